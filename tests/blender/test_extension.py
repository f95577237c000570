"""The extension zip: built and validated with Blender's tool, installed into isolated user
resources, enabled, and used through bpy.ops.ridealong (in its own process)."""

import json
import os
import subprocess
import sys
import zipfile

from .conftest import ROOT

CHILD = r"""
import json, sys
import bpy, addon_utils
zip_path, out = sys.argv[1], sys.argv[2]
res = {}
res["install"] = list(bpy.ops.extensions.package_install_files(
    filepath=zip_path, repo="user_default", enable_on_install=True))
res["module"] = [m for m in bpy.context.preferences.addons.keys() if m.endswith("ridealong")]
from devkit import demo_scene          # scene building only; the operators are the installed ones
bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=False)
car, rider = demo_scene.build_braking_scene(duration=1.5)
bpy.context.view_layer.objects.active = rider
authored = rider.animation_data.action
rider.ridealong.vehicle = car
res["bake"] = list(bpy.ops.ridealong.bake())
res["baked_action"] = rider.animation_data.action.name
res["revert"] = list(bpy.ops.ridealong.revert())
res["reverted_to_authored"] = rider.animation_data.action == authored
res["show"] = list(bpy.ops.ridealong.show_bake())
res["clear"] = list(bpy.ops.ridealong.clear())
res["cleared"] = rider.animation_data.action == authored and "rider_ridealong" not in bpy.data.actions
presets = {}
for item in bpy.ops.ridealong.apply_preset.get_rna_type().properties["name"].enum_items:
    presets[item.identifier] = list(bpy.ops.ridealong.apply_preset(name=item.identifier))
res["presets"] = presets
res["preset_add"] = list(bpy.ops.ridealong.preset_add(name="my rider"))
import os
res["user_preset_files"] = sorted(os.listdir(bpy.utils.preset_paths("ridealong")[0]))
mod = res["module"][0]
# The command line from the installed extension, as `blender -b --command ridealong ...` runs
# it (the bpy module has no --command: its function, called as Blender would).
import importlib, io, contextlib
ext = importlib.import_module(mod)
res["cli_registered"] = len(ext._CLI)
buf = io.StringIO()
with contextlib.redirect_stdout(buf):
    res["cli_presets"] = ext.cli.command(["presets"])
res["cli_presets_out"] = buf.getvalue()
bpy.ops.wm.save_as_mainfile(filepath=out + ".in.blend")
res["cli_bake"] = ext.cli.command(["bake", out + ".in.blend", "--armature", "rider", "--vehicle", "car",
                                    "--output", out + ".baked.blend", "--frames", "1:20"])
res["cli_bad"] = ext.cli.command(["bake", out + ".in.blend", "--armature", "nobody", "--output", out + ".x.blend"])
res["cli_no_sub"] = ext.cli.command([])
for _ in range(2):
    addon_utils.disable(mod)
    res.setdefault("after_disable", []).append(
        [hasattr(bpy.types.Object, "ridealong"), "RIDEALONG_PT_main" in dir(bpy.types)])
    addon_utils.enable(mod)
    res.setdefault("after_enable", []).append(hasattr(bpy.types.Object, "ridealong"))
json.dump(res, open(out, "w"))
"""


def test_zip_builds_installs_and_works(tmp_path):
    import build_extension

    zip_path = build_extension.build(str(tmp_path / "dist"))
    assert os.path.isfile(zip_path) and zip_path.endswith(".zip")
    with zipfile.ZipFile(zip_path) as z:
        names = sorted(n for n in z.namelist() if not n.endswith("/"))
    tracked = subprocess.run(["git", "ls-files", "addon"], cwd=ROOT, capture_output=True, text=True, check=True)
    product = sorted(os.path.relpath(p, "addon") for p in tracked.stdout.split())
    assert names == product, f"the zip must hold the product files, exactly: {sorted(set(names) ^ set(product))}"
    unwanted = [n for n in names if any(w in n for w in ("test", "synthetic", "demo", "fuzz", "bench"))]
    assert not unwanted, f"test or demo code in the extension: {unwanted}"
    child = tmp_path / "child.py"
    child.write_text(CHILD)
    out = tmp_path / "result.json"
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"), PYTHONPATH=ROOT)
    p = subprocess.run(
        [sys.executable, str(child), zip_path, str(out)], env=env, capture_output=True, text=True, timeout=300
    )
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads(out.read_text())
    assert res["install"] == ["FINISHED"] and res["module"] == ["bl_ext.user_default.ridealong"]
    # The command line comes with the extension: registered, and working from the installed
    # package (not the checkout).
    assert res["cli_registered"] == 1
    assert res["cli_presets"] == 0 and "car_driver" in res["cli_presets_out"]
    assert res["cli_bake"] == 0 and os.path.isfile(str(out) + ".baked.blend")
    assert res["cli_bad"] == 2 and not os.path.exists(str(out) + ".x.blend")
    assert res["cli_no_sub"] == 2
    assert res["bake"] == ["FINISHED"] and res["baked_action"] == "rider_ridealong"
    assert res["revert"] == ["FINISHED"] and res["reverted_to_authored"]
    assert res["show"] == ["FINISHED"] and res["clear"] == ["FINISHED"] and res["cleared"]
    assert set(res["presets"]) >= {
        "car_driver",
        "car_passenger",
        "motorbike_rider",
        "tractor_driver",
        "speedboat_passenger",
        "truck_bed_standing",
        "rigid",
    }
    assert all(v == ["FINISHED"] for v in res["presets"].values())
    assert res["preset_add"] == ["FINISHED"] and res["user_preset_files"] == ["my_rider.py"]
    assert res["after_disable"] == [[False, False], [False, False]], "disabling must leave nothing behind"
    assert res["after_enable"] == [True, True]
