"""The camera's landmark filter (devices/camera/landmark_filter.py, the One Euro filter): the jitter it
removes and the lag it adds, on real people (the landmark files of tests/data).

1. Jitter: per landmark group, the RMS of the positions' second difference (m) over the frames that
   show the person, raw and filtered. A smooth motion sampled at 12-30 fps has small second
   differences (a wrist moving at 1 m/s and turning in 0.5 s: about 1 cm); an estimate's
   frame-to-frame noise of σ gives √6 σ. The wrists' speed noise while still: the RMS of their
   frame-to-frame speed over the frames where the smoothed wrist (a centred 9-frame mean) moves
   slower than 0.1 m/s.
2. Lag: for a first-order low-pass a ramp's output trails by τ = 1 / (2π f_c); measured per group
   as the median of (raw − filtered)·v / |v|² over the frames where the landmark moves faster than
   0.3 m/s (v from the raw positions, centred differences), ms.
3. The step: the delay for the filter at rest to reach half of a 0.1 m step sampled at 30 fps.

Prints JSON.

    python benchmarks/landmark_filter.py
"""

import json
from pathlib import Path

import numpy as np

from moca_drake.devices.camera.landmark_filter import GROUPS, LandmarkFilter, LandmarkFilterConfig
from moca_drake.devices.camera.landmark_frames import LM, LoadLandmarks

DATA = Path(__file__).resolve().parent.parent / "tests" / "data"
CLIPS = ("tfjs_one_leg_landmarks.npz", "intel_walking_toward_landmarks.npz", "mediapipe_seated_desk_landmarks.npz",
         "intel_asl_sign_landmarks.npz", "mediapipe_dance_landmarks.npz")


def _filtered(frames, config):
    f = LandmarkFilter(config)
    return np.array([f(float(t), w) for t, w in zip(frames.times_s, frames.world)])


def _jitter(W):
    """RMS of the second difference per landmark group (m)."""
    a = np.linalg.norm(W[2:] - 2 * W[1:-1] + W[:-2], axis=2)  # (T-2, 33)
    out = {}
    for group in ("trunk", "joints", "hands", "feet"):
        v = a[:, [i for i, g in enumerate(GROUPS) if g == group]].ravel()
        v = v[np.isfinite(v)]
        if v.size >= 10:
            out[group] = float(np.sqrt(np.mean(v ** 2)))
    return out


def _lag_ms(t, W, F):
    """Per group: the median of (raw − filtered)·v/|v|² where the landmark moves faster than 0.3 m/s."""
    v = (W[2:] - W[:-2]) / (t[2:] - t[:-2])[:, None, None]
    e = (W - F)[1:-1]
    speed2 = np.sum(v * v, axis=2)
    lag = np.sum(e * v, axis=2) / np.where(speed2 > 0, speed2, np.nan)
    out = {}
    for group in ("trunk", "joints", "hands", "feet"):
        idx = [i for i, g in enumerate(GROUPS) if g == group]
        sel = (speed2[:, idx] > 0.3 ** 2) & np.isfinite(lag[:, idx])
        if sel.sum() >= 5:
            out[group] = round(1000.0 * float(np.median(lag[:, idx][sel])), 1)
    return out


def _still_wrist_noise(t, W):
    speeds = []
    for i in (LM["left_wrist"], LM["right_wrist"]):
        x = W[:, i]
        smooth = np.array([np.nanmean(x[max(0, k - 4):k + 5], axis=0) for k in range(len(x))])
        vs = np.linalg.norm(np.diff(smooth, axis=0), axis=1) / np.diff(t)
        v = np.linalg.norm(np.diff(x, axis=0), axis=1) / np.diff(t)
        speeds.append(v[np.isfinite(v) & (vs < 0.1)])
    v = np.concatenate(speeds)
    return (float(np.sqrt(np.mean(v ** 2))), int(v.size)) if v.size >= 5 else (None, 0)


def jitter_and_lag(config) -> dict:
    out = {}
    for name in CLIPS:
        frames = LoadLandmarks(DATA / name)
        seen = frames.seen(True)
        W = np.where(seen[:, None, None], frames.world, np.nan)
        F = _filtered(type(frames)(frames.source, frames.times_s, W, frames.visibility), config)
        t = frames.times_s
        jr, jf = _jitter(W), _jitter(F)
        row = {"frames": int(frames.num_frames), "fps": round(1.0 / float(np.median(np.diff(t))), 1),
               "jitter_mm": {g: {"raw": round(1000 * jr[g], 1), "filtered": round(1000 * jf[g], 1)} for g in jr},
               "lag_ms": _lag_ms(t, W, F)}
        raw, n = _still_wrist_noise(t, W)
        if raw is not None:
            # The filtered wrists on the same still frames (the raw smoothing picks them).
            filt, _ = _still_wrist_noise(t, F)
            row["wrist_speed_noise_still_m_s"] = {"raw_rms": round(raw, 3),
                                                  "filtered_rms": round(filt, 3) if filt is not None else None,
                                                  "frames": n}
        out[name] = row
    return out


def step_delay_ms(config, fps: float = 30.0) -> dict:
    """Per group: the delay (ms) for the filter at rest to reach half of a 0.1 m step."""
    out = {}
    for group in ("trunk", "joints", "hands", "feet"):
        i = GROUPS.index(group)
        f = LandmarkFilter(config)
        for k in range(60):
            x = np.zeros((33, 3))
            if k >= 30:
                x[i, 0] = 0.1
            y = f(k / fps, x)[i, 0]
            if k >= 30 and y >= 0.05:
                out[group] = round(1000.0 * (k - 30) / fps, 1)
                break
    return out


def main() -> int:
    config = LandmarkFilterConfig()
    result = {
        "filter": {g: vars(p) for g, p in config.groups.items()},
        "clips": jitter_and_lag(config),
        "step_to_half_ms_at_30fps": step_delay_ms(config),
    }
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
