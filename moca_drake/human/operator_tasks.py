"""The synthetic operator's tasks (moca_drake.human.synthetic_operator), as a scenario file names them:
each kind a dataclass of its fields; MakeTasks reads a list of ``{Kind: {fields}}`` mappings.
"""


from dataclasses import dataclass


from moca_drake.errors import InputError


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
    kinds = {t.__name__: t for t in TASKS}
    tasks = []
    for i, entry in enumerate(entries):
        if not isinstance(entry, dict) or len(entry) != 1:
            raise InputError(f"{source}[{i}]: a task is a one-key mapping {{Kind: {{fields}}}}, got {entry!r}.")
        (kind, fields), = entry.items()
        if kind not in kinds:
            raise InputError(f"{source}[{i}]: unknown task {kind!r}; tasks are {', '.join(kinds)}.")
        try:
            tasks.append(kinds[kind](**(fields or {})))
        except TypeError as e:
            raise InputError(f"{source}[{i}] ({kind}): {e}.") from None
    return tasks
