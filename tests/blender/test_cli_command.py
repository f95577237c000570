"""The command line as Blender's `--command ridealong SUBCOMMAND ...` (addon/cli.py's
`command`), called in-process, against the checkout's scripts/bake.py in its own process: the
same keys, the same refusals."""

import contextlib
import io
import json
import os
import signal

import bpy
import numpy as np
import pytest

from addon import cli
from addon.blender import keys

from .conftest import md5, run_cli
from .helpers import action_keys


@pytest.fixture
def in_process():
    """Call cli.command here, with this process's signal handlers and the messages' name put
    back afterwards; returns (exit code, stdout, stderr)."""
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    prog = cli.PROG

    def call(*argv):
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = cli.command(list(argv))
        return code, out.getvalue(), err.getvalue()

    yield call
    for s, h in handlers.items():
        signal.signal(s, h)
    cli.PROG = prog


def _keys(path):
    bpy.ops.wm.open_mainfile(filepath=path)
    return action_keys(keys.assigned(bpy.data.objects["rider"])[0])


def test_the_bake_subcommand_in_process_keys_what_the_script_keys(demo_file, tmp_path, in_process):
    before = md5(demo_file)
    a, b = str(tmp_path / "command.blend"), str(tmp_path / "script.blend")
    code, out, err = in_process("bake", demo_file, "--armature", "rider", "--output", a, "--preset", "car_driver")
    assert code == 0, err
    assert "baked rider on car" in out
    code, _o, err = run_cli(demo_file, "--armature", "rider", "--output", b, "--preset", "car_driver")
    assert code == 0, err
    ka, kb = _keys(a), _keys(b)
    assert ka.keys() == kb.keys() and all(np.array_equal(ka[k], kb[k]) for k in ka)
    assert md5(demo_file) == before, "the input file was changed"


def test_subcommands_list_detect_and_refuse_as_the_options_do(demo_file, tmp_path, in_process):
    code, out, _e = in_process("settings")
    assert code == 0 and "lateral_sway" in out and "head_level" in out
    code, out, _e = in_process("presets")
    assert code == 0 and "truck_bed_standing" in out
    code, out, err = in_process("detect", demo_file, "--armature", "rider")
    assert code == 0, err
    assert "pelvis:" in out and sorted(os.listdir(tmp_path)) == []
    code, _o, err = in_process("bake", demo_file, "--armature", "nobody", "--output", str(tmp_path / "x.blend"))
    assert code == 2 and err.startswith("ridealong: error:") and "'nobody'" in err
    assert not os.path.exists(tmp_path / "x.blend")
    code, _o, err = in_process("fly")
    assert code == 2 and "give a subcommand: bake, detect, batch, shot, gather, settings, presets" in err


def test_the_shot_and_gather_subcommands_are_a_farm_task_and_its_summary(demo_file, tmp_path, in_process):
    manifest = tmp_path / "shots.json"
    manifest.write_text(
        json.dumps([{"input": demo_file, "armature": "rider", "output": "one.blend", "frames": "1:30"}])
    )
    reports = str(tmp_path / "reports")
    code, _o, err = in_process("shot", str(manifest), "1", "--reports", reports)
    assert code == 0, err
    assert os.path.isfile(tmp_path / "one.blend")
    code, out, err = in_process("gather", str(manifest), reports)
    assert code == 0, err
    assert "gather: 1 baked, 0 failed or missing" in out
    code, _o, err = in_process("shot", str(manifest))
    assert code == 2 and "shot needs MANIFEST N" in err
