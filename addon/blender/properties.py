"""PropertyGroups (user settings only); request.to_settings reads them.

The settings properties are generated from the solver's Settings fields (name, default, range,
tooltip with unit), so there is one list of settings. They live on the armature object as
``object.ridealong`` and are saved with the .blend file. The three user-force fields are one
animatable vector here (``user_force``): its value at each frame is sampled by the bake.
"""

import math

import bpy
import numpy as np
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    FloatVectorProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from ..solver.body import ROLES
from ..solver.errors import RidealongError
from ..solver.settings import Settings, describe_fields
from . import preview, rig_mapping, sampling
from .request import FORCE, default_vehicle, manual_map

_ROLE_ITEMS = [(r, r, "") for r in ROLES]


def _changed(self, context):
    """Any setting of a rider changed: its live preview looks again (see preview/)."""
    preview.changed(self.id_data)


def _tooltip(f):
    unit = f" ({f['unit']})" if f["unit"] not in ("bool", "enum", "", "x", "count", "fraction") else ""
    return f["doc"] + unit


# Labels where the field's name does not read well as one.
_LABELS = {
    "com_weight": "COM weight",
    "balance_reference": "Reference",
    "unbalanced_response": "Thrown",
    "unbalanced_recovery_time": "Thrown recovery",
    "sized_tone": "Tone sized to body",
}


def label(f) -> str:
    """The panel's label of a settings field (a dict of describe_fields)."""
    text = _LABELS.get(f["name"]) or f["name"].replace("_", " ").capitalize()
    return text.replace(" deg", "") if f["unit"] == "deg" else text


def _setting_property(f):
    doc = _tooltip(f)
    label_text = label(f)
    # Only the settings the solver reads per tick can be keyed (a keyframe dot in the panel).
    options = {"ANIMATABLE"} if f.get("keyable") else set()
    common = {"name": label_text, "description": doc, "default": f["default"], "options": options, "update": _changed}
    if f["type"] == "bool":
        return BoolProperty(**common)
    if f["choices"]:
        return EnumProperty(items=[(c, c.title(), "") for c in f["choices"]], **common)
    if f["type"] == "int":
        return IntProperty(min=f["min"], max=f["max"], **common)
    kw = {}
    # Shown with Blender's units: "0.25 s", "1 m/s²", "75 kg", "60 Hz", a factor as a slider.
    # Angles are stored in degrees, as files and presets hold them; the panel shows each through
    # its ANGLE_PROXY (Blender's angle subtype stores radians).
    unit = f["unit"]
    if unit == "m":
        kw["subtype"], kw["unit"] = "DISTANCE", "LENGTH"
    elif unit == "s":
        kw["subtype"], kw["unit"] = "TIME_ABSOLUTE", "TIME_ABSOLUTE"
    elif unit == "m/s^2":
        kw["unit"] = "ACCELERATION"
    elif unit == "kg":
        kw["unit"] = "MASS"
    elif unit == "Hz":
        kw["subtype"], kw["unit"] = "FREQUENCY", "FREQUENCY"
    elif unit == "fraction":
        kw["subtype"] = "FACTOR"
    return FloatProperty(
        min=f["min"],
        max=f["max"],
        precision=4 if f["max"] is not None and f["max"] <= 1 else 3,
        **common,
        **kw,
    )


class RIDEALONG_PG_role(bpy.types.PropertyGroup):
    """One entry of the manual mapping: a body role and the bone that plays it."""

    role: EnumProperty(name="Role", items=_ROLE_ITEMS, description="Body role", update=_changed)
    bone: StringProperty(name="Bone", description="The bone that plays this role", update=_changed)


def _vehicle_poll(self, obj):
    return obj != self.id_data


def _vehicle_update(self, context):
    """Picking an armature as the vehicle picks the bone the rider is parented to (or follows)
    on it, if any: a car rig's body bone."""
    obj, bone = default_vehicle(self.id_data)
    if self.vehicle is not None and self.vehicle == obj and bone:
        self.vehicle_bone = bone
    elif self.vehicle is None or self.vehicle.type != "ARMATURE" or self.vehicle_bone not in self.vehicle.data.bones:
        self.vehicle_bone = ""
    _changed(self, context)


ANGLE = "{}_angle"  # the proxy of a setting in degrees, shown in the panel with Blender's angle unit


def _angle_proxy(f):
    """A property shown as an angle that reads and writes the setting `f` (in degrees): not
    saved itself, so files and presets keep the degrees."""
    name = f["name"]

    def get(self):
        return math.radians(getattr(self, name))

    def set_(self, value):
        setattr(self, name, math.degrees(value))

    return FloatProperty(
        name=label(f),
        description=_tooltip(f),
        subtype="ANGLE",
        unit="ROTATION",
        min=math.radians(f["min"]) if f["min"] is not None else -math.inf,
        max=math.radians(f["max"]) if f["max"] is not None else math.inf,
        precision=1,
        get=get,
        set=set_,
        # A keyable setting's proxy takes the keys (a keyframe dot in the panel); the sweep reads
        # the setting through it (sampling.keyed_paths).
        options={"SKIP_SAVE", "ANIMATABLE"} if f.get("keyable") else {"SKIP_SAVE"},
    )


def angle_name(name):
    """The property the panel draws for a setting: its angle proxy when it is in degrees."""
    return ANGLE.format(name) if name in _DEGREES else name


_DEGREES = {f["name"] for f in describe_fields() if f["unit"] == "deg"}


def _build_settings_group():
    ann = {}
    for f in describe_fields():
        if f["name"] not in FORCE:
            ann[f["name"]] = _setting_property(f)
        if f["unit"] == "deg":
            ann[ANGLE.format(f["name"])] = _angle_proxy(f)
    ann["user_force"] = FloatVectorProperty(
        name="User force",
        size=3,
        subtype="XYZ",
        default=(0.0, 0.0, 0.0),
        update=_changed,
        description="Extra whole-body force in newtons, world axes; keyframe it for a push or a gust",
    )
    ann["vehicle"] = PointerProperty(
        name="Vehicle",
        type=bpy.types.Object,
        poll=_vehicle_poll,
        update=_vehicle_update,
        options=set(),
        description="The object the rider rides (empty: what the rider is parented to)",
    )
    ann["vehicle_bone"] = StringProperty(
        name="Bone",
        default="",
        options=set(),
        update=_changed,
        description="The bone of the vehicle armature that carries the motion "
        "(a car rig's body bone); empty: the armature object itself",
    )
    ann["colliders"] = PointerProperty(
        name="Colliders",
        type=bpy.types.Collection,
        options=set(),
        update=_changed,
        description="A collection of objects the body is kept out of (steering wheel, dashboard, seat, "
        "roof): meshes as boxes fitted to their bounds, empties shown as a Cube or a Sphere; the custom "
        "property ridealong_shape (box, sphere, capsule, plane) chooses another fit",
    )
    ann["use_scene_range"] = BoolProperty(
        name="Scene range", default=True, options=set(), update=_changed, description="Bake the scene's frame range"
    )
    ann["frame_start"] = IntProperty(
        name="Start", default=1, options=set(), update=_changed, description="First frame to bake"
    )
    ann["frame_end"] = IntProperty(
        name="End", default=250, options=set(), update=_changed, description="Last frame to bake"
    )
    ann["use_manual_map"] = BoolProperty(
        name="Manual mapping",
        default=False,
        options=set(),
        update=_changed,
        description="Use the role list below instead of the automatic mapping",
    )
    ann["allow_partial"] = BoolProperty(
        name="Allow Partial Map",
        default=False,
        options=set(),
        update=_changed,
        description="Bake even when the mapping lacks roles the settings need (the trunk to the head, "
        "the arms whose hands hold contacts, the legs whose feet do); off, such a bake is refused",
    )
    ann["bake_layer"] = BoolProperty(
        name="As Layer",
        default=False,
        options=set(),
        description="Bake the secondary motion as a correction on an NLA track (Ridealong layer) combined with the "
        "authored action, which stays the active action and editable: edits of it show through. The strip's own "
        "influence blends the bones' rotations and moves the hands off what they hold: use Amount instead",
    )
    ann["bake_onto"] = EnumProperty(
        name="Bake Onto",
        items=[
            (
                "AUTO",
                "Auto",
                "The controls where the rider is animated through them (its action keys other bones "
                "than the simulated ones, or it is a generated Rigify rig), else the deform bones",
            ),
            (
                "CONTROLS",
                "Controls",
                "Key the controls the deform bones follow; nothing is muted and the rig stays "
                "live: the controls can still be edited after the bake",
            ),
            ("DEFORM", "Deform", "Key the deform bones and mute the constraints that drive them"),
        ],
        default="AUTO",
        options=set(),
        update=_changed,
        description="Where the bake's keys go",
    )
    ann["bake_loop"] = BoolProperty(
        name="Loop",
        default=False,
        options=set(),
        update=_changed,
        description="The frame range is one cycle of a repeating ride (the frame after its end starts the next): "
        "bake its periodic solution, simulated cycle after cycle until one repeats the one before, with cyclic "
        "keys that play seamlessly; a shot that does not repeat is refused, saying what differs",
    )
    ann["reduce_keys"] = BoolProperty(
        name="Reduce Keys",
        default=False,
        options=set(),
        description="Bake Bezier keys only where they are needed to rebuild the motion within the tolerance, "
        "instead of a key per frame; the hands and feet in contact stay within 0.5 mm of the dense bake",
    )
    ann["reduce_tolerance"] = FloatProperty(
        name="Tolerance",
        subtype="ANGLE",
        default=math.radians(0.5),
        min=math.radians(0.01),
        max=math.radians(45.0),
        soft_max=math.radians(5.0),
        precision=2,
        step=5,
        options=set(),
        description="How far a bone may turn from the dense bake between reduced keys (locations: the arc of "
        "this angle at a quarter of the rider's size)",
    )
    ann["roles"] = CollectionProperty(type=RIDEALONG_PG_role)
    ann["active_role"] = IntProperty(options=set())
    ann["preset_name"] = StringProperty(
        name="Preset", default="default", options=set(), description="The preset last applied"
    )
    return type(
        "RIDEALONG_PG_settings",
        (bpy.types.PropertyGroup,),
        {
            "__annotations__": ann,
            "__doc__": "Ridealong settings of one rider, saved with the file",
        },
    )


RIDEALONG_PG_settings = _build_settings_group()


def set_from_settings(props, settings: Settings):
    """Write Settings into a rider's properties."""
    for f in describe_fields():
        name = f["name"]
        if name in FORCE:
            props.user_force[FORCE.index(name)] = getattr(settings, name)
        else:
            setattr(props, name, getattr(settings, name))


CLASSES = (RIDEALONG_PG_role, RIDEALONG_PG_settings)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Object.ridealong = PointerProperty(type=RIDEALONG_PG_settings)


def unregister():
    del bpy.types.Object.ridealong
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)


# What the panels draw and the operators poll, shared by both: the rider being worked on and
# the mapping its bake would use (cached per armature and manual map).
_MAPPING_CACHE: dict = {}


def forget_mappings():
    """Drop the cached mappings (after a change of the manual map, on unregister)."""
    _MAPPING_CACHE.clear()
    _SIZE_CACHE.clear()


def rider(context):
    """The armature being worked on: the active object, if it is an armature."""
    obj = context.active_object if hasattr(context, "active_object") else None
    return obj if obj is not None and obj.type == "ARMATURE" else None


def mapping_status(arm):
    """The mapping the bake would use (cached per armature and manual map, for drawing)."""
    props = arm.ridealong
    manual = manual_map(props)
    key = (arm.as_pointer(), len(arm.data.bones), tuple(sorted((k, tuple(v)) for k, v in (manual or {}).items())))
    hit = _MAPPING_CACHE.get(key)
    if hit is None:
        try:
            hit = rig_mapping.detect(arm, manual)
        except RidealongError as e:
            hit = e
        if len(_MAPPING_CACHE) > 64:
            _MAPPING_CACHE.clear()
        _MAPPING_CACHE[key] = hit
    return hit


_SIZE_CACHE: dict = {}


def body_size(arm):
    """The rider's Body.size (m) under the mapping its bake would use, or None when it has no
    usable mapping (cached, for drawing)."""
    m = mapping_status(arm)
    if isinstance(m, Exception):
        return None
    key = (arm.as_pointer(), id(m))
    if key not in _SIZE_CACHE:
        try:
            _SIZE_CACHE[key] = sampling.rest_body(arm, m.roles, sampling.needed_bones(arm, m.roles)).size
        except RidealongError:
            _SIZE_CACHE[key] = None
        if len(_SIZE_CACHE) > 64:
            _SIZE_CACHE.clear()
    size = _SIZE_CACHE[key]
    # In metres of the world: the rest is in the armature's units (0.01 m for an FBX in cm).
    return None if size is None else size * float(np.linalg.norm(np.array(arm.matrix_world)[:3, :3], axis=0).mean())
