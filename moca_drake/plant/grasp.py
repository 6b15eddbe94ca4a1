"""The grasp: a stand-in for the Pisa/IIT SoftHand's adaptive grasp.

The real SoftHand wraps its fingers around a handle and holds it through compliant contact, the
fingers drawing the object into the palm as they close. Finger contact is not simulated here;
instead, each graspable frame of the scene (a frame whose name ends in ``_grasp``: the door handle,
the drill's handle, the valve's knob) is coupled to the hand's ``softhand_grasp`` frame by soft rods,
Drake distance constraints (spring-dampers solved implicitly by SAP), added inactive:

- a **point grasp** (handles and knobs, ``GraspConfig.point_grasps``, about which a soft hand can
  roll): four rods from the grasp point on the object to the vertices of a regular tetrahedron of
  circumradius ``rod_length`` around the grasp point in the hand. The four lengths are all equal to
  ``rod_length`` only when the two points coincide (Σᵢ uᵢ = 0), and for a small offset δ the rods
  pull back with Σᵢ k uᵢuᵢᵀ δ = (4/3) k δ, isotropic, with no torque about the point;
- a **tool grasp** (the drill): a six-rod truss, as a Stewart platform's legs, between three points
  of the object's grasp frame (its origin and ``point_spacing`` along its x and y axes) and the same
  three points of the hand's lifted ``rod_length`` along its z: each hand point to its own object
  point and to the next one. Three rods along z and three diagonals in as many directions fix the
  six degrees of freedom of the object in the hand (a compliant weld).

Each rod has ``stiffness`` (N/m) and the damping of ``damping_ratio`` of critical for the object's
mass shared by its rods.

The grasp engages when

- the hand is closed (synergy closure σ at least ``close_threshold``), and
- the graspable frame is within ``capture_distance`` and ``capture_angle`` of ``softhand_grasp``;

then the rods start at the lengths they have (no force at the capture) and are drawn in to
``rod_length`` over ``draw_time`` (a smooth step, their stiffness rising with it from a hundredth),
as the fingers pull the object onto the palm, so that an object captured off the nominal grasp is
brought onto it without the jerk a rigid constraint engaged at once gives (a rigid weld pulled the
drill the last millimetres in one 1 ms step, a transient the collision reflex took for a collision).
It releases when the hand opens (σ below ``open_threshold``).

The rods' active flags and parameters live in the plant's Context (they are the grasp state; the
draw's start time and initial lengths are kept by the manager per Context, and a Context cloned
during a draw has it finished at its next update), and only the code that drives the Simulator can
change them: call :meth:`GraspManager.Initialize` on a
new context and :meth:`GraspManager.Update` between ``AdvanceTo`` calls (``AdvanceWithGrasp`` does
both, every millisecond while a grasp is being drawn in, else every ``update_period``).
"""

from dataclasses import dataclass, field
import math

import numpy as np
from pydrake.multibody.plant import DistanceConstraintParams, MultibodyPlant
from pydrake.multibody.tree import Frame, RevoluteJoint
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context

from moca_drake.errors import CheckPositive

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
    # Graspable frames held at a point (handles and knobs) instead of in full pose: a soft hand can
    # roll about a handle; a full-pose grasp would also snap the hand's orientation onto the frame's.
    # Tools (the drill) are held in full pose.
    point_grasps: list[str] = field(default_factory=lambda: ["closet::closet_handle_grasp", "valve::valve_handle_grasp"])
    # The grasp's compliance: each rod's stiffness (N/m) and the damping ratio. UNCONFIRMED for the
    # SoftHand (no published grasp stiffness); at 5e4 N/m the drill's 19.6 N sags it by about
    # 0.2 mm, a 20 N drilling force moves it by under 1 mm.
    stiffness: float = 5e4
    damping_ratio: float = 1.0
    # The point grasp's rod length, the tool grasp's lift between its triangles (m), and the spacing
    # of a tool grasp's three points (m).
    rod_length: float = 0.05
    point_spacing: float = 0.08
    # How long the hand takes to draw a captured object onto the grasp (s).
    draw_time: float = 0.3

    def Validate(self) -> None:
        CheckPositive(self, ("capture_distance", "capture_angle", "update_period", "stiffness", "rod_length",
                      "point_spacing", "draw_time"))
        if not (math.isfinite(self.damping_ratio) and self.damping_ratio >= 0.0):
            raise ValueError(f"GraspConfig.damping_ratio must be finite and >= 0, got {self.damping_ratio}.")
        if not 0.0 <= self.open_threshold < self.close_threshold <= 1.0:
            raise ValueError("GraspConfig: 0 <= open_threshold < close_threshold <= 1 is needed, got "
                             f"{self.open_threshold} and {self.close_threshold}.")


#: The directions of the rods of one grasp point: the vertices of a regular tetrahedron.
_TETRAHEDRON = np.array([[1.0, 1.0, 1.0], [1.0, -1.0, -1.0], [-1.0, 1.0, -1.0], [-1.0, -1.0, 1.0]]) / math.sqrt(3.0)
#: The smooth step's stiffness at the capture, as a fraction of the full stiffness.
_INITIAL_STIFFNESS = 0.01


@dataclass
class _Rod:
    id: object  # MultibodyConstraintId
    hand_body: object
    p_HP: np.ndarray  # on the hand body
    object_body: object
    p_OQ: np.ndarray  # on the object's body
    length: float  # m, at the nominal grasp
    stiffness: float  # N/m, of the rod
    damping: float  # N s/m, of the rod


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
        self._config.Validate()
        c = self._config
        self._rods = {}  # graspable name -> its rods
        hand_body = hand_frame.body()
        X_BH = hand_frame.GetFixedPoseInBodyFrame()
        for name, frame in self._graspable_frames.items():
            X_OG = frame.GetFixedPoseInBodyFrame()
            # Rod ends (p_G on the object, p_H on the hand, in the grasp frame at the nominal grasp,
            # where G and H coincide).
            if name in c.point_grasps:
                ends = [(np.zeros(3), c.rod_length * u) for u in _TETRAHEDRON]
            else:
                corners = [np.zeros(3), c.point_spacing * np.array([1.0, 0, 0]), c.point_spacing * np.array([0, 1.0, 0])]
                lift = np.array([0.0, 0.0, c.rod_length])
                ends = [(corners[j], corners[j] + lift) for j in range(3)] + \
                       [(corners[(j + 1) % 3], corners[j] + lift) for j in range(3)]
            mass = frame.body().default_mass()
            k = c.stiffness
            d = 2.0 * c.damping_ratio * math.sqrt(k * mass / len(ends))
            rods = []
            for p_G, p_H in ends:
                p_OQ, p_BP = X_OG @ p_G, X_BH @ p_H
                length = float(np.linalg.norm(p_H - p_G))
                cid = plant.AddDistanceConstraint(hand_body, p_BP, frame.body(), p_OQ, length, k, d)
                rods.append(_Rod(cid, hand_body, p_BP, frame.body(), p_OQ, length, k, d))
            self._rods[name] = rods
        self._draws = {}  # id(plant context) -> (plant context, {name: (capture time, initial lengths)})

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

    def constraint_ids(self, name: str) -> list:
        """The ids of the distance constraints (rods) of the graspable frame ``name``."""
        self.graspable_frame(name)
        return [rod.id for rod in self._rods[name]]

    def Initialize(self, plant_context: Context) -> None:
        """Releases every grasp (constraints are active by default in a new context)."""
        for name in self._rods:
            self._set_active(plant_context, name, False)

    def _set_active(self, plant_context, name, active: bool) -> None:
        for rod in self._rods[name]:
            self._plant.SetConstraintActiveStatus(plant_context, rod.id, active)

    def closure(self, plant_context: Context) -> float:
        """The hand's synergy closure σ ∈ [0, 1] from the synergy joint's position."""
        q = self._synergy_joint.get_angle(plant_context)
        return float(q / self._synergy_joint.position_upper_limit())

    def grasped(self, plant_context: Context) -> str | None:
        """The name of the held graspable frame, or None."""
        for name, rods in self._rods.items():
            if self._plant.GetConstraintActiveStatus(plant_context, rods[0].id):
                return name
        return None

    def drawing(self, plant_context: Context) -> bool:
        """Whether a grasp is being drawn in (its rods not yet at their length)."""
        entry = self._draws.get(id(plant_context))
        return bool(entry is not None and entry[0] is plant_context and entry[1])

    def capture_error(self, plant_context: Context, name: str) -> tuple[float, float]:
        """(distance in m, angle in rad) between softhand_grasp and the graspable frame ``name``."""
        X_HO = self.graspable_frame(name).CalcPose(plant_context, self._hand_frame)
        distance = float(np.linalg.norm(X_HO.translation()))
        angle = float(X_HO.rotation().ToAngleAxis().angle())
        return distance, angle

    def _rod_lengths(self, plant_context, name) -> np.ndarray:
        lengths = []
        for rod in self._rods[name]:
            p_WP = self._plant.CalcPointsPositions(plant_context, rod.hand_body.body_frame(), rod.p_HP,
                                                   self._plant.world_frame())
            p_WQ = self._plant.CalcPointsPositions(plant_context, rod.object_body.body_frame(), rod.p_OQ,
                                                   self._plant.world_frame())
            lengths.append(float(np.linalg.norm(p_WP - p_WQ)))
        return np.array(lengths)

    def _set_rods(self, plant_context, name, lengths, stiffness_fraction) -> None:
        for rod, length in zip(self._rods[name], lengths):
            self._plant.SetDistanceConstraintParams(plant_context, rod.id, DistanceConstraintParams(
                rod.hand_body.index(), rod.p_HP, rod.object_body.index(), rod.p_OQ, max(float(length), 1e-4),
                stiffness_fraction * rod.stiffness, stiffness_fraction * rod.damping))

    def _finish_draw(self, plant_context, name) -> None:
        """A held grasp whose draw this manager does not know of (a Context cloned during a draw)
        gets its rods' nominal lengths and full stiffness at once."""
        rod = self._rods[name][0]
        if self._plant.GetDistanceConstraintParams(plant_context, rod.id).stiffness() < rod.stiffness:
            self._set_rods(plant_context, name, [r.length for r in self._rods[name]], 1.0)

    def _draw(self, plant_context, t) -> None:
        """Moves the rods of the grasps being drawn in along their smooth step."""
        entry = self._draws.get(id(plant_context))
        if entry is None or entry[0] is not plant_context:
            return
        c = self._config
        for name, (t0, initial) in list(entry[1].items()):
            u = min(max((t - t0) / c.draw_time, 0.0), 1.0)
            s = u * u * (3.0 - 2.0 * u)  # smooth step: no jump in the rods' rate at either end
            nominal = np.array([rod.length for rod in self._rods[name]])
            self._set_rods(plant_context, name, (1.0 - s) * initial + s * nominal,
                           _INITIAL_STIFFNESS + (1.0 - _INITIAL_STIFFNESS) * s)
            if u >= 1.0:
                del entry[1][name]

    def Update(self, plant_context: Context) -> str | None:
        """Engages or releases the grasp from the hand's closure and the frames' poses, and draws in
        a grasp being engaged.

        Returns "grasp:<name>" or "release:<name>" when the state changed, else None.
        """
        t = plant_context.get_time()
        self._draw(plant_context, t)
        sigma = self.closure(plant_context)
        held = self.grasped(plant_context)
        c = self._config
        if held is not None:
            if not self.drawing(plant_context):
                self._finish_draw(plant_context, held)
            if sigma < c.open_threshold:
                self._set_active(plant_context, held, False)
                entry = self._draws.get(id(plant_context))
                if entry is not None and entry[0] is plant_context:
                    entry[1].pop(held, None)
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
        initial = self._rod_lengths(plant_context, best)
        self._set_rods(plant_context, best, initial, _INITIAL_STIFFNESS)
        self._set_active(plant_context, best, True)
        entry = self._draws.get(id(plant_context))
        if entry is None or entry[0] is not plant_context:
            entry = self._draws[id(plant_context)] = (plant_context, {})
        entry[1][best] = (t, initial)
        return f"grasp:{best}"


def AdvanceInChecks(simulator: Simulator, t_final: float, period: float, step: float, check) -> None:
    """Advances ``simulator`` to ``t_final`` in the steps of the grasp and sleep checks: before each
    advance ``check(t, due)`` runs at the current time t (``due``: a periodic check, every
    ``period`` from the call's start) and returns whether a grasp is being drawn in; the advance
    is then one plant ``step``, else to the next periodic check. AdvanceWithGrasp's schedule."""
    root = simulator.get_context()
    next_check = root.get_time()
    while root.get_time() < t_final - 1e-12:
        t = root.get_time()
        due = t >= next_check - 1e-12
        if due:
            next_check = t + period
        horizon = t + step if check(t, due) else next_check
        simulator.AdvanceTo(min(horizon, t_final))


def AdvanceWithGrasp(simulator: Simulator, t_final: float, plant: MultibodyPlant, grasp: GraspManager,
                     sleep=None, sleep_events: list | None = None, events: list | None = None,
                     checked=None) -> list:
    """Advances ``simulator`` to ``t_final``, updating the grasp every ``grasp.config.update_period``
    (every 1 ms while a grasp is drawn in) and, with ``sleep`` (a moca_drake.plant.sleep.SleepManager,
    e.g. MocaPlant.sleep), the sleeping scene bodies right after it (their events, as (time, event)
    pairs, appended to ``sleep_events``): AdvanceInChecks.

    Returns the grasp events as (time, event) pairs (appended to ``events`` when given, so that
    they survive an exception out of the Simulator). ``checked(t, drawing)``, if given, is called
    after each check with its time and whether the grasp is being drawn in.
    """
    root = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(root)
    events = [] if events is None else events
    step = plant.time_step() if plant.time_step() > 0.0 else 1e-3

    def check(t, due):
        if due or grasp.drawing(plant_context):
            event = grasp.Update(plant_context)
            if event is not None:
                events.append((t, event))
            if due and sleep is not None:
                changes = sleep.Update(root)
                if sleep_events is not None:
                    sleep_events.extend((t, e) for e in changes)
        drawing = grasp.drawing(plant_context)
        if checked is not None:
            checked(t, drawing)
        return drawing

    AdvanceInChecks(simulator, t_final, grasp.config.update_period, step, check)
    return events
