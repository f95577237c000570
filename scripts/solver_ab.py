"""The solver's cost against another revision's, in the same run: each tree is exported to a
temporary folder and timed in its own processes, the two taking turns, on the same shot (the
metarig rider in stop-and-go driving, as solver_cost.py; or with --shot crash the crash of
scripts/profile_solver.py, with --shot crash-colliders that crash with the car's colliders), and
the results compared bit for bit.

    .venv/bin/python scripts/solver_ab.py REV [--frames 480] [--rounds 6] [--shot drive|crash|crash-colliders]

Prints each tree's best and median ms per frame and the ratio of the working tree to REV.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Run in each tree's own process, with only that tree importable.
CHILD = r"""
import hashlib, json, sys, time
import numpy as np
try:
    from devkit import synthetic as syn
except ImportError:
    from addon.solver import synthetic as syn
from addon.solver import Settings, simulate
frames, repeats, shot, fps = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], 24.0
t = np.arange(frames) / fps
body = syn.metarig_rider()
if shot == "drive":
    vehicle = syn.translation_track(np.outer(8.0 * t + 8.0 * np.sin(t), syn.FORWARD))
else:  # 50 km/h into a wall after a second, stopped within 0.15 s
    v0, t_hit, stop = 50 / 3.6, 1.0, 0.15
    tb = np.clip(t - t_hit, 0, stop)
    d = v0 * np.minimum(t, t_hit) + v0 * tb - 0.5 * (v0 / stop) * tb**2
    vehicle = syn.translation_track(d[:, None] * syn.FORWARD)
inputs = syn.static_inputs(body, vehicle)
if shot == "crash-colliders":
    import dataclasses
    inputs = dataclasses.replace(inputs, colliders=syn.car_colliders(body, vehicle))
times = []
for _ in range(repeats):
    t0 = time.perf_counter()
    res = simulate(body, Settings(), inputs, fps)
    times.append(time.perf_counter() - t0)
digest = hashlib.sha256(res.positions.tobytes() + res.rotation.tobytes() + res.location.tobytes()).hexdigest()
print(json.dumps({"times": times, "digest": digest}))
"""


def export(rev: str, into: str) -> str:
    """The tree of `rev` (addon/ and devkit/ when it has one) in a folder of its own."""
    os.makedirs(into)
    paths = [
        p
        for p in ("addon", "devkit")
        if subprocess.run(["git", "cat-file", "-e", f"{rev}:{p}"], cwd=ROOT, capture_output=True).returncode == 0
    ]
    archive = subprocess.run(["git", "archive", rev, *paths], cwd=ROOT, capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", into], input=archive, check=True)
    return into


def run(tree: str, frames: int, repeats: int, shot: str = "drive") -> dict:
    env = dict(os.environ, PYTHONPATH=tree)
    out = subprocess.run(
        [sys.executable, "-S", "-c", _with_site(CHILD), str(frames), str(repeats), shot],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def _with_site(code: str) -> str:
    """The child without this venv's .pth of the checkout (-S), but with its site-packages."""
    import sysconfig

    return f"import sys; sys.path[1:1] = [{sysconfig.get_paths()['purelib']!r}]\n" + code


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev", help="the revision to compare with (a commit, a tag, HEAD~3)")
    ap.add_argument("--frames", type=int, default=480)
    ap.add_argument("--rounds", type=int, default=6, help="turns each tree takes (2 runs a turn)")
    ap.add_argument("--shot", choices=("drive", "crash", "crash-colliders"), default="drive")
    args = ap.parse_args(argv)
    import numpy as np

    with tempfile.TemporaryDirectory() as tmp:
        trees = {"old": export(args.rev, os.path.join(tmp, "old")), "new": ROOT}
        times, digests = {"old": [], "new": []}, {}
        for r in range(args.rounds):
            for name in ("old", "new") if r % 2 == 0 else ("new", "old"):
                got = run(trees[name], args.frames, 2, args.shot)
                times[name] += got["times"]
                digests[name] = got["digest"]
    ms = {k: 1000 * np.array(v) / args.frames for k, v in times.items()}
    for name, label in (("old", args.rev), ("new", "working tree")):
        print(f"{label:>14} ({args.shot}): best {ms[name].min():.3f}, median {np.median(ms[name]):.3f} ms/frame")
    print(
        f"working tree / {args.rev}: best {ms['new'].min() / ms['old'].min():.3f}, "
        f"median {np.median(ms['new']) / np.median(ms['old']):.3f}"
    )
    same = digests["old"] == digests["new"]
    print("results bit-identical" if same else "results DIFFER")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
