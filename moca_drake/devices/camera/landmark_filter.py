"""The camera's landmarks smoothed before they are mapped onto the body: the One Euro filter.

G. Casiez, N. Roussel, D. Vogel, "1 € Filter: A Simple Speed-based Low-pass Filter for Noisy
Input in Interactive Systems", CHI 2012. A first-order low-pass whose cutoff rises with the
signal's speed: still, the cutoff is ``min_cutoff`` (jitter removed); moving, ``min_cutoff +
beta |ẋ|`` (little lag). For each landmark and each frame of time step Δt (the frames' own
time stamps):

    α(f_c) = 1 / (1 + τ / Δt),  τ = 1 / (2π f_c)
    ẋ_k = (x_k − x̂_{k−1}) / Δt,  ẋ̂_k = ẋ̂_{k−1} + α(d_cutoff) (ẋ_k − ẋ̂_{k−1})
    f_c = min_cutoff + beta ‖ẋ̂_k‖,  x̂_k = x̂_{k−1} + α(f_c) (x_k − x̂_{k−1})

The speed is a landmark's (the norm of its 3-D velocity), so each point's three coordinates
share one cutoff (isotropic, as the original's 2-D pointer). A landmark unseen (NaN) restarts
its filter at its next sighting, as does a gap longer than ``max_gap_s``.

The parameters are per landmark group (LandmarkFilterConfig); their values and what they cost
in lag are measured on real people's clips (benchmarks/landmark_filter.py, docs/operators.md).
"""

from dataclasses import dataclass, field
import math

import numpy as np

from moca_drake.devices.camera.landmark_frames import LANDMARKS, NUM_LANDMARKS


@dataclass
class OneEuroParams:
    min_cutoff: float  # Hz, the cutoff while still
    beta: float  # Hz per (m/s): how fast the cutoff rises with the speed
    d_cutoff: float = 1.0  # Hz, the speed estimate's own low-pass


def _group(name: str) -> str:
    if any(name.endswith(s) for s in ("wrist", "pinky", "index", "thumb")) and "foot" not in name:
        return "hands"
    if name.endswith(("elbow", "knee")):
        return "joints"
    if name.endswith(("ankle", "heel", "foot_index")):
        return "feet"
    if name.endswith(("shoulder", "hip")):
        return "trunk"
    return "head"


#: Each landmark's group.
GROUPS = tuple(_group(n) for n in LANDMARKS)


@dataclass
class LandmarkFilterConfig:
    """The One Euro filter's parameters per landmark group (GROUPS). The hands move fastest and
    jitter most, the trunk least; the feet carry the support polygon (their jitter moves the
    CoP's reference) and are smoothed hardest while still."""

    groups: dict = field(default_factory=lambda: {
        "trunk": OneEuroParams(min_cutoff=1.0, beta=2.0),
        "joints": OneEuroParams(min_cutoff=1.0, beta=3.0),
        "hands": OneEuroParams(min_cutoff=1.0, beta=4.0),
        "feet": OneEuroParams(min_cutoff=0.7, beta=2.0),
        "head": OneEuroParams(min_cutoff=1.0, beta=2.0),
    })
    # A gap between two seen frames longer than this (s) restarts the filter.
    max_gap_s: float = 0.5
    enabled: bool = True

    def arrays(self):
        """(min_cutoff, beta, d_cutoff), each (33,), per landmark."""
        p = [self.groups[g] for g in GROUPS]
        return (np.array([q.min_cutoff for q in p]), np.array([q.beta for q in p]),
                np.array([q.d_cutoff for q in p]))


def _alpha(cutoff, dt):
    tau = 1.0 / (2.0 * math.pi * cutoff)
    return 1.0 / (1.0 + tau / dt)


class LandmarkFilter:
    """The One Euro filter over one person's 33 landmarks, frame by frame (the module docstring)."""

    def __init__(self, config: LandmarkFilterConfig | None = None):
        self.config = config or LandmarkFilterConfig()
        self._min_cutoff, self._beta, self._d_cutoff = self.config.arrays()
        self.reset()

    def reset(self) -> None:
        self._x = np.full((NUM_LANDMARKS, 3), np.nan)
        self._dx = np.zeros((NUM_LANDMARKS, 3))
        self._t = np.full(NUM_LANDMARKS, np.nan)

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        """The filtered landmarks (33, 3) of the frame at time ``t`` (s) with landmarks ``x``
        (33, 3; NaN where unseen: NaN out, and that landmark's filter restarts)."""
        x = np.asarray(x, float)
        if not self.config.enabled:
            return x.copy()
        seen = np.all(np.isfinite(x), axis=1)
        dt = t - self._t
        fresh = seen & ~(np.isfinite(dt) & (dt > 0.0) & (dt <= self.config.max_gap_s))
        going = seen & ~fresh
        out = np.full((NUM_LANDMARKS, 3), np.nan)
        if np.any(going):
            dtg = dt[going][:, None]
            a_d = _alpha(self._d_cutoff[going], dt[going])[:, None]
            dx = self._dx[going] + a_d * ((x[going] - self._x[going]) / dtg - self._dx[going])
            cutoff = self._min_cutoff[going] + self._beta[going] * np.linalg.norm(dx, axis=1)
            a = _alpha(cutoff, dt[going])[:, None]
            self._x[going] = self._x[going] + a * (x[going] - self._x[going])
            self._dx[going] = dx
        self._x[fresh] = x[fresh]
        self._dx[fresh] = 0.0
        self._t[seen] = t
        self._x[~seen] = np.nan
        self._t[~seen] = np.nan
        out[seen] = self._x[seen]
        return out


def FilterLandmarks(times_s: np.ndarray, world: np.ndarray, config: LandmarkFilterConfig | None = None) -> np.ndarray:
    """A recording's landmarks (T, 33, 3) through LandmarkFilter, in order."""
    f = LandmarkFilter(config)
    return np.array([f(float(t), w) for t, w in zip(times_s, world)]).reshape(np.shape(world))
