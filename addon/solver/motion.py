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

    A uniform Catmull-Rom spline (C1, reproduces linear motion exactly, and its acceleration is
    piecewise linear rather than a train of impulses, which linear interpolation would give),
    written as cubic Hermite segments with the tangent (v[i+1] - v[i-1]) / 2 at frame i, except
    that a frame next to a frame with the same value gets no tangent. So whatever stands still
    over some frames stands still between them: a vehicle that pulls away does not move back
    first (the plain spline dips by 7 % of the first frame's step), nor past where it stops.
    Ends are extended linearly, so times up to one frame past the last frame are valid.
    """
    v = np.asarray(values, float)
    F = len(v)
    if F == 1:
        return np.broadcast_to(v[0], (len(times),) + v.shape[1:]).copy()
    pad = np.concatenate([(2 * v[0] - v[1])[None], v, (2 * v[-1] - v[-2])[None], (3 * v[-1] - 2 * v[-2])[None]])
    # Tangents at pad[1:-1] (the frames and one past the last), per frame step.
    tangent = 0.5 * (pad[2:] - pad[:-2])
    axes = tuple(range(1, v.ndim))
    still = (pad[1:-1] == pad[:-2]).all(axis=axes) | (pad[1:-1] == pad[2:]).all(axis=axes)
    tangent[still] = 0.0
    s = np.asarray(times, float) * fps
    out = np.empty((len(s),) + v.shape[1:])
    for c in range(0, len(s), 1024):  # in blocks: the temporaries stay small
        sc = s[c : c + 1024]
        i = np.clip(np.floor(sc).astype(np.int64), 0, F - 1)
        u = (sc - i).reshape((-1,) + (1,) * (v.ndim - 1))
        p1, p2, m1, m2 = pad[i + 1], pad[i + 2], tangent[i], tangent[i + 1]
        u2 = u * u
        u3 = u2 * u
        out[c : c + 1024] = (
            (2 * u3 - 3 * u2 + 1) * p1 + (u3 - 2 * u2 + u) * m1 + (3 * u2 - 2 * u3) * p2 + (u3 - u2) * m2
        )
    return out


def acceleration(points: np.ndarray, h: float, smoothing: float) -> np.ndarray:
    """(K, 3) acceleration (m/s^2) of a tick trajectory (K, 3), smoothed causally.

    Second differences of positions are noisy and would make the stiffening flicker. A person
    reacts to what has happened, not to what is coming: tick k's acceleration is the backward
    second difference (ticks k - 2 to k) averaged over the ticks before it with the weights of a
    half Gaussian (sigma `smoothing` seconds, three sigmas long), so nothing reads an
    acceleration before the vehicle moves and the shot's end reads none it does not have. The
    first ticks, with no past, take the first difference measured.
    """
    K = len(points)
    if K < 3:
        return np.zeros((K, 3))
    a = np.empty((K, 3))
    a[2:] = (points[2:] - 2 * points[1:-1] + points[:-2]) / (h * h)
    a[:2] = a[2]
    sig = smoothing / h
    if sig < 1e-3:
        return a
    half = int(np.ceil(3 * sig))
    t = np.arange(half + 1)
    kern = np.exp(-0.5 * (t / sig) ** 2)
    kern /= kern.sum()
    padded = np.concatenate([np.repeat(a[:1], half, 0), a])
    # np.convolve flips the kernel: out[k] = sum_j kern[j] a[k - j], the past only.
    return np.stack([np.convolve(padded[:, k], kern, mode="valid") for k in range(3)], axis=-1)


def upright_axis(vehicle: np.ndarray) -> np.ndarray:
    """(3,) the vehicle's own up axis in its frame: the local axis (+-X, +-Y, +-Z) nearest the
    world's up at the shot's first frame (+Z for a vehicle modelled Z up; +Y for one imported Y
    up under an unrotated object). A shot that starts on a hill keeps its car's own up."""
    r = rotation_part(np.asarray(vehicle, float)[0])
    up_local = r.T @ np.array([0.0, 0.0, 1.0])
    k = int(np.argmax(np.abs(up_local)))
    out = np.zeros(3)
    out[k] = 1.0 if up_local[k] > 0 else -1.0
    return out


def felt_gravity(up: np.ndarray, gravity_scale: float) -> np.ndarray:
    """(..., 3) m/s^2: the gravity the body feels beyond what the authored pose holds. The pose
    is what the rider holds at 1 g along the vehicle's down (up: (..., 3) the vehicle's own up
    axis in the world), so a vehicle tilted away from upright pushes the body toward its low
    side as the same acceleration would: world gravity times the scale, plus 1 g along up."""
    g = float(np.linalg.norm(GRAVITY))
    return gravity_scale * GRAVITY + g * np.asarray(up, float)


def lagged(values: np.ndarray, share: float) -> np.ndarray:
    """A causal first-order lag of a sequence (K, ...) from its first value: each step moves
    `share` of the way from the last output to the new value (1 - exp(-dt / tau) for a time
    constant tau)."""
    out = np.empty_like(np.asarray(values, float))
    y = np.array(values[0], float)
    for k, x in enumerate(values):
        y += share * (x - y)
        out[k] = y
    return out
