"""The fourth tier: tests in a real, windowed Blender (scripts/real_blender.sh run, `make
test-ui`). The extension is built from the checkout and installed from its zip once per session
into a HOME of the session's own; every test then starts Blender with a copy of that HOME, so
nothing one test saves reaches another.

Run them with `make test-ui`. Outside that Blender (no `blender` on PATH, or no display) they are
skipped with the reason; `make test` does not collect them.
"""

import json
import os
import shutil
import subprocess

import pytest

from . import install
from .install import BLENDER, blender_env, scenario_env  # noqa: F401

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
HERE = os.path.dirname(os.path.abspath(__file__))
SAMPLES = os.path.join(ROOT, "blend_samples")
MODULE = "bl_ext.user_default.ridealong"

if BLENDER is None or not os.environ.get("DISPLAY"):
    pytest.skip(
        "the UI tests need a windowed Blender: run them with `make test-ui` (scripts/real_blender.sh)",
        allow_module_level=True,
    )


@pytest.fixture(scope="session")
def installed(tmp_path_factory):
    """(HOME with the extension installed from its zip and enabled in saved preferences, what the
    install reported, the zip's path)."""
    return install.installed_home(str(tmp_path_factory.mktemp("installed")))


@pytest.fixture
def home(installed, tmp_path):
    """A copy of the installed HOME for one test."""
    h = tmp_path / "home"
    shutil.copytree(installed[0], h, symlinks=True)
    return h


class Run:
    def __init__(self, results, stdout, stderr, code):
        self.results, self.stdout, self.stderr, self.code = results, stdout, stderr, code

    def __getitem__(self, k):
        return self.results[k]

    def errors(self):
        """Python errors Blender printed (a panel's draw, a handler, a timer): their tracebacks."""
        text = self.stderr + self.stdout
        return [block for block in text.split("Traceback (most recent call last):")[1:]]


@pytest.fixture
def scenario(home, tmp_path):
    """scenario(NAME, *args, blend=FILE, timeout=S): run scenarios.NAME in a windowed Blender with
    the extension installed; returns a Run whose results are what the scenario recorded. A
    scenario that raised or timed out fails the test with its traceback and Blender's output."""

    def run(name, *args, blend=None, timeout=240, size=(1600, 1000)):
        out = tmp_path / f"{name}.json"
        cmd = [BLENDER, "--enable-event-simulate", "--window-geometry", "0", "0", str(size[0]), str(size[1])]
        cmd += [blend] if blend else []
        cmd += ["--python-use-system-env", "--python", os.path.join(HERE, "scenarios.py"), "--", name, str(out)]
        cmd += [str(a) for a in args]
        try:
            p = subprocess.run(cmd, env=scenario_env(home), capture_output=True, text=True, timeout=timeout, cwd=ROOT)
        except subprocess.TimeoutExpired as e:
            pytest.fail(f"{name}: Blender did not finish in {timeout} s\n{(e.stderr or b'')[-4000:]}")
        if not out.exists():
            pytest.fail(
                f"{name}: Blender wrote no results (exit {p.returncode})\n{p.stdout[-3000:]}\n{p.stderr[-4000:]}"
            )
        res = json.loads(out.read_text())
        if not res.get("ok"):
            pytest.fail(f"{name} failed in Blender:\n{res.get('error')}\n--- stderr:\n{p.stderr[-3000:]}")
        return Run(res, p.stdout, p.stderr, p.returncode)

    return run


UI_BLOCKS = (b"WM\x00\x00", b"SN\x00\x00", b"WS\x00\x00", b"TEST")


def data_blocks(path):
    """An uncompressed .blend file's blocks, each ID with the DATA blocks that follow it, without
    the user interface's (window manager, screens, workspaces, the thumbnail): {(code, name): bytes}.
    The file header of Blender 5.x ("BLENDER17-01v..."): blocks of code, SDNA index, old pointer,
    length and count (4 + 4 + 8 + 8 + 8 bytes) then the data."""
    import struct

    raw = open(path, "rb").read()
    assert raw[:9] == b"BLENDER17", f"{path}: not an uncompressed Blender 5 file ({raw[:12]!r})"
    out, off, key = {}, 17, None
    while off + 32 <= len(raw):
        code = raw[off : off + 4]
        length = struct.unpack("<q", raw[off + 16 : off + 24])[0]
        body = raw[off + 32 : off + 32 + length]
        off += 32 + length
        if code == b"ENDB":
            break
        if code != b"DATA":
            name = (
                body[body.find(code[:2]) : body.find(b"\x00", body.find(code[:2]))] if code[2:] == b"\x00\x00" else b""
            )
            key = (code, name, len(out))
            out[key] = [body]
        elif key is not None:
            out[key].append(body)
    return {k[:2]: b"".join(v) for k, v in out.items() if k[0] not in UI_BLOCKS}


def sample(name):
    return os.path.join(SAMPLES, name + ".blend")


def samples():
    with open(os.path.join(SAMPLES, "samples.json")) as fh:
        return json.load(fh)
