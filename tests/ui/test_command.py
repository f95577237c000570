"""`blender -b --command ridealong ...` with the real binary and the extension installed from its
zip (the bpy module has no --command): every subcommand, --help at every level, a batch whose
shots run in Blenders of their own, a farm task and its gather, and the farm template for the
extension run by openjd-cli with the binary, as a Deadline Cloud worker runs it."""

import json
import os
import shutil
import signal
import subprocess
import time

import pytest

from .conftest import BLENDER, ROOT, blender_env, sample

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


OPENJD = shutil.which("openjd")
TEMPLATE = os.path.join(ROOT, "farm", "ridealong-bake-extension.yaml")


@pytest.mark.skipif(OPENJD is None, reason="openjd-cli is not in this root (scripts/real_blender.sh setup installs it)")
def test_the_farm_template_for_the_extension_runs_with_the_binary(home, tmp_path):
    """openjd-cli runs farm/ridealong-bake-extension.yaml: every Bake task is `blender -b --command
    ridealong shot`, the Gather task `ridealong gather`. A broken shot fails its own task alone,
    and the gather then fails saying so."""
    shots = [
        {"input": sample("car_crash"), "armature": "rider", "output": str(tmp_path / "one.blend"), "frames": "1:20"},
        {
            "input": sample("city_braking"),
            "armature": "nobody",
            "output": str(tmp_path / "two.blend"),
            "frames": "1:20",
        },
        {
            "input": sample("city_braking"),
            "armature": "rider",
            "output": str(tmp_path / "three.blend"),
            "frames": "1:20",
        },
    ]
    manifest = tmp_path / "shots.json"
    manifest.write_text(json.dumps({"shots": shots}))
    reports = tmp_path / "reports"

    def openjd(*args):
        params = {"Manifest": manifest, "ShotCount": len(shots), "ReportDir": reports, "Blender": BLENDER}
        cmd = [OPENJD, "run", TEMPLATE, *[a for k, v in params.items() for a in ("-p", f"{k}={v}")], *args]
        return subprocess.run(cmd, env=blender_env(home), capture_output=True, text=True, timeout=600)

    check = subprocess.run([OPENJD, "check", TEMPLATE], capture_output=True, text=True)
    assert check.returncode == 0 and "passes validation" in check.stdout, check.stdout + check.stderr
    codes = [openjd("--step", "Bake", "--task-param", f"Shot={n}").returncode for n in (1, 2, 3)]
    assert codes[0] == 0 and codes[1] != 0 and codes[2] == 0, codes
    assert (tmp_path / "one.blend").exists() and (tmp_path / "three.blend").exists()
    assert not (tmp_path / "two.blend").exists()
    p = openjd("--step", "Gather", "--no-run-dependencies")
    assert p.returncode != 0 and "gather: 2 baked, 1 failed or missing" in p.stdout, p.stdout[-2000:]
    summary = json.loads((reports / "summary.json").read_text())
    assert [r["status"] for r in summary["shots"]] == ["ok", "failed", "ok"], summary
    assert "'nobody'" in summary["shots"][1]["error"], summary
    # The whole job, once the broken shot is mended: every task, then the gather, exit 0.
    shots[1]["armature"] = "rider"
    manifest.write_text(json.dumps({"shots": shots}))
    shutil.rmtree(reports)
    for n in ("one.blend", "three.blend"):
        (tmp_path / n).unlink()
    p = openjd("--step", "Gather", "--run-dependencies")
    assert p.returncode == 0, p.stdout[-3000:]
    assert "gather: 3 baked, 0 failed or missing" in p.stdout, p.stdout[-2000:]
    assert all((tmp_path / n).exists() for n in ("one.blend", "two.blend", "three.blend"))


@pytest.mark.skipif(OPENJD is None, reason="openjd-cli is not in this root (scripts/real_blender.sh setup installs it)")
def test_a_cancelled_farm_task_of_the_binary_writes_nothing_and_its_retry_bakes(home, tmp_path):
    """The worker cancels a Bake task while the binary is simulating (the run held there, see
    addon/cli/atomic.checkpoint): openjd passes SIGTERM on to Blender, which leaves no file and a
    report saying 'cancelled'; the retry bakes."""
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    shot = {"input": sample("car_crash"), "armature": "rider", "output": str(out_dir / "baked.blend"), "frames": "1:30"}
    manifest = tmp_path / "shots.json"
    manifest.write_text(json.dumps({"shots": [shot]}))
    reports = tmp_path / "reports"
    params = {"Manifest": manifest, "ShotCount": 1, "ReportDir": reports, "Blender": BLENDER}
    cmd = [OPENJD, "run", TEMPLATE, *[a for k, v in params.items() for a in ("-p", f"{k}={v}")]]
    cmd += ["--step", "Bake", "--task-param", "Shot=1"]
    marker = tmp_path / "held"
    env = dict(blender_env(home), RIDEALONG_TEST_HOLD=f"simulating:{marker}")
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not marker.exists():
        assert p.poll() is None, f"the task ended (exit {p.returncode}) before it simulated: {p.communicate()}"
        assert time.monotonic() < deadline, "the task did not reach its simulation in 120 s"
        time.sleep(0.05)
    p.send_signal(signal.SIGTERM)
    p.communicate(timeout=120)
    assert p.returncode != 0
    assert os.listdir(out_dir) == [], f"a cancelled task left {os.listdir(out_dir)}"
    report = json.loads((reports / "shot-1.json").read_text())
    assert report["status"] == "cancelled" and "SIGTERM" in report["error"], report
    retry = subprocess.run(cmd, env=blender_env(home), capture_output=True, text=True, timeout=300)
    assert retry.returncode == 0, retry.stdout[-2000:]
    assert os.listdir(out_dir) == ["baked.blend"]
    assert json.loads((reports / "shot-1.json").read_text())["status"] == "ok"
