"""The HTML playback of a run opens in headless Chromium (Debian's package, which .ci/run
installs) with no network: the page loads, its 3D canvas shows something other than one colour,
and no request fails. Every network name resolves to nothing, so a page that tried to fetch
anything from outside would fail; Chromium's NetLog records every request and its error. The
checks are tried on pages that must fail them."""

import json
import shutil
import subprocess

import numpy as np
from matplotlib.image import imread

from moca_drake.scenarios import LoadScenario, RunScenario, ScenarioPath

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
# Chromium's own background services (time sync, updates, accounts), not the page.
BROWSER_HOSTS = ("google.com/", "googleapis.com/", "gstatic.com/", "gvt1.com/")
# Under --virtual-time-budget the screenshot comes after every animation frame of the budget has
# been drawn, and with software WebGL (SwiftShader) each 60 Hz frame of the playing recording
# costs real time: 8 s of virtual time at 800x600 took 3-16 s here and over 180 s on a slower
# 2-core machine. One virtual second is enough for the page's scripts to build the scene and draw.
VIRTUAL_TIME_MS = 1000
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


def _blank(png) -> bool:
    """True if the image is (nearly) one colour."""
    image = imread(png)[..., :3]
    colors, counts = np.unique((image * 255).astype(np.uint8).reshape(-1, 3), axis=0, return_counts=True)
    return counts.max() / counts.sum() > 0.98 or float(image.std()) < 0.01


def test_playback_renders_offline(tmp_path):
    html = tmp_path / "navigation.html"
    config = LoadScenario(ScenarioPath("navigation"))
    RunScenario(config, html=html, duration=2.0)
    text = html.read_text()
    assert "<canvas" in text or "three" in text.lower()
    png = tmp_path / "navigation.png"
    failed = _screenshot(html.as_uri(), png, tmp_path)
    assert not failed, failed
    assert not _blank(png)


def test_the_checks_can_fail(tmp_path):
    """An empty page is blank, and a page that fetches a script from outside logs a failed load."""
    empty = tmp_path / "empty.html"
    empty.write_text("<html><body style='background:#fff'></body></html>")
    png = tmp_path / "empty.png"
    _screenshot(empty.as_uri(), png, tmp_path)
    assert _blank(png)
    fetching = tmp_path / "fetching.html"
    fetching.write_text("<html><body><script src='https://cdn.example.org/three.min.js'></script></body></html>")
    failed = _screenshot(fetching.as_uri(), tmp_path / "fetching.png", tmp_path)
    assert any("cdn.example.org" in f for f in failed), failed
