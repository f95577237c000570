"""What a bake's output options give, measured in Blender on the samples: prints a table.

    .venv/bin/python scripts/output_table.py [--reduce DEG] [--sample city_braking]

Reduce: the sample baked with a key per frame and with `--reduce DEG`, both through the command
line; each file opened and played frame by frame in Blender; printed: the keys the bake wrote in
each (on the curves of the bones it keys), the worst distance between the two of any joint (every
bone's head and tail, world metres) and of the hands and feet, and the bake times.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import bpy  # noqa: E402

from addon import cli  # noqa: E402
from addon.blender import keys, record  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXTREMITIES = ("hand", "foot")


def played(path, armature):
    """(joints (F, 2B, 3) world heads and tails per frame, {bone: role}, keys on the baked
    bones' curves) of a baked file, as Blender plays it."""
    bpy.ops.wm.open_mainfile(filepath=path)
    arm = bpy.data.objects[armature]
    scene = bpy.context.scene
    action = keys.assigned(arm)[0]
    baked = set(arm.get(record.CHANNELS, {}).keys())
    n_keys = sum(
        len(fc.keyframe_points)
        for fc in keys.fcurves_of(action, arm.animation_data.action_slot if keys.SLOTTED else None)
        if fc.data_path.startswith("pose.bones[") and fc.data_path.split('"')[1] in baked
    )
    out = []
    for f in range(scene.frame_start, scene.frame_end + 1):
        scene.frame_set(f)
        mw = np.array(arm.matrix_world)
        pts = [mw @ np.append(np.array(v), 1.0) for pb in arm.pose.bones for v in (pb.head, pb.tail)]
        out.append(np.array(pts)[:, :3])
    return np.array(out), [pb.name for pb in arm.pose.bones], n_keys


def bake(sample, armature, output, extra):
    t = time.perf_counter()
    code = cli.run(["bake", sample, "--armature", armature, "--output", output, "--quiet", *extra])
    if code != 0:
        sys.exit(f"output_table.py: the bake of {sample} {' '.join(extra)} failed (exit {code})")
    return time.perf_counter() - t


def reduce_rows(sample_name, degrees):
    sample = os.path.join(ROOT, "blend_samples", sample_name + ".blend")
    with tempfile.TemporaryDirectory() as tmp:
        dense, reduced = os.path.join(tmp, "dense.blend"), os.path.join(tmp, "reduced.blend")
        t_dense = bake(sample, "rider", dense, ["--reduce", "0"])
        t_reduced = bake(sample, "rider", reduced, ["--reduce", str(degrees)])
        a, names, k_dense = played(dense, "rider")
        b, _names, k_reduced = played(reduced, "rider")
    dist = np.linalg.norm(a - b, axis=2)  # (F, 2B)
    ends = [i for i, n in enumerate(names) for _ in (0, 1) if any(w in n.lower() for w in EXTREMITIES)]
    ends = [2 * i + k for i in sorted(set(ends)) for k in (0, 1)]
    worst = int(np.argmax(dist.max(axis=0)))
    print(f"Reduce, {sample_name} at --reduce {degrees:g} (command line bakes, played in Blender)")
    print(f"  keys on the baked bones' curves   {k_dense} dense, {k_reduced} reduced ({k_reduced / k_dense:.3f})")
    print(
        f"  worst joint deviation             {1000 * dist.max():.2f} mm "
        f"({names[worst // 2]} {'tail' if worst % 2 else 'head'})"
    )
    print(f"  worst hand or foot deviation      {1000 * dist[:, ends].max():.3f} mm")
    print(f"  bake time                         {t_dense:.2f} s dense, {t_reduced:.2f} s reduced")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reduce", type=float, default=0.5)
    ap.add_argument("--sample", default="city_braking")
    args = ap.parse_args(argv)
    reduce_rows(args.sample, args.reduce)


if __name__ == "__main__":
    main()
