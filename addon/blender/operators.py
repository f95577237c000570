"""Thin operators: poll messages, progress, cancel, errors -> self.report. The work is in bake.py."""

import time

import bpy
from bl_operators.presets import AddPresetBase
from bpy.props import EnumProperty

from ..solver.errors import RidealongError
from ..solver.settings import PRESET_DOCS, PRESETS, preset
from . import bake as bake_mod
from . import preview, properties, request, rig_mapping

PRESET_SUBDIR = "ridealong"
_PRESET_ITEMS = [(n, n.replace("_", " ").title(), PRESET_DOCS[n]) for n in PRESETS]


def _poll_rider(cls, context):
    arm = properties.rider(context)
    if arm is None:
        cls.poll_message_set("Make the rider's armature the active object")
        return None
    return arm


def riders_to_bake(context):
    """The active rider, and every other selected armature that rides the same vehicle or has
    a vehicle of its own set: all baked in one frame sweep."""
    arm = properties.rider(context)
    out = [arm]
    ride = request.vehicle_of(arm)
    for obj in getattr(context, "selected_objects", []) or []:
        if obj is arm or obj.type != "ARMATURE":
            continue
        if obj.ridealong.vehicle is not None or request.vehicle_of(obj) == ride:
            out.append(obj)
    return out


def _rider_job(arm):
    return request.request_of(arm)[0]


class RIDEALONG_OT_bake(bpy.types.Operator):
    """Simulate the rider's secondary motion on the vehicle and bake it as keys; other selected
    riders of the same vehicle are baked with it in one sweep (Esc cancels)"""

    bl_idname = "ridealong.bake"
    bl_label = "Bake Ride"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        arm = _poll_rider(cls, context)
        if arm is None:
            return False
        if context.mode not in ("OBJECT", "POSE"):
            cls.poll_message_set("Switch to Object or Pose Mode to bake")
            return False
        if request.vehicle_of(arm)[0] is None:
            cls.poll_message_set("Choose the vehicle in the Ridealong panel (the rider is parented to nothing)")
            return False
        m = properties.mapping_status(arm)
        if isinstance(m, Exception):
            manual = request.manual_map(arm.ridealong)
            cls.poll_message_set(f"Fix the manual mapping: {m}" if manual else f"No body found on this rig: {m}")
            return False
        if "pelvis" not in m.found:
            cls.poll_message_set("The mapping has no pelvis: detect the mapping or map the roles by hand")
            return False
        return True

    def _start(self, context):
        _rider, start, end = request.request_of(properties.rider(context))
        return bake_mod.bake_steps(context.scene, [_rider_job(a) for a in riders_to_bake(context)], start, end)

    def _finish(self, reports):
        first = reports[0]
        who = (
            first.armature if len(reports) == 1 else f"{len(reports)} riders ({', '.join(r.armature for r in reports)})"
        )
        seconds = sum(r.seconds["total"] for r in reports)
        self.report(
            {"INFO"},
            f"Baked {first.frames} frames of {who} ({sum(r.bones_keyed for r in reports)} bones) in {seconds:.2f} s",
        )
        for r in reports:
            for w in r.warnings:
                self.report({"WARNING"}, w if len(reports) == 1 else f"{r.armature}: {w}")

    def execute(self, context):
        wm = context.window_manager
        wm.progress_begin(0, 100)
        try:
            reports = bake_mod.run_steps(self._start(context), lambda f, _stage: wm.progress_update(int(100 * f)))
            self._finish(reports)
            return {"FINISHED"}
        except RidealongError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        finally:
            wm.progress_end()

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        try:
            self._gen = self._start(context)
        except RidealongError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.01, window=context.window)
        wm.progress_begin(0, 100)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _end(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        context.workspace.status_text_set(None)

    def modal(self, context, event):
        if event.type == "ESC":
            self._gen.close()  # the bake puts everything back as it was
            self._end(context)
            self.report({"WARNING"}, "Bake cancelled; the scene is as it was")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"RUNNING_MODAL"}
        deadline = time.perf_counter() + 0.05
        try:
            while time.perf_counter() < deadline:
                fraction, stage = next(self._gen)
                context.window_manager.progress_update(int(100 * fraction))
                context.workspace.status_text_set(f"Ridealong: {stage} {100 * fraction:.0f} %  (Esc cancels)")
        except StopIteration as done:
            self._end(context)
            self._finish(done.value)
            return {"FINISHED"}
        except RidealongError as e:
            self._end(context)
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return {"RUNNING_MODAL"}


class RIDEALONG_OT_preview(bpy.types.Operator):
    """Show the simulation on the rider while scrubbing and playing, without keys (the riders
    Bake would bake); again to turn it off and show exactly what was shown before"""

    bl_idname = "ridealong.preview"
    bl_label = "Live Preview"
    bl_options = {"REGISTER"}

    mode: EnumProperty(
        name="Mode",
        items=[
            ("TOGGLE", "Toggle", "Turn the preview on, or off when it is on"),
            ("ON", "On", "Turn the preview on"),
            ("OFF", "Off", "Turn the preview off"),
        ],
        default="TOGGLE",
    )

    @classmethod
    def poll(cls, context):
        arm = _poll_rider(cls, context)
        if arm is None:
            return False
        if preview.is_on(arm):
            return True
        return RIDEALONG_OT_bake.poll(context)

    def execute(self, context):
        arm = properties.rider(context)
        on = {"ON": True, "OFF": False}.get(self.mode, not preview.is_on(arm))
        riders = riders_to_bake(context) if on else [a for a in riders_to_bake(context) if preview.is_on(a)]
        if not on:
            for a in riders:
                preview.disable(a)
            self.report({"INFO"}, f"Preview off: {', '.join(a.name for a in riders)} shows what it showed before")
            return {"FINISHED"}
        for a in riders:
            preview.enable(a, context.scene)
        if bpy.app.background or context.window is None:
            preview.work()  # headless: no timer runs the refill
            errors = [p.error for p in map(preview.get, riders) if p is not None and p.error]
            if errors:
                for e in errors:
                    self.report({"ERROR"}, e)
                return {"CANCELLED"}
        self.report({"INFO"}, f"Preview on: {', '.join(a.name for a in riders)}")
        return {"FINISHED"}

    def invoke(self, context, event):
        result = self.execute(context)
        if not bpy.app.background and context.window is not None and preview.pending():
            bpy.ops.ridealong.preview_worker("INVOKE_DEFAULT")
        return result


class RIDEALONG_OT_preview_worker(bpy.types.Operator):
    """Refill the live preview's cache a slice at a time (internal: it ends when nothing is
    left to do, so autosave is not held up)"""

    bl_idname = "ridealong.preview_worker"
    bl_label = "Ridealong Preview Worker"
    bl_options = {"INTERNAL"}

    BUDGET = 0.025  # seconds of work per timer event

    def invoke(self, context, event):
        ticket = preview.PREVIEWS.worker_start() if context.window is not None else None
        if ticket is None:  # one runs already (or no window to run in)
            return {"CANCELLED"}
        self._ticket = ticket
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.02, window=context.window)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if self._ticket.cancelled:
            self._end(context)
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        try:
            more = preview.work(self.BUDGET)
        except Exception:
            self._end(context)
            raise
        for area in context.screen.areas if context.screen else ():
            if area.type in ("VIEW_3D", "DOPESHEET_EDITOR", "TIMELINE"):
                area.tag_redraw()
        if not more:
            self._end(context)
            return {"FINISHED"}
        return {"PASS_THROUGH"}

    def cancel(self, context):
        """Blender drops the worker (a file load, its window closed): a new one is started by
        the next event that leaves work."""
        self._end(context)
        preview.PREVIEWS.post("worker_dropped", ticket=self._ticket)

    def _end(self, context):
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None
        preview.PREVIEWS.worker_end(self._ticket)


class _BakeStateOperator:
    """Revert / Show / Clear: an action on the rider's bake, allowed when `refusal` is None."""

    bl_options = {"REGISTER", "UNDO"}

    @staticmethod
    def refusal(arm):
        return None

    @staticmethod
    def act(arm):
        raise NotImplementedError

    @classmethod
    def poll(cls, context):
        arm = _poll_rider(cls, context)
        if arm is None:
            return False
        why = cls.refusal(arm)
        if why:
            cls.poll_message_set(why)
            return False
        return True

    def execute(self, context):
        arm = properties.rider(context)
        with preview.suspended([arm]):
            self.act(arm)
        return {"FINISHED"}


class RIDEALONG_OT_revert(_BakeStateOperator, bpy.types.Operator):
    """Show the authored animation again; the bake is kept (Show Bake brings it back)"""

    bl_idname = "ridealong.revert"
    bl_label = "Revert to Authored"

    @staticmethod
    def refusal(arm):
        return None if bake_mod.is_baked(arm) else "The authored animation is already shown"

    act = staticmethod(bake_mod.revert)


class RIDEALONG_OT_show_bake(_BakeStateOperator, bpy.types.Operator):
    """Show the kept bake again after a revert"""

    bl_idname = "ridealong.show_bake"
    bl_label = "Show Bake"

    @staticmethod
    def refusal(arm):
        if not bake_mod.has_bake(arm):
            return "Nothing baked on this rider yet"
        return "The bake is already shown" if bake_mod.is_baked(arm) else None

    act = staticmethod(bake_mod.show_bake)


class RIDEALONG_OT_clear(_BakeStateOperator, bpy.types.Operator):
    """Delete the bake and give the rider its authored animation back"""

    bl_idname = "ridealong.clear"
    bl_label = "Clear Bake"

    @staticmethod
    def refusal(arm):
        return None if bake_mod.has_bake(arm) else "Nothing baked on this rider"

    act = staticmethod(bake_mod.clear)


class RIDEALONG_OT_detect_mapping(bpy.types.Operator):
    """Find the body roles from the bone names (or the bone tree) and fill the role list"""

    bl_idname = "ridealong.detect_mapping"
    bl_label = "Detect Mapping"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _poll_rider(cls, context) is not None

    def execute(self, context):
        arm = properties.rider(context)
        props = arm.ridealong
        m = rig_mapping.detect(arm)
        props.roles.clear()
        for role, bones in m.found.items():
            for b in bones:
                item = props.roles.add()
                item.role, item.bone = role, b
        properties.forget_mappings()
        preview.changed(arm)
        if m.missing:
            self.report({"WARNING"}, f"{m.family}: missing " + ", ".join(m.missing))
        else:
            self.report({"INFO"}, f"{m.family}: every role found")
        return {"FINISHED"}


class RIDEALONG_OT_role_add(bpy.types.Operator):
    """Add an entry to the manual mapping (a role may have several bones: a spine, a neck, the
    halves of a split limb bone)"""

    bl_idname = "ridealong.role_add"
    bl_label = "Add Role Entry"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _poll_rider(cls, context) is not None

    def execute(self, context):
        props = properties.rider(context).ridealong
        item = props.roles.add()
        if len(props.roles) > 1:
            item.role = props.roles[min(props.active_role, len(props.roles) - 2)].role
        props.active_role = len(props.roles) - 1
        properties.forget_mappings()
        preview.changed(props.id_data)
        return {"FINISHED"}


class RIDEALONG_OT_role_remove(bpy.types.Operator):
    """Remove the selected entry of the manual mapping"""

    bl_idname = "ridealong.role_remove"
    bl_label = "Remove Role Entry"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        arm = _poll_rider(cls, context)
        if arm is None:
            return False
        if not len(arm.ridealong.roles):
            cls.poll_message_set("The manual mapping is empty")
            return False
        return True

    def execute(self, context):
        props = properties.rider(context).ridealong
        props.roles.remove(min(props.active_role, len(props.roles) - 1))
        props.active_role = max(0, min(props.active_role, len(props.roles) - 1))
        properties.forget_mappings()
        preview.changed(props.id_data)
        return {"FINISHED"}


class RIDEALONG_OT_apply_preset(bpy.types.Operator):
    """Set every Ridealong setting of the rider to a shipped preset"""

    bl_idname = "ridealong.apply_preset"
    bl_label = "Apply Preset"
    bl_options = {"REGISTER", "UNDO"}

    name: EnumProperty(name="Preset", items=_PRESET_ITEMS)

    @classmethod
    def poll(cls, context):
        return _poll_rider(cls, context) is not None

    def execute(self, context):
        props = properties.rider(context).ridealong
        properties.set_from_settings(props, preset(self.name))
        props.preset_name = self.name
        return {"FINISHED"}


class RIDEALONG_MT_presets(bpy.types.Menu):
    """Shipped presets, then the user's own (saved with Blender's preset system)"""

    bl_label = "Ridealong Presets"
    preset_subdir = PRESET_SUBDIR
    preset_operator = "script.execute_preset"

    def draw(self, context):
        layout = self.layout
        for n in PRESETS:
            if n != "default":
                layout.operator(RIDEALONG_OT_apply_preset.bl_idname, text=n.replace("_", " ").title()).name = n
        paths = bpy.utils.preset_paths(PRESET_SUBDIR)
        if paths:
            layout.separator()
            self.path_menu(
                paths,
                self.preset_operator,
                props_default={"menu_idname": self.bl_idname},
                filter_ext=lambda ext: ext.lower() == ".py",
            )


def _preset_values():
    names = [
        n
        for n in properties.RIDEALONG_PG_settings.__annotations__
        if n
        not in (
            "vehicle",
            "vehicle_bone",
            "roles",
            "active_role",
            "use_scene_range",
            "frame_start",
            "frame_end",
            "use_manual_map",
            "preset_name",
            # what a bake writes, not how the rider moves (and a loop is the shot's range)
            "bake_layer",
            "bake_loop",
            "bake_onto",
            "reduce_keys",
            "reduce_tolerance",
        )
        and not n.endswith("_angle")  # the angle proxies: their settings are saved in degrees
    ]
    return ["props." + n for n in names]


class RIDEALONG_OT_preset_add(AddPresetBase, bpy.types.Operator):
    """Save the rider's Ridealong settings as a preset, or remove the chosen one"""

    bl_idname = "ridealong.preset_add"
    bl_label = "Add Ridealong Preset"
    preset_menu = "RIDEALONG_MT_presets"
    preset_subdir = PRESET_SUBDIR
    preset_defines = ["props = bpy.context.active_object.ridealong"]
    preset_values = _preset_values()


CLASSES = (
    RIDEALONG_OT_bake,
    RIDEALONG_OT_preview,
    RIDEALONG_OT_preview_worker,
    RIDEALONG_OT_revert,
    RIDEALONG_OT_show_bake,
    RIDEALONG_OT_clear,
    RIDEALONG_OT_detect_mapping,
    RIDEALONG_OT_role_add,
    RIDEALONG_OT_role_remove,
    RIDEALONG_OT_apply_preset,
    RIDEALONG_MT_presets,
    RIDEALONG_OT_preset_add,
)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
    properties.forget_mappings()
