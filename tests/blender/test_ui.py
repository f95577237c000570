"""The add-on in Blender: registration, settings on the armature, operators and their polls."""

import bpy
import pytest

import addon
from addon.blender import keys
from addon.solver.settings import PRESETS, Settings, preset
from devkit import demo_scene

from .helpers import baked_actions, build_armature


def _leftovers():
    """What registration leaves in Blender: classes, the property, the menu entries."""
    from addon.blender import panels

    names = [n for n in dir(bpy.types) if n.startswith("RIDEALONG_")]
    if hasattr(bpy.types.Object, "ridealong"):
        names.append("Object.ridealong")
    for menu in panels._MENUS:
        if panels.draw_menu in getattr(getattr(bpy.types, menu).draw, "_draw_funcs", []):
            names.append(f"{menu} entry")
    return names


def test_register_and_unregister_twice_leave_nothing(fresh):
    assert not _leftovers()
    for _ in range(2):
        addon.register()
        assert hasattr(bpy.types.Object, "ridealong") and "RIDEALONG_PT_main" in dir(bpy.types)
        for menu in ("VIEW3D_MT_pose", "VIEW3D_MT_object_animation"):
            assert addon.blender.panels.draw_menu in getattr(bpy.types, menu).draw._draw_funcs, menu
        addon.unregister()
        assert not _leftovers(), _leftovers()


def test_settings_survive_save_and_reload(registered, tmp_path):
    car, rider = demo_scene.build_braking_scene(duration=0.5)
    props = rider.ridealong
    props.vehicle = car
    props.stiffness_spine = 0.123
    props.balance_mode = "STANDING"
    props.calm_enabled = False
    props.user_force = (10.0, 0.0, -5.0)
    props.use_manual_map = True
    item = props.roles.add()
    item.role, item.bone = "hand.L", "hand.L"
    path = str(tmp_path / "saved.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    bpy.ops.wm.open_mainfile(filepath=path)
    props = bpy.data.objects["rider"].ridealong
    assert props.vehicle == bpy.data.objects["car"]
    assert abs(props.stiffness_spine - 0.123) < 1e-6 and props.balance_mode == "STANDING"
    assert not props.calm_enabled and tuple(props.user_force) == (10.0, 0.0, -5.0)
    assert props.use_manual_map and props.roles[0].role == "hand.L" and props.roles[0].bone == "hand.L"
    s = addon.blender.request.to_settings(props)
    assert s.stiffness_spine == 0.123 and s.user_force_x == 10.0 and s.balance_mode == "STANDING"


def test_default_properties_give_default_settings(registered):
    car, rider = demo_scene.build_braking_scene(duration=0.5)
    assert addon.blender.request.to_settings(rider.ridealong) == Settings()


def _activate(obj):
    bpy.context.view_layer.objects.active = obj


def _poll_error(op):
    with pytest.raises(RuntimeError) as info:
        op()
    return str(info.value)


def test_polls_say_what_is_missing(registered):
    ops = bpy.ops.ridealong
    assert "armature the active object" in _poll_error(ops.bake)
    assert "armature the active object" in _poll_error(ops.detect_mapping)
    car, rider = demo_scene.build_braking_scene(duration=0.5)
    rider.parent = None  # parented, it would ride its parent by default
    _activate(rider)
    assert "Choose the vehicle" in _poll_error(ops.bake)
    rider.parent = car
    assert "already shown" in _poll_error(ops.revert)
    assert "Nothing baked" in _poll_error(ops.clear)
    assert "Nothing baked" in _poll_error(ops.show_bake)
    odd = build_armature("odd", [("a", None, (0, 0, 0), (0, 0, 1), False), ("b", "a", (0, 0, 1), (0, 0, 2), True)])
    odd.ridealong.vehicle = car
    _activate(odd)
    assert "No body found" in _poll_error(ops.bake) and "by hand" in _poll_error(ops.bake)
    _activate(rider)
    rider.ridealong.vehicle = car
    rider.ridealong.use_manual_map = True
    bad = rider.ridealong.roles.add()
    bad.role, bad.bone = "pelvis", "no such bone"
    assert "manual mapping" in _poll_error(ops.bake)


def test_bake_revert_show_clear_through_the_operators(registered):
    car, rider = demo_scene.build_braking_scene(duration=1.0)
    _activate(rider)
    authored = keys.assigned(rider)[0]
    rider.ridealong.vehicle = car
    rider.ridealong.use_scene_range = False
    rider.ridealong.frame_start, rider.ridealong.frame_end = 3, 20
    assert bpy.ops.ridealong.bake() == {"FINISHED"}
    baked = keys.assigned(rider)[0]
    assert baked != authored and len(keys.fcurves_of(baked)[0].keyframe_points) in (18, 1)
    spine = [fc for fc in keys.fcurves_of(baked) if fc.data_path == 'pose.bones["spine.006"].rotation_quaternion']
    assert len(spine[0].keyframe_points) == 18, "the custom frame range must be used"
    assert bpy.ops.ridealong.revert() == {"FINISHED"} and keys.assigned(rider)[0] == authored
    assert bpy.ops.ridealong.show_bake() == {"FINISHED"} and keys.assigned(rider)[0] == baked
    assert bpy.ops.ridealong.clear() == {"FINISHED"} and keys.assigned(rider)[0] == authored
    assert not baked_actions()


def test_bake_operator_reports_errors_without_a_traceback(registered):
    car, rider = demo_scene.build_braking_scene(duration=0.5)
    _activate(rider)
    rider.ridealong.vehicle = car
    rider.ridealong.use_scene_range = False
    rider.ridealong.frame_start, rider.ridealong.frame_end = 30, 10
    with pytest.raises(RuntimeError, match="reversed"):
        bpy.ops.ridealong.bake()
    assert keys.assigned(rider)[0].name == "rider_seated" and not baked_actions()


def test_detect_mapping_fills_the_role_list(registered):
    car, rider = demo_scene.build_braking_scene(duration=0.5)
    _activate(rider)
    assert bpy.ops.ridealong.detect_mapping() == {"FINISHED"}
    roles = {r.role: r.bone for r in rider.ridealong.roles}
    assert roles["pelvis"] == "spine" and roles["foot.R"] == "foot.R" and len(rider.ridealong.roles) == 23


def test_every_shipped_preset_applies(registered):
    car, rider = demo_scene.build_braking_scene(duration=0.5)
    _activate(rider)
    props = rider.ridealong
    for name in PRESETS:
        props.stiffness_legs = 0.77  # every preset must reset what it does not set
        assert bpy.ops.ridealong.apply_preset(name=name) == {"FINISHED"}
        assert addon.blender.request.to_settings(props) == preset(name), name
        assert props.preset_name == name


def test_manual_mapping_list_keeps_several_bones_per_role(registered):
    arm = demo_scene.add_metarig("rider")
    bpy.context.view_layer.objects.active = arm
    assert bpy.ops.ridealong.detect_mapping() == {"FINISHED"}
    props = arm.ridealong
    props.use_manual_map = True
    from addon.blender import request

    assert request.manual_map(props)["spine"] == ["spine.001", "spine.002", "spine.003"], (
        "Detect Mapping then Manual Mapping keeps every bone it found"
    )
    n = len(props.roles)
    props.active_role = 0
    assert bpy.ops.ridealong.role_add() == {"FINISHED"} and len(props.roles) == n + 1
    props.roles[-1].bone = "spine.004"
    assert props.roles[-1].role == props.roles[0].role
    assert bpy.ops.ridealong.role_remove() == {"FINISHED"} and len(props.roles) == n


class _Layout:
    """A stand-in for a panel's layout: every call gives another, and every prop it is asked to
    draw is checked to exist on its data."""

    drawn: list = []
    labels: list = []  # the texts of the labels drawn

    def __getattr__(self, name):
        def call(*args, **kw):
            if name in ("prop", "prop_search") and args:
                data, prop = args[0], args[1]
                assert prop in data.bl_rna.properties, f"{type(data).__name__} has no property {prop!r}"
                _Layout.drawn.append(prop)
            if name == "label":
                _Layout.labels.append(kw.get("text", ""))
            return _Layout()

        return call

    def __setattr__(self, name, value):
        pass


def test_every_panel_draws_with_the_properties_it_names(registered):
    """Panels do not draw headless; their draw code runs here against a stand-in layout, so a
    misspelt property or a failing call shows (the Colliders panel with its radii too)."""
    from types import SimpleNamespace

    from addon.blender import panels

    car, rider = demo_scene.build_braking_scene()
    coll = bpy.data.collections.new("car_colliders")
    bpy.context.scene.collection.children.link(coll)
    coll.objects.link(bpy.data.objects["steering_wheel"])
    rider.ridealong.colliders = coll
    bpy.context.view_layer.objects.active = rider
    _Layout.drawn = []
    for cls in panels.CLASSES:
        if issubclass(cls, bpy.types.Panel):
            ns = SimpleNamespace(layout=_Layout(), toggle=getattr(cls, "toggle", ""), column=None)
            if hasattr(cls, "column"):
                ns.column = lambda context, c=cls, n=ns: c.column(n, context)
            if hasattr(cls, "draw_header") and getattr(cls, "toggle", ""):
                cls.draw_header(ns, bpy.context)
            cls.draw(ns, bpy.context)
    for name in ("colliders", "collision_friction", "collision_neck_head", "vehicle", "stiffness_spine"):
        assert name in _Layout.drawn, name


def test_a_setting_in_degrees_is_shown_as_an_angle_and_saved_in_degrees(registered, tmp_path):
    import math

    from addon.blender import properties, request

    car, rider = demo_scene.build_braking_scene(duration=0.5)
    props = rider.ridealong
    name = properties.angle_name("balance_max_lean")
    prop = props.bl_rna.properties[name]
    assert prop.subtype == "ANGLE" and prop.unit == "ROTATION", (prop.subtype, prop.unit)
    assert math.isclose(getattr(props, name), math.radians(props.balance_max_lean), rel_tol=1e-6)
    setattr(props, name, math.radians(25.0))  # what the panel's field sets when 25° is typed
    assert math.isclose(props.balance_max_lean, 25.0, rel_tol=1e-6)
    assert request.to_settings(props).balance_max_lean == 25.0
    path, rider_name = str(tmp_path / "deg.blend"), rider.name
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    props = bpy.data.objects[rider_name].ridealong
    stored = list(props.keys())  # the ID properties saved (`in props` would ask the RNA, the proxy included)
    assert props.balance_max_lean == 25.0 and "balance_max_lean_angle" not in stored, stored
