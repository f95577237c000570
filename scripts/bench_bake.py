"""Time the bake against Blender's own Bake Action in the same run.

    .venv/bin/python scripts/bench_bake.py [--frames 1000] [--repeats 3]

Builds the braking demo shot with the Rigify-metarig driver over the asked number of frames,
then times, on the same armature and frames: Ridealong's bake through the command line's code
(open the file, sample, solve, write keys, save), its bake() call alone, and
bpy.ops.nla.bake with visual keying on all pose bones. Prints the medians and the ratios.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)

    import bake as bake_cli
    import bench
    import bpy

    from addon.blender.bake import Rider, bake
    from addon.solver import Settings
    from devkit import demo_scene

    tmp = tempfile.mkdtemp()
    src = os.path.join(tmp, "bench.blend")
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    demo_scene.build_braking_scene(duration=(args.frames - 1) / 24.0)
    n_bones = len(bpy.data.objects["rider"].pose.bones)
    bpy.ops.wm.save_as_mainfile(filepath=src, compress=True)
    frames = args.frames

    cli, direct, split, nla = [], [], [], []
    for r in range(args.repeats):
        t0 = time.perf_counter()
        code = bake_cli.main(
            ["bake.py", src, "--armature", "rider", "--vehicle", "car", "--output", os.path.join(tmp, f"out{r}.blend")]
        )
        cli.append(time.perf_counter() - t0)
        assert code == 0

        bpy.ops.wm.open_mainfile(filepath=src)
        rider, car = bpy.data.objects["rider"], bpy.data.objects["car"]
        t0 = time.perf_counter()
        rep = bake(bpy.context.scene, Rider(rider, car, Settings()), 1, frames)[0]
        direct.append(time.perf_counter() - t0)
        split.append(rep.seconds)

        bpy.ops.wm.open_mainfile(filepath=src)
        nla.append(bench.nla_bake([bpy.data.objects["rider"]], frames))

    med = statistics.median
    per = 1000.0 / frames
    parts = {k: med(s[k] for s in split) for k in ("sampling", "solver", "keys")}
    print(f"metarig rider, {n_bones} pose bones, {frames} frames at 24 fps, median of {args.repeats}")
    print(f"  Ridealong, command line (open, bake, save) {med(cli):7.3f} s  {med(cli) * per:6.3f} ms/frame")
    print(
        f"  Ridealong, bake() alone                   {med(direct):7.3f} s  {med(direct) * per:6.3f} ms/frame"
        f"  (sampling {parts['sampling'] * per:.3f}, solver {parts['solver'] * per:.3f}, "
        f"keys {parts['keys'] * per:.3f})"
    )
    print(f"  bpy.ops.nla.bake, visual keying, all bones {med(nla):7.3f} s  {med(nla) * per:6.3f} ms/frame")
    print(f"  ratio command line / nla.bake {med(cli) / med(nla):.2f}; bake() / nla.bake {med(direct) / med(nla):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
