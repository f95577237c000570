"""Blender's handlers for the preview: each only posts what happened to the owner
(owner.PREVIEWS), which decides; and the timeline's bar of simulated frames."""

from __future__ import annotations

import bpy
from bpy.app.handlers import persistent

from .owner import PREVIEWS


def _post(kind):
    @persistent
    def handler(*_args):
        PREVIEWS.post(kind)

    handler.__name__ = f"ridealong_preview_{kind}"
    return handler


@persistent
def on_depsgraph(scene, depsgraph):
    """The updates Blender reports, as plain tuples: ("action", original action), ("object",
    session_uid, transform updated, geometry updated), ("scene",) for a scene, a collection
    or an armature's data."""
    if not PREVIEWS.riders:
        return
    updates = []
    for u in depsgraph.updates:
        idd = u.id
        if isinstance(idd, bpy.types.Action):
            updates.append(("action", idd.original))
        elif isinstance(idd, bpy.types.Object):
            updates.append(("object", idd.original.session_uid, u.is_updated_transform, u.is_updated_geometry))
        elif isinstance(idd, (bpy.types.Scene, bpy.types.Collection, bpy.types.Armature)):
            updates.append(("scene",))
    PREVIEWS.post("evaluated", updates=tuple(updates))


HANDLERS = (
    ("depsgraph_update_post", on_depsgraph),
    ("save_pre", _post("saving")),
    ("save_post", _post("saved")),
    ("load_pre", _post("loading")),
    ("load_post", _post("loaded")),
    ("undo_pre", _post("undoing")),
    ("redo_pre", _post("undoing")),
    ("undo_post", _post("undone")),
    ("redo_post", _post("undone")),
    ("animation_playback_pre", _post("playing")),
    ("animation_playback_post", _post("stopped")),
    ("render_init", _post("rendering")),
    ("render_complete", _post("rendered")),
    ("render_cancel", _post("rendered")),
)


def draw_timeline():
    """The simulated frames as a bar along the bottom of the timeline and the dope sheet."""
    if not PREVIEWS.riders:
        return
    context = bpy.context
    region = context.region
    scene = context.scene
    bars = []
    for p in PREVIEWS.riders.values():
        if p.scene_name != scene.name or p.frames is None:
            continue
        start, end, _fps = p.frames
        upto = end if p.task is None else start + (end - start) * p.progress
        bars.append((start, upto, (0.3, 0.8, 0.4, 0.9) if p.valid() else (0.9, 0.6, 0.2, 0.9)))
    if not bars:
        return
    import gpu
    from gpu_extras.batch import batch_for_shader

    shader = gpu.shader.from_builtin("UNIFORM_COLOR")
    v2d = region.view2d
    for start, upto, color in bars:
        x0 = v2d.view_to_region(start - 0.5, 0, clip=False)[0]
        x1 = v2d.view_to_region(upto + 0.5, 0, clip=False)[0]
        verts = ((x0, 2), (x1, 2), (x1, 6), (x0, 6))
        batch = batch_for_shader(shader, "TRIS", {"pos": verts}, indices=((0, 1, 2), (0, 2, 3)))
        shader.uniform_float("color", color)
        batch.draw(shader)


def register():
    for name, fn in HANDLERS:
        getattr(bpy.app.handlers, name).append(fn)
    if not bpy.app.background:
        PREVIEWS.draw = bpy.types.SpaceDopeSheetEditor.draw_handler_add(draw_timeline, (), "WINDOW", "POST_PIXEL")


def unregister():
    PREVIEWS.post("shutdown")
    for name, fn in HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        if fn in handlers:
            handlers.remove(fn)
    if PREVIEWS.draw is not None:
        bpy.types.SpaceDopeSheetEditor.draw_handler_remove(PREVIEWS.draw, "WINDOW")
        PREVIEWS.draw = None
    if PREVIEWS.kick is not None and bpy.app.timers.is_registered(PREVIEWS.kick):
        bpy.app.timers.unregister(PREVIEWS.kick)
    PREVIEWS.kick = None
