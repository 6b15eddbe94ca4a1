"""Measuring systems: what the scenarios read off the simulated physics.

They are sensors of the simulation, not part of the robot: nothing in the control loop reads them.
Their outputs are computed only when asked (by a logger at its publish rate).
"""

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import QueryObject
from pydrake.multibody.plant import ContactResults, MultibodyPlant
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from pydrake.systems.framework import DiagramBuilder

from moca_drake.plant.moca_plant import MocaPlant
from moca_drake.plant.protective_field import SceneObstacles
from moca_drake.plant.proximity import GeometryBounds


class ContactForceMonitor(LeafSystem):
    """The contact force that a set of bodies (a tool) exerts on another set (a wall), from the
    plant's contact results, summed over contact points: f_W (3, world), and the contact point the
    force is centred on (the force-weighted mean of the points; NaN without contact). The scene's
    geometries have no hydroelastic properties, so all their contacts are point contacts.

    .. pydrake_system::

        name: ContactForceMonitor
        input_ports:
        - contact_results
        - query_object (with a scene graph)
        - body_poses (with a scene graph)
        output_ports:
        - force_on_target (6: f_W, p_W)
    """

    def __init__(self, plant: MultibodyPlant, tool_bodies, target_bodies, scene_graph=None):
        super().__init__()
        self._tool = {b.index() for b in tool_bodies}
        self._target = {b.index() for b in target_bodies}
        if not self._tool or not self._target:
            raise ValueError("ContactForceMonitor needs at least one tool body and one target body.")
        self._contacts = self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
        # With ``scene_graph``: the contact results (a contact solve of the plant's step) are asked
        # for only when a tool-target pair of geometries may touch (PlatformContactMonitor's test).
        self._bounds = None
        if scene_graph is not None:
            self._bounds = GeometryBounds(plant, scene_graph.model_inspector(), [(b, 0) for b in target_bodies] + [
                (b, 1) for b in tool_bodies])
            self._in_target, self._in_tool = self._bounds.tag == 0, self._bounds.tag == 1
            self._query = self.DeclareAbstractInputPort("query_object", AbstractValue.Make(QueryObject()))
            self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareVectorOutputPort("force_on_target", 6, self._calc)

    def get_contact_results_input_port(self):
        return self._contacts

    def get_query_object_input_port(self):
        return self._query

    def get_body_poses_input_port(self):
        return self._poses

    def _calc(self, context, output):
        if self._bounds is not None and not _MayTouch(self._bounds, self._in_target, self._in_tool,
                                                      self._query, self._poses, context):
            output.SetFromVector(np.r_[np.zeros(3), np.full(3, math.nan)])
            return
        results = self._contacts.Eval(context)
        f = np.zeros(3)
        p = np.zeros(3)
        weight = 0.0
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            a, b = info.bodyA_index(), info.bodyB_index()
            # contact_force() is the force on body B, at the contact point.
            if a in self._tool and b in self._target:
                f_i = info.contact_force()
            elif b in self._tool and a in self._target:
                f_i = -info.contact_force()
            else:
                continue
            f += f_i
            w = float(np.linalg.norm(f_i))
            p += w * info.contact_point()
            weight += w
        output.SetFromVector(np.concatenate([f, p / weight if weight > 0.0 else np.full(3, math.nan)]))


class ClearanceMonitor(LeafSystem):
    """The smallest distance between two sets of collision geometries (the door and the robot),
    from SceneGraph's signed-distance query: negative when they penetrate; with ``subset`` (bodies
    of the second set), also the smallest distance to that subset alone (the door and the platform,
    apart from the arm).

    Exact, without querying every pair (80 for the door and the robot): the pairs are taken in the
    order of a lower bound of their distance (moca_drake.plant.proximity, from the bodies' poses) and
    queried until no bound is below the smallest distances found.

    .. pydrake_system::

        name: ClearanceMonitor
        input_ports:
        - query_object
        - body_poses
        output_ports:
        - clearance (1, or 2 with a subset: all, subset; m)
    """

    def __init__(self, plant: MultibodyPlant, scene_graph, bodies_a, bodies_b, subset=None):
        super().__init__()
        inside = {b.index() for b in subset} if subset is not None else set()
        # Tags: 0 the first set, 1 the second, 2 the second's subset.
        self._bounds = GeometryBounds(plant, scene_graph.model_inspector(), [(b, 0) for b in bodies_a] + [
            (b, 2 if b.index() in inside else 1) for b in bodies_b])
        tag = self._bounds.tag
        if not (tag == 0).any() or not (tag > 0).any():
            raise ValueError("ClearanceMonitor: the bodies have no collision geometry.")
        self._in_a, self._in_b = tag == 0, tag > 0
        self._size = 1 if subset is None else 2
        self._query = self.DeclareAbstractInputPort("query_object", AbstractValue.Make(QueryObject()))
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareVectorOutputPort("clearance", self._size, self._calc)

    def get_query_object_input_port(self):
        return self._query

    def get_body_poses_input_port(self):
        return self._poses

    def _calc(self, context, output):
        query = self._query.Eval(context)
        bounds = self._bounds
        ids, tag = bounds.geometry_ids, bounds.tag
        d, d_subset = math.inf, (math.inf if self._size == 2 else -math.inf)
        for a, b, bound in bounds.Pairs(bounds.Frames(self._poses.Eval(context)), self._in_a, self._in_b):
            in_subset = tag[b] == 2
            if bound >= d and bound >= d_subset:
                break  # the bounds come in increasing order: no later pair is closer than either
            if bound >= d and not in_subset:
                continue
            distance = query.ComputeSignedDistancePairClosestPoints(ids[a], ids[b]).distance
            d = min(d, distance)
            if in_subset:
                d_subset = min(d_subset, distance)
        output.SetAtIndex(0, d)
        if self._size == 2:
            output.SetAtIndex(1, d_subset)


def _MayTouch(bounds: GeometryBounds, in_a, in_b, query_port, poses_port, context) -> bool:
    """Whether a pair of geometries of the two sets penetrates or touches (signed distance ≤ 0),
    SceneGraph asked only for the pairs whose lower bound is not above zero: a point contact needs
    one, so without one the plant's contact results hold none between the sets."""
    pairs = bounds.Pairs(bounds.Frames(poses_port.Eval(context)), in_a, in_b, below=1e-9)
    if not pairs:
        return False
    query, ids = query_port.Eval(context), bounds.geometry_ids
    return any(query.ComputeSignedDistancePairClosestPoints(ids[a], ids[b]).distance <= 0.0 for a, b, _ in pairs)


class PlatformContactMonitor(LeafSystem):
    """The contact force the mobile platform exerts on the scene (its furniture, walls and objects;
    not the floor it stands on, not the robot's own arm and hand), summed over contact points, in
    the world frame: (fx, fy, fz, |f|) in N, zero without contact.

    The plant's contact results are asked for only when a pair of the platform's and the scene's
    geometries may touch: the pairs are taken in the order of a lower bound of their distance
    (moca_drake.plant.proximity, the scene's boxes bounded by themselves) and, while a bound is not
    above zero, SceneGraph's signed distance tells whether the pair penetrates. A platform clear of
    everything costs one compiled call.

    .. pydrake_system::

        name: PlatformContactMonitor
        input_ports:
        - query_object
        - body_poses
        - contact_results
        output_ports:
        - platform_contact (4: f_W, |f|)
    """

    def __init__(self, plant: MultibodyPlant, scene_graph, platform_bodies, scene_bodies):
        super().__init__()
        self._platform = {b.index() for b in platform_bodies}
        self._scene = {b.index() for b in scene_bodies}
        # Tags: 0 the scene (first: a box is bounded by itself), 1 the platform.
        self._bounds = GeometryBounds(plant, scene_graph.model_inspector(), [(b, 0) for b in scene_bodies] + [
            (b, 1) for b in platform_bodies])
        tag = self._bounds.tag
        if not (tag == 0).any() or not (tag == 1).any():
            raise ValueError("PlatformContactMonitor: the platform or the scene has no collision geometry.")
        self._in_scene, self._in_platform = tag == 0, tag == 1
        self._query = self.DeclareAbstractInputPort("query_object", AbstractValue.Make(QueryObject()))
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._contacts = self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
        self.DeclareVectorOutputPort("platform_contact", 4, self._calc)

    def get_query_object_input_port(self):
        return self._query

    def get_body_poses_input_port(self):
        return self._poses

    def get_contact_results_input_port(self):
        return self._contacts

    def _calc(self, context, output):
        if not _MayTouch(self._bounds, self._in_scene, self._in_platform, self._query, self._poses, context):
            output.SetFromVector(np.zeros(4))
            return
        results = self._contacts.Eval(context)
        f = np.zeros(3)
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            a, b = info.bodyA_index(), info.bodyB_index()
            if a in self._platform and b in self._scene:  # contact_force() acts on body B
                f += info.contact_force()
            elif b in self._platform and a in self._scene:
                f -= info.contact_force()
        output.SetFromVector(np.r_[f, np.linalg.norm(f)])


def AddMonitors(builder: DiagramBuilder, moca: MocaPlant, add=None) -> dict:
    """The measurements of the scenarios (not part of the loop): the drill's force on the wall, the
    door's clearance to the platform and the arm (the hand touches the handle by design), and the
    platform's contact force on the scene."""
    add = add or builder.AddNamedSystem
    plant = moca.plant
    systems = {}
    robot_bodies = [plant.get_body(i) for name in ("summit_xl", "panda")
                    for i in plant.GetBodyIndices(plant.GetModelInstanceByName(name))]
    if plant.HasModelInstanceNamed("drill") and plant.HasModelInstanceNamed("wall"):
        tool = systems["tool_force_monitor"] = add("tool_force_monitor", ContactForceMonitor(
            plant, [plant.GetBodyByName("drill_body")], [plant.GetBodyByName("wall_body")], moca.scene_graph))
        builder.Connect(plant.get_contact_results_output_port(), tool.get_contact_results_input_port())
        builder.Connect(moca.scene_graph.get_query_output_port(), tool.get_query_object_input_port())
        builder.Connect(plant.get_body_poses_output_port(), tool.get_body_poses_input_port())
    if plant.HasBodyNamed("closet_door"):
        platform = [plant.get_body(i) for i in plant.GetBodyIndices(plant.GetModelInstanceByName("summit_xl"))]
        clearance = systems["door_clearance_monitor"] = add("door_clearance_monitor", ClearanceMonitor(
            plant, moca.scene_graph, [plant.GetBodyByName("closet_door")], robot_bodies, subset=platform))
        builder.Connect(moca.scene_graph.get_query_output_port(), clearance.get_query_object_input_port())
        builder.Connect(plant.get_body_poses_output_port(), clearance.get_body_poses_input_port())
    platform = [plant.get_body(i) for i in plant.GetBodyIndices(moca.summit_xl)]
    scene = SceneObstacles(plant)
    if scene:
        monitor = systems["platform_contact_monitor"] = add("platform_contact_monitor", PlatformContactMonitor(
            plant, moca.scene_graph, platform, scene))
        builder.Connect(moca.scene_graph.get_query_output_port(), monitor.get_query_object_input_port())
        builder.Connect(plant.get_body_poses_output_port(), monitor.get_body_poses_input_port())
        builder.Connect(plant.get_contact_results_output_port(), monitor.get_contact_results_input_port())
    return systems
