"""Farm baking through Open Job Description (issue 17): the job template farm/ridealong-bake.yaml
run by openjd-cli on this machine, as an AWS Deadline Cloud worker runs it."""

import json
import os
import shutil
import signal
import subprocess
import sys

import bpy
import numpy as np
import pytest

from addon.blender import keys

from .conftest import ROOT, run_cli
from .helpers import action_keys, start_held

OPENJD = shutil.which("openjd", path=os.path.dirname(sys.executable)) or shutil.which("openjd")
pytestmark = pytest.mark.skipif(OPENJD is None, reason="openjd-cli is not installed (pip install openjd-cli)")
TEMPLATE = os.path.join(ROOT, "farm", "ridealong-bake.yaml")
SAMPLES = os.path.join(ROOT, "blend_samples")


def _params(manifest, shots, reports):
    return [
        a
        for k, v in {
            "Manifest": manifest,
            "ShotCount": shots,
            "ReportDir": reports,
            "Python": sys.executable,
            "BakeScript": os.path.join(ROOT, "scripts", "bake.py"),
        }.items()
        for a in ("-p", f"{k}={v}")
    ]


def _openjd(*args, **kw):
    return subprocess.run([OPENJD, *args], capture_output=True, text=True, cwd=ROOT, **kw)


def _manifest(path, shots):
    path.write_text(json.dumps({"shots": shots}))
    return str(path)


def _keys(path, armature):
    bpy.ops.wm.open_mainfile(filepath=path)
    return action_keys(keys.assigned(bpy.data.objects[armature])[0])


def test_the_template_validates_and_the_submitter_checks_the_manifest(tmp_path):
    p = _openjd("check", TEMPLATE)
    assert p.returncode == 0 and "passes validation" in p.stdout, p.stdout + p.stderr
    good = _manifest(tmp_path / "good.json", [{"input": "a.blend", "armature": "r", "output": "a_out.blend"}])
    submit = [sys.executable, os.path.join(ROOT, "scripts", "farm_submit.py")]
    p = subprocess.run(
        [*submit, good, "--reports", str(tmp_path / "r"), "--bundle", str(tmp_path / "b")],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stderr
    assert "openjd run" in p.stdout and "ShotCount=1" in p.stdout and "deadline bundle submit" in p.stdout
    assert sorted(os.listdir(tmp_path / "b")) == ["parameter_values.yaml", "template.yaml"]
    bad = _manifest(tmp_path / "bad.json", [{"input": "a.blend", "armature": "r", "output": "a.blend"}])
    p = subprocess.run([*submit, bad, "--reports", str(tmp_path / "r")], capture_output=True, text=True)
    assert p.returncode == 2 and "input of shot 1" in p.stderr and p.stderr.count("\n") == 1, p.stderr


def test_the_extension_template_validates_and_the_submitter_picks_it_for_a_blender_binary(tmp_path):
    """farm/ridealong-bake-extension.yaml (the workers run `blender -b --command ridealong`; the
    UI tests run it with the real binary) validates, and farm_submit.py --blender checks the job
    with it: its tasks are the binary's shot and gather subcommands."""
    ext = os.path.join(ROOT, "farm", "ridealong-bake-extension.yaml")
    p = _openjd("check", ext)
    assert p.returncode == 0 and "passes validation" in p.stdout, p.stdout + p.stderr
    good = _manifest(tmp_path / "good.json", [{"input": "a.blend", "armature": "r", "output": "a_out.blend"}])
    submit = [sys.executable, os.path.join(ROOT, "scripts", "farm_submit.py")]
    p = subprocess.run(
        [
            *submit,
            good,
            "--reports",
            str(tmp_path / "r"),
            "--blender",
            "/opt/blender/blender",
            "--bundle",
            str(tmp_path / "b"),
        ],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stderr
    assert "ridealong-bake-extension.yaml" in p.stdout and "Blender=/opt/blender/blender" in p.stdout, p.stdout
    assert "BakeScript" not in p.stdout, p.stdout
    with open(tmp_path / "b" / "template.yaml") as fh:
        assert "--command" in fh.read()
    p = subprocess.run(
        [*submit, good, "--reports", str(tmp_path / "r"), "--blender", "blender", "--python", "python3"],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 2 and "not allowed with" in p.stderr, p.stderr


def test_openjd_bakes_the_samples_with_the_keys_of_the_batch(tmp_path):
    info = json.load(open(os.path.join(SAMPLES, "samples.json")))
    shots = []
    for name, sample in info.items():
        if name == "rigify_driver":  # the samples of the metarig rider; the Rigify one is slow
            continue
        shot = sample["shots"][0]
        shots.append(
            {
                "name": name,
                "input": os.path.join(SAMPLES, sample["file"]),
                "armature": shot["armature"],
                "vehicle": shot["vehicle"],
                "preset": shot["preset"],
                "output": f"farm/{name}.blend",
            }
        )
    n = len(shots)
    assert n >= 6
    (tmp_path / "farm").mkdir()
    (tmp_path / "batch").mkdir()
    farm = _manifest(tmp_path / "farm.json", shots)
    batch = _manifest(tmp_path / "batch.json", [dict(s, output=f"batch/{s['name']}.blend") for s in shots])
    reports = str(tmp_path / "reports")
    p = _openjd("run", TEMPLATE, *_params(farm, n, reports), "--step", "Gather", "--run-dependencies")
    assert p.returncode == 0, p.stdout[-3000:]
    assert f"gather: {n} baked, 0 failed or missing" in p.stdout
    summary = json.load(open(os.path.join(reports, "summary.json")))
    assert [r["status"] for r in summary["shots"]] == ["ok"] * n and summary["failed"] == 0
    code, out, err = run_cli("--batch", batch)
    assert code == 0, out + err
    for s in shots:
        a = _keys(str(tmp_path / "farm" / f"{s['name']}.blend"), s["armature"])
        b = _keys(str(tmp_path / "batch" / f"{s['name']}.blend"), s["armature"])
        assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a), f"{s['name']} differs"


def test_a_broken_shot_fails_only_its_own_task_and_the_gather_says_so(demo_file, tmp_path):
    shots = [
        {"input": demo_file, "armature": "rider", "vehicle": "car", "output": str(tmp_path / "one.blend")},
        {"input": demo_file, "armature": "nobody", "vehicle": "car", "output": str(tmp_path / "two.blend")},
        {"input": demo_file, "armature": "rider", "vehicle": "car", "output": str(tmp_path / "three.blend")},
    ]
    manifest = _manifest(tmp_path / "shots.json", shots)
    reports = str(tmp_path / "reports")
    params = _params(manifest, 3, reports)
    codes = [
        _openjd("run", TEMPLATE, *params, "--step", "Bake", "--task-param", f"Shot={n}").returncode for n in (1, 2, 3)
    ]
    assert codes[0] == 0 and codes[1] != 0 and codes[2] == 0, codes
    assert os.path.isfile(shots[0]["output"]) and os.path.isfile(shots[2]["output"])
    assert not os.path.exists(shots[1]["output"])
    p = _openjd("run", TEMPLATE, *params, "--step", "Gather", "--no-run-dependencies")
    assert p.returncode != 0 and "gather: 2 baked, 1 failed or missing" in p.stdout, p.stdout[-2000:]
    summary = json.load(open(os.path.join(reports, "summary.json")))
    assert [r["status"] for r in summary["shots"]] == ["ok", "failed", "ok"]
    assert "'nobody'" in summary["shots"][1]["error"]


@pytest.mark.parametrize(
    "stage, kept",
    [("simulating", False), ("saved", False), ("committed", True)],
    ids=["while-baking", "saved-not-renamed", "after-the-commit"],
)
def test_a_cancelled_task_leaves_nothing_half_written_and_its_retry_is_idempotent(demo_file, tmp_path, stage, kept):
    """The worker cancels the task (openjd passes SIGTERM on to bake.py) while the run is held
    at a named point: while baking, once the baked file is saved under its temporary name, or
    once it and its report are in place. Before the commit nothing is left but a report saying
    'cancelled'; after it the bake is complete and its report says 'ok'. Either way the retry
    succeeds and writes the same keys."""
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    output = str(out_dir / "baked.blend")
    reports = tmp_path / "reports"
    shot = {"input": demo_file, "armature": "rider", "vehicle": "car", "output": output, "frames": "1:40"}
    manifest = _manifest(tmp_path / "shots.json", [shot])
    args = [OPENJD, "run", TEMPLATE, *_params(manifest, 1, str(reports)), "--step", "Bake", "--task-param", "Shot=1"]
    p = start_held(args, stage, tmp_path, cwd=ROOT)
    p.send_signal(signal.SIGTERM)
    p.communicate(timeout=120)
    assert p.returncode != 0
    report = json.load(open(reports / "shot-1.json"))
    if kept:
        assert os.listdir(out_dir) == ["baked.blend"] and report["status"] == "ok", (os.listdir(out_dir), report)
        first = _keys(output, "rider")
    else:
        assert os.listdir(out_dir) == [], f"a cancelled task left {os.listdir(out_dir)}"
        assert report["status"] == "cancelled" and "SIGTERM" in report["error"], report
    retry = subprocess.run(args, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert retry.returncode == 0, retry.stdout[-2000:]
    assert os.listdir(out_dir) == ["baked.blend"]
    assert json.load(open(reports / "shot-1.json"))["status"] == "ok"
    if kept:
        again = _keys(output, "rider")
        assert first.keys() == again.keys() and all(np.array_equal(first[k], again[k]) for k in first)
