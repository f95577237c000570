"""What to bake: the one builder of a bake request, used by the panel, the operators, the live
preview and the command line.

A request is a `Rider` per armature (its vehicle and bone, settings, manual map, colliders) and
a frame range. What is not given is read from the rider's saved properties (``object.ridealong``),
and a vehicle that is neither given nor saved is what the rider is parented to or follows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..solver import RidealongError
from ..solver.settings import Settings, describe_fields
from . import keys
from .colliders import collection_objects

FORCE = ("user_force_x", "user_force_y", "user_force_z")  # one animatable vector property


class BakeError(RidealongError):
    """A bad bake request: the message names the object, bone, frame or setting at fault."""


@dataclass
class Rider:
    """One rider to bake: its armature; the vehicle it rides, an object or a bone of an
    armature (vehicle_bone: a car rig's body bone); its settings; an optional manual role map
    (role -> bone names) that replaces the automatic mapping; colliders: objects the body is
    kept out of (see colliders.py for what each becomes); allow_partial: bake a mapping that
    lacks roles the settings need (see rig_mapping.required_roles) instead of refusing it;
    reduce: the keys' tolerance in degrees (channels.reduced_frames), None for a key per frame;
    layer: bake a correction on an NLA track combined with the authored action, which stays the
    active action (edit.py), instead of an action that replaces it; loop: the range is one cycle
    of a repeating ride, baked as its periodic solution with cyclic keys (solver/loop.py);
    onto: where the keys go (controls.py): "controls" keys the controls the deform bones follow and
    mutes nothing, "deform" keys the deform bones and mutes what drives them; None chooses
    (controls.uses_controls)."""

    armature: object
    vehicle: object = None
    settings: Settings = field(default_factory=Settings)
    manual_map: dict | None = None
    vehicle_bone: str | None = None
    colliders: tuple = ()
    allow_partial: bool = False
    reduce: float | None = None
    layer: bool = False
    loop: bool = False
    onto: str | None = None  # "controls" or "deform"; None: controls where the rider is animated through them


def default_vehicle(armature):
    """(object, bone name or None) the rider rides by default: the bone it is parented to
    (parent type Bone) or follows by a Child Of constraint, else the object it is parented to
    or follows; (None, None) when there is none."""
    if armature.parent is not None and armature.parent_type == "BONE" and armature.parent_bone:
        return armature.parent, armature.parent_bone
    for c in armature.constraints:
        if c.type == "CHILD_OF" and not c.mute and c.influence > 0 and c.target is not None:
            bone = c.subtarget if c.target.type == "ARMATURE" and c.subtarget else None
            return c.target, bone
    if armature.parent is not None:
        return armature.parent, None
    return None, None


def vehicle_label(vehicle, bone=None) -> str:
    return f"{vehicle.name!r} bone {bone!r}" if bone else repr(vehicle.name)


def _props(arm):
    return getattr(arm, "ridealong", None) if getattr(arm, "type", None) == "ARMATURE" else None


def vehicle_of(arm, vehicle=None, vehicle_bone=None):
    """(object, bone name or None) the rider's bake uses: the one given (with the bone the
    rider is parented to on it, when none is given), else the one saved on the rider, else
    what it is parented to or follows."""
    props = _props(arm)
    if vehicle is not None:
        parent, parent_bone = default_vehicle(arm) if props is not None else (None, None)
        if vehicle_bone is None and parent == vehicle:
            vehicle_bone = parent_bone  # a car rig: the body bone the rider is parented to
        return vehicle, vehicle_bone
    if props is not None and props.vehicle is not None:
        return props.vehicle, vehicle_bone or props.vehicle_bone or None
    veh, bone = default_vehicle(arm) if props is not None else (None, None)
    return veh, vehicle_bone or bone


def to_settings(props) -> Settings:
    """The solver's Settings from a rider's properties (the user force at the current frame).
    A keyed setting (KEYABLE, with an F-curve on the rider) is sampled at every frame by the
    bake (sampling.sample_steps) and given to the solver as a curve; here it takes its first
    key's value, so that the Settings do not change as the animation plays (the live preview
    compares them)."""
    keyed = _keyed_values(props)
    values = {}
    for f in describe_fields():
        name = f["name"]
        if name in FORCE:
            values[name] = _decimal(props.user_force[FORCE.index(name)])
        elif name in keyed:
            values[name] = keyed[name]
        else:
            v = getattr(props, name)
            values[name] = _decimal(v) if f["type"] == "float" else v
    return Settings(**values)


def _keyed_values(props) -> dict:
    """{keyable setting: its first key's value} of the settings keyed on the rider's action."""
    obj = getattr(props, "id_data", None)
    if obj is None or obj.animation_data is None:
        return {}
    action, slot = keys.assigned(obj)
    curves = keys.fcurves_of(action, slot) if action is not None else []
    if not len(curves):
        return {}
    out = {}
    for f in describe_fields():
        if not f["keyable"]:
            continue
        fc = curves.find("ridealong." + f["name"])
        scale = 1.0
        if fc is None and f["unit"] == "deg":  # keyed through the panel's angle proxy, in radians
            fc, scale = curves.find("ridealong." + f["name"] + "_angle"), 180.0 / math.pi
        if fc is not None and len(fc.keyframe_points):
            out[f["name"]] = min(max(_decimal(scale * fc.keyframe_points[0].co.y), f["min"]), f["max"])
    return out


def _decimal(v) -> float:
    """Blender keeps float properties in single precision; 7 significant digits give back the
    value that was typed (0.05, not 0.0500000007), so a saved default equals Settings()'s."""
    return float(f"{float(v):.7g}")


def manual_map(props):
    """role -> bones (in the list's order) of the manual mapping, or None when it is off or
    empty. A role may have several entries: a spine or neck of several bones, split limbs."""
    if not props.use_manual_map or not len(props.roles):
        return None
    out = {}
    for r in props.roles:
        if r.bone:
            out.setdefault(r.role, []).append(r.bone)
    return out or None


def colliders_of(arm) -> tuple:
    """The objects of the rider's saved collider collection (none when it has no collection)."""
    props = _props(arm)
    coll = props.colliders if props is not None else None
    return () if coll is None else tuple(collection_objects(coll))


def reduce_of(props):
    """The keys' tolerance in degrees that a rider's saved properties ask for, or None."""
    if props is None or not props.reduce_keys:
        return None
    return _decimal(math.degrees(props.reduce_tolerance))


def rider_request(
    arm,
    vehicle=None,
    vehicle_bone=None,
    settings=None,
    manual=None,
    colliders=None,
    partial=False,
    reduce=None,
    layer=None,
    loop=None,
    onto=None,
):
    """The Rider of an armature: what is given, the rest from its saved properties (reduce: 0
    for a key per frame whatever the rider's saved choice, None for that choice; layer: None for
    the saved choice; loop and onto likewise)."""
    props = _props(arm)
    veh, bone = vehicle_of(arm, vehicle, vehicle_bone)
    if settings is None:
        settings = to_settings(props) if props is not None else Settings()
    if manual is None and props is not None:
        manual = manual_map(props)
    if colliders is None:
        colliders = colliders_of(arm)
    partial = bool(partial or (props is not None and props.allow_partial))
    if reduce is None:
        reduce = reduce_of(props)
    if layer is None:
        layer = bool(props is not None and props.bake_layer)
    if loop is None:
        loop = bool(props is not None and props.bake_loop)
    if onto is None and props is not None and props.bake_onto != "AUTO":
        onto = props.bake_onto.lower()
    return Rider(
        arm, veh, settings, manual, bone, tuple(colliders), partial, reduce or None, bool(layer), bool(loop), onto
    )


def request_of(arm):
    """(Rider, frame start, frame end) that Bake makes of a rider's saved properties; the
    frames None for the scene's range."""
    props = arm.ridealong
    start, end = (None, None) if props.use_scene_range else (props.frame_start, props.frame_end)
    return rider_request(arm), start, end
