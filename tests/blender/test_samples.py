"""The committed samples are what scripts/make_samples.py builds, and every shot bakes cleanly."""

import json
import os
import subprocess
import sys

import bpy
import numpy as np

from addon.blender import keys

from .conftest import ROOT, run_cli
from .helpers import action_keys

SAMPLES = os.path.join(ROOT, "blend_samples")


def _content(path):
    """Object names, parents, rest transforms, and every action's keys, of a .blend file."""
    bpy.ops.wm.open_mainfile(filepath=path)
    objects = {
        o.name: (o.type, o.parent.name if o.parent else None, tuple(np.round(o.matrix_world, 6).ravel()))
        for o in bpy.data.objects
    }
    actions = {a.name: {k: np.round(v, 5) for k, v in action_keys(a).items()} for a in bpy.data.actions}
    return objects, actions, (bpy.context.scene.frame_start, bpy.context.scene.frame_end)


def test_samples_are_built_from_code(tmp_path):
    p = subprocess.run(
        [sys.executable, os.path.join(ROOT, "scripts", "make_samples.py"), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    assert json.load(open(tmp_path / "samples.json")) == json.load(open(os.path.join(SAMPLES, "samples.json")))
    with open(os.path.join(SAMPLES, "references", "blender_version.txt")) as fh:
        built_with = fh.read().strip()
    for name, info in json.load(open(os.path.join(SAMPLES, "samples.json"))).items():
        if info.get("version_dependent") and bpy.app.version_string.split()[0] != built_with:
            continue  # e.g. a generated Rigify rig: Blender built_with made the committed file
        built, committed = _content(str(tmp_path / info["file"])), _content(os.path.join(SAMPLES, info["file"]))
        assert built[0] == committed[0] and built[2] == committed[2], f"{name}: objects differ; rebuild the samples"
        assert built[1].keys() == committed[1].keys()
        for act in built[1]:
            a, b = built[1][act], committed[1][act]
            assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a), f"{name}: {act} differs"


def test_every_sample_shot_bakes_from_the_cli_without_missing_roles_or_a_wrong_vehicle(tmp_path):
    for name, info in json.load(open(os.path.join(SAMPLES, "samples.json"))).items():
        src = os.path.join(SAMPLES, info["file"])
        for i, shot in enumerate(info["shots"]):
            out, report = str(tmp_path / f"{name}_{i}.blend"), str(tmp_path / f"{name}_{i}.json")
            code, _o, err = run_cli(
                src,
                "--armature",
                shot["armature"],
                "--vehicle",
                shot["vehicle"],
                "--preset",
                shot["preset"],
                "--output",
                out,
                "--report",
                report,
                *[a for kv in shot.get("set", []) for a in ("--set", kv)],
            )
            assert code == 0, f"{name} shot {i}: {err}"
            data = json.load(open(report))
            # A sample may name the roles its rig has no bones for (skinned_stop's character has no toes).
            want = info.get("missing_roles", [])
            assert sorted(data["missing_roles"]) == sorted(want), f"{name}: missing {data['missing_roles']}"
            assert want or not any("roles not found" in w for w in data["warnings"]), data["warnings"]
            assert not any("authored pose puts" in w for w in data["warnings"]), data["warnings"]
            assert not any("does not ride" in w for w in data["warnings"]), data["warnings"]
            bpy.ops.wm.open_mainfile(filepath=out)
            assert keys.assigned(bpy.data.objects[shot["armature"]])[0].name == shot["armature"] + "_ridealong"
            src = out  # the next shot of the file builds on this one
