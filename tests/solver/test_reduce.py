"""Fewer keys (solver/reduce.py): the frames kept rebuild every curve within its tolerance, the
rebuild is what Bezier keys with those handles play, and a reduced pose matches its definition."""

import numpy as np

from addon.solver import pose as posemod
from addon.solver import reduce as red


def _bezier_at(p0, h0, h1, p1, t):
    """A cubic Bezier segment (points (frame, value)) evaluated at frame t the way an F-curve is:
    the curve parameter found from the frame by bisection, then the value at it."""
    lo, hi = 0.0, 1.0
    for _ in range(60):
        u = 0.5 * (lo + hi)
        x = (1 - u) ** 3 * p0[0] + 3 * (1 - u) ** 2 * u * h0[0] + 3 * (1 - u) * u * u * h1[0] + u**3 * p1[0]
        lo, hi = (u, hi) if x < t else (lo, u)
    u = 0.5 * (lo + hi)
    return (1 - u) ** 3 * p0[1] + 3 * (1 - u) ** 2 * u * h0[1] + 3 * (1 - u) * u * u * h1[1] + u**3 * p1[1]


def _curves(n=121):
    t = np.arange(n, dtype=np.float64)
    return t, np.stack([np.sin(t / 9.0) + 0.3 * np.sin(t / 2.3), np.exp(-(((t - 60) / 8.0) ** 2))], axis=1)


def test_the_rebuild_is_what_bezier_keys_with_those_handles_play():
    t, v = _curves()
    kept = np.array([0, 7, 19, 40, 41, 77, 120])
    s = red.slopes(t, v)
    rebuilt = red.rebuild(t, v, kept, s)
    left, right = red.handles(t, v, kept, s)
    for c in range(v.shape[1]):
        for k in range(len(kept) - 1):
            a, b = kept[k], kept[k + 1]
            p0, p1 = (t[a], v[a, c]), (t[b], v[b, c])
            for f in range(a, b + 1):
                want = _bezier_at(p0, right[k, c], left[k + 1, c], p1, t[f])
                assert abs(rebuilt[f, c] - want) < 1e-9, (c, f, rebuilt[f, c], want)
    assert np.array_equal(rebuilt[kept], v[kept]), "the kept keys are not the dense values"


def test_kept_frames_rebuild_every_frame_within_the_tolerance_and_fewer_for_a_looser_one():
    t, v = _curves()
    counts = []
    for tol in (0.001, 0.01, 0.1):
        kept = red.keep_frames(t, v, lambda r, tol=tol: np.abs(r - v).max(axis=1) / tol)
        err = np.abs(red.rebuild(t, v, kept, red.slopes(t, v)) - v).max()
        assert err <= tol, f"tolerance {tol}: off by {err}"
        assert kept[0] == 0 and kept[-1] == len(t) - 1
        counts.append(len(kept))
    assert counts[0] > counts[1] > counts[2], counts
    assert counts[2] < len(t) / 4, counts


def test_a_straight_line_keeps_its_ends_and_given_frames_are_kept():
    t = np.arange(50, dtype=np.float64)
    v = np.stack([2.0 * t - 3.0], axis=1)
    assert red.keep_frames(t, v, lambda r: np.abs(r - v).max(axis=1) / 1e-9).tolist() == [0, 49]
    assert red.keep_frames(t, v, lambda r: np.abs(r - v).max(axis=1) / 1e-9, kept=[20]).tolist() == [0, 20, 49]


def test_rotation_matrices_of_each_mode_match_the_pose_module_and_the_angle_between_them():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    m = posemod.matrix_from_quat(q)
    assert np.allclose(red.rotation_matrices("QUATERNION", 2.5 * q), m), "a quaternion is not normalised first"
    e = posemod.euler_from_matrix(m, "ZXY")
    assert np.allclose(red.rotation_matrices("ZXY", e), m)
    w = np.where(q[:, :1] < 0, -q, q)
    angle = 2 * np.arccos(np.clip(w[:, 0], -1, 1))
    axis = w[:, 1:] / np.linalg.norm(w[:, 1:], axis=1, keepdims=True)
    assert np.allclose(red.rotation_matrices("AXIS_ANGLE", np.concatenate([angle[:, None], axis], axis=1)), m)
    turn = posemod.matrix_from_quat(np.tile([np.cos(0.1), np.sin(0.1), 0.0, 0.0], (20, 1)))
    assert np.allclose(red.angle_between(m, m @ turn), 0.2), "the angle between two rotations"


def test_the_quaternion_product_is_the_product_of_the_rotations():
    rng = np.random.default_rng(7)
    a, b = rng.normal(size=(2, 30, 4))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    got = posemod.matrix_from_quat(posemod.quat_multiply(a, b))
    assert np.allclose(got, posemod.matrix_from_quat(a) @ posemod.matrix_from_quat(b), atol=1e-12)
