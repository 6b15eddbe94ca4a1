"""Cheap lower bounds on the distances between collision geometries, to query SceneGraph only
for the pairs that may matter.

Each geometry gets a bounding sphere about its own origin, carried by its body; a box also keeps
its own extent. The distance of a pair is at least the gap between their spheres, or, when the
first geometry is a box, the distance from that box to the second's sphere (a door leaf or a shelf
is far tighter bounded by itself than by its sphere), and when both are boxes, their largest
separation along one of their six face normals (a platform's deck beside a wall). Both are lower bounds of the signed distance,
penetration included: a shape lies inside its sphere, and the signed distance of two sets is at
least that of sets that contain them. Bounds for all pairs of two sets come from
the bodies' poses (MultibodyPlant's ``body_poses`` output) in one compiled call; the callers
(moca_drake.plant.sleep, moca_drake.analysis.monitors) then ask SceneGraph for the exact signed
distance of the pairs in order of their bounds and stop as soon as no bound can change the answer.
"""

import math

from numba import njit
import numpy as np
from pydrake.geometry import Box, Capsule, Cylinder, Ellipsoid, Sphere


def BoundingRadius(shape) -> float:
    """The radius of a sphere about the shape's origin that contains it (inf for a shape without
    a closed form here, e.g. a mesh: its pairs are then always queried)."""
    if isinstance(shape, Sphere):
        return shape.radius()
    if isinstance(shape, Box):
        return 0.5 * math.sqrt(shape.width() ** 2 + shape.depth() ** 2 + shape.height() ** 2)
    if isinstance(shape, Capsule):
        return shape.radius() + 0.5 * shape.length()
    if isinstance(shape, Cylinder):
        return math.hypot(shape.radius(), 0.5 * shape.length())
    if isinstance(shape, Ellipsoid):
        return max(shape.a(), shape.b(), shape.c())
    return math.inf


class GeometryBounds:
    """The collision geometries of some bodies, each with a tag (an int of the caller's, e.g. its
    owner), and the bounds of :meth:`Pairs`."""

    def __init__(self, plant, inspector, tagged_bodies):
        """``tagged_bodies``: (body, tag) pairs; bodies without collision geometry are left out."""
        tagged = [(b, tag) for b, tag in tagged_bodies if plant.GetCollisionGeometriesForBody(b)]
        #: The bodies' indices, in the order of the rows of :meth:`Frames`.
        self.body_index = [int(b.index()) for b, _ in tagged]
        rows = [(row, tag, g) for row, (b, tag) in enumerate(tagged) for g in plant.GetCollisionGeometriesForBody(b)]
        #: Per geometry: its id, its body's row and its tag.
        self.geometry_ids = [g for _, _, g in rows]
        self.body = np.array([row for row, _, _ in rows], dtype=np.int64)
        self.tag = np.array([tag for _, tag, _ in rows], dtype=np.int64)
        poses = [inspector.GetPoseInFrame(g) for g in self.geometry_ids]
        self._centre = np.array([X.translation() for X in poses]).reshape(-1, 3)
        self._rotation = np.array([X.rotation().matrix() for X in poses]).reshape(-1, 3, 3)
        shapes = [inspector.GetShape(g) for g in self.geometry_ids]
        self._radius = np.array([BoundingRadius(s) for s in shapes])
        self._box_half = np.array([0.5 * np.array([s.width(), s.depth(), s.height()]) if isinstance(s, Box)
                                   else np.zeros(3) for s in shapes]).reshape(-1, 3)

    def Frames(self, body_poses) -> np.ndarray:
        """The bodies' poses (rows of :attr:`body_index`) as (n, 3, 4) from the plant's body_poses."""
        return np.array([body_poses[i].GetAsMatrix34() for i in self.body_index]).reshape(-1, 3, 4)

    def Pairs(self, X, in_a, in_b, below: float = math.inf) -> list:
        """(a, b, bound) for each geometry a with in_a[a] and b with in_b[b] (indices into
        :attr:`geometry_ids`) whose bound is below ``below``, the smallest bound first."""
        return _pairs(X, self.body, self._centre, self._radius, self._rotation, self._box_half,
                      np.asarray(in_a, dtype=np.bool_), np.asarray(in_b, dtype=np.bool_), float(below))


@njit(cache=True)
def _box_box_gap(Ra, ha, Tb, rotation_b, hb, d0, d1, d2):
    """A lower bound of two boxes' signed distance: their largest separation along one of the six
    face normals (the separating axis test's face axes; the signed distance of convex sets is the
    largest separation over all directions). Ra: box a's axes in the world; Tb, rotation_b: box
    b's body pose and its axes in the body; d: from a's centre to b's."""
    Rb = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            Rb[i, j] = Tb[i, 0] * rotation_b[0, j] + Tb[i, 1] * rotation_b[1, j] + Tb[i, 2] * rotation_b[2, j]
    gap = -math.inf
    for k in range(3):
        # Along a's axis k: b's half extent there is Σ_j hb_j |Rb_j · Ra_k|.
        ua0, ua1, ua2 = Ra[0, k], Ra[1, k], Ra[2, k]
        ub0, ub1, ub2 = Rb[0, k], Rb[1, k], Rb[2, k]
        extent_b, extent_a = 0.0, 0.0
        for j in range(3):
            extent_b += hb[j] * abs(Rb[0, j] * ua0 + Rb[1, j] * ua1 + Rb[2, j] * ua2)
            extent_a += ha[j] * abs(Ra[0, j] * ub0 + Ra[1, j] * ub1 + Ra[2, j] * ub2)
        gap = max(gap, abs(d0 * ua0 + d1 * ua1 + d2 * ua2) - ha[k] - extent_b,
                  abs(d0 * ub0 + d1 * ub1 + d2 * ub2) - hb[k] - extent_a)
    return gap


@njit(cache=True)
def _pairs(X, body, centre, radius, rotation, box_half, in_a, in_b, below):
    n = body.shape[0]
    world = np.empty((n, 3))
    for g in range(n):
        T = X[body[g]]
        for i in range(3):
            world[g, i] = T[i, 3] + T[i, 0] * centre[g, 0] + T[i, 1] * centre[g, 1] + T[i, 2] * centre[g, 2]
    found = []
    bounds = []
    R = np.empty((3, 3))
    for a in range(n):
        if not in_a[a]:
            continue
        box = box_half[a, 0] > 0.0
        if box:  # the box's axes in the world, R_WB R_BG
            T = X[body[a]]
            for i in range(3):
                for j in range(3):
                    R[i, j] = T[i, 0] * rotation[a, 0, j] + T[i, 1] * rotation[a, 1, j] + T[i, 2] * rotation[a, 2, j]
        for b in range(n):
            if not in_b[b] or b == a:
                continue
            d0, d1, d2 = world[b, 0] - world[a, 0], world[b, 1] - world[a, 1], world[b, 2] - world[a, 2]
            if box:
                # The signed distance from the box to b's centre (inside: minus the distance to the
                # nearest face), less b's radius: the signed distance of the box and b's sphere,
                # which contains b.
                acc, depth = 0.0, math.inf
                for j in range(3):
                    outside = abs(R[0, j] * d0 + R[1, j] * d1 + R[2, j] * d2) - box_half[a, j]
                    if outside > 0.0:
                        acc += outside * outside
                    depth = min(depth, -outside)
                bound = (math.sqrt(acc) if acc > 0.0 else -depth) - radius[b]
                if box_half[b, 0] > 0.0:
                    bound = max(bound, _box_box_gap(R, box_half[a], X[body[b]], rotation[b], box_half[b], d0, d1, d2))
            else:
                bound = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) - radius[a] - radius[b]
            if bound < below:
                found.append((a, b, bound))
                bounds.append(bound)
    order = np.argsort(np.array(bounds)) if bounds else np.zeros(0, dtype=np.int64)
    return [found[i] for i in order]
