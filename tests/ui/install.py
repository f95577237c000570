"""The extension built from the checkout and installed from its zip into a HOME of its own, in the
real Blender (scripts/real_blender.sh run): for the UI tests (conftest.py) and for the pictures
(scripts/ui_pictures.py)."""

import json
import os
import shutil
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BLENDER = shutil.which("blender")

INSTALL = r"""
import json, sys
import bpy
zip_path, out = sys.argv[sys.argv.index("--") + 1:]
res = {"install": sorted(bpy.ops.extensions.package_install_files(
    filepath=zip_path, repo="user_default", enable_on_install=True))}
prefs = bpy.context.preferences
res["enabled"] = sorted(m for m in prefs.addons.keys() if m.endswith("ridealong"))
prefs.view.show_splash = False
prefs.view.use_save_prompt = False
prefs.filepaths.use_auto_save_temporary_files = False
bpy.ops.wm.save_userpref()
import addon_utils
res["version"] = ".".join(map(str, addon_utils.module_bl_info(sys.modules[res["enabled"][0]])["version"])) \
    if res["enabled"] else None
json.dump(res, open(out, "w"))
"""


def blender_env(home):
    env = {k: v for k, v in os.environ.items() if not k.startswith(("XDG_", "BLENDER_USER"))}
    env["HOME"] = str(home)
    return env


def scenario_env(home):
    """blender_env, with tests/ui on Python's path for scenarios.py (which imports window.py
    beside it): Blender reads it when started with --python-use-system-env."""
    env = blender_env(home)
    env["PYTHONPATH"] = os.pathsep.join(
        p for p in (os.path.dirname(os.path.abspath(__file__)), env.get("PYTHONPATH")) if p
    )
    return env


def installed_home(base):
    """Build the zip into BASE/dist and install it into BASE/home (saved preferences: the
    extension enabled, no splash); returns (home, what the install reported, the zip's path).
    Raises RuntimeError with Blender's output when a step fails."""
    home, dist = os.path.join(base, "home"), os.path.join(base, "dist")
    os.makedirs(home, exist_ok=True)
    env = dict(blender_env(home), BLENDER=BLENDER)
    built = subprocess.run(
        [sys.executable, os.path.join(ROOT, "scripts", "build_extension.py"), "--output-dir", dist],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    if built.returncode != 0:
        raise RuntimeError(f"the extension did not build:\n{built.stdout}\n{built.stderr}")
    zip_path = built.stdout.strip().splitlines()[-1]
    out = os.path.join(base, "install.json")
    p = subprocess.run(
        [BLENDER, "-b", "--factory-startup", "--python-expr", INSTALL, "--", zip_path, out],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    if not os.path.exists(out):
        raise RuntimeError(f"the install script wrote nothing:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}")
    with open(out) as fh:
        return home, json.load(fh), zip_path
