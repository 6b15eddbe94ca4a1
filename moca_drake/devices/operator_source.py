"""Where the operator's signals come from: the synthetic operator, an MVNX recording with EMG
files, a live MVN stream with Trigno EMG, or the gamepad; picked and calibrated in one place
(AddOperatorSource), as an experimenter calibrates a subject before a session.
"""

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path
import time

import numpy as np
from pydrake.systems.framework import DiagramBuilder, LeafSystem, OutputPort

from moca_drake.errors import InputError
from moca_drake.human.emg import EmgConfig, EmgProcessor, mvc_from_recording
from moca_drake.devices.emg_csv import read_emg_csv
from moca_drake.human.human_signal import EMG_CHANNELS
from moca_drake.devices.mvnx import BodyModelFromMvnx, read_mvnx
from moca_drake.devices.recorded_operator import RecordedOperator
from moca_drake.human.sesc import IdentifySesc, SescModel, sesc_from_body
from moca_drake.human.synthetic_operator import SyntheticOperator
from moca_drake.devices.trigno import TrignoConfig
from moca_drake.devices.calibration import Calibration, CalibrateFromFile, CalibrateFromStream, CalibrationConfig
from moca_drake.devices.emg_csv import EmgCsvError
from moca_drake.devices.gamepad import GamepadManipulationConfig, GamepadTeleop, MeshcatGamepad
from moca_drake.devices.mvn_stream import LiveOperator, MvnStreamReceiver
from moca_drake.devices.trigno import TrignoClient, TrignoEmg
from moca_drake.human.body_model import BodyModel
from moca_drake.devices.camera.camera_operator import CalibrateLandmarks, CameraOperator, RecordedCameraFrames
from moca_drake.devices.operator_grammar import OPERATOR_GRAMMAR
from moca_drake.devices.camera.mediapipe_pose import ReadVideoWithProgress
from moca_drake.devices.camera.landmark_frames import LoadLandmarks
from moca_drake.devices.camera.webcam import LiveCameraFrames, WebcamConfig


@dataclass
class OperatorSource:
    """Where the operator's signals come from.

    - ``synthetic``: the SyntheticOperator working through the scenario's tasks (calibrated like a
      subject: SESC from its static postures on a force plate, EMG MVC from its MVC trial).
    - ``mvnx``: an Xsens MVNX recording (``mvnx``), optionally with EMG (``emg``, CSV), played back in
      simulated time. The body model comes from the file's segment points and ``subject_mass``; with
      no force-plate calibration, the SESC is that body model's (de Leva) parameters. The EMG MVC is
      the 99th percentile of the artefact-rejected envelope of the MVC trial (``mvc``, CSV, as the
      EMG) when given, else of the recording's own.
      No hand command is recorded: the hand stays open.
    - ``stream``: a live MVN network stream (MXTP02) on ``host``:``port`` (127.0.0.1 unless asked); the body model
      calibrated to the operator (from ``calibration``, an MVNX file of the subject, or the
      stream's first still seconds; ``subject_mass`` for the masses), the SESC that body's; an
      upper-body suit detected then; no hand command. EMG from a
      Delsys Trigno SDK server when ``trigno`` is given (moca_drake.devices.trigno), normalized by the
      MVC trial ``mvc`` (CSV, recorded with the same sensors); without it none (the stiffness stays
      at its floor).
    - ``gamepad``: a gamepad (Meshcat's, which needs ``meshcat``; or ``gamepad``, a function of
      time giving a moca_drake.devices.gamepad.GamepadInput, for a script) in both modes
      (GamepadTeleop: the sticks drive the base in Locomotion through the admittance and move the
      TCP target in Manipulation, the trigger sets the stiffness, buttons switch the mode and the
      hand). It gives the robot its commands itself, in place of the human side's estimators; a
      standing synthetic operator supplies the body signals the plausibility gate and the
      operator watchdog watch (and the overlay draws).
    - ``video``: a video file of a person (``video``), its MediaPipe landmarks computed before the
      run (devices/camera/mediapipe_pose.py, the ``webcam`` extra) and played in simulated time;
      ``webcam``: a live camera (OpenCV index ``camera``), its estimator in a process of its own
      (devices/camera/webcam.py). The 23-segment body from the landmarks (devices/camera/pose_landmarks.py),
      calibrated on the first second the person stands in view (``subject_mass`` for the masses),
      the SESC that body's; the SoftHand from the right hand's closure, the co-contraction from
      the left fist's, a stand-in for the EMG (devices/camera/camera_operator.py). ``landmarks``: such
      landmarks saved before (landmark_frames.SaveLandmarks: a video's, a webcam session's, a
      converted motion capture's), played as a video's without MediaPipe.
    """

    kind: str = "synthetic"
    mvnx: str | None = None
    emg: str | None = None
    mvc: str | None = None  # a dedicated MVC trial for the EMG's normalisation (CSV, as emg)
    port: int = 9763
    subject_mass: float = 75.0
    trigno: "TrignoConfig | None" = None  # live EMG with the stream (moca_drake.devices.trigno)
    # The address the MVN stream is received on: this machine only unless asked (stream:HOST:PORT,
    # e.g. 0.0.0.0 for MVN on another computer).
    host: str = "127.0.0.1"
    # The stream's calibration to the operator (moca_drake.devices.calibration): from an MVNX file of
    # the same subject (stream:PORT,calibration:FILE.mvnx), else from the stream's first still
    # seconds (``calibration_config``).
    calibration: str | None = None
    calibration_config: "CalibrationConfig | None" = None
    # The webcam's OpenCV index (kind "webcam"), or a video file played as a live camera.
    camera: "int | str" = 0
    video: str | None = None  # the video file (kind "video"), or the landmark file (kind "landmarks")
    record: str | None = None  # where a webcam session's landmarks are saved (.npz), at its end
    webcam: "WebcamConfig | None" = None  # the live camera's settings (moca_drake.devices.camera.webcam)
    # A scripted gamepad for kind "gamepad": read(t) -> GamepadInput | None (default: Meshcat's).
    gamepad: object = None

    @staticmethod
    def Parse(text: str) -> "OperatorSource":
        """From the CLI's form, operator_grammar.OPERATOR_GRAMMAR."""
        if text in ("synthetic", "gamepad"):
            return OperatorSource(kind=text)
        if text == "webcam" or text.startswith(("webcam:", "webcam,")):
            head, *parts = text.split(",")
            index = head[len("webcam:"):] if head.startswith("webcam:") else "0"
            if index.isdigit():
                source = OperatorSource(kind="webcam", camera=int(index))
            elif index and Path(index).is_file():  # a video played as a live camera, at its frame rate
                source = OperatorSource(kind="webcam", camera=index)
            else:
                raise InputError(f"--operator {text!r}: webcam:INDEX needs the camera's number (0 for the first), "
                                 "or a video file to play as a live camera.")
            for part in parts:
                kind, _, name = part.partition(":")
                if kind != "record" or not name.endswith(".npz") or source.record is not None:
                    raise InputError(f"--operator {text!r}: after webcam[:INDEX] record:FILE.npz can follow (the "
                                     f"session's landmarks, for landmarks:FILE.npz), got {part!r}.")
                source.record = name
            return source
        if text.startswith("landmarks:"):
            if not text[len("landmarks:"):]:
                raise InputError(f"--operator {text!r}: landmarks: needs a file name.")
            return OperatorSource(kind="landmarks", video=text[len("landmarks:"):])
        if text.startswith("video:"):
            if not text[len("video:"):]:
                raise InputError(f"--operator {text!r}: video: needs a file name.")
            return OperatorSource(kind="video", video=text[len("video:"):])
        if text.startswith("mvnx:"):
            parts = text.split(",")
            source = OperatorSource(kind="mvnx", mvnx=parts[0][len("mvnx:"):])
            for part in parts[1:]:
                kind, _, name = part.partition(":")
                if kind not in ("emg", "mvc") or getattr(source, kind) is not None:
                    raise InputError(f"--operator {text!r}: after the MVNX file emg:FILE and then mvc:FILE can follow, "
                                     f"got {part!r}.")
                if not name:
                    raise InputError(f"--operator {text!r}: {kind}: needs a file name.")
                setattr(source, kind, name)
            if not source.mvnx:
                raise InputError(f"--operator {text!r}: mvnx: needs a file name.")
            if source.mvc is not None and source.emg is None:
                raise InputError(f"--operator {text!r}: mvc:FILE (an MVC trial) needs the recording's emg:FILE.")
            return source
        if text.startswith("stream:"):
            parts = text.split(",")
            host, _, port_text = parts[0][len("stream:"):].rpartition(":")
            try:
                port = int(port_text)
            except ValueError:
                raise InputError(f"--operator {text!r}: stream:[HOST:]PORT needs a UDP port number.") from None
            if not 1 <= port <= 65535:
                raise InputError(f"--operator {text!r}: a UDP port is a number from 1 to 65535.")
            source = OperatorSource(kind="stream", port=port, host=host or "127.0.0.1")
            for part in parts[1:]:
                kind, _, name = part.partition(":")
                if kind == "emg" and name.startswith("trigno:") and source.trigno is None:
                    source.trigno = TrignoConfig.Parse(name[len("trigno:"):])
                elif kind == "mvc" and name and source.mvc is None:
                    source.mvc = name
                elif kind == "calibration" and name and source.calibration is None:
                    source.calibration = name
                else:
                    raise InputError(f"--operator {text!r}: after stream:PORT emg:trigno:HOST[:CMD_PORT:DATA_PORT]"
                                     f"[/BICEPS/TRICEPS], mvc:FILE and calibration:FILE.mvnx can follow, got {part!r}.")
            if source.trigno is not None and source.mvc is None:
                raise InputError(f"--operator {text!r}: live EMG needs an MVC trial recorded with the same sensors: "
                                 "add ,mvc:FILE (`moca-drake trigno-record HOST --out FILE.csv` records one).")
            if source.mvc is not None and source.trigno is None:
                raise InputError(f"--operator {text!r}: mvc:FILE needs the live EMG emg:trigno:HOST before it.")
            return source
        import difflib

        kinds = ["synthetic", "mvnx", "stream", "gamepad", "webcam", "video", "landmarks"]
        near = difflib.get_close_matches(text.split(":")[0].split(",")[0], kinds, n=1)
        hint = f" (did you mean {near[0]}?)" if near else ""
        raise InputError(f"--operator {text!r}{hint}: expected {OPERATOR_GRAMMAR}.")

    @property
    def live(self) -> bool:
        return self.kind in ("stream", "gamepad", "webcam")

    @property
    def recorded(self) -> bool:
        """A recording that plays to its end (an MVNX file, a video)."""
        return self.kind in ("mvnx", "video", "landmarks")


def _recorded_mvc(emg_config, emg, trial=None) -> np.ndarray:
    """The MVC normalisation of a recorded EMG file, with the filters designed for the file's own
    sample rate (set in ``emg_config``): the 99th percentile of the envelope after its first 0.5 s,
    its artefacts rejected (moca_drake.human.emg.reject_artefacts), of the dedicated MVC trial
    ``trial`` when given (an EmgRecording at the same sample rate), else of the recording itself.
    A rate too low for surface EMG, a recording under 1 s, a trial at another rate or a flat
    channel is an error naming the file."""
    emg_config.sample_rate = float(emg.sample_rate)
    try:
        processor = EmgProcessor(emg_config)
    except ValueError:
        raise EmgCsvError(f"{emg.path}: sampled at {emg.sample_rate:.0f} Hz, too low for surface EMG: its "
                          f"{emg_config.band[0]:.0f}-{emg_config.band[1]:.0f} Hz band needs more than "
                          f"{2 * emg_config.band[1]:.0f} Hz (1 kHz or more).") from None
    source = trial if trial is not None else emg
    if trial is not None and abs(trial.sample_rate - emg.sample_rate) > 0.01 * emg.sample_rate:
        raise EmgCsvError(f"{trial.path}: the MVC trial is sampled at {trial.sample_rate:.0f} Hz, the recording "
                          f"{emg.path} at {emg.sample_rate:.0f} Hz: both must come from the same acquisition.")
    duration = float(source.times_s[-1] - source.times_s[0])
    if duration < 1.0:
        raise EmgCsvError(f"{source.path}: {duration:.2f} s of EMG; the MVC normalisation needs at least 1 s.")
    mvc = mvc_from_recording(processor, source.samples, percentile=99.0)
    flat = [name for name, value in zip(EMG_CHANNELS, mvc) if not value > 0.0]
    if flat:
        raise EmgCsvError(f"{source.path}: the {flat[0]} channel carries no signal (its envelope is zero)." if len(flat) == 1
                          else f"{source.path}: the {' and '.join(flat)} channels carry no signal (their envelopes are zero).")
    return mvc


@dataclass
class Operator:
    """What AddOperatorSource added: the operator's system and what the human side needs from it.

    ``system`` ("operator") outputs ``segment_poses`` (the 23 segments' poses), and, as its kind
    has them, ``frame_time`` (the frames' own time stamps), ``emg`` and ``hand_closure_commanded``.
    """

    system: LeafSystem
    body: BodyModel  # the operator's body model (segment lengths, masses)
    sesc: SescModel  # the SESC the CoP estimator takes
    emg: OutputPort  # the EMG samples the tele-impedance takes (none: the stiffness stays at its floor)
    tracks_legs: bool  # False: an upper-body suit (no feet, so no support polygon, no CoP)
    frame_time: OutputPort | None = None  # the frames' own time stamps (a recording's, a stream's)
    hand_closure: OutputPort | None = None  # the hand command; None: the hand stays open
    # A device that gives the robot its commands itself (the gamepad: a GamepadTeleop, with the
    # ports of the human side's outputs), in place of the human side's estimators.
    commands: LeafSystem | None = None
    # Whether the operator watches the robot (the synthetic one: inputs base_pose_observed,
    # ee_pose_observed, phase_observed).
    observes_robot: bool = False
    # The EMG processing the tele-impedance takes (its MVC normalisation from this operator's trial).
    emg_config: EmgConfig | None = None
    calibration: Calibration | None = None  # a live stream's calibration to the operator
    # The live devices' handles, for their health checks: "mvn_stream" (MvnStreamReceiver),
    # "trigno" (TrignoClient).
    live: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)  # what the user should know (e.g. no leg tracking)
    systems: dict = field(default_factory=dict)  # the systems added beside ``system`` (name -> system)


def AddOperatorSource(builder: DiagramBuilder, config, tasks, meshcat=None, notify=None) -> Operator:
    """Adds the operator of ``config.operator_source`` (a TeleoperationConfig's): a
    SyntheticOperator working through ``tasks``, a RecordedOperator of an MVNX recording, a
    LiveOperator of an MVN stream (with a TrignoEmg for live EMG), or the gamepad (Meshcat's,
    ``meshcat``) beside a standing synthetic operator; and calibrates what the human side needs
    from it, as an experimenter calibrates a subject before a session. A synthetic operator's SESC
    is identified from its own calibration postures and its EMG MVC (in ``Operator.emg_config``;
    ``config`` is not modified) from its own MVC recording; a recording's MVC is the 99th
    percentile of the envelope of its MVC trial (or of the recording itself), artefacts rejected.
    A live stream is calibrated to the operator (moca_drake.devices.calibration: from
    ``source.calibration``, an MVNX file of the subject, or from the stream's first still seconds,
    ``notify(message)`` told as it waits)."""
    add = builder.AddNamedSystem
    source = config.operator_source
    emg_config = copy.deepcopy(config.tele_impedance.emg)  # its MVC and rate set below, for the Operator
    operator_config = copy.deepcopy(config.operator)
    operator_config.planner_scale = config.planner.scale  # the hand's motion is scaled so onto the robot
    processor = EmgProcessor(emg_config)
    if source.kind == "gamepad" and meshcat is None and source.gamepad is None:
        raise InputError("The gamepad operator needs Meshcat (moca-drake run ... --meshcat).")
    if source.kind in ("synthetic", "gamepad"):
        system = add("operator", SyntheticOperator(tasks if source.kind == "synthetic" else [], operator_config))
        sesc = IdentifySesc(*system.calibration_data(config.calibration_postures, config.calibration_noise),
                            prior=system.nominal_body)
        emg_config.mvc = list(mvc_from_recording(processor, system.mvc_recording(), percentile=50.0))
        operator = Operator(system=system, body=system.body, sesc=sesc, emg=system.GetOutputPort("emg"),
                            tracks_legs=True, hand_closure=system.GetOutputPort("hand_closure_commanded"),
                            observes_robot=True)
        if source.kind == "gamepad":
            tele = config.tele_impedance
            pad_config = GamepadManipulationConfig(
                min_stiffness=tele.min_stiffness, max_stiffness=tele.max_stiffness,
                rotational_stiffness=tele.rotational_stiffness, max_lead=config.planner.max_lead,
                max_lead_angle=config.planner.max_lead_angle)
            gamepad = add("gamepad", GamepadTeleop(source.gamepad or MeshcatGamepad(meshcat), pad_config))
            operator.commands = gamepad
            operator.hand_closure = gamepad.GetOutputPort("hand_closure_commanded")
            operator.systems["gamepad"] = gamepad
        operator.emg_config = emg_config
        return operator
    if source.kind == "mvnx":
        recording = read_mvnx(source.mvnx)
        emg = read_emg_csv(source.emg) if source.emg else None
        trial = read_emg_csv(source.mvc) if source.mvc else None
        system = add("operator", RecordedOperator(recording, emg))
        body = BodyModelFromMvnx(recording, source.subject_mass)
        sesc = SescModel(d=sesc_from_body(body), calibration_rms_m=float("nan"), num_postures=0)
        if emg is not None:
            emg_config.mvc = list(_recorded_mvc(emg_config, emg, trial))
        operator = Operator(system=system, body=body, sesc=sesc, emg=system.GetOutputPort("emg"),
                            tracks_legs=system.tracks_legs, frame_time=system.GetOutputPort("frame_time"))
        _note_legs(operator)
        operator.emg_config = emg_config
        return operator
    if source.kind == "stream":
        live, emg = {}, None
        if source.trigno is not None:
            trial = read_emg_csv(source.mvc)
            client = TrignoClient(source.trigno)  # asks the server its rate (FRAME INTERVAL?, MAX SAMPLES EMG?)
            rate = client.sample_rate
            if abs(trial.sample_rate - rate) > 0.01 * rate:
                client.close()
                raise InputError(f"{source.mvc}: the MVC trial is sampled at {trial.sample_rate:.1f} Hz, the Trigno "
                                 f"server's EMG at {rate:.1f} Hz: record the trial with the same sensors "
                                 "(moca-drake trigno-record).")
            try:
                emg_config.mvc = list(_recorded_mvc(emg_config, trial))
            except BaseException:
                client.close()
                raise
            emg_config.sample_rate = rate  # the live EMG's filters at the server's rate
            trigno_emg = add("trigno_emg", TrignoEmg(client, period=config.operator.period))
            emg = trigno_emg.GetOutputPort("emg")
            live["trigno"] = client
        try:
            receiver = MvnStreamReceiver(source.port, host=source.host)
        except BaseException:
            if "trigno" in live:
                live["trigno"].close()
            raise
        try:
            if source.calibration is not None:
                calibration = CalibrateFromFile(source.calibration, source.subject_mass)
            else:
                calibration = CalibrateFromStream(receiver, source.subject_mass, source.calibration_config,
                                                  notify=notify)
        except BaseException:
            receiver.close()
            if "trigno" in live:
                live["trigno"].close()
            raise
        live["mvn_stream"] = receiver
        system = add("operator", LiveOperator(receiver, tracks_legs=calibration.tracks_legs))
        body = calibration.body
        sesc = SescModel(d=sesc_from_body(body), calibration_rms_m=float("nan"), num_postures=0)
        operator = Operator(system=system, body=body, sesc=sesc, emg=emg or system.GetOutputPort("emg"),
                            tracks_legs=calibration.tracks_legs,
                            frame_time=system.GetOutputPort("frame_time"), calibration=calibration, live=live,
                            notes=[calibration.Describe()],
                            systems={"trigno_emg": trigno_emg} if source.trigno is not None else {})
        _note_legs(operator)
        operator.emg_config = emg_config
        return operator
    if source.kind in ("video", "webcam", "landmarks"):
        return _AddCameraOperator(builder, config, source, emg_config, notify)
    raise ValueError(f"OperatorSource.kind must be synthetic, mvnx, stream, gamepad, webcam or video, got "
                     f"{source.kind!r}.")


def _AddCameraOperator(builder: DiagramBuilder, config, source: OperatorSource, emg_config: EmgConfig,
                       notify=None) -> Operator:
    """A video's or a webcam's operator (devices/camera/camera_operator.py), calibrated on the first
    second the person stands in view; the EMG stand-in's MVC from its unit-activation trial."""
    if source.kind in ("video", "landmarks"):
        prepass = None
        if source.kind == "video":
            if notify is not None:
                notify(f"moca-drake: {source.video}: finding the person in every frame (MediaPipe) ...")
            start = time.perf_counter()
            landmarks = ReadVideoWithProgress(source.video, quiet=notify is None)
            prepass = time.perf_counter() - start
        else:
            landmarks = LoadLandmarks(source.video)
        frames = RecordedCameraFrames(landmarks, CalibrateLandmarks(landmarks, source.subject_mass))
        frames.prepass_s = prepass
        live = {}
    else:
        frames = LiveCameraFrames.Start(source.camera, source.subject_mass, config=source.webcam, notify=notify,
                                        pace=isinstance(source.camera, str), record=source.record)
        live = {"camera": frames}
    operator_config = config.operator
    try:
        system = builder.AddNamedSystem("operator", CameraOperator(
            frames, period=operator_config.period, emg_rate=operator_config.emg_rate,
            emg_amplitude=operator_config.emg_amplitude, seed=operator_config.seed))
    except BaseException:
        frames.close()  # a live camera's worker process
        raise
    emg_config.sample_rate = operator_config.emg_rate
    emg_config.mvc = list(mvc_from_recording(EmgProcessor(emg_config), system.mvc_recording(), percentile=50.0))
    body = frames.mapping.body
    sesc = SescModel(d=sesc_from_body(body), calibration_rms_m=float("nan"), num_postures=0)
    where = source.video if source.kind != "webcam" else f"webcam {source.camera}"
    notes = [f"{where}: the body from MediaPipe's landmarks (stature {body.subject.height:.2f} m from the "
             "calibration); the SoftHand follows the right fist; the co-contraction, which a camera cannot see, is "
             "the left fist's clench (a stand-in for EMG)."]
    upper_body = frames.mapping.upper_body
    if upper_body:
        notes.append(f"{where}: upper body only: Locomotion disabled (no feet in view, so no lean; the base does not "
                     "drive); the arm gestures and Manipulation work.")
    for side, relaxed in zip(("right", "left"), frames.mapping.hands_relaxed):
        if not math.isfinite(relaxed):
            notes.append(f"{where}: the {side} hand was not seen relaxed in the calibration: "
                         + ("the SoftHand stays open" if side == "right" else "the stiffness stays at its floor")
                         + " until it is seen with the arms at the sides.")
    drops = frames.drops() if hasattr(frames, "drops") else {}
    if any(drops.values()):
        notes.append(f"{where}: frames that give no body: " + ", ".join(f"{n} {k.replace('_', ' ')}"
                                                                        for k, n in drops.items() if n) + ".")
    return Operator(system=system, body=body, sesc=sesc, emg=system.GetOutputPort("emg"), tracks_legs=not upper_body,
                    frame_time=system.GetOutputPort("frame_time"),
                    hand_closure=system.GetOutputPort("hand_closure_commanded"), emg_config=emg_config, live=live,
                    notes=notes)


def _note_legs(operator: Operator) -> None:
    """A recording or stream without leg tracking (an "UpperBody" configuration: no feet, so no
    support polygon and no CoP) leaves Locomotion's input neutral (AddHumanSide); the user is told."""
    if not operator.tracks_legs:
        system = operator.system
        operator.notes.append(f"{system.source_path}: configuration {system.configuration!r} has no leg tracking: "
                              "the feet, and so the lean, are not measured; Locomotion input stays neutral (the base "
                              "does not drive); the arm gestures and Manipulation work.")
