"""Sleeping scene bodies: a scene body at rest, with nothing moving near it, is held where it rests.

A body resting on the scene is a constrained problem at every step for the plant's SAP solver: the
drill standing on its shelf is four contact pairs, the closed door on its stop a joint-limit
constraint, the valve's wheel its friction actuator. Any one of them turns the robot's otherwise
unconstrained step into a full SAP solve (the held plant of the mission's scene steps in about
twice the time of the robot alone, ``benchmarks/plant_step.py``). Rigid-body engines call the
remedy sleeping: a body that has stayed at rest is taken out of the dynamics until something comes
near it, and put back before it can be touched.

Here a sleeper is a scene body attached to the world through a joint that is not a weld (the
drill's floating joint, the door's hinge, the valve's joint) together with the bodies outboard of
it. It falls asleep when

- every one of its bodies has moved slower than ``linear_speed`` and ``angular_speed`` for at
  least ``still_time``,
- no geometry of anything that moves (the robot, an awake scene body) is within
  ``sleep_distance`` of its collision geometry, and
- no grasp holds it;

asleep, its joints are locked (Drake's ``Joint::Lock``: its velocities are zero and SAP leaves its
degrees of freedom out of the problem) and its contacts with the world's anchored geometry are
filtered out (a collision filter in SceneGraph's Context), so neither its contacts nor its
constraints enter the step. It wakes, its joints unlocked and the filter removed, when a moving
geometry comes within ``wake_distance`` of it or a grasp engages on it. Its contacts then resume
from the penetration it had when it fell asleep, i.e. from the equilibrium it was resting in.

The distances are checked every ``update_period`` (the grasp's check, 10 ms) while a body sleeps,
and every ``rest_check_period`` (50 ms) for the awake ones: with ``wake_distance`` 0.1 m, nothing
can reach a sleeper between two checks unless a point of the robot moves faster than 10 m/s (the
Panda's TCP is limited to 1.7 m/s, the base to 1 m/s and 1.5 rad/s). A lower bound of each pair's
distance (a sleeper's geometry and one of the robot or of a moving sleeper) comes from the bodies'
poses (moca_drake.plant.proximity: bounding spheres, a box bounded by itself); only the pairs whose bound
is within the distance that matters are queried, closest first, one by one (SceneGraph's signed
distance of the pair, filtered pairs such as the hand and a point-grasped body included), so a
check costs a look at the bodies' poses while the robot is away.

What a sleeper does while asleep is what the physics would do: a body at rest under static
friction or on its stop, untouched, stays at rest. What it leaves out is the residual motion below
the speed thresholds (a millimetre per second) and the stiff contact's micro-oscillation.

All the state is in the Context (the joints' lock flags in the plant's, the filters in SceneGraph's)
except the time since each sleeper came to rest, which the manager keeps per Context.
"""

from dataclasses import dataclass, field
import math

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet, SceneGraph
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import Context

from moca_drake.errors import CheckPositive
from moca_drake.plant.proximity import GeometryBounds


@dataclass
class SleepConfig:
    """When scene bodies fall asleep and wake up."""

    # Whether scene bodies may sleep at all.
    enabled: bool = True
    # Largest speed of a body's origin (m/s) and angular speed (rad/s) at rest.
    linear_speed: float = 1e-3
    angular_speed: float = 1e-2
    # How long a body must stay at rest before it falls asleep (s).
    still_time: float = 0.2
    # A sleeper wakes when a moving geometry comes this close (m); it falls asleep only when none
    # is within sleep_distance (hysteresis).
    wake_distance: float = 0.10
    sleep_distance: float = 0.15
    # How often an awake body is checked for rest (s); an asleep one is checked at every Update.
    rest_check_period: float = 0.05

    def Validate(self) -> None:
        CheckPositive(self, ("linear_speed", "angular_speed", "still_time", "wake_distance", "sleep_distance",
                      "rest_check_period"))
        if self.sleep_distance < self.wake_distance:
            raise ValueError(f"SleepConfig.sleep_distance ({self.sleep_distance}) must be at least wake_distance "
                             f"({self.wake_distance}).")


@dataclass
class _Sleeper:
    name: str  # the model instance's name
    joints: list  # the joints locked while asleep
    bodies: list
    geometries: set  # collision geometry ids
    graspable: list  # graspable frame names on its bodies
    # The collision filters it was put to sleep with (SceneGraph's transient declarations; a
    # Context cloned from another holds the same ones, so all are kept and the active ones removed).
    filter_ids: list = field(default_factory=list)


class SleepManager:
    """Puts the scene's resting bodies to sleep and wakes them (see the module's docstring).

    Built by AddMocaPlant after ``plant.Finalize()``; call :meth:`Update` between ``AdvanceTo``
    calls (``moca_drake.plant.grasp.AdvanceWithGrasp`` does, after the grasp's update).
    """

    def __init__(self, plant: MultibodyPlant, scene_graph: SceneGraph, robot_instances, grasp,
                 config: SleepConfig | None = None):
        self._config = config or SleepConfig()
        self._config.Validate()
        self._plant, self._scene_graph, self._grasp = plant, scene_graph, grasp
        inspector = scene_graph.model_inspector()
        robot = set(robot_instances)

        def geometries(bodies):
            return {g for b in bodies for g in plant.GetCollisionGeometriesForBody(b)}

        children = {}
        for index in plant.GetJointIndices():
            joint = plant.get_joint(index)
            children.setdefault(joint.parent_body().index(), []).append(joint)
        self._sleepers = []
        for index in plant.GetJointIndices():
            joint = plant.get_joint(index)
            if (joint.model_instance() in robot or joint.num_velocities() == 0
                    or not plant.IsAnchored(joint.parent_body())):
                continue
            joints, bodies, frontier = [joint], [], [joint.child_body()]
            while frontier:  # the joint's child and everything outboard of it
                body = frontier.pop()
                bodies.append(body)
                for child in children.get(body.index(), []):
                    if child.num_velocities() > 0:
                        joints.append(child)
                    frontier.append(child.child_body())
            graspable = [n for n in grasp.graspable_names
                         if grasp.graspable_frame(n).body().index() in {b.index() for b in bodies}]
            self._sleepers.append(_Sleeper(plant.GetModelInstanceName(joint.model_instance()), joints, bodies,
                                           geometries(bodies), graspable))
        anchored = [g for i in range(plant.num_model_instances()) for b in plant.GetBodyIndices(ModelInstanceIndex(i))
                    if plant.IsAnchored(plant.get_body(b)) for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))]
        self._anchored = GeometrySet(anchored)
        # The collision geometry of what moves (the robot, tagged -1, and each sleeper, tagged with
        # its index) with bounds on the distances of its pairs; filtered pairs count too (the hand
        # and a point-grasped body are filtered, and their distance matters).
        robot_bodies = [plant.get_body(b) for i in robot for b in plant.GetBodyIndices(i)]
        self._bounds = GeometryBounds(plant, inspector, [(b, -1) for b in robot_bodies]
                                      + [(b, k) for k, s in enumerate(self._sleepers) for b in s.bodies])
        # id(plant context) -> (the plant context, per sleeper the time it has been at rest since or
        # None, [the time of the last look at the awake ones]); the context is held so its id stays its own.
        self._memory = {}

    @property
    def config(self) -> SleepConfig:
        return self._config

    @property
    def sleeper_names(self) -> list[str]:
        return [s.name for s in self._sleepers]

    def asleep(self, plant_context: Context, name: str) -> bool:
        """Whether the sleeper (a scene model instance's name) is asleep in this Context."""
        return self._asleep(plant_context, self._sleeper(name))

    def _sleeper(self, name):
        for s in self._sleepers:
            if s.name == name:
                return s
        raise KeyError(f"SleepManager: no sleeping body named {name!r}; the scene's are {self.sleeper_names}.")

    def _asleep(self, plant_context, s) -> bool:
        return s.joints[0].is_locked(plant_context)

    def _at_rest(self, plant_context, s) -> bool:
        c = self._config
        for body in s.bodies:
            V = body.EvalSpatialVelocityInWorld(plant_context)
            v, w = V.translational(), V.rotational()
            if v.dot(v) > c.linear_speed ** 2 or w.dot(w) > c.angular_speed ** 2:
                return False
        return True

    def _grasped(self, plant_context, s) -> bool:
        held = self._grasp.grasped(plant_context)
        return held is not None and held in s.graspable

    def Update(self, root_context: Context) -> list[str]:
        """Puts to sleep and wakes the sleepers from the state in ``root_context`` (the
        Simulator's). Returns the events, "sleep:<name>" or "wake:<name>"."""
        if not self._config.enabled or not self._sleepers:
            return []
        plant_context = self._plant.GetMyMutableContextFromRoot(root_context)
        sg_context = self._scene_graph.GetMyMutableContextFromRoot(root_context)
        t = root_context.get_time()
        entry = self._memory.get(id(plant_context))
        if entry is None or entry[0] is not plant_context:
            entry = self._memory[id(plant_context)] = (plant_context, [None] * len(self._sleepers), [-math.inf])
        rest_since, last_rest_check = entry[1], entry[2]
        asleep = [self._asleep(plant_context, s) for s in self._sleepers]
        c = self._config
        # Awake bodies are looked at every rest_check_period (whether they may fall asleep is not
        # urgent); the asleep ones at every call (whether they must wake is).
        if not any(asleep) and t < last_rest_check[0] + c.rest_check_period - 1e-9:
            return []
        look = t >= last_rest_check[0] + c.rest_check_period - 1e-9
        if look:
            last_rest_check[0] = t
        moving = [not a and (not look or not self._at_rest(plant_context, s)) for a, s in zip(asleep, self._sleepers)]
        if all(moving):
            rest_since[:] = [None] * len(rest_since)
            return []  # nothing asleep and nothing at rest: no distance needed
        # Whether a mover is within wake_distance of a sleeper, within sleep_distance of an awake
        # body at rest; a grasped body wakes, or stays awake, whatever the distances.
        grasped = [self._grasped(plant_context, s) for s in self._sleepers]
        reach = [None if g else (c.wake_distance if a else (c.sleep_distance if look and not m else None))
                 for a, m, g in zip(asleep, moving, grasped)]
        near = self._near(plant_context, sg_context, moving, reach)
        events = []
        filters = self._scene_graph.collision_filter_manager(sg_context)
        for k, s in enumerate(self._sleepers):
            if asleep[k]:
                if near[k] or grasped[k]:
                    self._wake(plant_context, filters, s)
                    rest_since[k] = None
                    events.append(f"wake:{s.name}")
                continue
            if not look:
                continue  # awake, and not looked at this time: its rest is judged at the next look
            if moving[k] or grasped[k] or near[k]:
                rest_since[k] = None
                continue
            if rest_since[k] is None:
                rest_since[k] = t
            if t - rest_since[k] >= c.still_time - 1e-9:
                for joint in s.joints:
                    joint.Lock(plant_context)
                declaration = CollisionFilterDeclaration().ExcludeBetween(GeometrySet(list(s.geometries)),
                                                                          self._anchored)
                s.filter_ids.append(filters.ApplyTransient(declaration))
                events.append(f"sleep:{s.name}")
        return events

    def Wake(self, root_context: Context, name: str) -> bool:
        """Wakes the sleeper ``name`` (e.g. before moving it by hand); returns whether it slept.
        It may fall asleep again at a later Update."""
        s = self._sleeper(name)
        plant_context = self._plant.GetMyMutableContextFromRoot(root_context)
        if not self._asleep(plant_context, s):
            return False
        sg_context = self._scene_graph.GetMyMutableContextFromRoot(root_context)
        self._wake(plant_context, self._scene_graph.collision_filter_manager(sg_context), s)
        entry = self._memory.get(id(plant_context))
        if entry is not None and entry[0] is plant_context:
            entry[1][self._sleepers.index(s)] = None
        return True

    def _wake(self, plant_context, filters, s) -> None:
        for joint in s.joints:
            joint.Unlock(plant_context)
        for filter_id in s.filter_ids:
            if filters.IsActive(filter_id):
                filters.RemoveDeclaration(filter_id)

    def _near(self, plant_context, sg_context, moving, reach) -> list[bool]:
        """Per sleeper with a distance that matters (``reach[k]`` not None), whether a geometry of
        the robot or of a moving sleeper is closer than reach[k] to one of its own: the pairs whose
        bounds (moca_drake.plant.proximity) come that close are queried, the closest first, until one is."""
        near = [False] * len(self._sleepers)
        if all(r is None for r in reach):
            return near
        bounds = self._bounds
        X = bounds.Frames(self._plant.get_body_poses_output_port().Eval(plant_context))
        tag = bounds.tag
        mover = np.append(np.array(moving, dtype=bool), True)[tag]  # the robot's tag, -1, picks True
        query = None
        for k, r in enumerate(reach):
            if r is None:
                continue
            for a, b, _ in bounds.Pairs(X, tag == k, mover & (tag != k), below=r):
                if query is None:
                    query = self._scene_graph.get_query_output_port().Eval(sg_context)
                pair = query.ComputeSignedDistancePairClosestPoints(bounds.geometry_ids[a], bounds.geometry_ids[b])
                if pair.distance < r:
                    near[k] = True
                    break
        return near
