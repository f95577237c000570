"""What a keyed setting does to a bake (issue 45): prints a table, measured in Blender on car_crash.

    .venv/bin/python scripts/directing_table.py

Each case bakes the crash sample's rider twice, with the setting keyed and without, and plays both
files: the largest joint distance before the key (every bone's head in the car's frame), the
largest frame-to-frame step of any joint against the shot's largest without the key, and where
the setting asks for it the distance from the authored pose. The cases: the driver's amount fading
from 1 to 0 over frames 35 to 41; a passenger's arms (hands free) stiffened from 0.08 to 0.6 at
frame 25; the driver's left hand letting go at frame 16 and grabbing the wheel again at frame 31;
the driver's legs at amount_legs 0 (the upper body only) for the whole shot.
"""

from __future__ import annotations

import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [ROOT]

import bpy  # noqa: E402

import addon  # noqa: E402
from addon.blender import bake as bk  # noqa: E402
from addon.blender import properties, request  # noqa: E402
from addon.solver import preset  # noqa: E402

SAMPLE = os.path.join(ROOT, "blend_samples", "car_crash.blend")


HANDS = []  # the bone names in pose order, set by _joints


def _joints(arm, car, frames):
    HANDS[:] = [pb.name for pb in arm.pose.bones]
    out = []
    for f in frames:
        bpy.context.scene.frame_set(f)
        m = np.linalg.inv(np.array(car.matrix_world)) @ np.array(arm.matrix_world)
        out.append([(m @ np.append(np.array(pb.head), 1.0))[:3] for pb in arm.pose.bones])
    return np.array(out)


def _baked(settings, keyed):
    """(frames, the authored joints, the baked joints) of the sample's rider with these settings
    and keys [(setting, frame, value)]."""
    bpy.ops.wm.open_mainfile(filepath=SAMPLE)
    scene, arm, car = bpy.context.scene, bpy.data.objects["rider"], bpy.data.objects["car"]
    frames = list(range(scene.frame_start, scene.frame_end + 1))
    authored = _joints(arm, car, frames)
    properties.set_from_settings(arm.ridealong, settings)
    for name, frame, value in keyed:
        setattr(arm.ridealong, name, value)
        arm.ridealong.keyframe_insert(name, frame=frame)
    rider, _s, _e = request.request_of(arm)
    bk.bake(scene, rider)
    return frames, authored, _joints(arm, car, frames)


def _step(j):
    return float(np.linalg.norm(np.diff(j, axis=0), axis=-1).max())


def main() -> int:
    addon.register()
    try:
        rows = []
        fade = [("amount", 35, 1.0), ("amount", 41, 0.0)]
        stiffer = [("stiffness_arms", 24, 0.08), ("stiffness_arms", 25, 0.6)]
        passenger = preset("car_passenger", stiffness_arms=0.08)
        grab = [("hold_hand_l", 15, 1.0), ("hold_hand_l", 16, 0.0), ("hold_hand_l", 30, 0.0), ("hold_hand_l", 31, 1.0)]
        cases = (
            ("amount 1 to 0 over frames 35-41 (driver)", preset("car_driver"), fade, 35, "authored"),
            ("stiffness_arms 0.08 to 0.6 at frame 25 (passenger)", passenger, stiffer, 25, "hands"),
            ("hold_hand_l 0 at frame 16, 1 again at 31 (driver)", preset("car_driver"), grab, 16, "grab"),
            ("amount_legs 0, the whole shot (driver)", preset("car_driver", amount_legs=0.0), [], 1, "legs"),
        )
        for label, settings, keyed, at, ask in cases:
            frames, authored, got = _baked(settings, keyed)
            _f, _a, base = _baked(settings if ask != "legs" else preset("car_driver"), [])
            i = frames.index(at)
            before = float(np.linalg.norm(got[:i] - base[:i], axis=-1).max(initial=0.0))
            step, step0 = _step(got), _step(base)
            if ask == "authored":
                j = frames.index(41)
                asked = f"{float(np.linalg.norm(got[j:] - authored[j:], axis=-1).max()) * 1000:.4f} mm from authored"
            elif ask == "grab":
                hand = HANDS.index("hand.L")
                off = np.linalg.norm(got[:, hand] - authored[:, hand], axis=-1)
                i31, blend = frames.index(31), 6  # hold_blend_time 0.25 s at 24 fps
                ret = float(np.linalg.norm(np.diff(got[i31 - 1 : i31 + blend + 1, hand], axis=0), axis=-1).max())
                asked = (
                    f"the wrist free on frames 17-30 up to {off[i + 1 : i31].max() * 1000:.1f} mm off its grip; "
                    f"its largest step coming back {ret * 1000:.1f} mm; held again from frame {31 + blend} within "
                    f"{off[i31 + blend :].max() * 1000:.3f} mm"
                )
            elif ask == "legs":
                knees = [HANDS.index(n) for n in ("shin.L", "shin.R")]
                feet = [HANDS.index(n) for n in ("toe.L", "toe.R")]
                k = float(np.linalg.norm(got[:, knees] - authored[:, knees], axis=-1).max())
                k0 = float(np.linalg.norm(base[:, knees] - authored[:, knees], axis=-1).max())
                ft = float(np.linalg.norm(got[:, feet] - authored[:, feet], axis=-1).max())
                asked = (
                    f"the knees up to {k * 1000:.1f} mm off authored (whole body: {k0 * 1000:.1f}); "
                    f"the feet {ft * 1000:.3f} mm"
                )
                before = float("nan")
            else:
                j, hands = frames.index(30), [HANDS.index(n) for n in ("hand.L", "hand.R")]
                swing = float(np.linalg.norm(got[j:, hands] - authored[j:, hands], axis=-1).max())
                swing0 = float(np.linalg.norm(base[j:, hands] - authored[j:, hands], axis=-1).max())
                asked = f"the hands from frame 30 {swing * 100:.1f} cm off authored (without: {swing0 * 100:.1f})"
            first = "(from the first frame)" if before != before else f"{before * 1000:.4f} mm"
            rows.append(
                f"| {label} | {first} | {step * 1000:.1f} mm / {step0 * 1000:.1f} mm ({step / step0:.2f}) | {asked} |"
            )
    finally:
        addon.unregister()
    print("| case | largest difference before the key | largest step / the shot's largest without it | asked for |")
    print("| --- | --- | --- | --- |")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
