"""Running a scenario (moca_drake.app.scenario_config): the whole loop (moca_drake.teleoperation)
simulated in chunks, its outputs written, and the outcome measured on the plant (ScenarioRun.Metrics,
moca_drake.app.scenario_metrics).
"""

from dataclasses import dataclass, field
from pathlib import Path
import math
import sys
import time

import numpy as np
from pydrake.systems.analysis import Simulator

from moca_drake import json_out
from moca_drake.app import kernels
from moca_drake.plant.grasp import AdvanceWithGrasp
from moca_drake.analysis.metrics import OperatorMetrics
from moca_drake.robot.admittance import AdmittanceConfig
from moca_drake.app.live_sources import NO_SENDER_WARNING_S, LagWarning, LiveSourceHealth  # noqa: F401
from moca_drake.app.scenario_metrics import ScenarioMetrics
from moca_drake.analysis.signal_log import ExtractLog, SaveLog
from moca_drake.analysis.figures import PlotRun
from moca_drake.analysis.overlay import Legend
from moca_drake.analysis.visualization import (FollowBase, MakeMeshcat, RobotCameraView, SaveRecordingHtml,
                                               StartRecording)
from moca_drake.app.scenario_config import LoadScenario, ScenarioPath
from moca_drake.devices.operator_source import OperatorSource
from moca_drake.teleoperation import MakeTeleoperationDiagram, Teleoperation, TeleoperationConfig
from moca_drake.app.scenario_config import ResolveTasks, ScenarioConfig, ScenarioTeleoperationConfig

#: With a live operator, the lag of the simulation behind the wall clock (s) at which the loop
#: stops acting on the operator's frames (they are that much older than the person's motion): the
#: operator counts as lost for a moment (the base ramps to rest, the arm holds), the loop is paced
#: again from where it is, and the first time it says so, with the cause it can see. The camera's
#: own frame-to-command latency is 0.1-0.2 s (docs/operators.md); a quarter second more is a robot
#: visibly behind its operator.
LIVE_LAG_STOP_S = 0.25
#: The wall-clock window (s) over which the loop's own speed is reported when it falls behind.
LIVE_RATE_WINDOW_S = 2.0
#: How long (simulated s) a pacing stop holds the operator lost: the admittance's stop from its
#: speed limit to rest (AdmittanceConfig: 0.6 m/s at 2 m/s², 0.8 rad/s at 3 rad/s²), so that each
#: stop brings the base to rest before the operator's frames are acted on again.
LIVE_STOP_HOLD_S = max(v / a for v, a in zip(AdmittanceConfig().max_velocity, AdmittanceConfig().stop_deceleration))


#: The metrics that depend on the wall clock, not on the simulation (they differ from run to run).
TIMING_METRICS = ("realtime_factor", "wall_time_s", "realtime_lag_max_s", "camera_prepass_s",
                  "end_to_end_realtime_factor", "pacing_stops")
#: After a recording's last frame the operator is gone and the base's desired velocity ramps to
#: zero (AdmittanceConfig: 0.6 m/s at 2 m/s², 0.3 s); the run goes on this long (s) so that it
#: ends with the robot at rest, not at the last frame's speed.
RECORDING_RAMP_DOWN_S = 1.0

#: The loop's AdvanceTo() chunk: its progress, stop and live-lag checks (and the grasp and sleep
#: checks' restart).
CHUNK_S = 0.05


@dataclass
class ScenarioRun:
    """A scenario's loop built and initialized, ready to step (BuildScenario): the diagram of
    moca_drake.teleoperation (``teleop``), its Simulator, and what the run has seen so far."""

    config: ScenarioConfig
    teleop_config: TeleoperationConfig
    operator_source: OperatorSource
    tasks: list  # the synthetic operator's, resolved against the scene
    teleop: Teleoperation
    simulator: Simulator
    duration: float  # the simulated time the run is for (s)
    events: list = field(default_factory=list)  # the grasp's (moca_drake.plant.grasp)
    sleep_events: list = field(default_factory=list)  # the sleeping scene bodies' (moca_drake.plant.sleep)
    chunk_end: float = 0.0  # where the last chunk ended (s)
    meshcat: object = None  # where the robot is drawn (and recorded, with ``recording``)
    recording: bool = False
    warn: object = None  # warn(message): what the run says as it goes (default: stderr)
    # What Run() measured: its wall time, the largest lag behind a live operator, the times it fell
    # LIVE_LAG_STOP_S behind, where Ctrl-C stopped it, the camera's status at the end.
    wall_s: float = 0.0
    lag_max_s: float = 0.0
    pacing_stops: int = 0
    interrupted_at: float | None = None
    camera_status: dict | None = None
    _metrics: tuple | None = None  # (the time they are of, the metrics)
    _closed: bool = False  # a Run() closed the live devices (camera, Trigno) at its end

    @property
    def diagram(self):
        return self.teleop.diagram

    @property
    def context(self):
        return self.simulator.get_mutable_context()

    @property
    def plant(self):
        return self.teleop.moca.plant

    @property
    def plant_context(self):
        return self.plant.GetMyMutableContextFromRoot(self.context)

    @property
    def time(self) -> float:
        return self.context.get_time()

    def Advance(self, t: float) -> None:
        """Steps the loop to simulated time ``t`` (s), in CHUNK_S chunks on the grid the grasp's and
        the sleeping bodies' checks run on (moca_drake.plant.grasp.AdvanceWithGrasp). A ValueError
        for a time before the run's or beyond its ``duration`` (BuildScenario's)."""
        if not math.isfinite(t) or t < self.time - 1e-9:
            raise ValueError(f"ScenarioRun.Advance({t!r}): the run is at t = {self.time:g} s and cannot go back.")
        if t > self.duration + 1e-9:
            raise ValueError(f"ScenarioRun.Advance({t:g}): beyond the run's duration of {self.duration:g} s "
                             "(BuildScenario(..., duration=...) sets it; Run() goes to the end).")
        moca = self.teleop.moca
        while self.chunk_end < t - 1e-9:
            # The chunks' ends, not the context's time, make the grid: a grasp drawn in ends a chunk
            # within 1e-12 s of its end (moca_drake.plant.grasp.AdvanceInChecks).
            self.chunk_end = min(self.chunk_end + CHUNK_S, t)
            self.events += AdvanceWithGrasp(self.simulator, self.chunk_end, moca.plant, moca.grasp, moca.sleep,
                                            self.sleep_events)

    def Eval(self, port):
        """The value of an output port of the loop's diagram (a system's: ``run.teleop[name]``) now."""
        return port.Eval(port.get_system().GetMyContextFromRoot(self.context))

    def TasksDone(self) -> bool:
        """Whether a synthetic operator has worked through all its tasks (never for other operators)."""
        if self.operator_source.kind != "synthetic":
            return False
        operator = self.teleop["operator"]
        return operator.GetOutputPort("task_index").Eval(operator.GetMyContextFromRoot(self.context))[0] >= len(self.tasks)

    def TaskProgress(self) -> tuple[int, int] | None:
        """(tasks done, tasks) of a synthetic operator; None for other operators (no tasks)."""
        if self.operator_source.kind != "synthetic":
            return None
        operator = self.teleop["operator"]
        done = operator.GetOutputPort("task_index").Eval(operator.GetMyContextFromRoot(self.context))[0]
        return min(int(done), len(self.tasks)), len(self.tasks)

    def Run(self, progress=None) -> None:
        """Runs the loop to its end, as `moca-drake run` does: to ``duration``, or once a synthetic
        operator has worked through its tasks (after the first second). ``progress(t, T)`` is
        called every CHUNK_S of simulated time. A live operator's loop is paced to the wall clock
        (LIVE_LAG_STOP_S); live sources' troubles (no MVN datagram, bad EMG, a camera gone) are
        said through ``warn``. Ctrl-C stops it where it is (``interrupted_at``; Metrics() says so)
        and is raised again once the loop's devices are closed."""
        teleop, operator_source, T, context = self.teleop, self.operator_source, self.duration, self.context
        warn = self.warn or _warn
        if self._closed:
            raise ValueError("ScenarioRun.Run: this run's live devices were closed when its last Run() ended; "
                             "build a new run (BuildScenario) to run again.")
        self.interrupted_at = None
        if operator_source.live:
            # Every kernel loaded from numba's cache now, not at its first call inside the paced
            # loop (its first 50 ms chunk lagged 0.12 s behind the wall clock for those loads).
            kernels.Warm()
            self.simulator.ResetStatistics()  # paced from this Run's start
        trigno, camera = teleop.live.get("trigno"), teleop.live.get("camera")
        health = LiveSourceHealth(teleop.live)
        lag_max, pacing_stops, behind_until, paced = 0.0, 0, None, []
        behind = self.diagram.GetInputPort("loop_behind")
        started = time.perf_counter()
        start, t = started, self.time
        start -= t  # the lag below: wall clock minus simulated time since this Run began
        interrupted = None  # Ctrl-C: the run so far is written, then the interrupt goes on
        try:
            while t < T - 1e-9:
                t = min(t + CHUNK_S, T)
                self.Advance(t)
                health.Check(t, warn)
                if operator_source.live:
                    now = time.perf_counter()
                    lag = (now - start) - t  # wall clock minus simulated time since the (last) pacing start
                    lag_max = max(lag_max, lag)
                    paced.append((now, t))
                    while now - paced[0][0] > LIVE_RATE_WINDOW_S:
                        paced.pop(0)
                    if behind_until is not None and t >= behind_until - 1e-9:  # the base at rest: act again
                        behind.FixValue(context, [0.0])
                        behind_until = None
                    if lag > LIVE_LAG_STOP_S:
                        pacing_stops += 1
                        behind.FixValue(context, [1.0])
                        behind_until = t + LIVE_STOP_HOLD_S
                        if pacing_stops == 1:
                            warn(LagWarning(lag, t, paced, LIVE_LAG_STOP_S))
                        self.simulator.ResetStatistics()  # Drake's pacing, and ours, from here
                        start = now - t
                if progress is not None:
                    progress(t, T)
                if t > 1.0 and self.TasksDone():
                    break
        except KeyboardInterrupt:
            interrupted = self.time
        except BaseException:
            self._closed = True
            for device in (camera, trigno):
                if device is not None:
                    device.close()
            raise
        finally:
            if behind_until is not None:  # a stop not over when the loop ended: no stale hold
                behind.FixValue(context, [0.0])
        self.wall_s += time.perf_counter() - started
        if trigno is not None:
            trigno.close()  # STOP, then the sockets
        self.lag_max_s, self.pacing_stops = max(self.lag_max_s, lag_max), self.pacing_stops + pacing_stops
        if trigno is not None or camera is not None:
            self._closed = True
        if camera is not None:
            self.camera_status = camera.status()
            camera.close()
            if operator_source.record is not None:
                warn(f"moca-drake: the session's landmarks: {operator_source.record} (--operator "
                     f"landmarks:{operator_source.record} replays it)")
        self._metrics = None
        if interrupted is not None:
            self.interrupted_at = interrupted
            raise KeyboardInterrupt

    def Metrics(self) -> dict:
        """The run's metrics so far (docs/outputs.md; moca_drake.analysis.metrics) and its success
        by the scenario's criteria, as `moca-drake run --metrics` writes them (strict JSON:
        moca_drake.json_out.dumps)."""
        if self._metrics is not None and self._metrics[0] == self.time:
            return self._metrics[1]
        config, teleop, operator_source, plant, context = self.config, self.teleop, self.operator_source, self.plant, self.context
        moca, tasks, events = teleop.moca, self.tasks, self.events
        operator = teleop["operator"]
        operator_context = operator.GetMyContextFromRoot(context)
        synthetic = operator_source.kind == "synthetic"
        log, _ = ExtractLog(teleop.loggers, context, plant)
        wall = max(self.wall_s, 1e-9)
        task_log = operator.task_log(operator_context) if synthetic else []
        metrics = ScenarioMetrics(config, log, plant, task_log, events, tasks if synthetic else [],
                                 moca.arm_effort_limits())
        metrics["operator"] = operator_source.kind
        if teleop.calibration is not None:
            c = teleop.calibration
            metrics["calibration"] = {"source": c.source, "stature_m": round(float(c.body.subject.height), 3),
                                      "tracks_legs": c.tracks_legs, "frames": c.frames, "waited_s": c.waited_s}
        if self.camera_status is not None:
            metrics["camera"] = self.camera_status
        if operator_source.recorded:
            # The recording's end is its end: the operator's counts and state as they stood at its
            # last frame (what follows is the recording having ended, not frames rejected).
            last = float(operator.duration)
            metrics["recording_duration_s"] = round(last, 3)
            if context.get_time() > last + float(operator.frame_period):
                metrics["recording_ended_s"] = round(last + float(operator.frame_period), 3)
                metrics.update(OperatorMetrics(log, until=last))
                if "plant_state" in log:
                    v = plant.num_positions() + np.array([plant.GetJointByName(n).velocity_start() for n in ("base_x", "base_y")])
                    metrics["base_speed_at_end_m_s"] = round(float(np.hypot(*log["plant_state"][-1, v])), 3) + 0.0
        prepass = getattr(getattr(operator, "frames", None), "prepass_s", None)
        if prepass is not None:
            metrics["camera_prepass_s"] = round(float(prepass), 2)
        if operator_source.kind in ("mvnx", "stream") and not operator_source.emg and operator_source.trigno is None:
            metrics["no_emg"] = True  # the stiffness stays at the tele-impedance's floor
        metrics["sleep_events"] = [(round(t0, 2), e) for t0, e in self.sleep_events]
        ran = self.wall_s > 0.0  # Run() timed it (a run stepped by Advance alone has no wall time)
        metrics["wall_time_s"] = round(wall, 2) if ran else None
        metrics["realtime_factor"] = round(float(context.get_time()) / wall, 3) if ran else None
        if prepass is not None and ran:  # the video's estimator before the loop, and the loop: the user's wait
            metrics["end_to_end_realtime_factor"] = round(float(context.get_time()) / (wall + float(prepass)), 3)
        if operator_source.live:
            metrics["realtime_lag_max_s"] = round(self.lag_max_s, 3)
            metrics["pacing_stops"] = self.pacing_stops
        if self.interrupted_at is not None:
            metrics["interrupted_at_s"] = round(self.interrupted_at, 3)
            metrics["success"] = False
        self._metrics = (self.time, metrics)
        return metrics

    def Log(self) -> dict:
        """The signals so far as `--log` writes them (docs/outputs.md): each signal's array (samples
        × columns) under its name, its column names under ``<name>.columns``, and ``t``."""
        log, columns = ExtractLog(self.teleop.loggers, self.context, self.plant)
        out = dict(log)
        out.update({f"{name}.columns": np.array(cols) for name, cols in columns.items()})
        return out

    def SaveLog(self, path) -> None:
        """Writes Log() and the metrics to ``path`` (.npz), as `--log` does."""
        log, columns = ExtractLog(self.teleop.loggers, self.context, self.plant)
        SaveLog(path, log, columns, metadata=self.Metrics())

    def SaveHtml(self, path, view: str = "follow") -> None:
        """Writes the playback of the run so far to ``path`` (one HTML file), as `--html` does: the
        view ("follow": the robot kept in view, "robot": its camera_link, the paper's operator's,
        "scene": the scene's fixed view) and the overlay's legend. Needs BuildScenario(...,
        record=True)."""
        if not self.recording:
            raise ValueError("ScenarioRun.SaveHtml: the run is not recorded; build it with "
                             "BuildScenario(..., record=True).")
        if view not in ("follow", "robot", "scene"):
            raise ValueError(f"ScenarioRun.SaveHtml: view {view!r}: the views are follow, robot and scene.")
        log, _ = ExtractLog(self.teleop.loggers, self.context, self.plant)
        if view == "follow" and "plant_state" in log:
            FollowBase(self.meshcat, log["t"], log["plant_state"][:, :2])
        elif view == "robot" and "plant_state" in log:
            RobotCameraView(self.meshcat, log["t"], log["plant_state"][:, :3], _camera_at_origin(self.plant))
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        SaveRecordingHtml(self.meshcat, path, legend=Legend(self.teleop_config.overlay))

    def SavePlot(self, path) -> None:
        """Writes the run's figure (Fig. 4 and 5's signals) to ``path`` (PNG), as `--plot` does."""
        log, _ = ExtractLog(self.teleop.loggers, self.context, self.plant)
        PlotRun(log, self.Metrics(), path)


def BuildScenario(scenario: "ScenarioConfig | str | Path", operator: OperatorSource | None = None,
                  duration: float | None = None, meshcat=None, reflex: bool = True, overlay=None, warn=None,
                  record: bool = False, live_view: bool = False) -> ScenarioRun:
    """Builds a scenario's loop (a ScenarioConfig, or a scenario's name or YAML path) and its
    Simulator, initialized and ready to step (ScenarioRun.Advance). ``operator``: the operator
    (default: the synthetic one doing the scenario's tasks); ``duration``: the run's simulated time
    (default the scenario's; a recording's own length); ``meshcat``: draw the robot there, and
    with ``record`` record it for a playback (moca_drake.analysis.visualization, ``live_view``:
    keep the live view updating while recording); ``reflex=False`` leaves the collision reflex out;
    ``overlay``: what is drawn beside the robot (moca_drake.analysis.overlay.OverlayConfig);
    ``warn(message)``: told what a live calibration waits for (default: stderr); the diagram's
    notes (e.g. a recording without leg tracking) are in ``run.teleop.notes``."""
    if record and meshcat is None:
        meshcat = MakeMeshcat(quiet=True)  # a recording only: no "listening at" line
    config = scenario if isinstance(scenario, ScenarioConfig) else LoadScenario(
        scenario if Path(str(scenario)).suffix in (".yaml", ".yml") else ScenarioPath(str(scenario)))
    operator_source = operator or OperatorSource()
    tasks = ResolveTasks(config.tasks, config.scene, f"{config.source or config.name}: tasks")
    teleop_config = ScenarioTeleoperationConfig(config, operator_source)
    if not reflex:
        teleop_config.reflex = None
    if overlay is not None:
        teleop_config.overlay = overlay
    warn = warn or _warn
    teleop = MakeTeleoperationDiagram(teleop_config, tasks, meshcat=meshcat, notify=warn)
    simulator = Simulator(teleop.diagram)
    context = simulator.get_mutable_context()
    teleop.moca.grasp.Initialize(teleop.moca.plant.GetMyMutableContextFromRoot(context))
    if record:
        StartRecording(meshcat, live=live_view)
    if duration is not None:
        T = float(duration)
    elif operator_source.recorded:
        # The recording's last frame, one frame period (then the operator is gone and the base
        # stops), and the ramp-down: the run ends with the robot at rest.
        operator = teleop["operator"]
        T = float(operator.duration) + float(operator.frame_period) + RECORDING_RAMP_DOWN_S
    else:
        T = float(config.duration)
    simulator.Initialize()
    if operator_source.live:
        simulator.set_target_realtime_rate(1.0)
        simulator.ResetStatistics()  # pace from now, not from Initialize()
    return ScenarioRun(config=config, teleop_config=teleop_config, operator_source=operator_source, tasks=tasks,
                       teleop=teleop, simulator=simulator, duration=T, meshcat=meshcat, recording=record, warn=warn)


def _warn(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def RunScenario(config: "ScenarioConfig | str | Path", html: str | Path | None = None, duration: float | None = None,
                metrics_path: str | Path | None = None, log_path: str | Path | None = None,
                plot_path: str | Path | None = None, meshcat=None, progress=None,
                operator: OperatorSource | None = None, reflex: bool = True, warn=None,
                view: str = "follow", overlay=None, built=None) -> dict:
    """Runs a scenario (a ScenarioConfig, or a scenario's name or YAML path); returns the metrics,
    and writes them, the HTML playback, the signal log and the figures where asked.
    ``progress(t, T)`` is called as the simulation advances.

    ``operator`` chooses the operator (default: the synthetic one doing the scenario's tasks). A
    recorded operator plays until the recording ends (or ``duration``); live operators run in real
    time until ``duration``: the Simulator is paced to the wall clock, the largest lag of the
    simulation behind it is reported (metric ``realtime_lag_max_s``); whenever the lag exceeds
    LIVE_LAG_STOP_S the operator counts as lost for a moment (the diagram's ``loop_behind`` input,
    OperatorWatchdog: the base ramps to rest) and the loop is paced again from there (metric
    ``pacing_stops``), and ``warn(message)`` (default: print on stderr) says so the first time, with
    the loop's speed and the machine's load: a person never drives a robot that lags silently.
    ``reflex=False`` leaves the collision reflex out (TeleoperationConfig.reflex, on by default).
    ``view``: the playback's view: "follow" (the robot kept in view), "robot" (from its camera_link,
    what the paper's operator saw) or "scene" (the scene's fixed view). ``overlay``: what is drawn
    beside the robot in the playback and the live view (moca_drake.analysis.overlay.OverlayConfig; default:
    everything). ``built(run)``, if given, is called with the ScenarioRun once it is built, before
    it runs (the CLI's progress bar reads the operator's tasks from it).
    """
    warn = warn or _warn
    if view not in ("follow", "robot", "scene"):
        raise ValueError(f"RunScenario: view {view!r}: the views are follow, robot and scene.")
    live_view = meshcat is not None  # the caller shows it: keep it updating while recording
    run = BuildScenario(config, operator, duration=duration, meshcat=meshcat, reflex=reflex, overlay=overlay,
                        warn=warn, record=html is not None, live_view=live_view)
    for note in run.teleop.notes:
        warn(f"moca-drake: note: {note}")
    if built is not None:
        built(run)
    interrupted = False
    try:
        run.Run(progress)
    except KeyboardInterrupt:
        interrupted = True  # the run so far is written, then the interrupt goes on
    if html is not None:
        run.SaveHtml(html, view=view)
    metrics = run.Metrics()
    if metrics_path is not None:
        Path(metrics_path).parent.mkdir(parents=True, exist_ok=True)
        Path(metrics_path).write_text(json_out.dumps(metrics))
    if log_path is not None:
        run.SaveLog(log_path)
    if plot_path is not None:
        run.SavePlot(plot_path)
    if interrupted:
        raise KeyboardInterrupt
    return metrics


def _camera_at_origin(plant):
    """camera_link's pose in the world with the base at the origin (x = y = ψ = 0)."""
    context = plant.CreateDefaultContext()
    q = plant.GetPositions(context)
    for name in ("base_x", "base_y", "base_yaw"):
        q[plant.GetJointByName(name).position_start()] = 0.0
    plant.SetPositions(context, q)
    return plant.GetFrameByName("camera_link").CalcPoseInWorld(context)
