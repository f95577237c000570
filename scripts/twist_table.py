"""How far every body bone turns about its own axis in a bake (issue 43): prints a table.

    .venv/bin/python scripts/twist_table.py [--samples-only | --rigs-only] [--out out/twist]

Per shot: each mapped bone's twist (devkit.twist: its turn about its own Y axis against the
authored pose, frame by frame, as Blender plays the file) and the largest change of it in one
frame, by group (clavicles, spine, neck and head, limbs), with the bone that has it. The shots:
every sample's shots with their presets, the crash sample with car_passenger, and the real rigs
of tests/data/rigs as imported, standing on a braking truck bed (truck_bed_standing) and seated
in the crash sample's car (car_driver, with its colliders). The envelopes of the issue: the
clavicles within 30 degrees, every other bone within 45, no change over 10 degrees a frame; exit
1 when a shot is outside them.
"""

from __future__ import annotations

import argparse
import glob
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [ROOT, os.path.join(ROOT, "scripts")]

import bpy  # noqa: E402

from addon.solver.body import base_role  # noqa: E402
from devkit import imported, twist  # noqa: E402

RIGS = sorted(glob.glob(os.path.join(ROOT, "tests", "data", "rigs", "*.glb")))
LIMITS = {"clavicles": 30.0, "spine": 45.0, "neck and head": 45.0, "limbs": 45.0}
STEP_LIMIT = 10.0


def body_bones(arm):
    """The armature's mapped bones and their base roles."""
    found = imported._mapping(arm).found
    bones = [(b, base_role(r)) for r, bs in found.items() for b in bs]
    return [b for b, _r in bones], [r for _b, r in bones]


def played(arm, bones):
    scene = bpy.context.scene
    return imported.bone_rotations(arm, range(scene.frame_start, scene.frame_end + 1), bones)


def shot_figures(arm_name, bake):
    """Twist figures of one rider of the open file: its authored rotations, then `bake()`
    (in this session), then the baked ones. {group: (largest, bone, largest step, bone)}."""
    arm = bpy.data.objects[arm_name]
    bones, roles = body_bones(arm)
    authored = played(arm, bones)
    bake()
    arm = bpy.data.objects[arm_name]
    got = twist.figures(authored, played(arm, bones), roles)
    return {g: (big, bones[b], step, bones[s]) for g, (big, b, step, s) in got.items()}


def sample_shots():
    """(label, file, armature, bake function) of every sample shot, and the crash with
    car_passenger."""
    import render_check

    out = []
    for name, info in render_check.load_manifest().items():
        for i, shot in enumerate(info["shots"]):
            one = dict(info, shots=[shot])
            out.append((f"{name} {shot['armature']} ({shot['preset']})", name, info, one, shot["armature"]))
            if name == "car_crash" and i == 0:
                other = dict(shot, preset="car_passenger", set=[])
                out.append(
                    (
                        f"{name} {shot['armature']} (car_passenger)",
                        name,
                        info,
                        dict(info, shots=[other]),
                        shot["armature"],
                    )
                )
    return out


def sample_rows():
    import render_check

    rows = []
    for label, _name, info, one, arm in sample_shots():
        bpy.ops.wm.open_mainfile(filepath=os.path.join(render_check.SAMPLES, info["file"]))
        rows.append((label, shot_figures(arm, lambda one=one, name=_name: render_check.bake_sample(name, one))))
    return rows


def rig_rows(workdir):
    rows = []
    for rig in RIGS:
        name = os.path.splitext(os.path.basename(rig))[0]
        for shot, build, vehicle, preset, colliders in (
            ("standing", imported.truck_bed_shot, "bed", "truck_bed_standing", None),
            ("seated", imported.crash_car_shot, "car", "car_driver", "car_colliders"),
        ):
            path = os.path.join(workdir, f"{name}_{shot}.blend")
            arm = build(rig, path)
            baked = os.path.join(workdir, f"{name}_{shot}_{preset}.blend")
            imported._bake_cli(path, arm, vehicle, preset, baked, colliders)
            bpy.ops.wm.open_mainfile(filepath=path)
            rows.append(
                (f"{name} {shot} ({preset})", shot_figures(arm, lambda b=baked: bpy.ops.wm.open_mainfile(filepath=b)))
            )
    return rows


def outside(figures) -> list:
    """What of a shot's figures is outside the envelopes."""
    bad = []
    for group, (big, bone, step, sbone) in figures.items():
        if big > LIMITS[group]:
            bad.append(f"{bone} twists {big:.1f} deg")
        if step > STEP_LIMIT:
            bad.append(f"{sbone}'s twist changes {step:.1f} deg in a frame")
    return bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples-only", action="store_true")
    ap.add_argument("--rigs-only", action="store_true")
    ap.add_argument("--out", default=os.path.join(ROOT, "out", "twist"))
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    rows = [] if args.rigs_only else sample_rows()
    if not args.samples_only:
        rows += rig_rows(args.out)
    groups = list(LIMITS)
    lines = [
        "| shot | " + " | ".join(f"{g}: largest twist, in one frame" for g in groups) + " |",
        "|---|" + "---|" * len(groups),
    ]
    failed = 0
    for label, figs in rows:
        cells = []
        for g in groups:
            if g not in figs:
                cells.append("-")
                continue
            big, bone, step, sbone = figs[g]
            cells.append(f"{big:.1f} deg ({bone}), {step:.1f} deg ({sbone})")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
        bad = outside(figs)
        failed += bool(bad)
        if bad:
            print(f"OUTSIDE {label}: {'; '.join(bad)}", file=sys.stderr)
    print("\n".join(lines))
    print(f"{len(rows)} shots, {failed} outside the envelopes (clavicles 30 deg, other bones 45, 10 deg a frame)")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
