"""Blender objects as collision shapes (the solver's collide.Collider).

What an object becomes:
- an Empty shown as a Cube is a box of its display size, one shown as a Sphere a sphere;
- any object with geometry (mesh, curve, text, surface, metaball) is a box fitted to its
  bounding box in its own axes; a flat one (a plane, a panel) is a box of no thickness, solid
  from both sides;
- the custom property `ridealong_shape` on the object chooses another fit: "box", "sphere"
  (the bounding box's largest half extent), "capsule" (along the bounding box's longest axis,
  as thick as the larger of the other two) or "plane" (the bounding box's top face, solid for
  PLANE_DEPTH below it: a floor, a bed, a wall you only meet from one side).

The shape follows the object's evaluated world matrix at every frame (location and rotation may
be animated, a door that opens); its size comes from the object's scale at the first frame, and
a scale that changes during the shot is refused. Objects deformed by or parented to the rider
cannot be colliders (the rider's own mesh would hold it in place).
"""

from __future__ import annotations

import bpy
import numpy as np

from ..solver.collide import KINDS as SHAPES
from ..solver.collide import Collider
from ..solver.errors import RidealongError

PROPERTY = "ridealong_shape"
_GEOMETRY = {"MESH", "CURVE", "SURFACE", "FONT", "META", "CURVES", "POINTCLOUD", "VOLUME"}


class ColliderError(RidealongError):
    """An object that cannot be a collider, or a name that names none."""


def collection_objects(collection) -> list:
    """The objects of a collection and its children, in name order, once each."""
    return sorted(set(collection.all_objects), key=lambda o: o.name)


def find(names, scene=None) -> list:
    """Objects named by `names` (object or collection names); ColliderError names an unknown one."""
    out = []
    for name in names:
        obj = bpy.data.objects.get(name)
        coll = bpy.data.collections.get(name)
        if obj is not None:
            out.append(obj)
        elif coll is not None:
            objs = collection_objects(coll)
            if not objs:
                raise ColliderError(f"the collider collection {name!r} holds no object")
            out += objs
        else:
            raise ColliderError(f"no object or collection named {name!r} (for --colliders)")
    seen, unique = set(), []
    for o in out:
        if o.name not in seen:
            seen.add(o.name)
            unique.append(o)
    return unique


def fit(obj, rider, depsgraph):
    """(shape, lo, hi) of an object as a collider: the shape it makes (one of SHAPES) and the
    corners of its box in the object's own space (before its scale). ColliderError says why
    an object cannot be one."""
    if obj == rider:
        raise ColliderError(f"the rider {rider.name!r} cannot be its own collider")
    if _belongs_to(obj, rider):
        raise ColliderError(
            f"{obj.name!r} moves with the rider {rider.name!r} (parented to it or deformed by it): "
            "it cannot be a collider"
        )
    wanted = obj.get(PROPERTY)
    if wanted is not None and str(wanted).lower() not in SHAPES:
        raise ColliderError(f"{obj.name!r} has {PROPERTY} = {wanted!r}; it must be one of {', '.join(SHAPES)}")
    wanted = str(wanted).lower() if wanted is not None else None
    if obj.type == "EMPTY":
        size = float(obj.empty_display_size)
        shape = {"CUBE": "box", "SPHERE": "sphere"}.get(obj.empty_display_type)
        if shape is None:
            raise ColliderError(
                f"the empty {obj.name!r} is shown as {obj.empty_display_type.replace('_', ' ').title()}: "
                "a collider empty must be shown as a Cube (a box) or a Sphere"
            )
        if size <= 0:
            raise ColliderError(f"the empty {obj.name!r} has a display size of 0: it cannot be a collider")
        return wanted or shape, np.full(3, -size), np.full(3, size)
    if obj.type in _GEOMETRY:
        corners = np.array([tuple(c) for c in obj.evaluated_get(depsgraph).bound_box], float)
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        if not np.isfinite(lo).all() or (hi - lo).max() <= 0:
            raise ColliderError(f"{obj.name!r} has no extent (an empty mesh?): it cannot be a collider")
        return wanted or "box", lo, hi
    raise ColliderError(
        f"{obj.name!r} is a {obj.type.lower()} object: a collider is a mesh (or other geometry) "
        "or an empty shown as a Cube or a Sphere"
    )


def _belongs_to(obj, rider) -> bool:
    p = obj.parent
    while p is not None:
        if p == rider:
            return True
        p = p.parent
    return any(m.type == "ARMATURE" and m.object == rider for m in getattr(obj, "modifiers", ()))


def tracks(fitted, matrices) -> tuple:
    """The solver's Colliders. fitted: [(object, shape, lo, hi)] (see fit); matrices: (F, C, 4, 4)
    the objects' evaluated world matrices at the frames."""
    out = []
    for c, (obj, shape, lo, hi) in enumerate(fitted):
        m = np.asarray(matrices[:, c], float)
        axes = np.linalg.norm(m[:, :3, :3], axis=1)  # (F, 3): the object's scale along its axes
        scale = axes[0]
        if (scale < 1e-9).any():
            raise ColliderError(f"the collider {obj.name!r} is scaled to zero")
        if np.abs(axes / scale - 1.0).max() > 1e-3:
            raise ColliderError(
                f"the collider {obj.name!r} changes its scale during the shot: only its location and "
                "rotation may be animated"
            )
        rot = m[:, :3, :3] / axes[:, None, :]
        flip = np.linalg.det(rot) < 0
        rot[flip, :, 0] *= -1.0  # mirrored: the shapes are symmetric, their axes need not be
        half = (np.asarray(hi) - np.asarray(lo)) / 2 * scale
        centre = (m @ np.append((np.asarray(hi) + np.asarray(lo)) / 2, 1.0))[:, :3]
        if shape == "box":
            kind, size = "box", tuple(float(v) for v in half)
        elif shape == "sphere":
            kind, size = "sphere", (float(half.max()),)
        elif shape == "plane":
            centre = centre + rot[:, :, 2] * half[2]  # its top face
            kind, size = "plane", (float(half[0]), float(half[1]))
        else:
            axis = int(np.argmax(half))
            radius = float(np.delete(half, axis).max())
            rot = rot[:, :, [(axis + 1) % 3, (axis + 2) % 3, axis]]  # its Z along the longest axis
            kind, size = "capsule", (radius, float(max(half[axis] - radius, 0.0)))
        rigid = np.zeros_like(m)
        rigid[:, :3, :3], rigid[:, :3, 3], rigid[:, 3, 3] = rot, centre, 1.0
        out.append(Collider(obj.name, kind, size, rigid))
    return tuple(out)
