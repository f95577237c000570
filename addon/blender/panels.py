"""Draw code only: the Ridealong tab of the 3D View sidebar and the Pose menu entries."""

import textwrap

import bpy

from ..solver import collide
from . import bake as bake_mod
from . import keys, preview, properties, request, rig_mapping

CONTACT_ROLES = ("hand.L", "hand.R", "foot.L", "foot.R", "pelvis")


class _Base:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Ridealong"

    @classmethod
    def poll(cls, context):
        return properties.rider(context) is not None


class RIDEALONG_PT_main(_Base, bpy.types.Panel):
    bl_label = "Ridealong"

    @classmethod
    def poll(cls, context):
        return True

    def draw(self, context):
        layout = self.layout
        arm = properties.rider(context)
        if arm is None:
            layout.label(text="Make the rider's armature active", icon="INFO")
            return
        props = arm.ridealong
        layout.label(text=arm.name, icon="ARMATURE_DATA")
        layout.prop(props, "vehicle")
        if props.vehicle is not None and props.vehicle.type == "ARMATURE":
            layout.prop_search(props, "vehicle_bone", props.vehicle.data, "bones", text="Bone")
        elif props.vehicle is None:
            obj, bone = request.vehicle_of(arm)
            if obj is not None:
                layout.label(text=f"Rides its parent: {obj.name}" + (f", bone {bone}" if bone else ""), icon="INFO")
        row = layout.row(align=True)
        row.prop(props, "use_scene_range")
        if not props.use_scene_range:
            row.prop(props, "frame_start")
            row.prop(props, "frame_end")
        row = layout.row(align=True)
        row.menu("RIDEALONG_MT_presets", text=props.preset_name.replace("_", " ").title())
        row.operator("ridealong.preset_add", text="", icon="ADD")
        row.operator("ridealong.preset_add", text="", icon="REMOVE").remove_active = True
        row = layout.row(align=True)
        row.prop(props, "bake_layer")
        row.prop(props, "bake_loop")
        split = layout.split(factor=0.4)
        split.label(text="Bake Onto")
        split.prop(props, "bake_onto", text="")
        row = layout.row(align=True)
        row.prop(props, "amount", slider=True)
        row = layout.row(align=True)
        row.prop(props, "reduce_keys")
        sub = row.row(align=True)
        sub.active = props.reduce_keys
        sub.prop(props, "reduce_tolerance", text="")
        row = layout.row(align=True)
        row.operator("ridealong.bake", icon="RENDER_ANIMATION")
        on = preview.is_on(arm)
        row.operator("ridealong.preview", text="Preview", icon="PLAY", depress=on)
        if on:
            _draw_preview(layout, preview.get(arm))
        # Short words: at the default sidebar width the operators' full names are cut.
        row = layout.row(align=True)
        row.operator("ridealong.revert", text="Revert", icon="LOOP_BACK")
        row.operator("ridealong.show_bake", text="Show", icon="HIDE_OFF")
        row.operator("ridealong.clear", text="Clear", icon="TRASH")
        if bake_mod.is_baked(arm):
            layout.label(text=f"Showing the bake: {keys.assigned(arm)[0].name}", icon="CHECKMARK")
        elif bake_mod.has_bake(arm):
            layout.label(text="Showing the authored animation (a bake is kept)", icon="ACTION")
        else:
            layout.label(text="Not baked yet", icon="ACTION")


def _draw_preview(layout, p):
    """The preview's state: its progress while it refills, what is wrong when it stopped, and a
    warning that does not stop it."""
    if p.error:
        box = layout.box()
        box.alert = True
        box.label(text=p.status(), icon="ERROR")
    elif p.task is not None:
        layout.progress(factor=p.progress, type="BAR", text=p.status())
    else:
        layout.label(text=p.status(), icon="CHECKMARK" if p.valid() else "TIME")
    if p.note:
        box = layout.box()
        box.alert = True
        for i, line in enumerate(textwrap.wrap(p.note, 48)):
            box.label(text=line, icon="ERROR" if i == 0 else "BLANK1")


class RIDEALONG_PT_stiffness(_Base, bpy.types.Panel):
    bl_label = "Stiffness"
    bl_parent_id = "RIDEALONG_PT_main"

    def draw(self, context):
        props = properties.rider(context).ridealong
        col = self.layout.column(align=True)
        for region in ("pelvis", "spine", "neck_head", "arms", "legs"):
            col.prop(props, "stiffness_" + region, text=region.replace("_", " and ").title(), slider=True)
        self.layout.prop(props, "lateral_sway")
        self.layout.prop(props, "sized_tone")


class RIDEALONG_PT_parts(_Base, bpy.types.Panel):
    bl_label = "Amount per Part"
    bl_parent_id = "RIDEALONG_PT_main"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        props = properties.rider(context).ridealong
        col = self.layout.column(align=True)
        for part in ("spine", "neck_head", "arms", "legs"):
            col.prop(props, "amount_" + part, text=part.replace("_", " and ").title(), slider=True)


class _Toggled(_Base):
    """A section switched on and off by a checkbox in its header (the `toggle` setting)."""

    bl_parent_id = "RIDEALONG_PT_main"
    toggle = ""

    def draw_header(self, context):
        self.layout.prop(properties.rider(context).ridealong, self.toggle, text="")

    def column(self, context):
        props = properties.rider(context).ridealong
        col = self.layout.column()
        col.active = getattr(props, self.toggle)
        return props, col


class RIDEALONG_PT_calm(_Toggled, bpy.types.Panel):
    bl_label = "Oscillation Removal"
    toggle = "calm_enabled"

    def draw(self, context):
        props, col = self.column(context)
        col.prop(props, "calm_stiffness", slider=True)
        col.prop(props, "calm_sigma")
        col.prop(props, "accel_smoothing")


class RIDEALONG_PT_balance(_Toggled, bpy.types.Panel):
    bl_label = "Balance"
    toggle = "balance_enabled"

    def draw(self, context):
        props, col = self.column(context)
        col.row().prop(props, "balance_mode", expand=True)
        col.prop(props, "lean_into_acceleration", slider=True)
        col.prop(props, "balance_reaction_time")
        col.prop(props, properties.angle_name("balance_max_lean"))
        if props.balance_mode == "STANDING":
            # What the feet can hold, and what happens to the rest of the pull.
            sub = col.column(align=True)
            sub.prop(props, "balance_limit")
            sub.prop(props, "unbalanced_response")
            sub.prop(props, "unbalanced_recovery_time")
        col.prop(props, "head_level", slider=True)
        col.prop(props, "head_level_reaction_time")
        split = col.split(factor=0.4)  # an enum's label and menu share a row: the label was cut
        split.label(text="Reference")
        split.prop(props, "balance_reference", text="")
        col.prop(props, "com_weight", slider=True)


class RIDEALONG_PT_contacts(_Base, bpy.types.Panel):
    bl_label = "Contacts"
    bl_parent_id = "RIDEALONG_PT_main"

    def draw(self, context):
        arm = properties.rider(context)
        props = arm.ridealong
        layout = self.layout
        for part, pin in (("hands", "pin_hands"), ("feet", "pin_feet"), ("pelvis", "pin_pelvis")):
            row = layout.row(align=True)
            row.prop(props, "contact_" + part, text=part.title())
            sub = row.row(align=True)
            sub.active = getattr(props, "contact_" + part)
            sub.prop(props, pin, text="Pin", slider=True)
        # Each hand's and foot's hold (keyable: let go and grab again over the shot).
        col = layout.column(align=True)
        for part, names in (("hands", ("hold_hand_l", "hold_hand_r")), ("feet", ("hold_foot_l", "hold_foot_r"))):
            row = col.row(align=True)
            row.active = getattr(props, "contact_" + part)
            for name, side in zip(names, ("Left", "Right")):
                row.prop(props, name, text=f"Hold {side} {part[:-1].title()}", slider=True)
        col.prop(props, "hold_blend_time")
        layout.prop(props, "tether_radius")
        m = properties.mapping_status(arm)
        if isinstance(m, Exception):
            return
        box = layout.box()
        for role in CONTACT_ROLES:
            row = box.row()
            row.label(text=role)
            entry = next((r for r in props.roles if r.role == role), None) if props.use_manual_map else None
            if entry is not None:
                row.prop_search(entry, "bone", arm.data, "bones", text="")
            else:
                bones = m.found.get(role)
                row.alert = not bones
                row.label(text=bones[0] if bones else "not found")
        if not props.use_manual_map:
            box.label(text="Turn on Manual Mapping to choose other bones", icon="INFO")


class RIDEALONG_PT_colliders(_Base, bpy.types.Panel):
    bl_label = "Colliders"
    bl_parent_id = "RIDEALONG_PT_main"

    def draw(self, context):
        arm = properties.rider(context)
        props = arm.ridealong
        layout = self.layout
        layout.prop(props, "colliders", text="")
        objs = request.colliders_of(arm)
        if props.colliders is not None:
            layout.label(text=f"{len(objs)} object(s) in the collection", icon="MESH_CUBE")
        col = layout.column(align=True)
        col.active = props.colliders is not None
        col.prop(props, "collision_friction", slider=True)
        size = properties.body_size(arm)
        settings = request.to_settings(props)
        box = col.box()
        box.label(text="Collision radius")
        for region, role in (
            ("pelvis", "pelvis"),
            ("spine", "spine"),
            ("neck_head", "head"),
            ("arms", "upper_arm"),
            ("legs", "thigh"),
        ):
            row = box.row(align=True)
            row.prop(props, "collision_" + region, text=region.replace("_", " and ").title())
            r = collide.radius(role, size, settings) if size else None
            row.label(text=f"{role.replace('_', ' ')} {r * 100:.1f} cm" if r is not None else "")


class RIDEALONG_UL_roles(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        row = layout.row(align=True)
        row.prop(item, "role", text="")
        row.prop_search(item, "bone", context.active_object.data, "bones", text="")


class RIDEALONG_PT_mapping(_Base, bpy.types.Panel):
    bl_label = "Mapping"
    bl_parent_id = "RIDEALONG_PT_main"

    def draw(self, context):
        arm = properties.rider(context)
        props = arm.ridealong
        layout = self.layout
        m = properties.mapping_status(arm)
        if isinstance(m, Exception):
            row = layout.row()
            row.alert = True
            row.label(text=str(m), icon="ERROR")
        else:
            layout.label(
                text=f"{m.family}: {sum(1 for r in m.roles if r)} bones simulated",
                icon="CHECKMARK" if not m.missing else "INFO",
            )
            if m.missing:
                col = layout.column(align=True)
                col.alert = True
                for role in m.missing:
                    col.label(text=f"{role} not found", icon="ERROR")
                layout.label(text="Detect Mapping, then map the missing roles by hand")
            lacking = [r for r in rig_mapping.required_roles(request.to_settings(props)) if r not in m.found]
            if lacking:
                row = layout.row()
                row.alert = not props.allow_partial
                row.label(
                    text=("Bakes without " if props.allow_partial else "Bake refused: lacks ") + ", ".join(lacking),
                    icon="INFO" if props.allow_partial else "ERROR",
                )
                layout.prop(props, "allow_partial")
        row = layout.row(align=True)
        row.operator("ridealong.detect_mapping", icon="VIEWZOOM")
        row.prop(props, "use_manual_map")
        if props.use_manual_map:
            row = layout.row()
            row.template_list("RIDEALONG_UL_roles", "", props, "roles", props, "active_role", rows=4)
            col = row.column(align=True)
            col.operator("ridealong.role_add", text="", icon="ADD")
            col.operator("ridealong.role_remove", text="", icon="REMOVE")


class RIDEALONG_PT_advanced(_Base, bpy.types.Panel):
    bl_label = "Advanced"
    bl_parent_id = "RIDEALONG_PT_main"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        props = properties.rider(context).ridealong
        layout = self.layout
        layout.use_property_split = True
        col = layout.column(heading="Solver")
        for name in (
            "solver_rate",
            "fabrik_iterations",
            "fabrik_tolerance",
            "preroll_frames",
            "cut_distance",
            "cut_angle",
        ):
            col.prop(props, properties.angle_name(name))
        col = layout.column(heading="Forces")
        for name in ("gravity_scale", "body_mass", "user_force"):
            col.prop(props, name)
        col = layout.column(heading="Joint limits")
        col.prop(props, "joint_limits")
        sub = col.column()
        sub.active = props.joint_limits
        for name in ("cone_spine", "cone_neck", "cone_limb", "cone_extremity", "hinge_max", "hinge_twist"):
            sub.prop(props, properties.angle_name(name))
        col = layout.column(heading="Balance solve")
        for name in ("balance_damping", "balance_iterations", "posture_weight", "balance_max_shift"):
            col.prop(props, name)


def draw_menu(self, context):
    """Ridealong's entries at the bottom of the Pose menu and of Object > Animation, so that Bake
    Ride is in the menu search (F3) in either mode."""
    layout = self.layout
    layout.separator()
    layout.operator("ridealong.bake", icon="RENDER_ANIMATION")
    layout.operator("ridealong.preview", text="Ridealong Live Preview", icon="PLAY")
    layout.operator("ridealong.revert")
    layout.operator("ridealong.clear")


_MENUS = ("VIEW3D_MT_pose", "VIEW3D_MT_object_animation")


CLASSES = (
    RIDEALONG_PT_main,
    RIDEALONG_PT_stiffness,
    RIDEALONG_PT_calm,
    RIDEALONG_PT_balance,
    RIDEALONG_PT_parts,
    RIDEALONG_PT_contacts,
    RIDEALONG_PT_colliders,
    RIDEALONG_UL_roles,
    RIDEALONG_PT_mapping,
    RIDEALONG_PT_advanced,
)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    for m in _MENUS:
        getattr(bpy.types, m).append(draw_menu)


def unregister():
    for m in _MENUS:
        getattr(bpy.types, m).remove(draw_menu)
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
