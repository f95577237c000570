"""Vehicle motion: cuts, smooth interpolation to solver ticks, smoothed acceleration."""

from __future__ import annotations

import numpy as np

GRAVITY = np.array([0.0, 0.0, -9.81])


def rotation_part(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation of (..., 4, 4) matrices with their scale divided out."""
    r = m[..., :3, :3]
    return r / np.linalg.norm(r, axis=-2, keepdims=True)


def segment_starts(
    vehicle: np.ndarray,
    cut_distance: float,
    cut_angle_deg: float,
    fps: float | None = None,
    cut_acceleration: float | None = None,
) -> list[int]:
    """Frame indices where a new continuous segment starts: 0, then every cut.

    vehicle: (F, 4, 4) world matrices. A cut is a frame where the vehicle moved farther than
    cut_distance (m) or turned more than cut_angle_deg since the previous frame, or (given fps
    and cut_acceleration, m/s^2) where its speed changed in one frame by more than
    cut_acceleration / fps: a jump shorter than cut_distance that no vehicle could make (4.9 m
    in one frame at 120 fps is 590 m/s). The speed a jump is measured against is the last one
    that was not a jump, so the frame after a teleport, back at the old speed, is no cut.
    """
    if len(vehicle) < 2:
        return [0]
    delta = np.diff(vehicle[:, :3, 3], axis=0)
    step = np.linalg.norm(delta, axis=-1)
    r = rotation_part(vehicle)
    rel = np.swapaxes(r[:-1], -1, -2) @ r[1:]
    cos = np.clip((np.trace(rel, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.degrees(np.arccos(cos))
    cut = (step > cut_distance) | (angle > cut_angle_deg)
    limit = None if fps is None or cut_acceleration is None else cut_acceleration / fps / fps
    if limit is not None and len(delta) > 1 and (np.linalg.norm(np.diff(delta, axis=0), axis=-1) > limit).any():
        # The step a jump is measured against depends on the jumps before it: frame by frame.
        prev = delta[0]
        for i in range(1, len(delta)):
            d = delta[i]
            if cut[i]:
                continue
            if np.linalg.norm(d - prev) > limit:
                cut[i] = True
            else:
                prev = d
    return [0] + [int(c) + 1 for c in np.flatnonzero(cut)]


def catmull_rom(values: np.ndarray, fps: float, times: np.ndarray) -> np.ndarray:
    """Interpolate per-frame values (F, ...) at `times` (K,) seconds from the first frame.

    A uniform Catmull-Rom spline: C1, reproduces linear motion exactly, and its acceleration is
    piecewise linear rather than a train of impulses (which linear interpolation would give).
    Ends are extended linearly, so times up to one frame past the last frame are valid.
    """
    v = np.asarray(values, float)
    F = len(v)
    if F == 1:
        return np.broadcast_to(v[0], (len(times),) + v.shape[1:]).copy()
    pad = np.concatenate([(2 * v[0] - v[1])[None], v, (2 * v[-1] - v[-2])[None], (3 * v[-1] - 2 * v[-2])[None]])
    s = np.asarray(times, float) * fps
    out = np.empty((len(s),) + v.shape[1:])
    for c in range(0, len(s), 1024):  # in blocks: the temporaries stay small
        sc = s[c : c + 1024]
        i = np.clip(np.floor(sc).astype(np.int64), 0, F - 1)
        u = (sc - i).reshape((-1,) + (1,) * (v.ndim - 1))
        p0, p1, p2, p3 = pad[i], pad[i + 1], pad[i + 2], pad[i + 3]
        out[c : c + 1024] = 0.5 * (
            2 * p1 + (p2 - p0) * u + (2 * p0 - 5 * p1 + 4 * p2 - p3) * u**2 + (3 * p1 - p0 - 3 * p2 + p3) * u**3
        )
    return out


def acceleration(points: np.ndarray, h: float, smoothing: float) -> np.ndarray:
    """(K, 3) acceleration (m/s^2) of a tick trajectory (K, 3), smoothed by a centred Gaussian.

    Second differences of positions are noisy and would make the stiffening flicker; the bake is
    offline, so a centred (zero-lag) window is used. smoothing: Gaussian sigma in seconds.
    """
    K = len(points)
    if K < 3:
        return np.zeros((K, 3))
    a = np.empty((K, 3))
    a[1:-1] = (points[2:] - 2 * points[1:-1] + points[:-2]) / (h * h)
    a[0], a[-1] = a[1], a[-2]
    sig = smoothing / h
    if sig < 1e-3:
        return a
    half = int(np.ceil(3 * sig))
    t = np.arange(-half, half + 1)
    kern = np.exp(-0.5 * (t / sig) ** 2)
    kern /= kern.sum()
    padded = np.concatenate([np.repeat(a[:1], half, 0), a, np.repeat(a[-1:], half, 0)])
    return np.stack([np.convolve(padded[:, k], kern, mode="valid") for k in range(3)], axis=-1)
