"""`blender -b --command ridealong ...` with the real binary and the extension installed from its
zip (the bpy module has no --command): every subcommand, --help at every level, a batch whose
shots run in Blenders of their own, a farm task and its gather."""

import json
import subprocess

import pytest

from .conftest import BLENDER, blender_env, sample

SUBCOMMANDS = ("bake", "detect", "batch", "shot", "gather", "settings", "presets")


@pytest.fixture
def ridealong(home):
    def run(*args, timeout=300):
        p = subprocess.run(
            [BLENDER, "-b", "--command", "ridealong", *map(str, args)],
            env=blender_env(home),
            capture_output=True,
            text=True,
            timeout=timeout,
        )
        return p.returncode, p.stdout, p.stderr

    return run


def test_help_at_every_level(ridealong):
    code, out, err = ridealong("--help")
    assert code == 0, err
    assert "usage: ridealong" in out and all(s in out for s in SUBCOMMANDS), out
    for sub in SUBCOMMANDS:
        code, out, err = ridealong(sub, "--help")
        assert code == 0, f"{sub} --help: exit {code}\n{err}"
        assert f"usage: ridealong {sub}" in out, f"{sub} --help printed:\n{out}"
    code, _out, err = ridealong()
    assert code == 2 and "give a subcommand" in err and "--help" in err, (code, err)


def test_settings_presets_detect_and_a_refusal(ridealong, tmp_path):
    code, out, err = ridealong("settings")
    assert code == 0 and "lateral_sway" in out and "head_level" in out, err
    code, out, err = ridealong("presets")
    assert code == 0 and "car_driver" in out and "truck_bed_standing" in out, err
    code, out, err = ridealong("detect", sample("car_crash"), "--armature", "rider")
    assert code == 0 and "pelvis:" in out, err
    bad = tmp_path / "bad.blend"
    code, _out, err = ridealong("bake", sample("car_crash"), "--armature", "nobody", "--output", bad)
    assert code == 2 and "ridealong: error:" in err and "'nobody'" in err, (code, err)
    assert not bad.exists()


def test_bake_writes_the_output_and_its_report(ridealong, tmp_path):
    out_file, report = tmp_path / "baked.blend", tmp_path / "report.json"
    code, out, err = ridealong(
        "bake", sample("car_crash"), "--armature", "rider", "--output", out_file, "--frames", "1:30", "--report", report
    )
    assert code == 0, err
    assert "baked rider" in out, out
    r = json.loads(report.read_text())
    assert out_file.exists() and r["frames"] == 30, r


def test_a_batch_runs_each_shot_in_a_blender_of_its_own_and_a_farm_task_and_gather(ridealong, tmp_path):
    shots = [
        {"input": sample("car_crash"), "armature": "rider", "output": str(tmp_path / "one.blend"), "frames": "1:20"},
        {"input": sample("city_braking"), "armature": "rider", "output": str(tmp_path / "two.blend"), "frames": "1:20"},
    ]
    manifest = tmp_path / "shots.json"
    manifest.write_text(json.dumps(shots))
    code, out, err = ridealong("batch", manifest, "--jobs", "2", "--quiet")
    assert code == 0, f"{out}\n{err}"
    assert "batch: 2 baked, 0 failed" in out, out
    assert all((tmp_path / n).exists() for n in ("one.blend", "two.blend"))
    # A farm task: one shot alone, then the gather of the reports.
    for n in ("one.blend", "two.blend"):
        (tmp_path / n).unlink()
    reports = tmp_path / "reports"
    code, _out, err = ridealong("shot", manifest, "2", "--reports", reports, "--quiet")
    assert code == 0, err
    assert (tmp_path / "two.blend").exists() and not (tmp_path / "one.blend").exists()
    code, out, _err = ridealong("gather", manifest, reports)
    summary = json.loads((reports / "summary.json").read_text())
    assert code == 1 and summary["failed"] == 1, (code, out, summary)  # shot 1 left no report
    assert [s["status"] for s in summary["shots"]][1] == "ok", summary
