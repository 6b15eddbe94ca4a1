"""The support polygon, its dead-zone, and the CoP displacement ΔCP of Section III-A."""

from dataclasses import dataclass
import enum
import math

from numba import njit
import numpy as np


class DeadZoneMeasure(enum.Enum):
    """What the dead-zone percentage measures: the polygon's area, or its linear size."""

    kArea = "area"
    kSize = "size"


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (Andrew's monotone chain) of 2D points (N, 2)."""
    pts = sorted(map(tuple, np.asarray(points, float)))
    if len(pts) <= 2:
        return np.array(pts)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def polygon_area_centroid(poly: np.ndarray) -> tuple[float, np.ndarray]:
    x, y = poly[:, 0], poly[:, 1]
    xs, ys = np.roll(x, -1), np.roll(y, -1)
    a = x * ys - xs * y
    area = 0.5 * a.sum()
    if abs(area) < 1e-12:
        return 0.0, poly.mean(axis=0)
    c = np.array([((x + xs) * a).sum(), ((y + ys) * a).sum()]) / (6.0 * area)
    return abs(area), c


def closest_point_on_polygon(poly: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, bool]:
    """(closest point of the convex polygon ``poly`` (CCW) to ``p``, whether p is inside)."""
    n = len(poly)
    inside = True
    best, best_d2 = None, math.inf
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        ab = b - a
        if ab[0] * (p[1] - a[1]) - ab[1] * (p[0] - a[0]) < 0.0:
            inside = False
        t = min(max(float((p - a) @ ab) / float(ab @ ab), 0.0), 1.0) if ab @ ab > 0 else 0.0
        q = a + t * ab
        d2 = float((p - q) @ (p - q))
        if d2 < best_d2:
            best, best_d2 = q, d2
    return (p.copy() if inside else best), inside


@dataclass
class DeadZone:
    """The support polygon of the feet and its dead-zone sub-polygon, in the world (x, y)."""

    support: np.ndarray  # (n, 2) CCW
    zone: np.ndarray  # (n, 2) CCW: the support polygon scaled about its centroid
    centroid: np.ndarray
    #: Unit vectors of the stance frame in the world: x the feet's mean heel-to-toe direction.
    forward: np.ndarray
    left: np.ndarray

    def displacement(self, cop: np.ndarray) -> np.ndarray:
        """ΔCP in the world: 0 inside the dead-zone, else the vector from the zone's closest point
        to the CoP (its length is the distance to the closest side)."""
        q, inside = closest_point_on_polygon(self.zone, np.asarray(cop, float))
        return np.zeros(2) if inside else np.asarray(cop, float) - q

    def to_stance(self, v_world: np.ndarray) -> np.ndarray:
        """A world (x, y) vector in the stance frame (forward, left)."""
        return np.array([self.forward @ v_world, self.left @ v_world])


def MakeDeadZone(foot_points: np.ndarray, fraction: float = 0.5,
                 measure: DeadZoneMeasure = DeadZoneMeasure.kArea) -> DeadZone:
    """The dead-zone for foot points (right heel, right toe, left heel, left toe; (4, 2 or 3)).

    The support polygon is the convex hull of the four points, "the horizontal region bounded by the
    top and the bottom of the right and left foot"; the dead-zone is that polygon scaled about its
    centroid so that its area (kArea, the default) or its size (kSize) is ``fraction`` of it.
    """
    pts = np.asarray(foot_points, float)[:, :2]
    if pts.shape != (4, 2) or not np.all(np.isfinite(pts)):
        raise ValueError(f"MakeDeadZone: expected 4 finite foot points (heel, toe of each foot), got {pts.shape}.")
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"MakeDeadZone: the dead-zone fraction must be in (0, 1], got {fraction}.")
    support = convex_hull(pts)
    area, centroid = polygon_area_centroid(support)
    if len(support) < 3 or area < 1e-6:
        raise ValueError("MakeDeadZone: the feet do not span a support polygon (points collinear).")
    s = math.sqrt(fraction) if measure is DeadZoneMeasure.kArea else fraction
    zone = centroid + s * (support - centroid)
    forward = (pts[1] - pts[0]) + (pts[3] - pts[2])
    forward = forward / np.linalg.norm(forward)
    left = np.array([-forward[1], forward[0]])
    return DeadZone(support=support, zone=zone, centroid=centroid, forward=forward, left=left)


@njit(cache=True)
def _cross(o, a, b):
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


@njit(cache=True)
def dead_zone_displacement(pts, scale, cop, out) -> bool:
    """MakeDeadZone(pts, ...).to_stance(displacement(cop)) in one compiled call, for the estimator's
    every frame: the hull of the four foot points ``pts`` (4, 2) (the same monotone chain as
    convex_hull), scaled by ``scale`` about its centroid (√fraction for kArea, fraction for kSize),
    ΔCP of ``cop`` in the stance frame written into ``out`` (2). False (and ``out`` untouched) when
    the points are not finite or span no polygon (area below 1e-6 m²): MakeDeadZone's ValueError."""
    if not math.isfinite(pts.ravel().dot(pts.ravel())):
        return False
    # Sort the points by (x, y) (insertion sort of four).
    order = np.arange(4)
    for i in range(1, 4):
        j = i
        while j > 0 and (pts[order[j - 1], 0] > pts[order[j], 0] or (
                pts[order[j - 1], 0] == pts[order[j], 0] and pts[order[j - 1], 1] > pts[order[j], 1])):
            order[j - 1], order[j] = order[j], order[j - 1]
            j -= 1
    sorted_pts = np.empty((4, 2))
    for i in range(4):
        sorted_pts[i] = pts[order[i]]
    hull = np.empty((8, 2))
    k = 0
    for i in range(4):  # lower chain
        while k >= 2 and _cross(hull[k - 2], hull[k - 1], sorted_pts[i]) <= 0.0:
            k -= 1
        hull[k] = sorted_pts[i]
        k += 1
    lower = k + 1
    for i in range(2, -1, -1):  # upper chain
        while k >= lower and _cross(hull[k - 2], hull[k - 1], sorted_pts[i]) <= 0.0:
            k -= 1
        hull[k] = sorted_pts[i]
        k += 1
    n = k - 1  # the last point repeats the first
    if n < 3:
        return False
    area2 = cx = cy = 0.0
    for i in range(n):
        x0, y0, x1, y1 = hull[i, 0], hull[i, 1], hull[(i + 1) % n, 0], hull[(i + 1) % n, 1]
        a = x0 * y1 - x1 * y0
        area2 += a
        cx += (x0 + x1) * a
        cy += (y0 + y1) * a
    if abs(0.5 * area2) < 1e-6:
        return False
    cx, cy = cx / (3.0 * area2), cy / (3.0 * area2)
    # The closest point of the scaled polygon (closest_point_on_polygon).
    inside = True
    best_x = best_y = 0.0
    best_d2 = math.inf
    for i in range(n):
        ax, ay = cx + scale * (hull[i, 0] - cx), cy + scale * (hull[i, 1] - cy)
        j = (i + 1) % n
        bx, by = cx + scale * (hull[j, 0] - cx), cy + scale * (hull[j, 1] - cy)
        abx, aby = bx - ax, by - ay
        if abx * (cop[1] - ay) - aby * (cop[0] - ax) < 0.0:
            inside = False
        ab2 = abx * abx + aby * aby
        t = min(max(((cop[0] - ax) * abx + (cop[1] - ay) * aby) / ab2, 0.0), 1.0) if ab2 > 0.0 else 0.0
        qx, qy = ax + t * abx, ay + t * aby
        d2 = (cop[0] - qx) ** 2 + (cop[1] - qy) ** 2
        if d2 < best_d2:
            best_x, best_y, best_d2 = qx, qy, d2
    dx, dy = (0.0, 0.0) if inside else (cop[0] - best_x, cop[1] - best_y)
    fx = (pts[1, 0] - pts[0, 0]) + (pts[3, 0] - pts[2, 0])
    fy = (pts[1, 1] - pts[0, 1]) + (pts[3, 1] - pts[2, 1])
    norm = math.sqrt(fx * fx + fy * fy)
    fx, fy = fx / norm, fy / norm
    out[0] = fx * dx + fy * dy
    out[1] = -fy * dx + fx * dy
    return True
