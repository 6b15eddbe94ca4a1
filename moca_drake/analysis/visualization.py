"""Meshcat: a live view on request, and the recording of a run saved as one self-contained HTML."""

import logging
import math
from html import escape as html_escape
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams, Role, SceneGraph
from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder


def MakeMeshcat(host: str = "localhost", port: int | None = None, quiet: bool = False) -> Meshcat:
    """Starts a Meshcat server bound to ``host`` (localhost unless asked otherwise). ``quiet``:
    without Drake's "Meshcat listening for connections at ..." line (for a recording nobody watches
    live)."""
    logger = logging.getLogger("drake")
    level = logger.level
    if quiet:
        logger.setLevel(logging.WARNING)
    try:
        return Meshcat(MeshcatParams(host=host, port=port))
    finally:
        logger.setLevel(level)


#: Where the playback's camera starts (camera position, target; world frame, m), per scene: the
#: whole task in view.
SCENE_CAMERAS = {
    "full_mission": ((-0.2, -4.6, 3.4), (2.2, 0.0, 0.6)),
    "navigation": ((-1.6, -3.6, 2.8), (1.6, 0.0, 0.4)),
}
DEFAULT_CAMERA = ((-2.2, -2.6, 2.2), (1.0, 0.0, 0.6))


def AddMocaVisualizer(
    builder: DiagramBuilder, scene_graph: SceneGraph, meshcat: Meshcat, publish_period: float = 1.0 / 32.0,
    scene: str | None = None,
) -> MeshcatVisualizer:
    """Adds a MeshcatVisualizer of the illustration geometry, named "meshcat_visualizer", and points
    the camera at the scene."""
    params = MeshcatVisualizerParams(role=Role.kIllustration, publish_period=publish_period, prefix="moca")
    visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)
    visualizer.set_name("meshcat_visualizer")
    camera, target = SCENE_CAMERAS.get(scene, DEFAULT_CAMERA)
    meshcat.SetCameraPose(np.array(camera), np.array(target))
    return visualizer


def StartRecording(meshcat: Meshcat, frames_per_second: float = 32.0, live: bool = False) -> None:
    """Starts recording; with ``live`` False the browser view is not updated while recording."""
    meshcat.StartRecording(frames_per_second=frames_per_second, set_visualizations_while_recording=live)


#: The follow camera's offset from the base (camera position, target; world axes, m): the robot and
#: what it works on fill the middle of the view.
FOLLOW_CAMERA = ((-1.5, -2.3, 1.8), (0.6, 0.0, 0.7))
#: Time constant of the follow camera's low-pass on the base position (s): it glides instead of
#: shaking with the base's small corrections.
FOLLOW_TIME_CONSTANT = 0.5


#: The scene trees the follow and robot-camera views move: the MeshcatVisualizer's and the overlay's.
VIEW_PATHS = ("/drake/moca", "/drake/overlay")


def FollowBase(meshcat: Meshcat, times: np.ndarray, base_xy: np.ndarray, frames_per_second: float = 32.0,
               paths: tuple = VIEW_PATHS) -> None:
    """Keeps the base in view through the recording: the camera is set at FOLLOW_CAMERA from the
    base's first position, and the scene (``paths``: the visualizer's and the overlay's trees) is moved by minus the
    low-passed base displacement, one key per recording frame (``times`` (n,), ``base_xy`` (n, 2),
    world), so that the robot stays where the camera looks while the world goes by. (Moving the
    camera instead does not follow: Meshcat's orbit controls keep it pointed at a fixed target.)
    Meshcat's own grid and axes, which would stay put, are hidden; the scene's floor remains. Call
    before SaveRecordingHtml; in the playback the camera can still be turned and zoomed."""
    times, base_xy = np.asarray(times, float), np.asarray(base_xy, float)
    if len(times) == 0:
        return
    p0 = np.array([base_xy[0, 0], base_xy[0, 1], 0.0])
    camera, target = (p0 + np.asarray(v) for v in FOLLOW_CAMERA)
    meshcat.SetCameraPose(camera, target)
    meshcat.SetProperty("/Grid", "visible", False)
    meshcat.SetProperty("/Axes", "visible", False)
    recording = meshcat.get_mutable_recording()
    frames = np.arange(0.0, times[-1] + 1e-9, 1.0 / frames_per_second)
    x = np.interp(frames, times, base_xy[:, 0]) - p0[0]
    y = np.interp(frames, times, base_xy[:, 1]) - p0[1]
    a = 1.0 - math.exp(-1.0 / (frames_per_second * FOLLOW_TIME_CONSTANT))
    fx, fy = 0.0, 0.0
    for k in range(len(frames)):
        fx += a * (x[k] - fx)
        fy += a * (y[k] - fy)
        for path in paths:
            recording.SetTransform(k, path, RigidTransform([-fx, -fy, 0.0]))


def RobotCameraView(meshcat: Meshcat, times: np.ndarray, base_xy_yaw: np.ndarray, X_WC0: RigidTransform,
                    frames_per_second: float = 32.0, paths: tuple = VIEW_PATHS) -> None:
    """The playback seen from the robot's camera (camera_link: z the optical axis, y down), what the
    paper's operator watched on a screen: Meshcat's camera is set at camera_link's first pose, and
    the scene is moved by X_WC(0) X_WC(t)⁻¹ each recording frame, so that it is seen from where
    camera_link is at t. ``X_WC0`` is camera_link's pose with the base at the origin;
    X_WC(t) = [R_z(ψ), (x, y, 0)] X_WC0 from the base's (x, y, ψ) (``base_xy_yaw`` (n, 3)).
    Meshcat's grid and axes are hidden. Call before SaveRecordingHtml."""
    times, q = np.asarray(times, float), np.asarray(base_xy_yaw, float)
    if len(times) == 0:
        return

    def X_WC(x, y, yaw):
        return RigidTransform(RotationMatrix.MakeZRotation(yaw), [x, y, 0.0]) @ X_WC0

    first = X_WC(*q[0])
    eye = first.translation()
    meshcat.SetCameraPose(eye, eye + first.rotation().matrix()[:, 2])
    meshcat.SetProperty("/Grid", "visible", False)
    meshcat.SetProperty("/Axes", "visible", False)
    recording = meshcat.get_mutable_recording()
    frames = np.arange(0.0, times[-1] + 1e-9, 1.0 / frames_per_second)
    x, y = np.interp(frames, times, q[:, 0]), np.interp(frames, times, q[:, 1])
    yaw = np.interp(frames, times, np.unwrap(q[:, 2]))
    for k in range(len(frames)):
        X = first @ X_WC(x[k], y[k], yaw[k]).inverse()
        for path in paths:
            recording.SetTransform(k, path, X)


def SaveRecordingHtml(meshcat: Meshcat, path: str | Path, legend=()) -> Path:
    """Stops the recording, publishes it and writes Meshcat's self-contained HTML to ``path``, with
    the playback's time shown in its lower left corner and, below it, ``legend``: (label, Rgba) pairs
    (moca_drake.analysis.overlay.Legend)."""
    meshcat.StopRecording()
    meshcat.PublishRecording()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    html = meshcat.StaticHtml()
    at = html.rfind("</body>")
    path.write_text(html[:at] + _PlaybackLegend(legend) + html[at:] if at >= 0 else html, encoding="utf-8")
    return path


def _PlaybackLegend(legend) -> str:
    """The HTML of the playback's time display and legend (no external resource); a URL ending in
    ``#t=SECONDS`` opens the playback paused at that time."""
    rows = "".join(
        f'<div><span style="display:inline-block;width:10px;height:10px;margin-right:5px;'
        f'background:rgb({round(255 * c.r())},{round(255 * c.g())},{round(255 * c.b())})"></span>'
        f"{html_escape(label)}</div>" for label, c in legend)
    return ('<div id="moca-legend" style="position:absolute;left:8px;bottom:8px;font:12px sans-serif;'
            'color:#222;background:rgba(255,255,255,0.8);padding:5px 8px;border-radius:4px;'
            f'pointer-events:none"><div id="moca-time">t = 0.00 s</div>{rows}</div>'
            "<script>setInterval(function () { try { var a = viewer.animator;"
            " document.getElementById('moca-time').textContent = 't = ' + a.time.toFixed(2) + ' s of '"
            " + a.duration.toFixed(1) + ' s'; } catch (e) {} }, 100);"
            # playback.html#t=60: opens paused at 60 s (a moment to show or to link to).
            " var moca_t = parseFloat((location.hash.match(/t=([0-9.]+)/) || [])[1]);"
            " if (moca_t >= 0) { setTimeout(function () { try { viewer.animator.pause();"
            " viewer.animator.seek(moca_t); viewer.animator.display_progress(moca_t); } catch (e) {} }, 300); }"
            "</script>")
