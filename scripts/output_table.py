"""What a bake's output options give, measured in Blender on the samples: prints a table.

    .venv/bin/python scripts/output_table.py [--reduce DEG] [--sample city_braking] [--layer-sample car_crash]

Layer: the layer sample baked as a plain bake and as layers (--layer) at amounts 1, 0.5 and 0;
each file played in Blender; printed: the largest joint deviation of the amount-1 layer from the
plain bake, the head's peak displacement from the authored pose (in the vehicle's frame) at 0.5
against the plain bake's, how far the hands get from where the authored pose holds them in the
vehicle at 0.5, and the largest joint deviation from the authored pose at amount 0.

Loop: rough_road_loop baked plainly and with --loop; each played over one cycle and its wrap (the
plain bake back to its first frame, as an engine loops a clip; the loop on into the next cycle,
as Blender plays its cyclic keys); printed for the head and every joint: the step across the seam
against the largest step inside, the same of the second difference, the cycles the loop
simulated, and its time against the plain bake's.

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


def relative(path, armature, vehicle):
    """(F, 2B, 3) every bone's head and tail per frame in the vehicle's frame, as Blender plays the
    file, and the bone names."""
    bpy.ops.wm.open_mainfile(filepath=path)
    arm, veh = bpy.data.objects[armature], bpy.data.objects[vehicle]
    scene = bpy.context.scene
    out = []
    for f in range(scene.frame_start, scene.frame_end + 1):
        scene.frame_set(f)
        m = np.linalg.inv(np.array(veh.matrix_world)) @ np.array(arm.matrix_world)
        out.append([(m @ np.append(np.array(v), 1.0))[:3] for pb in arm.pose.bones for v in (pb.head, pb.tail)])
    return np.array(out), [pb.name for pb in arm.pose.bones]


def strip_half(path, vehicle):
    """The layer of a baked file played with its strip's influence at 0.5: (F, 2B, 3)."""
    bpy.ops.wm.open_mainfile(filepath=path)
    strip = bpy.data.objects["rider"].animation_data.nla_tracks["Ridealong layer"].strips[0]
    strip.use_animated_influence = True
    strip.influence = 0.5
    for fc in list(strip.fcurves):  # use_animated_influence keys the influence: a constant 0.5
        for k in fc.keyframe_points:
            k.co.y = 0.5
    tmp = path + ".half.blend"
    bpy.ops.wm.save_as_mainfile(filepath=tmp, copy=True)
    return relative(tmp, "rider", vehicle)[0]


def layer_rows(sample_name, vehicle="car"):
    sample = os.path.join(ROOT, "blend_samples", sample_name + ".blend")
    with tempfile.TemporaryDirectory() as tmp:
        authored, names = relative(sample, "rider", vehicle)
        files = {}
        for label, extra in (
            ("plain", []),
            ("layer 1", ["--layer"]),
            ("layer 0.5", ["--layer", "--amount", "0.5"]),
            ("plain 0.5", ["--amount", "0.5"]),
            ("layer 0", ["--layer", "--amount", "0"]),
        ):
            files[label] = os.path.join(tmp, label.replace(" ", "_") + ".blend")
            bake(sample, "rider", files[label], extra)
        got = {label: relative(path, "rider", vehicle)[0] for label, path in files.items()}
        files_kept = {"layer 1": files["layer 1"]}
        strip_half.result = strip_half(files_kept["layer 1"], vehicle)
    head = 2 * next(i for i, n in enumerate(names) if n.lower() in ("head", "spine.006")) + 1  # its tail
    hands = [2 * i + k for i, n in enumerate(names) if n.lower().startswith("hand") for k in (0, 1)]

    def peak(a):
        return float(np.linalg.norm(a[:, head] - authored[:, head], axis=-1).max())

    dev = np.linalg.norm(got["layer 1"] - got["plain"], axis=-1)
    print(f"Layer, {sample_name} (command line bakes, played in Blender, in the vehicle's frame)")
    print(f"  largest joint deviation, layer at 1 from the plain bake   {1000 * dev.max():.3f} mm")
    print(
        f"  head's peak at amount 0.5 against the plain bake's         {100 * peak(got['layer 0.5']):.1f} cm of "
        f"{100 * peak(got['plain']):.1f} cm ({peak(got['layer 0.5']) / peak(got['plain']):.3f})"
    )
    hand = np.linalg.norm(got["layer 0.5"][:, hands] - authored[:, hands], axis=-1).max()
    print(f"  hands from where the authored pose holds them, at 0.5    {1000 * hand:.3f} mm")
    zero = np.linalg.norm(got["layer 0"] - authored, axis=-1).max()
    print(f"  largest joint deviation from the authored pose at 0       {1000 * zero:.4f} mm")
    strip = strip_half.result
    hand = np.linalg.norm(strip[:, hands] - authored[:, hands], axis=-1).max()
    print(f"  hands from the wheel with the strip's influence at 0.5   {1000 * hand:.1f} mm (not the amount)")


def _cycle_points(path, armature, wrap):
    """(N + 2, 2B, 3) every bone's head and tail in armature space over one cycle as it loops:
    frames 1..N, then the wrap (frame `wrap` and the one after it), and the bone names."""
    bpy.ops.wm.open_mainfile(filepath=path)
    arm, scene = bpy.data.objects[armature], bpy.context.scene
    n = scene.frame_end - scene.frame_start + 1
    out = []
    for f in [*range(scene.frame_start, scene.frame_end + 1), wrap(n), wrap(n) + 1]:
        scene.frame_set(f)
        out.append([np.array(v) for pb in arm.pose.bones for v in (pb.head, pb.tail)])
    return np.array(out), [pb.name for pb in arm.pose.bones], n


def loop_rows(sample_name="rough_road_loop"):
    import json

    sample = os.path.join(ROOT, "blend_samples", sample_name + ".blend")
    with tempfile.TemporaryDirectory() as tmp:
        plain, looped = os.path.join(tmp, "plain.blend"), os.path.join(tmp, "loop.blend")
        report = os.path.join(tmp, "loop.json")
        t_plain = bake(sample, "rider", plain, ["--preset", "car_driver"])
        t_loop = bake(sample, "rider", looped, ["--preset", "car_driver", "--loop", "--report", report])
        with open(report) as fh:
            info = json.load(fh)["loop"]
        # The plain bake's keys end with the range: an engine looping it wraps to the first frame.
        # The loop's keys are cyclic: Blender plays the frame after the range as the next cycle's first.
        rows = {
            "plain": _cycle_points(plain, "rider", lambda n: 1),
            "loop": _cycle_points(looped, "rider", lambda n: n + 1),
        }
    print(f"Loop, {sample_name} (command line bakes with car_driver; one cycle and its wrap, armature space)")
    for label, (pts, names, n) in rows.items():
        head = 2 * names.index("spine.006") + 1
        for what, cols in (("head", [head]), ("every joint", slice(None))):
            p = pts[:, cols]
            step = np.linalg.norm(np.diff(p, axis=0), axis=-1).max(axis=1)  # step[n-1]: frame N to the wrap
            second = np.linalg.norm(np.diff(p, 2, axis=0), axis=-1).max(axis=1)
            seam, inside = step[n - 1], step[: n - 1].max()
            s_seam, s_inside = max(second[n - 2], second[n - 1]), second[: n - 2].max()
            print(
                f"  {label:5} {what:11}  seam step {1000 * seam:6.2f} mm, largest step inside {1000 * inside:6.2f} mm;"
                f"  second difference across the seam {1000 * s_seam:6.2f} mm, inside {1000 * s_inside:6.2f} mm"
            )
    print(f"  cycles simulated {info['cycles']}, settled after {info['settled_after']}, seam {info['seam_mm']} mm")
    print(f"  bake time {t_loop:.2f} s, a plain bake of the range {t_plain:.2f} s ({t_loop / t_plain:.2f} times)")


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
    ap.add_argument("--layer-sample", default="car_crash")
    args = ap.parse_args(argv)
    layer_rows(args.layer_sample)
    loop_rows()
    reduce_rows(args.sample, args.reduce)


if __name__ == "__main__":
    main()
