"""The main job on a bundled sample: bake the car crash and show what moved.

Bakes blend_samples/car_crash.blend (a seated Rigify-metarig driver in a car that hits a wall
at 50 km/h) through the command line's own code path into out/car_crash_baked.blend (report in
out/car_crash_report.json), renders the authored and the baked shot with Workbench at several
frames into the contact sheet out/car_crash_contact_sheet.png (top row authored, bottom row
baked, frames left to right), and prints how far the head moved relative to the car as a text
chart (out/car_crash_head.csv). Open the baked file in Blender and play it.

    make demo            (or: .venv/bin/python scripts/demo.py [--out DIR] [--sample NAME])

--sample rigify_driver does the same for the generated Rigify rig (out/rigify_driver_*).
"""

from __future__ import annotations

import argparse
import csv
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def head_and_hands(path, frames, roles):
    """Head tail and hand positions relative to the car, per frame, from a saved file; roles:
    the bake report's role -> bones."""
    import bpy
    import numpy as np

    bpy.ops.wm.open_mainfile(filepath=path)
    rider, car, scene = bpy.data.objects["rider"], bpy.data.objects["car"], bpy.context.scene
    bones = ((roles["head"][-1], "tail"), (roles["hand.L"][0], "head"), (roles["hand.R"][0], "head"))
    out = np.empty((len(frames), 3, 3))
    for i, f in enumerate(frames):
        scene.frame_set(f)
        inv = np.linalg.inv(np.array(car.matrix_world)) @ np.array(rider.matrix_world)
        for j, (bone, end) in enumerate(bones):
            p = getattr(rider.pose.bones[bone], end)
            out[i, j] = (inv @ np.append(np.array(p), 1.0))[:3]
    return out


# The samples a car driver bakes, what happens in them, and the frames of their contact sheets.
SAMPLES = {
    "car_crash": "the car hits the wall at t = 1 s and stops 0.15 s later",
    "city_braking": "the car pulls away, brakes at a light, pulls away again",
    "rigify_driver": "a generated Rigify rig: a speed bump at t = 1 s, braking at 8 m/s^2 from t = 2.5 s",
    "real_drive": "a car rolling and pitching: a lane change from 1 s, a left turn from 4.5 s, a bump at 8 s, "
    "a stop from 9 s (the driver keeps its head level; a belted passenger beside it)",
}
SHEET_FRAMES = {
    "car_crash": (20, 25, 27, 29, 32, 36, 44, 60),
    "city_braking": (20, 60, 150, 170, 185, 200),
    "rigify_driver": (20, 27, 30, 62, 70, 90, 105, 120),
    "real_drive": (40, 60, 80, 130, 160, 195, 230, 262),
}


def contact_sheet(src, dst, out_dir, frames, name="car_crash"):
    """Render both files at `frames` and tile them: authored on top, baked below."""
    import bpy
    import numpy as np
    import OpenImageIO as oiio
    import render_check

    rows = []
    for label, path in (("authored", src), ("baked", dst)):
        bpy.ops.wm.open_mainfile(filepath=path)
        paths = render_check.render_frames(label, frames, os.path.join(out_dir, "frames"))
        rows.append(np.concatenate([oiio.ImageBuf(p).get_pixels(oiio.FLOAT)[..., :3] for p in paths], axis=1))
    gap = np.ones((6,) + rows[0].shape[1:], dtype=rows[0].dtype)
    sheet = np.concatenate([rows[0], gap, rows[1]], axis=0)
    buf = oiio.ImageBuf(oiio.ImageSpec(sheet.shape[1], sheet.shape[0], 3, oiio.FLOAT))
    buf.set_pixels(oiio.ROI(), sheet)
    path = os.path.join(out_dir, f"{name}_contact_sheet.png")
    buf.write(path)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "out"), help="output folder (default out/)")
    ap.add_argument(
        "--sample", default="car_crash", choices=sorted(SAMPLES), help="the bundled sample to bake (default car_crash)"
    )
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)

    import json

    import bake as bake_cli
    import numpy as np

    name = args.sample
    src = os.path.join(ROOT, "blend_samples", f"{name}.blend")
    dst = os.path.join(args.out, f"{name}_baked.blend")
    report = os.path.join(args.out, f"{name}_report.json")
    with open(os.path.join(ROOT, "blend_samples", "samples.json")) as fh:
        shots = json.load(fh)[name]["shots"]
    # Every shot of the sample, each baked into the file the one before wrote (the report is
    # the first's: the driver's).
    for i, shot in enumerate(shots):
        code = bake_cli.main(
            ["bake.py", src if i == 0 else dst, "--armature", shot["armature"], "--vehicle", shot["vehicle"]]
            + ["--preset", shot["preset"]]
            + (["--output", dst] if i == 0 else ["--in-place"])
            + [a for kv in shot.get("set", []) for a in ("--set", kv)]
            + (["--report", report] if i == 0 else [])
        )
        if code != 0:
            return code
    roles = json.load(open(report))["roles"]
    import bpy

    bpy.ops.wm.open_mainfile(filepath=src)
    scene = bpy.context.scene
    frames = list(range(scene.frame_start, scene.frame_end + 1))
    fps = scene.render.fps
    before = head_and_hands(src, frames, roles)
    after = head_and_hands(dst, frames, roles)
    forward = -(after[:, 0, 1] - before[:, 0, 1])  # the car drives along -Y
    sideways = after[:, 0, 0] - before[:, 0, 0]  # + the rider's left
    hands = np.linalg.norm(after[:, 1:] - before[:, 1:], axis=-1).max()
    t = (np.array(frames) - frames[0]) / fps
    print(
        f"\nHead excursion forward of the authored pose, relative to the car (cm): {SAMPLES[name]}. "
        "'|' is zero, each '#' 1 cm.\n"
    )
    for i in range(0, len(t), 2):
        n = min(int(round(abs(forward[i]) * 100)), 40)
        bar = (" " * (20 - min(n, 20)) + "#" * min(n, 20) + "|") if forward[i] < 0 else (" " * 20 + "|" + "#" * n)
        print(f"  t {t[i]:5.2f} s  {100 * forward[i]:6.1f}  {bar}")
    print(
        f"\nPeak {100 * forward.max():.1f} cm at t = {t[forward.argmax()]:.2f} s; sideways at most "
        f"{100 * np.abs(sideways).max():.1f} cm; hands off the wheel at most {1000 * hands:.3f} mm."
    )
    sheet = contact_sheet(src, dst, args.out, SHEET_FRAMES[name], name)
    print("contact sheet: top row authored, bottom row baked, frames " + ", ".join(map(str, SHEET_FRAMES[name])))
    path = os.path.join(args.out, f"{name}_head.csv")
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", "time_s", "head_forward_m", "head_left_m"])
        for f, ti, x, y in zip(frames, t, forward, sideways):
            w.writerow([f, f"{ti:.4f}", f"{x:.6f}", f"{y:.6f}"])
    for p in (dst, report, sheet, path):
        print("wrote", os.path.relpath(p, ROOT))
    return 0


if __name__ == "__main__":
    sys.exit(main())
