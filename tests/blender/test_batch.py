"""Batch baking: the sample shots, one broken on purpose; parallel jobs give the same keys."""

import json
import os

import bpy
import numpy as np

from addon.blender import keys

from .conftest import ROOT, run_cli
from .helpers import action_keys

SAMPLES = os.path.join(ROOT, "blend_samples")


def _manifest(tmp_path, out_dir):
    info = json.load(open(os.path.join(SAMPLES, "samples.json")))
    shots = []
    for name, s in info.items():
        shot = s["shots"][0]
        shots.append(
            {
                "name": name,
                "input": os.path.join(SAMPLES, s["file"]),
                "armature": shot["armature"],
                "vehicle": shot["vehicle"],
                "preset": shot["preset"],
                "frames": "1:40",
                "output": f"{out_dir}/{name}.blend",
            }
        )
        if shot.get("loop"):  # its rider bakes a loop: its range is one cycle, so it is baked whole
            del shots[-1]["frames"]
    shots[2]["vehicle"] = "no_such_truck"  # broken on purpose
    path = tmp_path / f"{out_dir}.json"
    path.write_text(json.dumps({"shots": shots}))
    os.makedirs(tmp_path / out_dir, exist_ok=True)
    return str(path), {s["name"]: s["armature"] for s in shots}


def _keys_of(path, armature):
    bpy.ops.wm.open_mainfile(filepath=path)
    return action_keys(keys.assigned(bpy.data.objects[armature])[0])


def test_batch_goes_on_past_a_failed_shot_and_jobs_agree(tmp_path):
    m1, names = _manifest(tmp_path, "one")
    m2, _ = _manifest(tmp_path, "two")
    code, out, _err = run_cli("--batch", m1, "--jobs", "1")
    assert code == 1, "a failed shot makes the batch fail"
    lines = out.strip().splitlines()
    n = len(names)
    assert len([ln for ln in lines if ln.startswith("[")]) == n, out
    assert "FAILED: no object named 'no_such_truck'" in out and f"batch: {n - 1} baked, 1 failed (slopes)" in lines[-1]
    made = sorted(os.listdir(tmp_path / "one"))
    assert made == sorted(f"{n}.blend" for n in names if n != "slopes"), made
    code, out, _err = run_cli("--batch", m2, "--jobs", "2")
    assert code == 1 and f"batch: {n - 1} baked, 1 failed (slopes)" in out
    for n, armature in names.items():
        if n == "slopes":
            continue
        a = _keys_of(str(tmp_path / "one" / f"{n}.blend"), armature)
        b = _keys_of(str(tmp_path / "two" / f"{n}.blend"), armature)
        assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a), f"{n}: jobs 1 and 2 differ"


def test_toml_manifest_and_bad_manifests(tmp_path):
    toml = tmp_path / "shots.toml"
    toml.write_text(f'''[[shots]]
input = "{os.path.join(SAMPLES, "car_crash.blend")}"
armature = "rider"
vehicle = "car"
output = "crash.blend"
frames = "1:20"
settings = {{ stiffness_spine = 0.07, calm_enabled = false }}
''')
    code, out, err = run_cli("--batch", str(toml))
    assert code == 0, out + err
    assert os.path.exists(tmp_path / "crash.blend") and "batch: 1 baked, 0 failed" in out
    code, _o, err = run_cli("--batch", str(tmp_path / "missing.json"))
    assert code == 2 and "not found" in err
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps([{"input": "x.blend"}]))
    code, out, _e = run_cli("--batch", str(bad))
    assert code == 1 and "the shot has no armature, output" in out
