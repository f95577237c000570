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

from .conftest import BAKE, md5, run_cli
from .helpers import action_keys


@pytest.fixture
def in_process():
    """Call cli.command here, with this process's signal handlers and the messages' name put
    back afterwards; returns (exit code, stdout, stderr)."""
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    prog = cli.NAMES.prog

    def call(*argv):
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = cli.command(list(argv))
        return code, out.getvalue(), err.getvalue()

    yield call
    for s, h in handlers.items():
        signal.signal(s, h)
    cli.NAMES.prog = prog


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
    assert code == 2 and err.startswith("ridealong: error:") and "N" in err, err
    code, _o, err = in_process("gather", str(manifest), reports, "--armature", "rider")
    assert code == 2 and "--armature" in err  # not an option of gather


def test_the_shim_takes_the_subcommands_too(demo_file, tmp_path):
    """scripts/bake.py SUBCOMMAND ...: what Blender's command takes, in the script's own process."""
    before = md5(demo_file)
    code, out, err = run_cli("detect", demo_file, "--armature", "rider")
    assert code == 0 and "pelvis:" in out, err
    code, out, _e = run_cli("presets")
    assert code == 0 and "car_driver" in out
    code, _o, err = run_cli("bake", demo_file, "--armature", "nobody", "--output", str(tmp_path / "x.blend"))
    assert code == 2 and err.startswith("bake.py: error:") and "'nobody'" in err
    code, out, err = run_cli("bake", demo_file, "--armature", "rider", "--output", str(tmp_path / "y.blend"))
    assert code == 0 and "baked rider on car" in out, err
    assert "\r" not in err and "%" not in err  # no terminal: no progress line
    assert sorted(os.listdir(tmp_path)) == ["y.blend"] and md5(demo_file) == before


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_is_shown_on_a_terminal_with_the_time_left_and_not_with_quiet(demo_file, tmp_path, in_process):
    from addon.cli import progress

    ticks = iter(range(0, 1000, 2))  # a clock of 2 s a reading: the estimate is known
    shown = progress.Progress("rider", _Terminal(), clock=lambda: next(ticks))
    shown.update(0.25, "sampling")
    assert shown.stream.getvalue().endswith("rider: sampling 25 %, 6 s left")  # 2 s for a quarter
    shown.clear()
    assert shown.stream.getvalue().endswith("\r\x1b[K")

    out = tmp_path / "a.blend"
    for quiet, want in ((False, True), (True, False)):
        term = _Terminal()
        with contextlib.redirect_stderr(term):
            code = cli.command(
                ["bake", demo_file, "--armature", "rider", "--output", str(out), "--frames", "1:40"]
                + (["--quiet"] if quiet else [])
            )
        assert code == 0
        text = term.getvalue()
        assert ("rider: sampling" in text and "rider: writing keys" in text and "rider: saved 100 %" in text) is want, (
            text
        )
        assert text.endswith("\r\x1b[K") is want  # the line is taken away at the end


def test_a_manifest_shot_is_a_dataclass_and_a_misspelt_key_is_refused(tmp_path):
    from addon.cli.manifest import Manifest

    path = tmp_path / "shots.json"
    path.write_text(
        json.dumps(
            [
                {
                    "input": "a.blend",
                    "armature": ["r1", "r2"],
                    "output": "o.blend",
                    "preset": "car_driver",
                    "settings": {"lateral_sway": 2, "use_collisions": False},
                    "colliders": ["seat", "door"],
                },
                {"input": "b.blend", "armature": "r", "output": "p.blend", "presset": "car_driver"},
            ]
        )
    )
    m = Manifest.load(str(path))
    shot = m.shot(0, reports=str(tmp_path / "rep"))
    assert shot.input == str(tmp_path / "a.blend") and shot.armature == ["r1", "r2"]
    assert shot.report == str(tmp_path / "rep" / "shot-1.json") and shot.colliders == "seat,door"
    # The command line of a batch's shot says what the in-process farm task bakes.
    parsed = vars(cli.with_defaults(cli.subcommand_parser().parse_args(["bake", *shot.argv()])))
    assert {k: parsed[k] for k in shot.options()} == shot.options()
    assert parsed["sets"] == ["lateral_sway=2", "use_collisions=false"]
    with pytest.raises(cli.CliError, match="presset"):
        m.shot(1)


def test_a_batch_shows_its_shots_done_and_the_time_left_on_a_terminal(demo_file, tmp_path, in_process, monkeypatch):
    from addon.cli import progress

    # A clock of 10 s a reading: the time left is shown from the first shot done, however fast
    # the shots run (the estimate waits for 0.5 s of a real clock).
    ticks = iter(range(0, 100000, 10))
    monkeypatch.setattr(progress, "CLOCK", lambda: next(ticks))
    manifest = tmp_path / "shots.json"
    shots = [{"input": demo_file, "armature": "rider", "output": f"{n}.blend", "frames": "1:20"} for n in "ab"]
    manifest.write_text(json.dumps(shots))
    script, cli.NAMES.script = cli.NAMES.script, None  # not from scripts/bake.py (a test may have imported it)
    try:
        code, _o, err = in_process("batch", str(manifest))  # the bpy module: no Blender to run the shots
    finally:
        cli.NAMES.script = script
    assert code == 2 and "no Blender binary" in err and not (tmp_path / "a.blend").exists()
    term = _Terminal()
    out = io.StringIO()
    script, cli.NAMES.script = cli.NAMES.script, BAKE  # as scripts/bake.py sets it
    try:
        with contextlib.redirect_stderr(term), contextlib.redirect_stdout(out):
            code = cli.command(["batch", str(manifest)])
    finally:
        cli.NAMES.script = script
    assert code == 0, term.getvalue()
    text = term.getvalue()
    assert "batch: 0 of 2 shots 0 %" in text and "batch: 1 of 2 shots 50 %" in text, text
    assert "batch: 1 of 2 shots 50 %, 20 s left" in text and text.endswith("\r\x1b[K"), text
    assert "[1/2]" in out.getvalue() and "batch: 2 baked, 0 failed" in out.getvalue()
