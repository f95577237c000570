"""Fewer keys: which frames of a dense bake to keep, so that Bezier keys at them rebuild it
within a tolerance, and the handles that do.

Between two kept keys a curve is rebuilt as the cubic Hermite of their values and of the dense
curve's slopes at them. That is exactly what Blender evaluates for Bezier keys whose handles lie
a third of the way to the neighbouring key, along that slope: the handles' x spacing makes the
Bezier's time linear in its parameter. So what is checked here is what Blender plays.

A bone keeps one set of frames for all its channels (an animator edits a bone's keys together).
Keys are added where the rebuilt bone is off by more than the tolerance: its rotation by an
angle, its location by a distance, its scale by a share. Then the contacts (hands and feet) are
checked by forward kinematics of the whole rebuilt pose against the dense one, and keys are added
along the chains of those that moved, until every contact is within its own tolerance: key
reducers that check each curve alone let feet slide.
"""

from __future__ import annotations

import numpy as np

from . import pose as posemod


def slopes(frames: np.ndarray, values: np.ndarray, periodic=False) -> np.ndarray:
    """(F, C) the dense curves' slopes per frame (units per frame), second-order differences;
    periodic: the curves are one cycle closed by their last frame (equal to the first), so the
    first and last slopes are the central difference across the seam."""
    if len(frames) < 2:
        return np.zeros_like(values, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    t = np.asarray(frames, dtype=np.float64)
    out = np.gradient(v, t, axis=0)
    if periodic and len(t) > 2:
        out[0] = out[-1] = (v[1] - v[-2]) / ((t[1] - t[0]) + (t[-1] - t[-2]))
    return out


def rebuild(frames: np.ndarray, values: np.ndarray, kept: np.ndarray, slope: np.ndarray) -> np.ndarray:
    """(F, C) the curves as Bezier keys at the `kept` frame indices (sorted, first and last
    included) play them: the cubic Hermite of the kept values and slopes."""
    t = np.asarray(frames, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    if len(kept) < 2:
        return np.repeat(v[kept[:1]], len(t), axis=0)
    seg = np.clip(np.searchsorted(t[kept], t, side="right") - 1, 0, len(kept) - 2)
    a, b = kept[seg], kept[seg + 1]
    h = (t[b] - t[a])[:, None]
    u = (t[:, None] - t[a][:, None]) / h
    u2, u3 = u * u, u * u * u
    return (
        (2 * u3 - 3 * u2 + 1) * v[a]
        + (u3 - 2 * u2 + u) * h * slope[a]
        + (-2 * u3 + 3 * u2) * v[b]
        + (u3 - u2) * h * slope[b]
    )


def handles(frames: np.ndarray, values: np.ndarray, kept: np.ndarray, slope: np.ndarray):
    """(left, right): (K, C, 2) each, the Bezier handles (frame, value) of the kept keys, a third
    of the way to the neighbouring kept key along the dense slope (the first key's left handle and
    the last key's right one mirror their other handle)."""
    t = np.asarray(frames, dtype=np.float64)[kept]
    v = np.asarray(values, dtype=np.float64)[kept]
    s = slope[kept]
    gaps = np.diff(t)
    if len(gaps) == 0:
        gaps = np.ones(1)
    before = np.concatenate([gaps[:1], gaps])[:, None] / 3.0
    after = np.concatenate([gaps, gaps[-1:]])[:, None] / 3.0
    left = np.stack([np.broadcast_to(t[:, None] - before, v.shape), v - s * before], axis=-1)
    right = np.stack([np.broadcast_to(t[:, None] + after, v.shape), v + s * after], axis=-1)
    return left, right


def add_worst(kept: np.ndarray, err: np.ndarray, bad: np.ndarray) -> np.ndarray:
    """The kept frames with, in every span between two of them that has bad frames, its worst."""
    seg = np.searchsorted(kept, np.arange(len(err)), side="right") - 1
    cand = np.flatnonzero(bad)
    order = np.lexsort((-err[cand], seg[cand]))
    cand = cand[order]
    first = np.ones(len(cand), dtype=bool)
    first[1:] = seg[cand][1:] != seg[cand][:-1]
    return np.union1d(kept, cand[first])


def keep_frames(frames, values, error, kept=None, periodic=False) -> np.ndarray:
    """The frame indices to key so that `error(rebuilt) -> (F,)` is at most 1 on every frame:
    starting from the first and last (and `kept`), the worst frame of every span still off is
    added until none is. `values` (F, C)."""
    n = len(frames)
    start = np.array([0, n - 1]) if n > 1 else np.array([0])
    kept = np.union1d(start, np.asarray(kept if kept is not None else [], dtype=np.int64)).astype(np.int64)
    slope = slopes(frames, values, periodic)
    while True:
        err = error(rebuild(frames, values, kept, slope))
        bad = err > 1.0
        bad[kept] = False
        if not bad.any():
            return kept
        kept = add_worst(kept, err, bad)


def rotation_matrices(mode: str, values: np.ndarray) -> np.ndarray:
    """(F, 3, 3) rotations of a bone's rotation channel values (F, n) in its mode: a quaternion
    (normalised, as Blender does), axis and angle, or Euler angles in their order."""
    values = np.asarray(values, dtype=np.float64)
    if mode == "QUATERNION":
        q = values / np.maximum(np.linalg.norm(values, axis=1, keepdims=True), 1e-12)
        return posemod.matrix_from_quat(q)
    if mode == "AXIS_ANGLE":
        angle, axis = values[:, 0], values[:, 1:]
        axis = axis / np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-12)
        half = 0.5 * angle
        q = np.concatenate([np.cos(half)[:, None], axis * np.sin(half)[:, None]], axis=1)
        return posemod.matrix_from_quat(q)
    return posemod.matrix_from_euler(values, mode)


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(F,) radians between two rotations per frame, (F, 3, 3) each."""
    cos = (np.einsum("fij,fij->f", a, b) - 1.0) * 0.5
    return np.arccos(np.clip(cos, -1.0, 1.0))
