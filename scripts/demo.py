"""The main job on a bundled sample: a seated rider in a car that brakes hard.

Until the Blender bake lands, this runs the solver on the synthetic Rigify-metarig driver,
prints the head's forward excursion relative to the car over time as a text chart, and writes
the curve to out/demo_braking.csv.

    make demo            (or: .venv/bin/python scripts/demo.py [--fps 24])
"""

from __future__ import annotations

import argparse
import csv
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402

from addon.solver import Settings, simulate  # noqa: E402
from addon.solver import synthetic as syn  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fps", type=float, default=24.0, help="scene frame rate (default 24)")
    ap.add_argument("--out", default=os.path.join(ROOT, "out"), help="output folder (default out/)")
    args = ap.parse_args(argv)

    v0, decel, t_brake = 14.0, 8.0, 1.0
    body = syn.metarig_rider()
    vehicle = syn.braking_vehicle(args.fps, duration=5.0, v0=v0, decel=decel, t_brake=t_brake)
    on = simulate(body, Settings(), syn.static_inputs(body, vehicle), args.fps)
    off = simulate(body, Settings(calm_enabled=False), syn.static_inputs(body, vehicle), args.fps)

    head = body.tail_particle[body.bone_index("spine.006")]
    chest = body.tail_particle[body.bone_index("spine.003")]

    def forward(result, particle):
        sim = syn.relative_to_vehicle(result.positions, vehicle)[:, particle]
        goal = syn.relative_to_vehicle(result.goals, vehicle)[:, particle]
        return (sim - goal) @ syn.FORWARD

    t = np.arange(len(vehicle)) / args.fps
    speed = np.gradient(syn.braking_distance(t, v0, decel, t_brake), t)
    fh, fc, fh_off = forward(on, head), forward(on, chest), forward(off, head)

    print(f"Ridealong demo: {v0:g} m/s car braking at {decel:g} m/s^2 from t = {t_brake:g} s "
          f"to a stop at t = {t_brake + v0 / decel:.2f} s; {args.fps:g} fps, solver at "
          f"{Settings().solver_rate:g} Hz, {body.n_particles} particles.")
    print("Head excursion forward of the authored pose, relative to the car (cm);"
          " '|' marks zero, each '#' is 0.5 cm.\n")
    print("   t (s)  speed   head  chest  head, no stiffening")
    step = max(1, int(round(args.fps / 8)))
    for i in range(0, len(t), step):
        bar = _bar(fh[i])
        print(f"  {t[i]:5.2f}  {speed[i]:5.1f}  {100 * fh[i]:5.1f}  {100 * fc[i]:5.1f}  "
              f"{100 * fh_off[i]:5.1f}   {bar}")
    after = t > t_brake + v0 / decel
    print(f"\nPeak head excursion {100 * fh.max():.1f} cm at t = {t[fh.argmax()]:.2f} s; "
          f"rebound after the stop {100 * max(0.0, -fh[after].min()):.2f} cm "
          f"(without stiffening {100 * max(0.0, -fh_off[after].min()):.2f} cm).")
    print(f"Worst contact error {1000 * on.stats['max_contact_error']:.3f} mm; "
          f"solver {1000 * on.stats['seconds_total'] / len(t):.2f} ms per frame.")

    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "demo_braking.csv")
    with open(path, "w", newline="") as fh_csv:
        w = csv.writer(fh_csv)
        w.writerow(["time_s", "speed_m_s", "head_forward_m", "chest_forward_m", "head_forward_no_stiffening_m"])
        for row in zip(t, speed, fh, fc, fh_off):
            w.writerow([f"{v:.6f}" for v in row])
    print(f"Wrote {os.path.relpath(path, ROOT)}")
    return 0


def _bar(x: float) -> str:
    n = int(round(abs(x) * 200))
    n = min(n, 30)
    return (" " * (30 - n) + "#" * n + "|") if x < 0 else (" " * 30 + "|" + "#" * n)


if __name__ == "__main__":
    sys.exit(main())
