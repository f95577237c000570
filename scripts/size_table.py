"""Riders of every size, measured in Blender: the head's peak for riders scaled 0.6, 1.0 and 1.3
(the armature object's scale, no colliders), seated (car_crash's driver) and standing (slopes'
rider on the flatbed), with the default muscle tone sized to the body and with sized_tone off.

    .venv/bin/python scripts/size_table.py

Each bake goes through the command line; each baked file is played in Blender and the head (the
midpoint of the bone the mapping gives the head role) is measured in the vehicle's frame against
the authored animation. A scaled copy moves s times as far: the last column is the peak over s
times the unscaled rider's.
"""

from __future__ import annotations

import json
import os
import tempfile

import bpy
import numpy as np
from output_table import relative

from addon import cli

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CASES = (("seated", "car_crash", "rider", "car"), ("standing", "slopes", "rider", "flatbed"))
SCALES = (0.6, 1.0, 1.3)


def head_track(path, armature, vehicle, bone):
    """(F, 3) the head bone's midpoint per frame in the vehicle's frame, as Blender plays it."""
    points, names = relative(path, armature, vehicle)
    i = names.index(bone)
    return 0.5 * (points[:, 2 * i] + points[:, 2 * i + 1])


def main() -> int:
    tmp = tempfile.mkdtemp(prefix="ridealong-size-")
    print("| rider | scale | head peak, sized tone | / (s x unscaled) | head peak, sized_tone off | / (s x unscaled) |")
    print("| --- | --- | --- | --- | --- | --- |")
    for posture, sample, armature, vehicle in CASES:
        peaks = {}
        for s in SCALES:
            bpy.ops.wm.open_mainfile(filepath=os.path.join(ROOT, "blend_samples", f"{sample}.blend"))
            bpy.data.objects[armature].scale *= s
            scaled = os.path.join(tmp, f"{sample}_{s}.blend")
            bpy.ops.wm.save_as_mainfile(filepath=scaled, copy=True)
            authored = None
            for tone in ("true", "false"):
                out, report = os.path.join(tmp, f"{sample}_{s}_{tone}.blend"), os.path.join(tmp, "r.json")
                args = ["bake", scaled, "--armature", armature, "--vehicle", vehicle, "--colliders", "none"]
                args += ["--set", f"sized_tone={tone}", "--output", out, "--report", report, "--quiet"]
                code = cli.main(args)
                if code != 0:
                    print(f"bake failed ({code}): {args}")
                    return 1
                with open(report) as fh:
                    bone = json.load(fh)["roles"]["head"][0]
                if authored is None:
                    authored = head_track(scaled, armature, vehicle, bone)
                baked = head_track(out, armature, vehicle, bone)
                peaks[s, tone] = float(np.linalg.norm(baked - authored, axis=-1).max())
        for s in SCALES:
            row = [posture if s == SCALES[0] else "", f"{s:g}"]
            for tone in ("true", "false"):
                row += [f"{peaks[s, tone] * 100:.1f} cm", f"{peaks[s, tone] / (s * peaks[1.0, tone]):.2f}"]
            print("| " + " | ".join(row) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
