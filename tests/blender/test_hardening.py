"""The command line refuses what would overwrite a file or bake a frozen rider, and survives
signals (issue 19). Each case checks the exit code, the message, the files present afterwards
and that the input's bytes are unchanged."""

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

from .conftest import BAKE, ROOT, fresh_scene, md5, run_cli
from .helpers import action_keys, relative_to, start_held, world_joints

SAMPLES = os.path.join(ROOT, "blend_samples")


def _one_error_line(err):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _args(src, out, *extra):
    return [src, "--armature", "rider", "--vehicle", "car", "--output", out, *extra]


@pytest.fixture
def shot(demo_file, tmp_path):
    """A copy of the braking demo in its own folder, its md5, and an output folder."""
    src = str(tmp_path / "in" / "shot.blend")
    os.makedirs(os.path.dirname(src))
    shutil.copy(demo_file, src)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    return src, md5(src), out_dir


def test_report_cannot_overwrite_the_input_or_the_output(shot):
    src, before, out_dir = shot
    out = str(out_dir / "baked.blend")
    code, _o, err = run_cli(*_args(src, out, "--report", src))
    assert code == 2 and "--report" in _one_error_line(err) and "the input file" in err
    assert md5(src) == before and os.listdir(out_dir) == []
    code, _o, err = run_cli(*_args(src, out, "--report", out))
    assert code == 2 and "the --output file" in _one_error_line(err)
    assert os.listdir(out_dir) == []
    code, _o, err = run_cli(*_args(src, out, "--report", str(out_dir / "missing" / "r.json")))
    assert code == 2 and "does not exist" in _one_error_line(err)
    assert os.listdir(out_dir) == [], "a bad report path must fail before the baked file is saved"
    # A symbolic link to the input is the input too.
    link = str(out_dir / "link.blend")
    os.symlink(src, link)
    code, _o, err = run_cli(*_args(src, link))
    assert code == 2 and md5(src) == before
    assert sorted(os.listdir(out_dir)) == ["link.blend"]


def test_output_that_is_a_folder_or_in_a_read_only_folder(shot):
    src, before, out_dir = shot
    code, _o, err = run_cli(*_args(src, str(out_dir)))
    assert code == 2 and "is a folder" in _one_error_line(err)
    ro = out_dir / "ro"
    ro.mkdir()
    os.chmod(ro, 0o555)
    immutable = False
    if os.geteuid() == 0:  # root writes anywhere a mode allows: make the folder immutable
        immutable = subprocess.run(["chattr", "+i", str(ro)], capture_output=True).returncode == 0
    try:
        try:
            open(ro / "probe", "w").close()
            os.remove(ro / "probe")
            pytest.skip("cannot make a read-only folder on this machine")
        except OSError:
            pass
        code, _o, err = run_cli(*_args(src, str(ro / "baked.blend")))
        assert code == 2 and "not writable" in _one_error_line(err), err
        assert os.listdir(ro) == [] and md5(src) == before
        # Refused before any work: with a broken input the folder is still what is reported.
        broken = str(out_dir / "broken.blend")
        with open(src, "rb") as fh, open(broken, "wb") as out:
            out.write(fh.read()[:1000])
        code, _o, err = run_cli(*_args(broken, str(ro / "baked.blend")))
        assert code == 2 and "not writable" in _one_error_line(err), err
    finally:
        if immutable:
            subprocess.run(["chattr", "-i", str(ro)])
        os.chmod(ro, 0o755)


def _save_variant(demo_file, path, change):
    bpy.ops.wm.open_mainfile(filepath=demo_file)
    change()
    bpy.ops.wm.save_as_mainfile(filepath=path)
    fresh_scene()


def _into_collection(name):
    coll = bpy.data.collections.new(name)
    bpy.context.scene.collection.children.link(coll)
    rider = bpy.data.objects["rider"]
    for c in list(rider.users_collection):
        c.objects.unlink(rider)
    coll.objects.link(rider)
    return coll


@pytest.mark.parametrize(
    "how, words",
    [
        ("excluded", "excluded from the view layer"),
        ("disabled", "disabled in viewports"),
        ("collection_disabled", "collection 'Riders' is disabled in viewports"),
    ],
)
def test_a_rider_the_view_layer_does_not_evaluate_is_refused(demo_file, tmp_path, how, words):
    path = str(tmp_path / f"{how}.blend")

    def change():
        coll = _into_collection("Riders")
        if how == "excluded":
            bpy.context.view_layer.layer_collection.children["Riders"].exclude = True
        elif how == "disabled":
            bpy.data.objects["rider"].hide_viewport = True
        else:
            coll.hide_viewport = True

    _save_variant(demo_file, path, change)
    before = md5(path)
    out = str(tmp_path / "out.blend")
    code, _o, err = run_cli(*_args(path, out))
    line = _one_error_line(err)
    assert code == 2 and "'rider'" in line and words in line, line
    assert not os.path.exists(out) and md5(path) == before
    assert [f for f in os.listdir(tmp_path) if f.startswith(".")] == []


def test_a_rider_hidden_with_the_eye_is_still_baked(demo_file, tmp_path):
    """Hidden in the viewport (the eye) is still evaluated: that bake is right, not refused."""
    path = str(tmp_path / "eye.blend")
    _save_variant(demo_file, path, lambda: bpy.data.objects["rider"].hide_set(True))
    code, _o, err = run_cli(*_args(path, str(tmp_path / "out.blend")))
    assert code == 0, err


def _head_forward(path, scene_name=None):
    bpy.ops.wm.open_mainfile(filepath=path)
    if scene_name:
        bpy.context.window.scene = bpy.data.scenes[scene_name]
    rider, car = bpy.data.objects["rider"], bpy.data.objects["car"]
    scene = bpy.context.scene
    frames = list(range(scene.frame_start, scene.frame_end + 1))
    rel = relative_to(car, frames, world_joints(rider, frames, ["spine.006"]))
    return rel[:, 0, 1, 1]


def test_objects_in_a_second_scene_bake_in_that_scene(demo_file, tmp_path):
    path = str(tmp_path / "two_scenes.blend")

    def change():
        ride = bpy.context.scene
        ride.name = "Ride"
        empty = bpy.data.scenes.new("Empty")
        empty.frame_start, empty.frame_end = 1, 10
        bpy.context.window.scene = empty  # saved as the active scene

    _save_variant(demo_file, path, change)
    before = md5(path)
    out = str(tmp_path / "out.blend")
    code, _o, err = run_cli(*_args(path, out))
    assert code == 0, err
    assert md5(path) == before
    authored = _head_forward(demo_file)
    baked = _head_forward(out, "Ride")
    assert len(baked) == len(authored) == 121, "the range of the scene that holds the rider is baked"
    assert np.abs(baked - authored).max() > 0.01, "the rider must not be frozen"
    code, _o, err = run_cli(*_args(path, str(tmp_path / "out2.blend"), "--scene", "Empty"))
    assert code == 2 and "not in the scene 'Empty'" in _one_error_line(err)
    code, _o, err = run_cli(*_args(path, str(tmp_path / "out3.blend"), "--scene", "Nope"))
    assert code == 2 and "no scene named 'Nope'" in _one_error_line(err)
    assert not os.path.exists(tmp_path / "out2.blend") and not os.path.exists(tmp_path / "out3.blend")


def test_rider_and_vehicle_in_different_scenes_are_refused(demo_file, tmp_path):
    path = str(tmp_path / "apart.blend")

    def change():
        other = bpy.data.scenes.new("Garage")
        car = bpy.data.objects["car"]
        other.collection.objects.link(car)
        for c in list(car.users_collection):
            if c != other.collection:
                c.objects.unlink(car)

    _save_variant(demo_file, path, change)
    code, _o, err = run_cli(*_args(path, str(tmp_path / "out.blend")))
    line = _one_error_line(err)
    assert code == 2 and "no scene holds both" in line and "Garage" in line


def test_a_linked_rider_without_an_override_is_refused(demo_file, tmp_path):
    lib = str(tmp_path / "lib.blend")
    shutil.copy(demo_file, lib)
    path = str(tmp_path / "linked.blend")
    fresh_scene()
    with bpy.data.libraries.load(lib, link=True) as (src, dst):
        dst.objects = ["rider", "car"]
    for obj in dst.objects:
        bpy.context.scene.collection.objects.link(obj)
    bpy.context.scene.frame_end = 40
    bpy.ops.wm.save_as_mainfile(filepath=path)
    fresh_scene()
    before, lib_before = md5(path), md5(lib)
    out = str(tmp_path / "out.blend")
    code, _o, err = run_cli(*_args(path, out))
    line = _one_error_line(err)
    assert code == 2 and "linked from" in line and "library override" in line, line
    assert not os.path.exists(out) and md5(path) == before and md5(lib) == lib_before


def test_frames_blender_cannot_hold_are_refused_and_negative_frames_parse(shot):
    src, before, out_dir = shot
    out = str(out_dir / "baked.blend")
    code, _o, err = run_cli(*_args(src, out, "--frames", "1048570:1048600"))
    assert code == 2 and "outside the frames Blender can hold" in _one_error_line(err)
    code, _o, err = run_cli(*_args(src, out, "--frames", "-1048570:-1048560", "--set", "preroll_frames=10"))
    assert code == 2 and "with 10 preroll frames" in _one_error_line(err)
    assert os.listdir(out_dir) == [] and md5(src) == before
    code, stdout, err = run_cli(*_args(src, out, "--frames", "-71:0"))
    assert code == 0, err
    assert "frames -71-0" in stdout


def _held(args, stage, tmp_path):
    return start_held([sys.executable, BAKE, *args], stage, tmp_path, cwd=ROOT)


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_ends_the_bake_with_one_line_and_no_files(shot, tmp_path, sig, code):
    src, before, out_dir = shot
    p = _held(_args(src, str(out_dir / "baked.blend")), "simulating", tmp_path)
    p.send_signal(sig)
    _out, err = p.communicate(timeout=120)
    assert p.returncode == code, (p.returncode, err)
    line = _one_error_line(err)
    assert f"interrupted by {signal.Signals(sig).name}" in line and "nothing was written" in line, line
    assert os.listdir(out_dir) == [], os.listdir(out_dir)
    assert md5(src) == before


def test_a_signal_after_the_save_leaves_nothing_and_a_report_that_says_cancelled(shot, tmp_path):
    """Held once the baked file is complete under its temporary name, before the rename: the
    cancel still wins, the temporary file goes, and the report says what happened."""
    src, before, out_dir = shot
    report = str(out_dir / "report.json")
    p = _held(_args(src, str(out_dir / "baked.blend"), "--report", report), "saved", tmp_path)
    assert any(f.startswith(".baked.blend.ridealong-") for f in os.listdir(out_dir)), os.listdir(out_dir)
    p.send_signal(signal.SIGTERM)
    _out, err = p.communicate(timeout=120)
    assert p.returncode == 143 and "nothing was written" in _one_error_line(err), err
    assert os.listdir(out_dir) == ["report.json"], os.listdir(out_dir)
    data = json.load(open(report))
    assert data["status"] == "cancelled" and "interrupted by SIGTERM" in data["error"], data
    assert md5(src) == before


def test_a_signal_after_the_commit_keeps_the_complete_bake_and_says_so(shot, tmp_path):
    """A cancel that comes once the baked file and its report are in place is too late to
    undo them: both stay, complete, the report says ok, and the message says so."""
    src, before, out_dir = shot
    out, report = str(out_dir / "baked.blend"), str(out_dir / "report.json")
    p = _held(_args(src, out, "--report", report), "committed", tmp_path)
    p.send_signal(signal.SIGTERM)
    _out, err = p.communicate(timeout=120)
    line = _one_error_line(err)
    assert p.returncode == 143 and "after the bake was written" in line and out in line, line
    assert sorted(os.listdir(out_dir)) == ["baked.blend", "report.json"], os.listdir(out_dir)
    assert json.load(open(report))["status"] == "ok"
    held = _action_keys_of(out)
    code, _o, err = run_cli(*_args(src, out, "--report", report))
    assert code == 0, err
    again = _action_keys_of(out)
    assert held.keys() == again.keys() and all(np.array_equal(held[k], again[k]) for k in held), "retry differs"
    assert md5(src) == before


def _action_keys_of(path):
    bpy.ops.wm.open_mainfile(filepath=path)
    return action_keys(keys.assigned(bpy.data.objects["rider"])[0])


def test_a_killed_bake_leaves_no_output_and_the_retry_cleans_up(shot, tmp_path):
    src, before, out_dir = shot
    out = str(out_dir / "baked.blend")
    p = _held(_args(src, out), "simulating", tmp_path)
    p.kill()
    p.communicate(timeout=60)
    left = os.listdir(out_dir)
    assert left and all(f.startswith(".baked.blend.ridealong-") for f in left), left
    code, _o, err = run_cli(*_args(src, out, "--frames", "1:30"))
    assert code == 0, err
    assert os.listdir(out_dir) == ["baked.blend"], "the retry removes what the killed run left"
    assert md5(src) == before


def test_a_batch_may_not_write_over_its_own_files(tmp_path):
    src = os.path.join(SAMPLES, "car_crash.blend")
    shots = [
        {"input": src, "armature": "rider", "vehicle": "car", "output": "a.blend"},
        {"input": src, "armature": "rider", "vehicle": "car", "output": "a.blend"},
    ]
    m = tmp_path / "m.json"
    m.write_text(json.dumps(shots))
    code, _o, err = run_cli("--batch", str(m))
    assert code == 2 and "shot 2's output a.blend is the output of shot 1" in _one_error_line(err)
    shots[1] = {"input": src, "armature": "rider", "vehicle": "car", "output": src}
    m.write_text(json.dumps(shots))
    code, _o, err = run_cli("--batch", str(m))
    assert code == 2 and "is the input of shot 1" in _one_error_line(err)
    assert sorted(os.listdir(tmp_path)) == ["m.json"]


def test_car_crash_with_200_fabrik_iterations_bakes(tmp_path):
    src = os.path.join(SAMPLES, "car_crash.blend")
    before = md5(src)
    code, _o, err = run_cli(
        src,
        "--armature",
        "rider",
        "--vehicle",
        "car",
        "--output",
        str(tmp_path / "o.blend"),
        "--set",
        "fabrik_iterations=200",
        "--preset",
        "car_driver",
    )
    assert code == 0, err
    assert md5(src) == before
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "o.blend"))
    assert keys.assigned(bpy.data.objects["rider"])[0].name == "rider_ridealong"
