"""The bus_stop sample (issue 37): an emergency stop at 8 m/s^2 with two standing passengers,
baked as its shots say and played in Blender: the one holding a rail is held by its arms (head
forward at most 15 cm, hands within 1 mm of the rail, feet within 1 mm); the one with nothing to
hold is thrown forward 15 to 70 cm, never goes back more than 5 cm while the bus brakes, and
steps (issue 47): its feet in place until the first step, a step forward lifting the foot 2 cm or
more and planting it 10 cm or more ahead, a planted foot never sliding more than 2 mm, and both
feet back in the authored stance within 1 cm 2.5 s after the bus has stopped."""

import json
import os

import bpy
import numpy as np

from devkit import imported

from .conftest import ROOT, run_cli

SAMPLE = os.path.join(ROOT, "blend_samples", "bus_stop.blend")
BRAKING = (1.0, 1.0 + 14.0 / 8.0 + 0.3)  # s: the bus decelerates from the onset to its stop


def _track(path, armature):
    """(head midpoint (F, 3), hands (F, 2, 3), feet (F, 2, 3)) in the bus's frame, and times (F,)."""
    bpy.ops.wm.open_mainfile(filepath=path)
    arm, scene = bpy.data.objects[armature], bpy.context.scene
    frames = range(scene.frame_start, scene.frame_end + 1)
    bones = ["spine.006", "hand.L", "hand.R", "foot.L", "foot.R"]
    mid = (0.0, arm.data.bones["spine.006"].length / 2, 0.0)
    p = imported.track(arm, bpy.data.objects["bus"], frames, bones, [mid, None, None, None, None])
    return p, (np.array(frames) - scene.frame_start) / scene.render.fps


def test_the_bus_stop_passengers_are_held_and_thrown(tmp_path):
    shots = json.load(open(os.path.join(ROOT, "blend_samples", "samples.json")))["bus_stop"]["shots"]
    baked = str(tmp_path / "bus.blend")
    reports = {}
    for i, shot in enumerate(shots):
        report = str(tmp_path / f"{shot['armature']}.json")
        code, _o, err = run_cli(
            SAMPLE if i == 0 else baked,
            "--armature",
            shot["armature"],
            "--preset",
            shot["preset"],
            "--report",
            report,
            *(["--output", baked] if i == 0 else ["--in-place"]),
        )
        assert code == 0, err
        reports[shot["armature"]] = json.load(open(report))
    for name, held in (("holding", True), ("standing", False)):
        p0, t = _track(SAMPLE, name)
        p1, _t = _track(baked, name)
        h0, c0, f0, h1, c1, f1 = p0[:, 0], p0[:, 1:3], p0[:, 3:], p1[:, 0], p1[:, 1:3], p1[:, 3:]
        forward = (h1 - h0) @ np.array([0.0, -1.0, 0.0])
        braking = (t >= BRAKING[0]) & (t <= BRAKING[1])
        if held:
            assert not reports[name]["steps"], "holding: it stepped"
            assert np.linalg.norm(f1 - f0, axis=-1).max() < 1e-3, f"{name}: the feet slid"
            assert forward.max() <= 0.15, f"holding: head {forward.max() * 100:.1f} cm forward"
            assert np.linalg.norm(c1 - c0, axis=-1).max() < 1e-3, "holding: the hands left the rail"
        else:
            assert 0.15 <= forward.max() <= 0.70, f"standing: head {forward.max() * 100:.1f} cm forward"
            assert -forward[braking].min() <= 0.05, f"standing: head {-forward[braking].min() * 100:.1f} cm back"
            steps = reports[name]["steps"]
            got = imported._stepped({"points": p0}, {"points": p1}, steps, reports[name]["frame_start"])
            assert steps and got["feet_before_steps"] < 1e-3, (steps, got)
            first = reports[name]["frame_start"]
            ahead = [i for i, s in enumerate(steps) if t[s["frames"][0] - first] < BRAKING[1]]
            assert ahead and all(got["lifts"][i] >= 0.02 and got["lengths"][i] >= 0.10 for i in ahead), got
            assert got["slide"] <= 2e-3, f"standing: a planted foot slid {got['slide'] * 1000:.2f} mm"
            end = t >= BRAKING[1] + 2.5
            assert end.any() and np.linalg.norm(f1[end] - f0[end], axis=-1).max() <= 0.01, "standing: not back"
