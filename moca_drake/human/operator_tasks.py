"""The synthetic operator's tasks and settings (moca_drake.human.synthetic_operator): each task kind
a dataclass of its fields, as a scenario file names them (MakeTasks reads a list of
``{Kind: {fields}}`` mappings); OperatorConfig the person's.
"""

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from moca_drake.errors import InputError
from moca_drake.human.body_model import Subject

#: The right arm's joint angles hanging down (Locomotion's posture), the synthetic operator's default aim.
Q_ARM_DOWN = np.array([0.05, 0.12, 0.0, 0.25, 0.0, 0.0, 0.0])


@dataclass
class DriveTo:
    x: float
    y: float
    tolerance: float = 0.05
    timeout: float = 60.0


@dataclass
class EnterManipulation:
    timeout: float = 5.0


@dataclass
class ExitManipulation:
    timeout: float = 8.0


@dataclass
class ReachPose:
    position: tuple
    orientation_wxyz: tuple | None = None
    tolerance: float = 0.01
    co_contraction: float = 0.1
    timeout: float = 15.0


@dataclass
class FollowPath:
    waypoints: tuple  # world points the target passes through, in order
    # Optional orientation (w, x, y, z) at each waypoint, interpolated along the path (the door's
    # handle turns as it opens); None keeps the hand's orientation.
    orientations_wxyz: tuple | None = None
    speed: float = 0.08
    co_contraction: float = 0.4
    # The person only sweeps on while the end-effector they see keeps within this of the target
    # (they wait for a door that lags, and give up at the timeout if it never follows).
    lag_limit: float = 0.08
    timeout: float = 40.0


@dataclass
class Push:
    direction: tuple  # world direction
    depth: float  # how far beyond the pose at the start the target goes (m)
    duration: float = 3.0
    co_contraction: float = 0.6
    timeout: float = 20.0


@dataclass
class CloseHand:
    duration: float = 0.8


@dataclass
class OpenHand:
    duration: float = 0.8


@dataclass
class Wait:
    duration: float = 1.0


TASKS = (DriveTo, EnterManipulation, ExitManipulation, ReachPose, FollowPath, Push, CloseHand, OpenHand, Wait)


def MakeTasks(entries: list[dict], source: str = "tasks") -> list:
    """Tasks from plain dictionaries, e.g. a scenario YAML's list:
    ``[{DriveTo: {x: 2.0, y: 0.0}}, {EnterManipulation: {}}, {ReachPose: {position: [1, 0, 0.9]}}]``.

    Raises:
        ValueError: naming the entry (index, kind or field) that is not a task.
    """
    return [MakeTask(entry, f"{source}[{i}]") for i, entry in enumerate(entries)]


def MakeTask(entry, where: str = "task"):
    """One task from its one-key mapping ``{Kind: {fields}}``; errors start with ``where``."""
    kinds = {t.__name__: t for t in TASKS}
    if not isinstance(entry, dict) or len(entry) != 1:
        raise InputError(f"{where}: a task is a one-key mapping {{Kind: {{fields}}}}, got {entry!r}.")
    (kind, fields), = entry.items()
    if kind not in kinds:
        raise InputError(f"{where}: unknown task {kind!r}; tasks are {', '.join(kinds)}.")
    CheckTaskFields(kinds[kind], fields, f"{where} ({kind})")
    return kinds[kind](**(fields or {}))


def CheckTaskFields(kind: type, fields, where: str) -> None:
    """A task's fields against its dataclass: a mapping, every key one of its fields, every field
    without a default given; the error names ``where`` and the fields it takes."""
    if fields is not None and not isinstance(fields, dict):
        raise InputError(f"{where}: the fields are a mapping {{field: value}}, got {fields!r}.")
    given = set(fields or {})
    declared = dataclasses.fields(kind)
    names = [f.name for f in declared]
    unknown = sorted(given - set(names))
    required = [f.name for f in declared
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    missing = [n for n in required if n not in given]
    if unknown or missing:
        what = (f"unknown field{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}" if unknown else
                f"missing field{'s' if len(missing) > 1 else ''} {', '.join(missing)}")
        raise InputError(f"{where}: {what}; {kind.__name__} takes {', '.join(names)}"
                         + (f" ({', '.join(required)} required)." if required else "."))


@dataclass
class OperatorConfig:
    subject: Subject = field(default_factory=Subject)
    seed: int = 0
    period: float = 1.0 / 80.0
    # Latency of the person's view of the robot (camera stream and reaction), 150-250 ms.
    reaction_delay: float = 0.2
    # Standard deviation of the per-frame postural noise (rad) on lean and arm joints.
    motor_noise: float = 0.002
    # Time constants of the lean and of the arm (s), and the hand's top speed (m/s).
    lean_time_constant: float = 0.35
    arm_time_constant: float = 0.15
    hand_speed: float = 0.35
    # The person's model of the interface, for choosing a lean: K_S and D_adm (x, y).
    virtual_stiffness: float = 300.0
    admittance_damping: float = 40.0
    dead_zone_fraction: float = 0.5
    # Locomotion: the base velocity the person asks for, v = sat(gain e, max_speed).
    drive_gain: float = 0.6
    max_speed: float = 0.2
    # The motion planner's scale (robot motion per hand motion), which the person has learned.
    planner_scale: float = 1.0
    # Manipulation: the hand moves at reach_gain times the error the person sees (1/s), an
    # integral action on the seen error (stable with the delay: gain x delay << π/2).
    reach_gain: float = 1.5
    reach_rotation_gain: float = 1.5
    # Raw EMG amplitude at full activation, sample rate, and tonic activation of biceps and triceps.
    emg_amplitude: float = 1.0
    emg_rate: float = 1000.0
    tonic_activation: tuple = (0.04, 0.03)
    # Individual body variation (IndividualBody spreads).
    mass_spread: float = 0.15
    com_spread: float = 0.015
    length_spread: float = 0.03


@dataclass
class Aim:
    """What the person aims at in one frame (a task's step in the synthetic operator sets it): the
    lean (the CoM's offset, m), the right arm's joint target or the hand's (wrist, R_hand) in Σ_O,
    the left arm's raise, the co-contraction, and whether the task is done."""

    lean: np.ndarray = field(default_factory=lambda: np.zeros(2))
    q: np.ndarray = field(default_factory=lambda: Q_ARM_DOWN)
    hand: tuple | None = None
    left: float = 0.0
    a_cc: float = 0.0
    done: bool = False
