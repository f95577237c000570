"""Rigs as importers leave them (issue 27): four real characters by other people
(tests/data/rigs, imported with Blender's glTF importer and nothing else done to them) baked
standing on a braking truck bed (where they step, issue 47) and seated in the crash car with its
colliders, by the command line and by the operator; an FBX in centimetres as Mixamo delivers
them; scaled armature objects against their applied twins."""

import json
import math
import os

import bpy
import numpy as np
import pytest

import addon
from addon.blender import keys
from devkit import imported

from .conftest import ROOT, fresh_scene, run_cli
from .helpers import action_keys

RIGS = os.path.join(ROOT, "tests", "data", "rigs")
NAMES = ["quaternius_casual", "mannequiny-0.3.0", "makehuman_godot_anim", "quaternius_knight"]


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("rigs")


@pytest.fixture(scope="module")
def driver(work):
    return imported.sample_driver(str(work))


@pytest.fixture(scope="module")
def stander():
    return imported.synthetic_stander()


_MEASURED = {}


@pytest.fixture
def rig(request, work):
    name = request.param
    if name not in _MEASURED:
        _MEASURED[name] = imported.measure(os.path.join(RIGS, name + ".glb"), str(work))
    return name, _MEASURED[name]


@pytest.mark.parametrize("rig", NAMES, indirect=True)
def test_a_real_rig_bakes_standing_and_seated_like_a_rig_made_in_blender(rig, driver, stander):
    name, m = rig
    main = {"pelvis", "spine", "neck", "head"} | {
        r + s for r in ("upper_arm", "forearm", "hand", "thigh", "shin", "foot") for s in (".L", ".R")
    }
    assert main <= set(m["roles"]), f"{name}: main roles not mapped: {sorted(main - set(m['roles']))}"
    st, ap, se = m["standing"], m["applied"], m["seated"]
    # Distances are compared as shares of each body's size (a body s times another moves like a
    # scaled copy of it, sized_tone; the knight is 4.1 m tall as imported, the others adults).
    size = st["body_size"]
    # Standing, the rider leans back against the braking (by balance_max_lean at most): the
    # head goes as far as the synthetic standing rider's does on the same bed, within half to twice.
    ratio = (st["head_peak"] / size) / (stander["head_peak"] / stander["body_size"])
    assert 0.5 <= ratio <= 2.0, f"{name}: standing head peak {st['head_peak'] * 100:.1f} cm, {ratio:.2f} times"
    # Not leaning back (lean_into_acceleration 0), the head lurches forward as far as a person's
    # (3 to 20 cm for the 2.5 m of an adult's size).
    thrown = m["standing thrown"]["head_peak"] * 2.5 / size
    assert 0.03 <= thrown <= 0.20, f"{name}: standing head lurch {thrown * 100:.1f} cm at an adult's size"
    assert abs(st["head_peak"] / ap["head_peak"] - 1) <= 0.10, (
        f"{name}: {st['head_peak'] * 100:.2f} cm as imported, {ap['head_peak'] * 100:.2f} cm after Apply"
    )
    ratio = (se["head_peak"] / se["body_size"]) / (driver["head_peak"] / driver["body_size"])
    assert 0.5 <= ratio <= 2.0, f"{name}: seated crash head peak {ratio:.2f} times the sample driver's"
    assert max(se["feet"], se["hands"]) < 1e-3, f"{name}: a held hand or foot moved"
    # Standing at 8 m/s^2 it steps (issue 47): the feet in place before the first step, each
    # step lifting the foot 2 cm or more and planting it 10 cm or more away (at an adult's
    # size), a planted foot never sliding more than 2 mm.
    adult = size / 2.5
    assert st["steps"], f"{name}: no step standing at 8 m/s^2"
    assert st["feet_before_steps"] < 1e-3, f"{name}: the feet moved {st['feet_before_steps'] * 1000:.2f} mm"
    assert min(st["lifts"]) >= 0.02 * adult, f"{name}: lifts {st['lifts']}"
    assert st["lengths"][0] >= 0.10 * adult, f"{name}: steps {st['lengths']}"
    assert st["slide"] <= 2e-3 * max(adult, 1.0), f"{name}: a planted foot slid {st['slide'] * 1000:.2f} mm"
    for shot in ("standing rigid", "seated rigid"):
        assert m[shot]["turn"] < 0.05, f"{name}, {shot}: a bone turned {m[shot]['turn']:.3f} degrees"
        assert m[shot]["mesh"] < 1e-4, f"{name}, {shot}: the mesh moved {m[shot]['mesh'] * 1000:.3f} mm"


KNIGHT = {
    "pelvis": ["Hips"],
    "spine": ["Abdomen", "Torso"],
    "neck": ["Neck"],
    "head": ["Head"],
    **{f"{r}.{s}": [f"{b}.{s}"] for r, b in (("clavicle", "Shoulder"), ("upper_arm", "UpperArm")) for s in "LR"},
    **{f"{r}.{s}": [f"{b}.{s}"] for r, b in (("forearm", "LowerArm"), ("hand", "Palm")) for s in "LR"},
    **{f"{r}.{s}": [f"{b}.{s}"] for r, b in (("thigh", "UpperLeg"), ("shin", "LowerLeg")) for s in "LR"},
    **{f"foot.{s}": [f"Foot.{s}"] for s in "LR"},
}


def test_detect_maps_every_role_of_the_knight_as_imported(tmp_path):
    """Issue 46: the knight's feet hang from a root bone (IK style), so each shin is a leaf whose
    guessed tail (3 mm at the object's x100) says nothing of where the ankle is; the foot starts
    where such a shin could end, about a shin's length below the knee. Its legs hang from 'Body',
    its spine from the 'Hips' under it. Every main role maps, from the file as imported."""
    fresh_scene()
    arm = imported.import_rig(os.path.join(RIGS, "quaternius_knight.glb"))
    path = str(tmp_path / "knight.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    code, out, err = run_cli("detect", path, "--armature", arm.name)
    assert code == 0, err
    for role, bones in KNIGHT.items():
        line = next((ln for ln in out.splitlines() if ln.strip().startswith(f"{role}:")), None)
        assert line is not None and sorted(x.strip() for x in line.split(":", 1)[1].split(",")) == bones, (role, line)
    assert "'Foot.L' (foot.L) hangs elsewhere: joined where 'LowerLeg.L' ends" in out, out


def test_a_detached_foot_where_no_shin_could_end_is_still_refused(tmp_path):
    """The knight with its left foot moved to twice a shin's length below the knee: no leaf
    shin ends there, so the mapping by names is refused with the foot and the shin named (and
    the command line says so in one line, exit 2)."""
    fresh_scene()
    arm = imported.import_rig(os.path.join(RIGS, "quaternius_knight.glb"))
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    eb = arm.data.edit_bones
    knee, foot = eb["LowerLeg.L"].head.copy(), eb["Foot.L"]
    offset = (foot.head - knee) * 1.2  # the foot 2.2 times as far from the knee
    foot.head += offset
    foot.tail += offset
    bpy.ops.object.mode_set(mode="OBJECT")
    path = str(tmp_path / "knight_far_foot.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    code, out, err = run_cli("detect", path, "--armature", arm.name)
    text = out + err
    assert "'Foot.L' does not hang from the shin 'LowerLeg.L' and does not start where it ends" in text, text
    assert "foot.L: Foot.L" not in text, text


@pytest.mark.parametrize("rig", ["quaternius_casual"], indirect=True)
def test_the_operator_bakes_a_real_rig_as_the_command_line_does(rig):
    _name, m = rig
    seated = m["seated"]
    bpy.ops.wm.open_mainfile(filepath=seated["file"])
    cli = action_keys(keys.assigned(bpy.data.objects[seated["armature"]])[0])
    bpy.ops.wm.open_mainfile(filepath=seated["source"])
    arm = bpy.data.objects[seated["armature"]]
    addon.register()
    try:
        arm.ridealong.vehicle = bpy.data.objects["car"]
        arm.ridealong.colliders = bpy.data.collections["car_colliders"]
        bpy.context.view_layer.objects.active = arm
        assert bpy.ops.ridealong.apply_preset(name="car_driver") == {"FINISHED"}
        bpy.context.view_layer.objects.active = arm
        assert bpy.ops.ridealong.bake() == {"FINISHED"}
        ui = action_keys(keys.assigned(arm)[0])
    finally:
        addon.unregister()
    assert ui.keys() == cli.keys(), "the operator keys other curves"
    worst = max(float(np.abs(ui[k] - cli[k]).max()) for k in ui)
    assert worst < 1e-6, f"the operator's keys differ from the command line's by {worst}"


# -- an FBX in centimetres, as Mixamo delivers them ---------------------------------------------


def test_an_fbx_in_centimetres_bakes_as_the_same_rig_in_metres(tmp_path):
    """Blender's FBX importer leaves a centimetre rig's armature object at scale 0.01 and turned
    90 degrees about X (bones in centimetres). Seated on the braking car, it bakes as the same
    rig imported from an FBX in metres."""
    from devkit import demo_scene

    results = {}
    for unit in ("cm", "m"):
        fbx = str(tmp_path / f"rider_{unit}.fbx")
        fresh_scene()
        demo_scene.build_braking_scene(duration=2.0)
        rider, car = bpy.data.objects["rider"], bpy.data.objects["car"]
        pelvis = np.array(rider.matrix_world) @ np.append(np.array(rider.pose.bones["spine"].head), 1.0)
        imported.write_fbx(rider, fbx, centimetres=unit == "cm")
        for obj in [o for o in bpy.data.objects if o == rider or o.parent == rider]:
            bpy.data.objects.remove(obj)
        arm = imported.import_rig(fbx)
        s, turn = np.array(arm.matrix_world.to_scale()), arm.matrix_world.to_euler()
        assert np.allclose(s, 0.01 if unit == "cm" else 1.0, rtol=1e-4), f"{unit}: imported at scale {s}"
        assert abs(turn.x - math.pi / 2) < 1e-4, f"{unit}: imported turned {tuple(turn)}"
        imported.seat(arm, car, pelvis[:3])
        path = str(tmp_path / f"shot_{unit}.blend")
        bpy.ops.wm.save_as_mainfile(filepath=path)
        out = str(tmp_path / f"baked_{unit}.blend")
        name = arm.name
        # At the default tone sized to the body, both see the same body (the size in metres).
        report = str(tmp_path / f"report_{unit}.json")
        code, _o, err = run_cli(path, "--armature", name, "--vehicle", "car", "--output", out, "--report", report)
        assert code == 0, err
        with open(report) as fh:
            results[unit + " size"] = json.load(fh)["solver"]
        # The motion at the adult's tone, to which the bound below was set: a tone 10 % softer
        # (the sized tone of this 1.1-times-adult rider, or the same stiffnesses set by hand)
        # takes the same import's rounding to 0.27 mm (issue 37's note).
        code, _o, err = run_cli(path, "--armature", name, "--vehicle", "car", "--output", out, "--set", "sized_tone=0")
        assert code == 0, err
        bpy.ops.wm.open_mainfile(filepath=out)
        a = bpy.data.objects[name]
        frames = range(bpy.context.scene.frame_start, bpy.context.scene.frame_end + 1)
        results[unit] = imported.track(a, bpy.data.objects["car"], frames, [b.name for b in a.data.bones])
        results[unit + " bone"] = a.data.bones["spine"].length
    assert results["cm bone"] == pytest.approx(100 * results["m bone"], rel=1e-4), "bones in centimetres"
    sizes = results["cm size"], results["m size"]
    assert sizes[0]["body_size"] == pytest.approx(sizes[1]["body_size"], rel=1e-6) and 2.0 < sizes[1]["body_size"] < 3.5
    assert sizes[0]["tone_scale"] == pytest.approx(sizes[1]["tone_scale"], rel=1e-6) != 1.0
    cm, m = results["cm"], results["m"]
    worst = np.abs(cm - m).max()
    assert worst < 1e-4 * 2.5, f"the centimetre rig moves {worst * 1000:.3f} mm away from the metre rig"
    assert np.abs(m - m[:1]).max() > 0.02, "the rider moves in the braking (the test shows something)"


# -- no bake of a near-empty map ----------------------------------------------------------------

TRUNK_ONLY = ["--map", "pelvis=spine", "--map", "spine=spine.001,spine.002,spine.003", "--map", "head=spine.006"]


def test_a_map_without_the_limbs_the_contacts_need_is_refused_and_bakes_when_allowed(demo_file, tmp_path):
    from .conftest import md5

    before = md5(demo_file)
    out, report = str(tmp_path / "out.blend"), str(tmp_path / "report.json")
    args = [demo_file, "--armature", "rider", "--vehicle", "car", "--output", out, "--report", report, *TRUNK_ONLY]
    code, _o, err = run_cli(*args)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert "lacks roles the bake needs" in lines[0] and "upper_arm.L" in lines[0] and "thigh.R" in lines[0], lines[0]
    assert "'upper_arm.L'" in lines[0], "the message names the bones that may be the missing roles"
    assert "--allow-partial" in lines[0]
    assert not os.path.exists(out) and md5(demo_file) == before
    import json

    assert json.load(open(report))["status"] == "failed"
    # Without contacts for the hands and feet the trunk alone is what the settings simulate.
    code, _o, err = run_cli(*args, "--set", "contact_hands=false", "--set", "contact_feet=false")
    assert code == 0, err
    code, stdout, err = run_cli(*args, "--allow-partial")
    assert code == 0 and os.path.isfile(out), err
    assert "roles not found" in stdout


def test_the_panel_and_a_manifest_opt_in_to_a_partial_map(demo_file, tmp_path):
    import json

    manifest = tmp_path / "shots.json"
    shot = {"input": demo_file, "armature": "rider", "vehicle": "car", "output": "a.blend"}
    shot["map"] = {"pelvis": "spine", "spine": ["spine.001", "spine.002", "spine.003"], "head": "spine.006"}
    manifest.write_text(json.dumps([shot, dict(shot, output="b.blend", allow_partial=True)]))
    code, stdout, _err = run_cli("--batch", str(manifest))
    first = next(ln for ln in stdout.splitlines() if ln.startswith("[1/2]"))
    second = next(ln for ln in stdout.splitlines() if ln.startswith("[2/2]"))
    assert code == 1 and "FAILED" in first and "lacks roles" in first and ": ok in" in second, stdout
    assert not (tmp_path / "a.blend").exists() and (tmp_path / "b.blend").exists(), stdout
    bpy.ops.wm.open_mainfile(filepath=demo_file)
    arm = bpy.data.objects["rider"]
    authored = keys.assigned(arm)[0]
    addon.register()
    try:
        arm.ridealong.vehicle = bpy.data.objects["car"]
        arm.ridealong.use_manual_map = True
        for role, bones in shot["map"].items():
            for b in [bones] if isinstance(bones, str) else bones:
                item = arm.ridealong.roles.add()
                item.role, item.bone = role, b
        bpy.context.view_layer.objects.active = arm
        with pytest.raises(RuntimeError, match="lacks roles the bake needs"):
            bpy.ops.ridealong.bake()
        assert keys.assigned(arm)[0] == authored, "a refused bake leaves the rider as it was"
        arm.ridealong.allow_partial = True
        assert bpy.ops.ridealong.bake() == {"FINISHED"}
        assert keys.assigned(arm)[0] != authored
    finally:
        addon.unregister()


# -- numbered names: the tree and the rest pose alone -------------------------------------------


# The knight renamed so is not mapped by its shape alone (its IK feet and 1 mm bones at x100:
# a known limit, see the guide), only by its names.
@pytest.mark.parametrize("name", [n for n in NAMES if n != "quaternius_knight"])
def test_a_real_rig_with_numbered_names_maps_by_its_tree_and_rest_pose_as_by_its_names(fresh, name):
    """The rig's bones renamed j000, j001 ...: the mapper has only the tree and the rest pose as
    the importer leaves them (a Y-up armature under a turned object, bones of 9 mm, a rest pose
    with the arms raised above the head), and finds what it finds by the names."""
    from addon.blender import rig_mapping

    arm = imported.import_rig(os.path.join(RIGS, name + ".glb"))
    by_names = rig_mapping.detect(arm)
    numbered = {b.name: f"j{i:03d}" for i, b in enumerate(arm.data.bones)}
    for b in arm.data.bones:
        b.name = numbered[b.name]
    m = rig_mapping.detect(arm)
    assert m.family == "bone tree"
    want = {role: [numbered[b] for b in bones] for role, bones in by_names.found.items()}
    assert m.found == want, {
        r: (m.found.get(r), want.get(r)) for r in set(m.found) | set(want) if m.found.get(r) != want.get(r)
    }
