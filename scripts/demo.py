"""The main job on a bundled sample: bake a seated driver in a car that brakes hard.

Builds the shot from code (Blender's Rigify human metarig, posed seated with the hands on the
wheel, parented to a car that brakes at 8 m/s^2 from 14 m/s), saves it as
out/demo_braking.blend, bakes it through the command line's own code path into
out/demo_braking_baked.blend (with out/demo_braking_report.json), then reads the baked file
back and prints how far the head moved relative to the car, as a text chart, and writes the
curve to out/demo_braking.csv. Open the baked file in Blender and play it.

    make demo            (or: .venv/bin/python scripts/demo.py [--out DIR])
"""

from __future__ import annotations

import argparse
import csv
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "scripts"))


def head_and_hands(path, frames):
    """Head tail and hand positions relative to the car, per frame, from a saved file."""
    import bpy
    import numpy as np
    bpy.ops.wm.open_mainfile(filepath=path)
    rider, car, scene = bpy.data.objects["rider"], bpy.data.objects["car"], bpy.context.scene
    out = np.empty((len(frames), 3, 3))
    for i, f in enumerate(frames):
        scene.frame_set(f)
        inv = np.linalg.inv(np.array(car.matrix_world)) @ np.array(rider.matrix_world)
        for j, (bone, end) in enumerate((("spine.006", "tail"), ("hand.L", "head"), ("hand.R", "head"))):
            p = getattr(rider.pose.bones[bone], end)
            out[i, j] = (inv @ np.append(np.array(p), 1.0))[:3]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "out"), help="output folder (default out/)")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)

    import bpy
    import numpy as np

    import bake as bake_cli
    from addon.blender import demo_scene

    src = os.path.join(args.out, "demo_braking.blend")
    dst = os.path.join(args.out, "demo_braking_baked.blend")
    report = os.path.join(args.out, "demo_braking_report.json")
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    v0, decel, t_brake = 14.0, 8.0, 1.0
    demo_scene.build_braking_scene(v0=v0, decel=decel, t_brake=t_brake)
    scene = bpy.context.scene
    frames = list(range(scene.frame_start, scene.frame_end + 1))
    fps = scene.render.fps
    bpy.ops.wm.save_as_mainfile(filepath=src, compress=True)

    code = bake_cli.main(["bake.py", src, "--armature", "rider", "--vehicle", "car",
                          "--output", dst, "--report", report])
    if code != 0:
        return code

    before = head_and_hands(src, frames)
    after = head_and_hands(dst, frames)
    forward = -(after[:, 0, 1] - before[:, 0, 1])          # the car drives along -Y
    hands = np.linalg.norm(after[:, 1:] - before[:, 1:], axis=-1).max()
    t = (np.array(frames) - frames[0]) / fps
    t_stop = t_brake + v0 / decel
    print(f"\nHead excursion forward of the authored pose, relative to the car (cm); the car brakes "
          f"at t = {t_brake:g} s and stops at t = {t_stop:.2f} s. '|' is zero, each '#' 0.5 cm.\n")
    step = max(1, int(round(fps / 8)))
    for i in range(0, len(t), step):
        n = min(int(round(abs(forward[i]) * 200)), 30)
        bar = (" " * (30 - n) + "#" * n + "|") if forward[i] < 0 else (" " * 30 + "|" + "#" * n)
        print(f"  t {t[i]:5.2f} s  {100 * forward[i]:6.2f}  {bar}")
    after_stop = t > t_stop
    print(f"\nPeak {100 * forward.max():.1f} cm at t = {t[forward.argmax()]:.2f} s; rebound after the "
          f"stop {100 * max(0.0, -forward[after_stop].min()):.2f} cm; hands off the wheel at most "
          f"{1000 * hands:.3f} mm.")
    path = os.path.join(args.out, "demo_braking.csv")
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", "time_s", "head_forward_m"])
        for f, ti, x in zip(frames, t, forward):
            w.writerow([f, f"{ti:.4f}", f"{x:.6f}"])
    for p in (src, dst, report, path):
        print("wrote", os.path.relpath(p, ROOT))
    return 0


if __name__ == "__main__":
    sys.exit(main())
