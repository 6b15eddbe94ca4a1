"""Measuring systems: what the scenarios read off the simulated physics.

They are sensors of the simulation, not part of the robot: nothing in the control loop reads them.
Their outputs are computed only when asked (by a logger at its publish rate).
"""

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Box, Capsule, Cylinder, QueryObject, Sphere
from pydrake.multibody.plant import ContactResults, MultibodyPlant
from pydrake.systems.framework import LeafSystem


class ContactForceMonitor(LeafSystem):
    """The contact force that a set of bodies (a tool) exerts on another set (a wall), from the
    plant's contact results, summed over contact points: f_W (3, world), and the contact point the
    force is centred on (the force-weighted mean of the points; NaN without contact). The scene's
    geometries have no hydroelastic properties, so all their contacts are point contacts.

    .. pydrake_system::

        name: ContactForceMonitor
        input_ports:
        - contact_results
        output_ports:
        - force_on_target (6: f_W, p_W)
    """

    def __init__(self, plant: MultibodyPlant, tool_bodies, target_bodies):
        super().__init__()
        self._tool = {b.index() for b in tool_bodies}
        self._target = {b.index() for b in target_bodies}
        if not self._tool or not self._target:
            raise ValueError("ContactForceMonitor needs at least one tool body and one target body.")
        self._contacts = self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
        self.DeclareVectorOutputPort("force_on_target", 6, self._calc)

    def get_contact_results_input_port(self):
        return self._contacts

    def _calc(self, context, output):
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


def bounding_radius(shape) -> float:
    """The radius of a sphere about the shape's frame origin that contains the shape (boxes,
    cylinders, capsules and spheres, all centred on their frame's origin); inf for other shapes."""
    if isinstance(shape, Sphere):
        return shape.radius()
    if isinstance(shape, Box):
        return 0.5 * math.sqrt(shape.width() ** 2 + shape.depth() ** 2 + shape.height() ** 2)
    if isinstance(shape, Cylinder):
        return math.hypot(shape.radius(), 0.5 * shape.length())
    if isinstance(shape, Capsule):
        return shape.radius() + 0.5 * shape.length()
    return math.inf


class ClearanceMonitor(LeafSystem):
    """The smallest distance between two sets of collision geometries (the door and the robot),
    from SceneGraph's signed-distance query: negative when they penetrate.

    Exact, and cheap: each geometry's bounding sphere (about its frame's origin) gives a lower
    bound of every pair's signed distance, |p_a - p_b| - r_a - r_b (for penetrating shapes too:
    moving them apart by r_a + r_b - |p_a - p_b| separates the spheres and so the shapes); the
    pairs are queried in the order of their bounds until the next bound is no smaller than the
    smallest distance found.

    .. pydrake_system::

        name: ClearanceMonitor
        input_ports:
        - query_object
        output_ports:
        - clearance (1, m)
    """

    def __init__(self, plant: MultibodyPlant, bodies_a, bodies_b):
        super().__init__()
        geometries_a = [g for a in bodies_a for g in plant.GetCollisionGeometriesForBody(a)]
        geometries_b = [g for b in bodies_b for g in plant.GetCollisionGeometriesForBody(b)]
        if not geometries_a or not geometries_b:
            raise ValueError("ClearanceMonitor: the bodies have no collision geometry.")
        self._geometries = geometries_a + geometries_b
        self._pairs = [(ga, gb) for ga in geometries_a for gb in geometries_b]
        n_a, n_b = len(geometries_a), len(geometries_b)
        self._index_a = np.repeat(np.arange(n_a), n_b)
        self._index_b = n_a + np.tile(np.arange(n_b), n_a)
        self._pair_radii = None  # r_a + r_b per pair, from the query's inspector on first use
        self._query = self.DeclareAbstractInputPort("query_object", AbstractValue.Make(QueryObject()))
        self.DeclareVectorOutputPort("clearance", 1, self._calc)

    def get_query_object_input_port(self):
        return self._query

    def _calc(self, context, output):
        query = self._query.Eval(context)
        if self._pair_radii is None:
            inspector = query.inspector()
            radii = np.array([bounding_radius(inspector.GetShape(g)) for g in self._geometries])
            self._pair_radii = radii[self._index_a] + radii[self._index_b]
        p = np.array([query.GetPoseInWorld(g).translation() for g in self._geometries])
        d = p[self._index_a] - p[self._index_b]
        # A shape without a bounding sphere (radius inf) gets the bound -inf: always queried.
        bounds = np.sqrt(np.einsum("ij,ij->i", d, d)) - self._pair_radii
        best = math.inf
        for k in np.argsort(bounds):
            if bounds[k] >= best:
                break
            ga, gb = self._pairs[k]
            best = min(best, query.ComputeSignedDistancePairClosestPoints(ga, gb).distance)
        output.SetAtIndex(0, best)
