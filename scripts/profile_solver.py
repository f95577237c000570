"""Profile the solver on the crash shot, with and without the car's colliders (issue 29).

    .venv/bin/python scripts/profile_solver.py [--fps 24] [--top 12] [--parts]

The shot: the metarig driver of devkit/synthetic.py in a car at 50 km/h that stops within
0.15 s (as blend_samples/car_crash.blend), 3 s at the default 60 Hz solver rate; the colliders
are devkit.synthetic.car_colliders (the wheel, the dashboard, the seat and its back). Prints, per
case, the functions taking the most time of their own (cProfile's tottime): calls, calls per
tick, microseconds per tick, and the share of the whole simulate(). --parts: instead, without cProfile, what a tick
costs (the best of 5 simulate() runs), the strain limiting alone (StrainLimiter.solve_row replayed
on the shot's recorded ticks, best of 7) and its rotation fits alone (fit_rotation replayed on
the recorded calls), with how many fits a tick makes and how many Newton steps they take.
"""

from __future__ import annotations

import argparse
import copy
import cProfile
import os
import pstats
import sys
import time
from collections import Counter
from dataclasses import replace

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def crash_inputs(fps):
    from devkit import synthetic as syn

    body = syn.metarig_rider()
    t = np.arange(int(3.0 * fps) + 1) / fps
    v0, t_hit, stop = 50 / 3.6, 1.0, 0.15
    tb = np.clip(t - t_hit, 0, stop)
    d = v0 * np.minimum(t, t_hit) + v0 * tb - 0.5 * (v0 / stop) * tb**2
    vehicle = syn.translation_track(d[:, None] * syn.FORWARD)
    return body, vehicle, syn.static_inputs(body, vehicle)


def profile(body, settings, inputs, fps, top):
    from addon.solver import simulate

    simulate(body, settings, inputs, fps)  # warm caches and imports
    prof = cProfile.Profile()
    prof.enable()
    res = simulate(body, settings, inputs, fps)
    prof.disable()
    stats = pstats.Stats(prof)
    total = stats.total_tt
    ticks = res.stats.ticks
    rows = sorted(stats.stats.items(), key=lambda kv: -kv[1][2])[:top]
    print(f"  simulate: {total * 1000:.0f} ms over {ticks} ticks ({total / ticks * 1e6:.0f} us a tick)")
    print(f"  {'function':58} {'calls':>8} {'/tick':>7} {'us/tick':>8} {'share':>6}")
    for (path, line, name), (_cc, calls, tottime, _ct, _callers) in rows:
        where = f"{os.path.relpath(path, ROOT) if path.startswith(ROOT) else os.path.basename(path)}:{line} {name}"
        print(
            f"  {where[:58]:58} {calls:8d} {calls / ticks:7.1f} {tottime / ticks * 1e6:8.1f} "
            f"{100 * tottime / total:5.1f}%"
        )


def parts(body, settings, inputs, fps):
    """The parts of a tick, timed without a profiler (see the module's docstring)."""
    from addon.solver import simulate, strain

    best = min(_timed(lambda: simulate(body, settings, inputs, fps)) for _ in range(5))
    ticks = simulate(body, settings, inputs, fps).stats.ticks
    rows, fits = [], []
    solve_row, fit_rotation = strain.StrainLimiter.solve_row, strain.fit_rotation

    def record_row(self, x, row, warm, hold=False, collide=None):
        if collide is None and not hold:
            rows.append((self, list(x), row, copy.deepcopy(warm)))
        return solve_row(self, x, row, warm, hold, collide)

    def record_fit(a, r, iterations=20, eps=1e-10, settle=1e-3, exact=True):
        fits.append((a, r, iterations, eps, settle, exact))
        return fit_rotation(a, r, iterations, eps, settle, exact)

    strain.StrainLimiter.solve_row, strain.fit_rotation = record_row, record_fit
    try:
        simulate(body, settings, inputs, fps)
    finally:
        strain.StrainLimiter.solve_row, strain.fit_rotation = solve_row, fit_rotation
    numpy_part = min(_numpy_part(lambda: simulate(body, settings, inputs, fps)) for _ in range(5))

    def replay_rows():
        warm = [copy.deepcopy(w) for *_rest, w in rows]
        t0 = time.perf_counter()
        for (limiter, x, row, _w), w in zip(rows, warm):
            limiter.solve_row(x, row, w)
        return time.perf_counter() - t0

    t_rows = min(replay_rows() for _ in range(7)) if rows else 0.0
    t_fits = min(_timed(lambda: [fit_rotation(*f) for f in fits]) for _ in range(7))
    steps = Counter()
    for f in fits:
        out = fit_rotation(*f)
        n = next(n for n in range(1, f[2] + 1) if fit_rotation(f[0], f[1], n, *f[3:]) == out)
        steps["backward (one step)" if f[2] == 1 else f"forward, {n} step(s)"] += 1
    print(f"  simulate() over its ticks: {best / ticks * 1e6:.0f} us a tick ({ticks} ticks, best of 5)")
    print(f"  the step, the bound and the last guard (numpy): {numpy_part / ticks * 1e6:.0f} us a tick (best of 5)")
    if not rows:  # with colliders every tick has its collisions, which are not replayed
        return
    print(f"  strain limiting alone: {t_rows / len(rows) * 1e6:.0f} us a tick (solve_row replayed, best of 7)")
    print(f"  its rotation fits alone: {t_fits / ticks * 1e6:.0f} us a tick (fit_rotation replayed, best of 7)")
    for label, n in sorted(steps.items()):
        print(f"    {label}: {n / ticks:.2f} a tick")


def _numpy_part(run):
    """Seconds that integrate.step, bound and held_back take in one run, each call timed."""
    from addon.solver import integrate

    spent = [0.0]
    names = ("step", "bound", "held_back")
    real = {n: getattr(integrate, n) for n in names}

    def timed(f):
        def call(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return f(*args, **kwargs)
            finally:
                spent[0] += time.perf_counter() - t0

        return call

    for n in names:
        setattr(integrate, n, timed(real[n]))
    try:
        run()
    finally:
        for n in names:
            setattr(integrate, n, real[n])
    return spent[0]


def _timed(run):
    t0 = time.perf_counter()
    run()
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fps", type=float, default=24.0)
    ap.add_argument("--top", type=int, default=12)
    ap.add_argument("--parts", action="store_true", help="time the parts of a tick without cProfile")
    args = ap.parse_args(argv)
    from addon.solver import preset
    from devkit import synthetic as syn

    body, vehicle, inputs = crash_inputs(args.fps)
    settings = preset("car_driver")
    for label, case in (
        ("without colliders", inputs),
        ("with the car's colliders", replace(inputs, colliders=syn.car_colliders(body, vehicle))),
    ):
        print(f"crash, {label}:")
        if args.parts:
            parts(body, settings, case, args.fps)
        else:
            profile(body, settings, case, args.fps, args.top)
    return 0


if __name__ == "__main__":
    sys.exit(main())
