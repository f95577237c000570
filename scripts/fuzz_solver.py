"""The long seeded fuzz of the solver: random riders, settings anywhere in range, violent vehicles.

    .venv/bin/python scripts/fuzz_solver.py [--cases 2000] [--start 0] [--jobs 2] [--presets | --aliasing |
        --pelvis-free | --lines]

Each case is one seed of tests/solver/fuzzgen.py (random humanoid bodies in any bone order,
every setting at random inside its documented range, crashes up to 30 g, 300 km/h, rollovers,
2 rev/s spins, 30 Hz vibration, teleports, 1 to hundreds of frames, 12 to 120 fps). With
--presets the settings are the preset a user would pick (car driver or standing) instead, with
--pelvis-free random ones with contact_pelvis off, with --lines random ones on bodies whose spine, neck
and clavicle bones have children starting nearly on their line (tests/solver/fuzzgen.random_body).
A case fails when the solver raises anything but its own errors, returns a non-finite value,
lets a bone length drift by more than 1e-6 (METHOD.md 1.3), keys a joint more than 1 mm from where the
solver put it, lets a held contact off by more than 1 mm on a
frame it does not report, or lets a joint get farther from its goal than 60 % of the body's
stretched length. Prints every failure with its seed, then the figures; exit 1 on any failure.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

from tests.solver import fuzzgen

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _one(args):
    seed, kind = args
    if kind == "aliasing":
        return seed, fuzzgen.check_case(seed, fuzzgen.aliasing_settings, fuzzgen.vibration_vehicle)
    makers = {"presets": fuzzgen.preset_settings, "pelvis_free": fuzzgen.pelvis_free_settings}
    return seed, fuzzgen.check_case(seed, makers.get(kind, fuzzgen.random_settings), lines=kind == "lines")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=2000)
    ap.add_argument("--start", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--presets", action="store_true", help="preset settings instead of random ones")
    ap.add_argument("--pelvis-free", action="store_true", help="random settings with contact_pelvis off")
    ap.add_argument(
        "--lines",
        action="store_true",
        help="bodies whose spine, neck and clavicle bones have children starting nearly on their line (clusters "
        "whose turn about it the fit cannot tell, as the metarig's shoulders)",
    )
    ap.add_argument(
        "--aliasing",
        action="store_true",
        help="solver rates of 10 to 24 Hz against vehicles vibrating at 15 to 60 Hz (issue 30's neighbourhood)",
    )
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    kind = (
        "aliasing"
        if args.aliasing
        else "presets"
        if args.presets
        else "pelvis_free"
        if args.pelvis_free
        else "lines"
        if args.lines
        else "random"
    )
    seeds = [(s, kind) for s in range(args.start, args.start + args.cases)]
    worst = {"length": 0.0, "contact": 0.0, "reach": 0.0, "keys": 0.0}
    failed, refused, lost = [], 0, 0
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        for seed, out in pool.map(_one, seeds, chunksize=4):
            worst["length"] = max(worst["length"], out.length_error)
            worst["contact"] = max(worst["contact"], out.contact_error)
            worst["reach"] = max(worst["reach"], out.goal_distance)
            worst["keys"] = max(worst["keys"], out.key_error)
            refused += out.refused is not None
            lost += out.lost_frames
            if out.problem:
                failed.append(seed)
                print(f"FAIL {out.description}: {out.problem}", flush=True)
    n = len(seeds)
    print(
        f"{n} cases in {time.perf_counter() - t0:.0f} s: {len(failed)} failed, {refused} refused by the "
        f"solver's own validation, {lost} frames reported as letting go of a contact"
    )
    print(
        f"worst bone-length error {worst['length']:.2e} (limit 1e-6); worst held-contact error on a frame "
        f"reported held {worst['contact'] * 1000:.3f} mm (limit 1 mm); worst joint distance from its goal "
        f"{worst['reach']:.2f} of the limit (0.6 x the body's stretched length); worst joint of the keys from "
        f"the solver's {worst['keys'] * 1000:.3f} mm (limit 1 mm)"
    )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
