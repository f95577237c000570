"""Bad settings and inputs raise the solver's own errors, naming the field or bone."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from addon.solver import Body, BodyError, InputError, RidealongError, Settings, SettingsError, preset, simulate
from addon.solver.settings import describe_fields, parse_value
from devkit import synthetic as syn

ROOT = Path(__file__).resolve().parents[2]


def _chain(**changes):
    data = dict(
        names=["hips", "spine", "head"],
        parents=[-1, 0, 1],
        heads=[[0, 0, 1], [0, 0, 1.1], [0, 0, 1.5]],
        tails=[[0, 0, 1.1], [0, 0, 1.5], [0, 0, 1.7]],
        roles=["pelvis", "spine", "head"],
    )
    data.update(changes)
    return data


def test_a_minimal_chain_builds():
    body = Body.build(**_chain())
    assert body.n_particles == 4 and len(body.units) == 3


@pytest.mark.parametrize(
    "changes, words",
    [
        ({"stiffness_arms": 1.5}, ["stiffness_arms", "1.5"]),
        ({"body_mass": -70.0}, ["body_mass", "-70"]),
        ({"solver_rate": float("nan")}, ["solver_rate", "finite"]),
        ({"fabrik_iterations": 2.5}, ["fabrik_iterations", "integer"]),
        ({"calm_enabled": "yes"}, ["calm_enabled", "true or false"]),
    ],
)
def test_bad_settings_name_the_field(changes, words):
    with pytest.raises(SettingsError) as info:
        Settings(**changes)
    for w in words:
        assert w in str(info.value), f"{w!r} missing from: {info.value}"


def test_unknown_field_and_preset():
    with pytest.raises(SettingsError, match="stifness_arms"):
        Settings().replace(stifness_arms=0.1)
    with pytest.raises(SettingsError, match="bogus"):
        preset("bogus")
    with pytest.raises(SettingsError, match="calm_sigma"):
        parse_value("calm_sigma", "soft")


def test_every_field_is_described():
    rows = describe_fields()
    assert {r["name"] for r in rows} == set(Settings.__dataclass_fields__)
    assert all(r["doc"] and r["unit"] for r in rows), "each field needs a unit and a tooltip"
    assert parse_value("calm_enabled", "off") is False and parse_value("preroll_frames", "12") == 12


@pytest.mark.parametrize(
    "changes, words",
    [
        ({"names": [], "parents": [], "heads": np.zeros((0, 3)), "tails": np.zeros((0, 3)), "roles": []}, ["empty"]),
        ({"tails": [[0, 0, 1.1], [0, 0, 1.1], [0, 0, 1.7]]}, ["'spine'", "zero length"]),
        ({"parents": [-1, 0, 7]}, ["'head'", "parent index 7"]),
        ({"parents": [2, 0, 1]}, ["cycle"]),
        ({"heads": [[0, 0, 1], [0, 0, np.nan], [0, 0, 1.5]]}, ["'spine'", "non-finite"]),
        ({"roles": ["pelvis", "spine", "hat"]}, ["'head'", "'hat'"]),
        ({"roles": ["", "", ""]}, ["no bone has a body role"]),
        ({"roles": ["spine", "pelvis", "head"]}, ["'hips'", "pelvis"]),
    ],
)
def test_bad_bodies_name_the_bone(changes, words):
    with pytest.raises(BodyError) as info:
        Body.build(**_chain(**changes))
    for w in words:
        assert w in str(info.value), f"{w!r} missing from: {info.value}"


def test_negative_bone_mass_names_the_bone():
    with pytest.raises(BodyError, match="'spine'.*mass"):
        Body.build(**_chain(), bone_masses=[10.0, -1.0, 5.0])


def test_nan_in_the_authored_pose_names_bone_and_frame():
    body = syn.metarig_rider()
    veh = syn.braking_vehicle(24, duration=1.0)
    inputs = syn.static_inputs(body, veh)
    inputs.pose[7, body.bone_index("forearm.L"), 0, 3] = np.nan
    with pytest.raises(InputError, match=r"'forearm.L'.*frame 7"):
        simulate(body, Settings(), inputs, 24)


def test_a_bone_or_armature_scaled_to_zero_is_named_before_any_work():
    body = syn.metarig_rider()
    veh = syn.braking_vehicle(24, duration=1.0)
    inputs = syn.static_inputs(body, veh)
    inputs.pose[5, body.bone_index("shin.R"), :3, :3] = 0.0
    with pytest.raises(InputError, match=r"'shin.R'.*scaled to zero at frame 5"):
        simulate(body, Settings(), inputs, 24)
    inputs = syn.static_inputs(body, veh)
    inputs.armature[9, :3, :3] = 0.0
    with pytest.raises(InputError, match="armature.*scaled to zero at frame 9"):
        simulate(body, Settings(), inputs, 24)


def test_bad_frame_inputs():
    body = syn.metarig_rider()
    veh = syn.braking_vehicle(24, duration=1.0)
    inputs = syn.static_inputs(body, veh)
    with pytest.raises(InputError, match="fps"):
        simulate(body, Settings(), inputs, 0)
    bad = syn.static_inputs(body, veh.copy())
    bad.vehicle[3, 1, 1] = np.inf
    with pytest.raises(InputError, match="vehicle matrix of frame 3"):
        simulate(body, Settings(), bad, 24)
    with pytest.raises(InputError, match="preroll"):
        simulate(body, Settings(preroll_frames=len(veh)), inputs, 24)
    assert issubclass(InputError, RidealongError)


def test_the_solver_and_the_rig_code_import_without_blender():
    """Every module of addon.solver and addon.rig (the humanoid mapper, the rig graph, the
    follower math) imports with no bpy or mathutils."""
    code = (
        "import sys, pkgutil, importlib, addon, addon.solver, addon.rig\n"
        "pkgs = (addon.solver, addon.rig)\n"
        "names = [m.name for p in pkgs for m in pkgutil.iter_modules(p.__path__, p.__name__ + '.')]\n"
        "assert {'addon.rig.humanoid', 'addon.rig.graph', 'addon.rig.followers'} <= set(names), names\n"
        "[importlib.import_module(n) for n in names]\n"
        "bad = [m for m in sys.modules if m == 'bpy' or m.startswith(('bpy.', 'mathutils'))]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True)
