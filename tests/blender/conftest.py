"""Headless bpy tests: a fresh empty scene per test, and the demo shot saved once per session."""

import hashlib
import os
import subprocess
import sys

import pytest

bpy = pytest.importorskip("bpy")

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BAKE = os.path.join(ROOT, "scripts", "bake.py")


def fresh_scene():
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)


@pytest.fixture
def fresh():
    fresh_scene()
    yield bpy.context.scene
    fresh_scene()


@pytest.fixture
def registered(fresh):
    """A fresh scene with the add-on registered (the riders' properties, the operators, the
    preview's handlers), unregistered afterwards."""
    import addon

    addon.register()
    yield
    addon.unregister()


@pytest.fixture(scope="session")
def demo_file(tmp_path_factory):
    """The braking demo shot (121 frames at 24 fps), saved as a .blend file."""
    from devkit import demo_scene

    fresh_scene()
    demo_scene.build_braking_scene()
    path = str(tmp_path_factory.mktemp("demo") / "braking.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path, compress=True)
    fresh_scene()
    return path


def md5(path):
    with open(path, "rb") as fh:
        return hashlib.md5(fh.read()).hexdigest()


def run_cli(*args):
    """Run scripts/bake.py in its own process; returns (exit code, stdout, stderr)."""
    p = subprocess.run([sys.executable, BAKE, *args], capture_output=True, text=True, cwd=ROOT)
    return p.returncode, p.stdout, p.stderr
