"""Profile the solver on the crash shot, with and without the car's colliders (issue 29).

    .venv/bin/python scripts/profile_solver.py [--fps 24] [--top 12]

The shot: the metarig driver of devkit/synthetic.py in a car at 50 km/h that stops within
0.15 s (as blend_samples/car_crash.blend), 3 s at the default 60 Hz solver rate; the colliders
are devkit.synthetic.car_colliders (the wheel, the dashboard, the seat and its back). Prints, per
case, the functions taking the most time of their own (cProfile's tottime): calls, calls per
tick, microseconds per tick, and the share of the whole simulate().
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fps", type=float, default=24.0)
    ap.add_argument("--top", type=int, default=12)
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
        profile(body, settings, case, args.fps, args.top)
    return 0


if __name__ == "__main__":
    sys.exit(main())
