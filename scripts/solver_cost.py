"""Print the solver's cost in ms per frame for the metarig-like rider at the default solver rate.

    .venv/bin/python scripts/solver_cost.py [--frames 1000] [--fps 24] [--repeats 5]

The shot is stop-and-go driving with accelerations up to 8 m/s^2 on level ground (the balance IK
leaves it alone); the balance IK is timed apart on the same frames on slopes. Figures are the median
over repeats (and the best, for the whole solver: the machines are shared), split into the
per-tick loop (integration + strain limiting) and the rest
(interpolation, pose out, local bases). Also prints two FABRIK passes written with numpy calls
against plain floats, for one rider and for many riders at once (numpy over the rider axis),
as the measurement behind the plain-float choice.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

from addon.solver import Settings, simulate
from addon.solver.pose import joint_points, unit_geometry
from devkit import synthetic as syn

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--fps", type=float, default=24.0)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)

    body = syn.metarig_rider()
    # Stop-and-go driving: speed 8 (1 + cos t) m/s, accelerations up to 8 m/s^2.
    t = np.arange(args.frames) / args.fps
    vehicle = syn.translation_track(np.outer(8.0 * t + 8.0 * np.sin(t), syn.FORWARD))
    inputs = syn.static_inputs(body, vehicle)
    settings = Settings()

    totals, loops = [], []
    for _ in range(args.repeats):
        res = simulate(body, settings, inputs, args.fps)
        totals.append(res.stats.seconds_total)
        loops.append(res.stats.seconds_loop)
    n = args.frames
    total = statistics.median(totals) * 1000 / n
    loop = statistics.median(loops) * 1000 / n
    ticks = res.stats.ticks
    print(
        f"metarig rider: {body.n_bones} bones, {body.n_particles} particles, {len(body.units)} units; "
        f"{n} frames at {args.fps:g} fps, solver {settings.solver_rate:g} Hz ({ticks} ticks)"
    )
    print(f"  whole solver          {total:7.3f} ms/frame  (best of {args.repeats}: {min(totals) * 1000 / n:.3f})")
    print(
        f"  per-tick loop         {loop:7.3f} ms/frame  ({loop * n / ticks * 1000:6.1f} us/tick, "
        f"{res.stats.mean_iterations:.2f} FABRIK iterations/tick)"
    )
    print(f"  interpolation, pose   {total - loop:7.3f} ms/frame")

    # The balance IK on shots that need it every frame: seated on a 10 degree side slope, and
    # standing on a 15 degree slope (it costs nothing on frames already in balance).
    from addon.solver.balance import BalanceModel

    for label, make, tilt, extra in (
        ("seated, 10 deg side slope", syn.metarig_rider, syn.rotation_y(np.radians(10)), {}),
        (
            "standing, 15 deg slope",
            syn.standing_rider,
            syn.rotation_x(np.radians(-15)),
            {"balance_mode": "STANDING", "contact_hands": False},
        ),
    ):
        rider = make()
        veh = vehicle @ tilt
        inp = syn.static_inputs(rider, veh)
        world = inp.armature[:, None] @ inp.pose
        model = BalanceModel(rider, settings.replace(**extra))
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            res = model.solve(world, veh, np.zeros((n, 3)))
            times.append(time.perf_counter() - t0)
        print(
            f"  balance IK, {label}: {statistics.median(times) * 1000 / n:6.3f} ms/frame "
            f"({int(res.balanced.sum())}/{n} frames balanced, {res.iterations} iterations)"
        )

    # The same strain-limiting work, one numpy call per vector operation, for comparison.
    g = joint_points(body, body.rest[None])
    xa = body.rest[None][:, [u.bone for u in body.units]][..., :3, 0]
    gdir, glen, hinge = unit_geometry(body, g, xa)
    x = g[0] + np.random.default_rng(0).normal(scale=0.01, size=g[0].shape)
    plain = _time(lambda: _plain_pass(body, x.tolist(), glen[0].tolist()))
    vec = _time(lambda: _numpy_pass(body, x, glen[0]))
    print(
        f"  two FABRIK passes over the segments of one rider: plain floats {plain:6.1f} us, "
        f"numpy per vector op {vec:6.1f} us"
    )
    # Several riders at once: numpy over the rider axis against plain floats rider by rider.
    print("  the same passes for R riders at once, us per rider: R, plain floats, numpy over riders")
    for riders in (1, 4, 16, 64, 256):
        xs = np.repeat(x[None], riders, axis=0)
        lens = np.repeat(glen[0][None], riders, axis=0)
        lists = [(r.tolist(), ln.tolist()) for r, ln in zip(xs, lens)]
        reps = max(10, 300 // riders)
        p = _time(lambda: [_plain_pass(body, a, b) for a, b in lists], reps) / riders
        v = _time(lambda: _numpy_pass_riders(body, xs, lens), reps) / riders
        print(f"    {riders:4d} {p:8.1f} {v:8.1f}")
    return 0


def _time(fn, n=300):
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def _plain_pass(body, pos, glen):
    """_numpy_pass in plain float arithmetic."""
    pos = [tuple(p) for p in pos]
    units = body.units
    for i in range(len(units) - 1, -1, -1):
        u = units[i]
        h, c = pos[u.head], pos[u.points[0]]
        dx, dy, dz = h[0] - c[0], h[1] - c[1], h[2] - c[2]
        k = glen[i] / (dx * dx + dy * dy + dz * dz) ** 0.5
        pos[u.head] = (c[0] + k * dx, c[1] + k * dy, c[2] + k * dz)
    for i, u in enumerate(units):
        h, c = pos[u.head], pos[u.points[0]]
        dx, dy, dz = c[0] - h[0], c[1] - h[1], c[2] - h[2]
        k = glen[i] / (dx * dx + dy * dy + dz * dz) ** 0.5
        pos[u.points[0]] = (h[0] + k * dx, h[1] + k * dy, h[2] + k * dz)
    return pos


def _numpy_pass_riders(body, x, glen):
    """A backward and forward FABRIK pass over the segment units of R riders at once, one numpy
    call per vector operation: x (R, P, 3), glen (R, U)."""
    pos = x.copy()
    for i in range(len(body.units) - 1, -1, -1):
        u = body.units[i]
        c = u.points[0]
        d = pos[:, u.head] - pos[:, c]
        pos[:, u.head] = pos[:, c] + glen[:, i, None] * d / np.linalg.norm(d, axis=-1, keepdims=True)
    for i, u in enumerate(body.units):
        c = u.points[0]
        d = pos[:, c] - pos[:, u.head]
        pos[:, c] = pos[:, u.head] + glen[:, i, None] * d / np.linalg.norm(d, axis=-1, keepdims=True)
    return pos


def _numpy_pass(body, x, glen):
    """A backward and forward FABRIK pass over the segment units of one rider, numpy vector ops."""
    return _numpy_pass_riders(body, x[None], glen[None])[0]


if __name__ == "__main__":
    sys.exit(main())
