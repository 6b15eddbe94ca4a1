"""The grasp: a stand-in for the Pisa/IIT SoftHand's adaptive grasp.

The real SoftHand wraps its fingers around a handle and holds it through compliant contact. Finger
contact is not simulated here; instead, each graspable frame of the scene (a frame whose name ends in
``_grasp``: the door handle, the drill's handle, the valve's knob) has a constraint to the hand's
``softhand_grasp`` frame, added inactive: a weld for tools (the drill), a ball (point) constraint for
handles and knobs (``GraspConfig.point_grasps``), about which a soft hand can roll. The grasp engages, i.e. the constraint is switched on, when

- the hand is closed (synergy closure σ at least ``close_threshold``), and
- the graspable frame is within ``capture_distance`` and ``capture_angle`` of ``softhand_grasp``;

it releases when the hand opens (σ below ``open_threshold``). The constraint holds the object at its
nominal grasp pose (point) in the hand, so an object captured off it is pulled onto it when the
constraint engages; the capture tolerances bound that pull.

The constraints' active flags live in the plant's Context (they are the grasp state), and only the
code that drives the Simulator can change them: call :meth:`GraspManager.Initialize` on a new
context and :meth:`GraspManager.Update` between ``AdvanceTo`` calls (``AdvanceWithGrasp`` does both).
"""

from dataclasses import dataclass, field
import math

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame, RevoluteJoint
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context

GRASPABLE_SUFFIX = "_grasp"


@dataclass
class GraspConfig:
    """When the hand captures and releases a graspable frame."""

    # Largest distance between softhand_grasp and a graspable frame for a capture (m).
    capture_distance: float = 0.03
    # Largest angle between their orientations for a capture (rad).
    capture_angle: float = math.radians(25.0)
    # Closure σ (fraction of the synergy range) at or above which the hand counts as closed.
    close_threshold: float = 0.7
    # Closure σ below which a held object is released (hysteresis against chatter).
    open_threshold: float = 0.3
    # How often AdvanceWithGrasp checks the grasp (s).
    update_period: float = 0.01
    # Graspable frames held by a ball (point) constraint instead of a weld: handles and knobs, about
    # which a soft hand can roll; the weld's orientation lock would also snap the hand's
    # orientation onto the frame's at capture. Tools (the drill) keep the weld.
    point_grasps: list[str] = field(default_factory=lambda: ["closet::closet_handle_grasp", "valve::valve_handle_grasp"])


class GraspManager:
    """Owns the grasp weld constraints of one plant and switches them on and off.

    Construct it before ``plant.Finalize()``; it adds one inactive-at-initialisation weld
    constraint per graspable frame.
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        hand_frame: Frame,
        synergy_joint: RevoluteJoint,
        graspable_frames: dict[str, Frame],
        config: GraspConfig | None = None,
    ):
        if plant.is_finalized():
            raise RuntimeError("GraspManager must be constructed before the plant is finalized.")
        self._plant = plant
        self._config = config or GraspConfig()
        self._hand_frame = hand_frame
        self._synergy_joint = synergy_joint
        self._graspable_frames = dict(graspable_frames)
        self._constraint_ids = {}
        hand_body = hand_frame.body()
        X_BH = hand_frame.GetFixedPoseInBodyFrame()
        for name, frame in self._graspable_frames.items():
            X_OG = frame.GetFixedPoseInBodyFrame()
            if name in self._config.point_grasps:
                self._constraint_ids[name] = plant.AddBallConstraint(
                    hand_body, X_BH.translation(), frame.body(), X_OG.translation())
            else:
                self._constraint_ids[name] = plant.AddWeldConstraint(hand_body, X_BH, frame.body(), X_OG)

    @property
    def config(self) -> GraspConfig:
        return self._config

    @property
    def graspable_names(self) -> list[str]:
        return list(self._graspable_frames)

    def graspable_frame(self, name: str) -> Frame:
        try:
            return self._graspable_frames[name]
        except KeyError:
            raise KeyError(
                f"No graspable frame {name!r}; the graspable frames are: {', '.join(self._graspable_frames)}."
            ) from None

    def constraint_id(self, name: str):
        self.graspable_frame(name)
        return self._constraint_ids[name]

    def Initialize(self, plant_context: Context) -> None:
        """Releases every grasp (constraints are active by default in a new context)."""
        for cid in self._constraint_ids.values():
            self._plant.SetConstraintActiveStatus(plant_context, cid, False)

    def closure(self, plant_context: Context) -> float:
        """The hand's synergy closure σ ∈ [0, 1] from the synergy joint's position."""
        q = self._synergy_joint.get_angle(plant_context)
        return float(q / self._synergy_joint.position_upper_limit())

    def grasped(self, plant_context: Context) -> str | None:
        """The name of the held graspable frame, or None."""
        for name, cid in self._constraint_ids.items():
            if self._plant.GetConstraintActiveStatus(plant_context, cid):
                return name
        return None

    def capture_error(self, plant_context: Context, name: str) -> tuple[float, float]:
        """(distance in m, angle in rad) between softhand_grasp and the graspable frame ``name``."""
        X_HO = self.graspable_frame(name).CalcPose(plant_context, self._hand_frame)
        distance = float(np.linalg.norm(X_HO.translation()))
        angle = float(X_HO.rotation().ToAngleAxis().angle())
        return distance, angle

    def Update(self, plant_context: Context) -> str | None:
        """Engages or releases the grasp from the hand's closure and the frames' poses.

        Returns "grasp:<name>" or "release:<name>" when the state changed, else None.
        """
        sigma = self.closure(plant_context)
        held = self.grasped(plant_context)
        c = self._config
        if held is not None:
            if sigma < c.open_threshold:
                self._plant.SetConstraintActiveStatus(plant_context, self._constraint_ids[held], False)
                return f"release:{held}"
            return None
        if sigma < c.close_threshold:
            return None
        best, best_distance = None, math.inf
        for name in self._graspable_frames:
            distance, angle = self.capture_error(plant_context, name)
            if distance <= c.capture_distance and angle <= c.capture_angle and distance < best_distance:
                best, best_distance = name, distance
        if best is None:
            return None
        self._plant.SetConstraintActiveStatus(plant_context, self._constraint_ids[best], True)
        return f"grasp:{best}"


def AdvanceWithGrasp(simulator: Simulator, t_final: float, plant: MultibodyPlant, grasp: GraspManager,
                     sleep=None, sleep_events: list | None = None) -> list:
    """Advances ``simulator`` to ``t_final``, updating the grasp every ``grasp.config.update_period``
    and, with ``sleep`` (a moca_drake.sleep.SleepManager, e.g. MocaPlant.sleep), the sleeping scene
    bodies right after it (their events, as (time, event) pairs, appended to ``sleep_events``).

    Returns the grasp events as (time, event) pairs.
    """
    root = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(root)
    events = []
    period = grasp.config.update_period
    while root.get_time() < t_final - 1e-12:
        event = grasp.Update(plant_context)
        if event is not None:
            events.append((root.get_time(), event))
        if sleep is not None:
            changes = sleep.Update(root)
            if sleep_events is not None:
                sleep_events += [(root.get_time(), e) for e in changes]
        simulator.AdvanceTo(min(root.get_time() + period, t_final))
    return events
