"""The HTML playback of a run opens in headless Chromium (Debian's package, which .ci/run
installs) with no network: the page loads, its 3D canvas shows something other than one colour,
and no request fails. Every network name resolves to nothing, so a page that tried to fetch
anything from outside would fail; Chromium's NetLog records every request and its error. The
checks are tried on pages that must fail them. The overlay (moca_drake.analysis.overlay) is found in the
rendered page by its colours: every part has a hue of its own, and its pixels are counted against
the same state rendered without the overlay."""

import json
import shutil
import subprocess

import numpy as np
from matplotlib.image import imread

from matplotlib.colors import rgb_to_hsv

from moca_drake.analysis.overlay import COLORS, OverlayConfig
from moca_drake.app.scenario_config import LoadScenario, ScenarioPath
from moca_drake.app.scenarios import RunScenario
from moca_drake.analysis.visualization import MakeMeshcat

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
# Chromium's own background services (time sync, updates, accounts), not the page.
BROWSER_HOSTS = ("google.com/", "googleapis.com/", "gstatic.com/", "gvt1.com/")
# Under --virtual-time-budget the screenshot comes once the budget has passed. A playing
# recording drew every 60 Hz frame of it in software WebGL (SwiftShader), which cost real time;
# the pages here are opened paused (#t=) or static and draw on demand, so the budget costs little
# (a static page: 2.6 s at 0.3 s of virtual time, 2.3 s at 10 s). Too short a budget hangs
# Chromium instead (0.1 s: no screenshot after 240 s), as the page's scripts and first frame take
# longer on a busy machine: 10 s leaves them that room.
VIRTUAL_TIME_MS = 10000
WINDOW = "640,480"
TIMEOUT_S = 240


def _screenshot(url: str, png, tmp_path) -> list[str]:
    """Renders url headless to png; returns the page's failed requests (URL and net error)."""
    assert CHROMIUM, "Chromium is needed for this test: apt-get install chromium (as .ci/run does)."
    profile = tmp_path / f"profile_{png.stem}"
    netlog = tmp_path / f"netlog_{png.stem}.json"
    try:
        result = subprocess.run(
            [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
             "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run", "--disable-background-networking",
             "--disable-component-update", "--disable-sync", f"--user-data-dir={profile}",
             f"--log-net-log={netlog}", "--host-resolver-rules=MAP * ~NOTFOUND",
             f"--window-size={WINDOW}", f"--virtual-time-budget={VIRTUAL_TIME_MS}", f"--screenshot={png}", url],
            capture_output=True, text=True, timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired as error:
        stderr = error.stderr.decode(errors="replace") if isinstance(error.stderr, bytes) else error.stderr or ""
        raise AssertionError(f"Chromium did not finish {url} within {TIMEOUT_S} s (virtual time "
                             f"{VIRTUAL_TIME_MS} ms, window {WINDOW}); stderr:\n{stderr[-2000:]}") from error
    assert png.is_file(), f"Chromium wrote no screenshot:\n{result.stderr[-2000:]}"
    return _failed_requests(json.loads(netlog.read_text()))


def _failed_requests(netlog: dict) -> list[str]:
    """The page's requests that ended with a network error, from a Chromium NetLog."""
    urls, errors = {}, {}
    for event in netlog["events"]:
        params = event.get("params", {})
        source = event["source"]["id"]
        if "url" in params:
            urls.setdefault(source, params["url"])
        if params.get("net_error", 0) < 0:
            errors[source] = params["net_error"]
    return [f"{url} (net error {errors[source]})" for source, url in urls.items()
            if source in errors and not any(host in url for host in BROWSER_HOSTS)]


def _robot_pixels(png) -> int:
    """The screenshot's pixels of the SUMMIT-XL's orange (summit_xl_steel.urdf: 0.93, 0.45, 0.10): a
    saturated orange hue (15-40°, saturation above 0.7), which nothing else in the navigation scene
    has (its door is a desaturated brown, its obstacles blue), whatever the shading."""
    from matplotlib.colors import rgb_to_hsv

    hsv = rgb_to_hsv(np.clip(imread(png)[..., :3], 0.0, 1.0))
    hue = hsv[..., 0] * 360.0  # (the overlay's colours: none in this band; the test draws without it)
    return int(np.count_nonzero((hue >= 15.0) & (hue <= 40.0) & (hsv[..., 1] > 0.7) & (hsv[..., 2] > 0.25)))


def _blank(png) -> bool:
    """True if the image is (nearly) one colour."""
    image = imread(png)[..., :3]
    colors, counts = np.unique((image * 255).astype(np.uint8).reshape(-1, 3), axis=0, return_counts=True)
    return counts.max() / counts.sum() > 0.98 or float(image.std()) < 0.01


def test_playback_renders_offline(tmp_path):
    html = tmp_path / "navigation.html"
    config = LoadScenario(ScenarioPath("navigation"))
    RunScenario(config, html=html, duration=2.0, overlay=OverlayConfig.Parse("none"))  # the robot and the scene alone
    png = tmp_path / "navigation.png"
    # Opened at #t= the playback starts paused there: the screenshot does not wait for the
    # autoplaying animation's frames (software WebGL draws each in real time: minutes on a busy
    # 2-core machine, seconds paused).
    failed = _screenshot(html.as_uri() + "#t=1.0", png, tmp_path)
    assert not failed, failed
    assert not _blank(png)
    # The robot itself is drawn (not only the viewer's background or the scene): its base's orange.
    assert _robot_pixels(png) >= 200, _robot_pixels(png)
    # The time display follows the playback: opened at #t=1.5 it reads that time of the 2 s run.
    dom = subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
                          "--enable-unsafe-swiftshader", "--no-first-run", f"--user-data-dir={tmp_path / 'dom'}",
                          "--host-resolver-rules=MAP * ~NOTFOUND", f"--window-size={WINDOW}",
                          f"--virtual-time-budget={VIRTUAL_TIME_MS}", "--dump-dom", html.as_uri() + "#t=1.5"],
                         capture_output=True, text=True, timeout=TIMEOUT_S).stdout
    assert '<div id="moca-time">t = 1.50 s of 2.0 s</div>' in dom, dom[dom.find("moca-legend") - 100:][:400]


def test_the_checks_can_fail(tmp_path):
    """An empty page is blank, and a page that fetches a script from outside logs a failed load."""
    empty = tmp_path / "empty.html"
    empty.write_text("<html><body style='background:#fff'></body></html>")
    png = tmp_path / "empty.png"
    _screenshot(empty.as_uri(), png, tmp_path)
    assert _blank(png) and _robot_pixels(png) == 0
    fetching = tmp_path / "fetching.html"
    fetching.write_text("<html><body><script src='https://cdn.example.org/three.min.js'></script></body></html>")
    failed = _screenshot(fetching.as_uri(), tmp_path / "fetching.png", tmp_path)
    assert any("cdn.example.org" in f for f in failed), failed


def _hue_counts(png, hues: dict, tolerance_deg: float = 12.0) -> dict:
    """Pixels of each hue (degrees) among the saturated, lit ones (saturation > 0.4, value > 0.2:
    shading and half transparency over the grey floor keep a colour's hue)."""
    hsv = rgb_to_hsv(imread(png)[..., :3].reshape(-1, 3))
    lit = hsv[(hsv[:, 1] > 0.4) & (hsv[:, 2] > 0.2), 0] * 360.0
    return {name: int(np.sum(np.abs((lit - h + 180.0) % 360.0 - 180.0) <= tolerance_deg)) for name, h in hues.items()}


def test_overlay_draws_every_part(tmp_path):
    """The door pull at 9 s (Manipulation, the handle held, the base pulled back): the same state
    rendered with the overlay and without; each part's hue appears only with it."""
    parts = {"operator": "operator", "support polygon": "support", "CoP": "cop",
             "virtual-torque arrow": "virtual_torque", "stiffness ellipsoid": "stiffness",
             "mode (Manipulation)": "manipulation"}
    hues = {name: float(rgb_to_hsv(np.array([[COLORS[c].r(), COLORS[c].g(), COLORS[c].b()]]))[0, 0] * 360.0)
            for name, c in parts.items()}
    counts = {}
    for overlay in ("all", "none"):
        meshcat = MakeMeshcat(quiet=True)
        RunScenario(LoadScenario(ScenarioPath("door_opening")), meshcat=meshcat, duration=9.0,
                    overlay=OverlayConfig.Parse(overlay))
        page = tmp_path / f"overlay_{overlay}.html"
        page.write_text(meshcat.StaticHtml())  # the live scene at 9 s, no animation
        png = tmp_path / f"overlay_{overlay}.png"
        failed = _screenshot(page.as_uri(), png, tmp_path)
        assert not failed, failed
        counts[overlay] = _hue_counts(png, hues)
    for name in parts:
        # At 640 x 480 the smallest part (the CoP's 5 cm ball between the feet) covers about 25 pixels.
        assert counts["all"][name] - counts["none"][name] >= 10, (name, counts)
