"""The base's protective field: the mobile platform slows and stops before it meets the scene.

The SUMMIT-XL STEEL carries two laser scanners at its front-right and rear-left corners
(REFERENCE_FACTS §2.1: Hokuyo UST-10LX, 25 ms a scan) whose fields a mobile base's own controller
uses to keep its chassis off obstacles, whoever commands it. Without such a field the whole-body
controller, reaching for the drill in the closet or pressing the drill on the wall, drove the
platform into the closet and then the wall and held it there, the velocity interface's following
error pushing with up to 1.5 kN, for 21 s of the 31 s drilling run (docs/design.md).

Here the scanners are ideal: at each scan (``period``) the field takes the exact distances between
the platform's collision geometries and the scene's (every body that is neither the robot's nor
the floor; moving ones, the door leaf, included), from SceneGraph's signed-distance query on the
pairs whose lower bound (moca_drake.plant.proximity) is within ``slow_distance``. For the
``max_constraints`` nearest pairs it keeps, in the world frame, the horizontal direction n from the
platform towards the obstacle, the platform's closest point relative to the base's origin r, and
the fastest the platform may approach there:

    v_n,max(d) = approach_speed · clamp((d − stop_distance) / (slow_distance − stop_distance), 0, 1),

so the approach slows linearly over the field (a first-order approach with time constant
(slow_distance − stop_distance) / approach_speed, 0.4 s by default, within the base's acceleration
limit) and stops at ``stop_distance``. The velocity interface (moca_drake.plant.base_velocity_interface)
then holds each point's approach speed, (v + ω × r) · n ≤ v_n,max, by taking the excess out of the
commanded translation along n: motion along and away from an obstacle is untouched, and so is the
yaw rate unless two constraints cannot both be met by translating (then the yaw rate is stopped
too). A pair whose closest points lie one above the other (a shelf over the deck) has no horizontal
direction and is left out: no horizontal motion brings them closer.

What a real scanner does not see (glass, objects below or above its plane) the ideal one sees; what
it adds (a safety-rated stop, muting) is left out. An object the hand carries is an obstacle like
any other (the field does not know the grasp): carried at the hand's height it is far above the
deck, and only the camera pole could come within the field's reach of it.
"""

from dataclasses import dataclass
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import QueryObject
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from pydrake.multibody.tree import BodyIndex

from moca_drake.errors import CheckPositive
from moca_drake.plant.models import ROBOT_INSTANCES
from moca_drake.plant.proximity import GeometryBounds

#: Columns of a constraint row: n (2, world, unit), r (2, world, m), v_n,max (m/s). A row with
#: n = 0 constrains nothing.
CONSTRAINT_SIZE = 5


def SceneObstacles(plant) -> list:
    """The scene's bodies with collision geometry that the platform can meet: every body that is
    neither the robot's nor the floor's (the field's obstacles, and what the platform contact
    monitor measures against)."""
    own = {plant.GetModelInstanceByName(name) for name in ROBOT_INSTANCES}
    if plant.HasModelInstanceNamed("floor"):
        own.add(plant.GetModelInstanceByName("floor"))
    bodies = (plant.get_body(BodyIndex(i)) for i in range(plant.num_bodies()))
    return [b for b in bodies if b.model_instance() not in own and plant.GetCollisionGeometriesForBody(b)]


@dataclass
class ProtectiveFieldConfig:
    """The base's protective field (module docstring)."""

    # False: no field (the platform is driven into whatever its command meets; the results before
    # the field was modelled).
    enabled: bool = True
    # A scan (s): the Hokuyo UST-10LX's 25 ms.
    period: float = 0.025
    # Clearance at which the platform stops approaching an obstacle (m).
    stop_distance: float = 0.03
    # Clearance from which the approach speed is limited (m).
    slow_distance: float = 0.15
    # The approach speed allowed at slow_distance (m/s).
    approach_speed: float = 0.3
    # The nearest platform-obstacle pairs held at each scan.
    max_constraints: int = 4

    def Validate(self) -> None:
        CheckPositive(self, ("period", "stop_distance", "slow_distance", "approach_speed"))
        if not self.slow_distance > self.stop_distance:
            raise ValueError(f"ProtectiveFieldConfig: slow_distance ({self.slow_distance}) must exceed "
                             f"stop_distance ({self.stop_distance}).")
        if int(self.max_constraints) != self.max_constraints or self.max_constraints < 1:
            raise ValueError(f"ProtectiveFieldConfig.max_constraints must be a positive integer, got "
                             f"{self.max_constraints}.")


class BaseProtectiveField(LeafSystem):
    """The field's scan (module docstring): per scan, the constraints the velocity interface holds.

    .. pydrake_system::

        name: BaseProtectiveField
        input_ports:
        - query_object
        - body_poses
        output_ports:
        - constraints (max_constraints x 5: n, r, v_n,max)
    """

    def __init__(self, plant, scene_graph, base_body, platform_bodies, scene_bodies,
                 config: ProtectiveFieldConfig | None = None):
        super().__init__()
        self._config = config = config or ProtectiveFieldConfig()
        config.Validate()
        # Tags: 0 the scene (first: a box is bounded by itself), 1 the platform.
        self._bounds = GeometryBounds(plant, scene_graph.model_inspector(), [(b, 0) for b in scene_bodies] + [
            (b, 1) for b in platform_bodies])
        tag = self._bounds.tag
        if not (tag == 1).any():
            raise ValueError("BaseProtectiveField: the platform has no collision geometry.")
        self._in_scene, self._in_platform = tag == 0, tag == 1
        self._platform_ids = {self._bounds.geometry_ids[g] for g in np.flatnonzero(self._in_platform)}
        self._base_row = self._bounds.body_index.index(int(base_body.index()))
        self._k = int(config.max_constraints)
        self._query = self.DeclareAbstractInputPort("query_object", AbstractValue.Make(QueryObject()))
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._state = self.DeclareDiscreteState(self._k * CONSTRAINT_SIZE)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclarePeriodicDiscreteUpdateEvent(float(config.period), 0.0, self._update)
        self._output = self.DeclareStateOutputPort("constraints", self._state)

    @property
    def config(self) -> ProtectiveFieldConfig:
        return self._config

    def get_query_object_input_port(self):
        return self._query

    def get_body_poses_input_port(self):
        return self._poses

    def get_constraints_output_port(self):
        return self._output

    def _update(self, context, discrete_state):
        discrete_state.get_mutable_value(self._state)[:] = self.Scan(self._query.Eval(context),
                                                                     self._poses.Eval(context)).ravel()

    def Scan(self, query, body_poses) -> np.ndarray:
        """The constraints (max_constraints x 5) for the bodies at ``body_poses``."""
        c = self._config
        bounds = self._bounds
        X = bounds.Frames(body_poses)
        base = X[self._base_row][:2, 3]
        ids = bounds.geometry_ids
        found = []  # (d, n (2), r (2))
        for a, b, bound in bounds.Pairs(X, self._in_scene, self._in_platform, below=c.slow_distance):
            if len(found) >= self._k and bound >= found[-1][0]:
                break  # the bounds come in increasing order: no later pair is nearer
            pair = query.ComputeSignedDistancePairClosestPoints(ids[a], ids[b])
            if pair.distance >= c.slow_distance:
                continue
            platform_is_a = pair.id_A in self._platform_ids
            p_platform = query.GetPoseInWorld(pair.id_A if platform_is_a else pair.id_B) @ (
                pair.p_ACa if platform_is_a else pair.p_BCb)
            n = -pair.nhat_BA_W if platform_is_a else pair.nhat_BA_W  # from the platform to the obstacle
            horizontal = math.hypot(n[0], n[1])
            if not horizontal >= 0.5 or not math.isfinite(pair.distance):
                continue  # one above the other (or undefined): no horizontal motion closes the gap
            found.append((pair.distance, n[:2] / horizontal, p_platform[:2] - base))
            found.sort(key=lambda f: f[0])
            del found[self._k:]
        out = np.zeros((self._k, CONSTRAINT_SIZE))
        for row, (d, n, r) in zip(out, found):
            fraction = min(max((d - c.stop_distance) / (c.slow_distance - c.stop_distance), 0.0), 1.0)
            row[:] = (n[0], n[1], r[0], r[1], c.approach_speed * fraction)
        return out
