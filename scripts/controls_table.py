"""What a bake onto the controls gives (issue 44): prints a table, measured in Blender on rigify_driver.

    .venv/bin/python scripts/controls_table.py

For the sample's Rigify driver baked --onto controls, the same shot with --preset car_passenger
(hands free), and --layer onto controls: the constraints muted; the bones keyed, by kind (the
controls, and DEF-, ORG- or MCH- bones); the deform joints' largest distance from the same bake
--onto deform (every deform bone's head and tail, every frame); the torso control raised 10 cm
after the bake (its keys in the baked action, or in the authored action under a layer): how far
the pelvis moves, and the largest move of a joint on the bone it hangs from; the bake's time
against --onto deform (the best of two runs each).
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import replace

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [ROOT]

import bpy  # noqa: E402

import addon  # noqa: E402
from addon.blender import bake as bk  # noqa: E402
from addon.blender import keys, properties, request  # noqa: E402
from addon.solver import preset  # noqa: E402

SAMPLE = os.path.join(ROOT, "blend_samples", "rigify_driver.blend")
MECHANISM = ("DEF-", "ORG-", "MCH-")
PAIRS = [
    ("DEF-spine", "DEF-spine.001"),
    ("DEF-spine.003", "DEF-spine.004"),
    ("DEF-spine.005", "DEF-spine.006"),
    ("DEF-spine.003", "DEF-shoulder.L"),
    ("DEF-shoulder.L", "DEF-upper_arm.L"),
    ("DEF-upper_arm.L.001", "DEF-forearm.L"),
    ("DEF-forearm.L.001", "DEF-hand.L"),
    ("DEF-shoulder.R", "DEF-upper_arm.R"),
    ("DEF-forearm.R.001", "DEF-hand.R"),
    ("DEF-spine", "DEF-thigh.L"),
    ("DEF-thigh.L.001", "DEF-shin.L"),
    ("DEF-shin.L.001", "DEF-foot.L"),
]


def _bake(settings, onto, layer=False):
    bpy.ops.wm.open_mainfile(filepath=SAMPLE)
    arm = bpy.data.objects["rider"]
    properties.set_from_settings(arm.ridealong, settings)
    rider, _s, _e = request.request_of(arm)
    muted = {(pb.name, c.name) for pb in arm.pose.bones for c in pb.constraints if c.mute}
    t = time.perf_counter()
    (rep,) = bk.bake(bpy.context.scene, replace(rider, onto=onto, layer=layer))
    t = time.perf_counter() - t
    rep.muted_now = {(pb.name, c.name) for pb in arm.pose.bones for c in pb.constraints if c.mute} - muted
    return arm, rep, t


def _deform(arm, frames):
    scene, names = bpy.context.scene, [b.name for b in arm.data.bones if b.use_deform]
    out = []
    for f in frames:
        scene.frame_set(f)
        out.append([[np.array(arm.pose.bones[n].head), np.array(arm.pose.bones[n].tail)] for n in names])
    return np.array(out)


def _joints_on_parents(arm, frames):
    scene, pb = bpy.context.scene, arm.pose.bones
    out = []
    for f in frames:
        scene.frame_set(f)
        row = [np.array(pb["DEF-spine"].head)]
        for parent, child in PAIRS:
            m = np.linalg.inv(np.array(pb[parent].matrix))
            row.append((m @ np.append(np.array(pb[child].head), 1.0))[:3])
        out.append(row)
    return np.array(out)


def _raise_torso(arm, layer):
    """The torso's location keys raised 10 cm (in the action an animator edits: the baked one, or
    the authored one under a layer)."""
    action = arm.animation_data.action if layer else keys.assigned(arm)[0]
    slot = None if layer else keys.assigned(arm)[1]
    up = np.array(arm.data.bones["torso"].matrix_local)[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    n = 0
    for fc in keys.fcurves_of(action, slot):
        if fc.data_path == 'pose.bones["torso"].location':
            for k in fc.keyframe_points:
                for attr in ("co", "handle_left", "handle_right"):
                    getattr(k, attr)[1] += 0.1 * up[fc.array_index]
            fc.update()
            n += 1
    return n


def main() -> int:
    addon.register()
    rows = []
    try:
        cases = (
            ("--onto controls (driver)", preset("car_driver"), False),
            ("--onto controls --preset car_passenger", preset("car_passenger"), False),
            ("--onto controls --layer (driver)", preset("car_driver"), True),
        )
        for label, settings, layer in cases:
            t_deform = min(_bake(settings, "deform", layer)[2] for _ in range(2))
            arm, _rep, _t = _bake(settings, "deform", layer)
            scene = bpy.context.scene
            frames = list(range(scene.frame_start, scene.frame_end + 1))
            want = _deform(arm, frames)
            runs = [_bake(settings, "controls", layer) for _ in range(2)]
            arm, rep, _t = runs[-1]
            t_controls = min(r[2] for r in runs)
            muted = len(rep.muted_now)
            action, slot = keys.assigned(arm)
            if layer:
                track = arm.animation_data.nla_tracks.get("Ridealong layer")
                action, slot = track.strips[0].action, None
            keyed = {
                fc.data_path.split('"')[1] for fc in keys.fcurves_of(action, slot) if fc.data_path.startswith("pose.b")
            }
            mech = sorted(b for b in keyed if b.startswith(MECHANISM))
            off = float(np.linalg.norm(_deform(arm, frames) - want, axis=-1).max())
            step = frames[::4]
            before = _joints_on_parents(arm, step)
            raised = _raise_torso(arm, layer)
            after = _joints_on_parents(arm, step)
            rise = after[:, 0, 2] - before[:, 0, 2]
            tear = float(np.linalg.norm(after[:, 1:] - before[:, 1:], axis=-1).max())
            moved = f"pelvis up {rise.min() * 100:.1f}-{rise.max() * 100:.1f} cm" if raised else "no torso keys"
            rows.append(
                f"| {label} | {muted} (a plain bake --onto deform: {len(_bake(settings, 'deform')[1].muted_now)}) | "
                f"{len(keyed) - len(mech)} controls, {len(mech)} DEF-/ORG-/MCH- | {off * 1000:.3f} mm | "
                f"{moved}, joints on their bones within {tear * 1000:.3f} mm | {t_controls:.2f} s / {t_deform:.2f} s "
                f"({t_controls / t_deform:.1f} times) |"
            )
    finally:
        addon.unregister()
    print(
        "| bake | constraints muted | bones keyed | deform joints from --onto deform | torso raised 10 cm after "
        "the bake | time / --onto deform |"
    )
    print("| --- | --- | --- | --- | --- | --- |")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
