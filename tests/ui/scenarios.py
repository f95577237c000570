"""Scenarios run in a windowed Blender by tests/ui (conftest.scenario): each is a generator that
acts as a user does (keys through Blender's event simulation, menu search, playback) and records
what the user would see, for the test to assert on. Started as

    blender --enable-event-simulate [FILE] --python tests/ui/scenarios.py -- NAME RESULT.json ARGS...
"""

import hashlib
import importlib
import os
import sys
import time

import bpy
import window as w  # tests/ui is on Blender's path: see conftest.scenario and scripts/ui_pictures.py

MODULE = "bl_ext.user_default.ridealong"


def ext(sub=""):
    return importlib.import_module(MODULE + (("." + sub) if sub else ""))


def rider_active(name="rider"):
    """Make the rider the active, selected object, in Object Mode, as a click in the outliner
    does."""
    if bpy.context.object is not None and bpy.context.object.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    arm = bpy.data.objects[name]
    for o in bpy.context.view_layer.objects:
        o.select_set(o is arm)
    bpy.context.view_layer.objects.active = arm
    return arm


def sidebar(category="Ridealong"):
    """The 3D View's sidebar shown (N) and on a tab, reached as a user can: Ctrl+wheel over the
    sidebar steps through its tabs."""
    space = w.area("VIEW_3D").spaces.active
    for _ in range(3):
        if space.show_region_ui and w.region("VIEW_3D", "UI").width > 1:
            break
        w.hover("VIEW_3D")
        yield
        w.key("N")
        yield 0.3
    for wheel in ("WHEELDOWNMOUSE",) * 15 + ("WHEELUPMOUSE",) * 30:  # the tabs do not wrap round
        if w.region("VIEW_3D", "UI").active_panel_category == category:
            return
        w.hover("VIEW_3D", "UI", top=True)
        yield
        w.key(wheel, ctrl=True)
        yield
    r = w.region("VIEW_3D", "UI")
    raise RuntimeError(
        f"no sidebar tab {category!r} in {bpy.data.filepath}: at {r.active_panel_category!r} "
        f"(sidebar {space.show_region_ui}, {r.width}x{r.height})"
    )


def dismiss_autorun_warning():
    """A file with a registered text script (Rigify's rig_ui.py) opens behind Blender's warning
    that auto-run is disabled: Esc answers it with Ignore, as a user may."""
    if any(t.use_module for t in bpy.data.texts):
        w.hover("VIEW_3D")
        yield
        w.key("ESC")
        yield 0.2


def open_file(path):
    bpy.ops.wm.open_mainfile(filepath=path)
    yield 0.2
    yield from dismiss_autorun_warning()


def menu_search(text):
    """F3, type, Enter: the first menu entry that matches runs, as it runs from its menu."""
    w.hover("VIEW_3D")
    yield
    w.key("F3")
    yield 0.3
    w.type_text(text)
    yield 0.5
    w.key("RET")


def watch_bake():
    """Record the bake's progress as the operator sees it: every (fraction, stage) its steps yield,
    with the time, wrapped around the installed extension's bake_steps."""
    bake_mod = ext("blender.bake")
    seen = []
    original = bake_mod.bake_steps

    def bake_steps(*a, **k):
        gen = original(*a, **k)
        try:
            while True:
                item = next(gen)
                seen.append((time.perf_counter(), item[0], item[1]))
                yield item
        except StopIteration as done:
            return done.value
        finally:
            gen.close()

    bake_mod.bake_steps = bake_steps
    return seen


def file_bytes(path):
    """Save a copy, uncompressed (so that the test can read its blocks); its md5."""
    bpy.ops.wm.save_as_mainfile(filepath=path, copy=True, compress=False)
    with open(path, "rb") as fh:
        return hashlib.md5(fh.read()).hexdigest()


def scrubbed():
    """The scene as a user has it once Blender evaluated it (a frame forward and back): a
    sample's script stored 0.0 where the evaluated animation gives -0.0."""
    scene = bpy.context.scene
    f = scene.frame_current
    scene.frame_set(f + 1)
    scene.frame_set(f)


def baked_state(arm_name="rider"):
    """What the user sees of the rider's animation: the active action, its keys, every action."""
    arm = bpy.data.objects[arm_name]
    act = arm.animation_data.action if arm.animation_data else None
    keys = ext("blender.keys")
    curves = list(keys.fcurves_of(act)) if act is not None else []
    total = sum(len(c.keyframe_points) for c in curves)
    return {
        "action": act.name if act else None,
        "keys": total,
        "actions": sorted(a.name for a in bpy.data.actions),
        "tracks": [t.name for t in arm.animation_data.nla_tracks] if arm.animation_data else [],
    }


def pose_at(arm, frame):
    """Every pose bone's world matrix at a frame, flat."""
    bpy.context.scene.frame_set(frame)
    mw = arm.matrix_world
    return [round(v, 6) for pb in arm.pose.bones for row in (mw @ pb.matrix) for v in row]


# ---- scenarios ----------------------------------------------------------------------------------


def panels(r, *files):
    """Every sample's riders, active in turn with the Ridealong tab shown and every panel open:
    what each panel's draw did (calls and errors) per rider."""
    from bpy.types import Panel

    mod = ext("blender.panels")
    record = {}

    def wrap(cls, attr):
        fn = getattr(cls, attr)

        def drawn(self, context):
            key = f"{cls.__name__}.{attr}"
            entry = record.setdefault(key, {"calls": 0, "errors": []})
            entry["calls"] += 1
            try:
                return fn(self, context)
            except Exception as e:
                entry["errors"].append(f"{type(e).__name__}: {e}")
                raise

        setattr(cls, attr, drawn)

    classes = [c for c in mod.CLASSES if issubclass(c, Panel)]
    for c in classes:
        # Open every panel (a closed panel draws its header only): registered again without
        # DEFAULT_CLOSED, which only sets how a panel starts.
        bpy.utils.unregister_class(c)
        c.bl_options = set(getattr(c, "bl_options", set())) - {"DEFAULT_CLOSED"}
        wrap(c, "draw")
        if hasattr(c, "draw_header"):
            wrap(c, "draw_header")
        bpy.utils.register_class(c)
    r["riders"] = {}
    for path in files:
        yield from open_file(path)
        for arm in [o for o in bpy.data.objects if o.type == "ARMATURE" and o.ridealong.vehicle is not None] or [
            o for o in bpy.data.objects if o.type == "ARMATURE" and o.name.startswith("rider")
        ]:
            record.clear()
            rider_active(arm.name)
            yield from sidebar()
            yield 0.3
            w.area("VIEW_3D").tag_redraw()
            yield 0.3
            r["riders"][f"{os.path.basename(path)}:{arm.name}"] = {k: dict(v) for k, v in record.items()}
    r["panels"] = [c.__name__ for c in classes]


def bake(r, shot_png=""):
    """Bake Ride through the menu search, as a user starts it: does it run modally, with
    progress, and what does the user see at the end."""
    rider_active()
    yield from sidebar()
    seen = watch_bake()
    r["before"] = baked_state()
    yield 0.3
    yield from menu_search("bake ride")
    # The window's own turns while the bake runs: a timer of ours fires only between the modal
    # operator's events, so turns that fall between its first and last step show it is modal.
    turns = []

    def done():
        turns.append((time.perf_counter(), seen[-1][1] if seen else None))
        if shot_png and not getattr(done, "shot", False) and seen and 0.2 < seen[-1][1] < 0.9:
            os.system(f"import -window root {shot_png}")
            done.shot = True
        return bool(seen) and baked_state()["action"] != r["before"]["action"]

    yield w.until(done, 120, "the bake to end")
    first, last = seen[0][0], seen[-1][0]
    inside = [f for t, f in turns if first < t < last]
    r["turns_while_running"] = len(inside)
    r["progress_seen_while_running"] = sorted({round(f, 3) for f in inside if f is not None})
    r["progress"] = [(round(t - first, 3), round(f, 4), s) for t, f, s in seen]
    yield 0.5  # the operator reports on its last event, after the keys are in
    r["after"] = baked_state()
    r["reports"] = w.reports()


def esc(r, before_path, after_path):
    """Start Bake Ride, press Esc once it has made progress: the saved file before and after."""
    rider_active()
    yield from sidebar()
    scrubbed()
    yield 0.2
    r["before_md5"] = file_bytes(before_path)
    r["before"] = baked_state()
    seen = watch_bake()
    yield from menu_search("bake ride")
    yield w.until(lambda: seen and seen[-1][1] > 0.05, 30, "the bake to make progress")
    r["progress_at_esc"] = seen[-1][1]
    w.key("ESC")
    yield 0.5
    n = len(seen)
    yield 0.5
    r["steps_after_esc"] = len(seen) - n
    r["after"] = baked_state()
    r["after_md5"] = file_bytes(after_path)
    r["reports"] = w.reports()


def undo(r):
    """Bake Ride, then Ctrl+Z and Ctrl+Shift+Z as a user presses them."""
    rider_active()
    yield 0.2
    r["before"] = baked_state()
    yield from menu_search("bake ride")
    yield w.until(lambda: baked_state()["action"] != r["before"]["action"], 120, "the bake to end")
    yield 0.3
    r["baked"] = baked_state()
    w.hover("VIEW_3D")
    w.key("Z", ctrl=True)
    yield 0.5
    r["undone"] = baked_state()
    w.key("Z", ctrl=True, shift=True)
    yield 0.5
    r["redone"] = baked_state()


def preview_state(arm):
    """The rider's preview as the panel shows it: on or off, its phase and status line."""
    pv = ext("blender.preview")
    p = pv.get(arm)
    return {"on": pv.is_on(arm), "phase": p.phase if p else None, "status": p.status() if p else None}


def bone_matrices(arm):
    """Every pose bone's matrix as evaluated now, flat."""
    return [v for pb in arm.pose.bones for row in pb.matrix for v in row]


def start_preview(r, arm, key="phases"):
    """Live Preview from the menu search; its phases as the panel shows them, until it shows."""
    seen = r.setdefault(key, [])

    def showing():
        st = preview_state(arm)
        if not seen or seen[-1][1:] != [st["phase"], st["status"]]:
            seen.append([round(time.perf_counter(), 3), st["phase"], st["status"]])
        return st["on"] and st["phase"] == "showing"

    yield from menu_search("ridealong live preview")
    yield w.until(showing, 180, "the preview to show")


def preview(r, saved_path):
    """The live preview as a user meets it: turned on from the menu search, its phases, frames
    stepped with the arrow keys against a bake of the same frames, then the file saved with the
    preview on and opened again."""
    arm = rider_active()
    yield from sidebar()
    scene = bpy.context.scene
    start = scene.frame_current
    yield from start_preview(r, arm)
    # Scrubbing: Right arrow, as a user steps through frames; the pose shown at each.
    shown = {}
    w.hover("VIEW_3D")
    for _ in range(6):
        w.key("RIGHT_ARROW")
        yield 0.2
        yield w.until(lambda: preview_state(arm)["phase"] == "showing", 30, "the preview after a frame step")
        shown[scene.frame_current] = bone_matrices(arm)
    r["frames_stepped"] = sorted(shown)
    r["preview_track"] = [t.name for t in arm.animation_data.nla_tracks]
    # Saved with the preview on: the session keeps showing it, the file opens with the authored pose.
    authored = arm.animation_data.action.name
    p = ext("blender.preview").get(arm)
    n = len(p.history)
    bpy.ops.wm.save_as_mainfile(filepath=saved_path, copy=True)
    yield 0.3
    yield w.until(lambda: preview_state(arm)["phase"] == "showing", 60, "the preview after saving")
    r["after_save"] = preview_state(arm)
    r["phases_after_save"] = list(p.history)[n:]
    r["authored"] = authored
    # The same frames baked: what the preview showed is what a bake keys.
    yield from _bake_shown(r, arm, shown)
    scene.frame_set(start)
    name = arm.name
    yield from open_file(saved_path)
    arm = bpy.data.objects[name]
    ad = arm.animation_data
    r["reopened"] = {
        "action": ad.action.name if ad.action else None,
        "influence": ad.action_influence,
        "tracks": [t.name for t in ad.nla_tracks],
        "preview_actions": [a.name for a in bpy.data.actions if a.get(ext("blender.preview").ACTION_TAG) is not None],
        "preview": preview_state(arm),
    }


def _field_under(prop, x_share=0.7, step=6):
    """The pointer moved down the sidebar until it is over a field of the rider's settings, as a
    user looks for it: at each place Ctrl+Shift+C (Copy Data Path) says what is under it."""
    wm = bpy.context.window_manager
    reg = w.region("VIEW_3D", "UI")
    x = reg.x + int(reg.width * x_share)
    for y in range(reg.y + reg.height - 40, reg.y + 10, -step):
        w.window().event_simulate(type="MOUSEMOVE", value="NOTHING", x=x, y=y)
        w.hover.at = (x, y)
        yield
        wm.clipboard = ""
        w.key("C", ctrl=True, shift=True)
        yield
        if wm.clipboard.endswith("ridealong." + prop):
            return (x, y)
    raise RuntimeError(f"no field of {prop!r} in the sidebar")


def key_setting(r, prop="stiffness_arms", first=1, at=20, value=0.6):
    """The live preview on; a setting keyed in the panel as a user keys it (I over the field at
    frame `first`, the value changed and I again at frame `at`); the frames stepped with the arrow
    keys: the preview sweeps again and shows the keyed setting, as a bake of it does."""
    arm = rider_active()
    scene = bpy.context.scene
    scene.frame_set(first)
    yield from sidebar()
    yield from start_preview(r, arm)
    p = ext("blender.preview").get(arm)
    n = len(p.history)
    frames = list(range(at - 3, at + 9, 2))
    plain = {}
    for f in frames:
        scene.frame_set(f)
        plain[f] = bone_matrices(arm)
    scene.frame_set(first)
    yield 0.2
    r["field"] = yield from _field_under(prop)
    w.key("I")
    yield 0.3
    scene.frame_set(at)
    yield 0.2
    # The key made the preview sweep again; an edit of a keyed setting that is not keyed yet is
    # lost when the frame changes (the sweep steps through frames): a user waits for it to show.
    yield w.until(lambda: preview_state(arm)["phase"] == "showing", 120, "the preview after the first key")
    # The new value typed into the field (Enter edits it as text), then I over it again.
    w.key("RET")
    yield 0.1
    w.key("A", ctrl=True)
    w.type_text(str(value))
    w.key("RET")
    yield 0.1
    r["typed"] = getattr(arm.ridealong, prop)
    w.key("I")
    yield 0.3
    keys = ext("blender.keys")
    r["keyed"] = [
        [float(k.co[0]), float(k.co[1])]
        for fc in keys.fcurves_of(*keys.assigned(arm))
        if fc.data_path == "ridealong." + prop
        for k in fc.keyframe_points
    ]
    r["reports"] = w.reports()
    # Scrubbing back over the key with the arrow keys.
    scene.frame_set(frames[0] - 1)
    w.hover("VIEW_3D")
    shown = {}
    for _ in range(frames[-1] - frames[0] + 1):
        w.key("RIGHT_ARROW")
        yield 0.1
        yield w.until(lambda: preview_state(arm)["phase"] == "showing", 120, "the preview after the key")
        if scene.frame_current in plain:
            shown[scene.frame_current] = bone_matrices(arm)
    r["phases_after_key"] = [h for h in list(p.history)[n:]]
    r["preview"] = preview_state(arm)
    r["shown_frames"] = sorted(shown)
    r["before_key"] = max(abs(a - b) for f in shown if f < at for a, b in zip(shown[f], plain[f]))
    r["after_key"] = max(abs(a - b) for f in shown if f > at + 2 for a, b in zip(shown[f], plain[f]))
    yield from _bake_shown(r, arm, shown)


def _bake_shown(r, arm, shown):
    """The preview turned off and the frames it showed baked: r["bake"], the operator's result,
    and r["largest_difference"], the farthest a bone's matrix of the bake is from the preview's."""
    scene = bpy.context.scene
    bpy.ops.ridealong.preview(mode="OFF")
    yield 0.2
    with bpy.context.temp_override(window=w.window(), area=w.area("VIEW_3D")):
        r["bake"] = sorted(bpy.ops.ridealong.bake("EXEC_DEFAULT"))
    baked = {}
    for f in shown:
        scene.frame_set(f)
        baked[f] = bone_matrices(arm)
    r["largest_difference"] = max(abs(a - b) for f in shown for a, b in zip(shown[f], baked[f]))


def playback_fps(r, seconds, rounds):
    """Frames per second of playback (Space, as the user plays) with the preview off and on,
    alternated `rounds` times, each for `seconds`."""
    arm = rider_active()
    scene = bpy.context.scene
    stamps = []

    def count(_scene, *_a):
        stamps.append(time.perf_counter())

    bpy.app.handlers.frame_change_post.append(count)
    r["fps"] = {"off": [], "on": []}
    for i in range(2 * int(rounds)):
        mode = ("off", "on")[i % 2]
        if mode == "on":
            yield from start_preview(r, arm, "phases_" + str(i))
        elif preview_state(arm)["on"]:
            bpy.ops.ridealong.preview(mode="OFF")
        scene.frame_set(scene.frame_start)
        yield 0.5
        w.hover("VIEW_3D")
        w.key("SPACE")
        yield w.until(lambda: bpy.context.screen.is_animation_playing, 10, "playback to start")
        stamps.clear()
        yield float(seconds)
        n, t = len(stamps), stamps[-1] - stamps[0] if len(stamps) > 1 else 0.0
        w.key("SPACE")
        yield w.until(lambda: not bpy.context.screen.is_animation_playing, 10, "playback to stop")
        r["fps"][mode].append(round((n - 1) / t, 3) if t else 0.0)
        r.setdefault("states", []).append(preview_state(arm))
    bpy.app.handlers.frame_change_post.remove(count)


def extension_toggle(r):
    """Disable the extension in Preferences with the preview on, and enable it again: what is
    left in Blender, and whether Bake Ride works after."""
    arm = rider_active()
    yield from start_preview(r, arm)
    r["tracks_on"] = [t.name for t in arm.animation_data.nla_tracks]
    bpy.ops.preferences.addon_disable(module=MODULE)
    yield 0.3
    arm = bpy.data.objects["rider"]
    r["disabled"] = {
        "classes": [n for n in dir(bpy.types) if n.startswith("RIDEALONG_")],
        "tracks": [t.name for t in arm.animation_data.nla_tracks],
        "action": arm.animation_data.action.name,
        "influence": arm.animation_data.action_influence,
    }
    bpy.ops.preferences.addon_enable(module=MODULE)
    yield 0.3
    arm = rider_active()
    yield from sidebar()
    r["enabled_classes"] = sorted(n for n in dir(bpy.types) if n.startswith("RIDEALONG_PT"))
    before = baked_state()
    yield from menu_search("bake ride")
    yield w.until(lambda: baked_state()["action"] != before["action"], 120, "the bake after enabling")
    r["baked_after"] = baked_state()


def autokey_while_playing(r, bone="upper_arm.L"):
    """Preview on, auto-keying on; in Pose Mode a bone is turned (R 15 Enter) while the shot plays
    (Space), then playback stops (Space): where the key went."""
    arm = rider_active()
    yield from start_preview(r, arm)
    scene = bpy.context.scene
    scene.tool_settings.use_keyframe_insert_auto = True
    authored = arm.animation_data.action
    path = f'pose.bones["{bone}"].rotation_quaternion'
    ext_keys = ext("blender.keys")

    def keyed_frames():
        return sorted(
            {float(k.co[0]) for fc in ext_keys.fcurves_of(authored) if fc.data_path == path for k in fc.keyframe_points}
        )

    r["before"] = keyed_frames()
    w.hover("VIEW_3D")
    yield
    w.key("TAB", ctrl=True)  # Pose Mode
    yield w.until(lambda: bpy.context.mode == "POSE", 10, "Pose Mode")
    pb = arm.pose.bones[bone]
    for other in arm.pose.bones:
        if hasattr(other, "select"):
            other.select = other == pb
        else:
            other.bone.select = other == pb
    arm.data.bones.active = pb.bone
    yield 0.2
    w.key("SPACE")
    yield w.until(lambda: bpy.context.screen.is_animation_playing, 10, "playback")
    yield 0.6
    w.key("R")
    yield 0.2
    w.type_text("15")
    yield 0.1
    w.key("RET")
    yield 0.3
    r["keyed_at"] = scene.frame_current
    w.key("SPACE")
    yield w.until(lambda: not bpy.context.screen.is_animation_playing, 10, "playback to stop")
    yield 0.5
    r["after"] = keyed_frames()
    r["preview"] = preview_state(arm)
    r["note"] = ext("blender.preview").get(arm).note
    r["active_is_authored"] = arm.animation_data.action == authored


def _drawn():
    """The window drawn now, as it is (a status bar's new text is otherwise drawn only once the
    events in hand are handled)."""
    with bpy.context.temp_override(window=w.window()):
        bpy.ops.wm.redraw_timer(type="DRAW_WIN_SWAP", iterations=1)


def _status_strip(path):
    """The status bar's left half (its text) of a full screenshot, as raw RGB bytes."""
    win = w.window()
    height = round(20 * bpy.context.preferences.system.ui_scale)  # the status bar: one widget unit
    raw = path + ".strip.rgb"
    os.system(f"convert {path} -crop {win.width // 2}x{height}+0+{win.height - height} +repage rgb:{raw}")
    with open(raw, "rb") as fh:
        data = fh.read()
    os.remove(raw)
    return data


def _shot(path, region=None, scale=None, keep_full=False):
    """A screenshot of the virtual display, cropped to a region of the window (x, y, w, h in the
    window's own coordinates, y up) when given, scaled by `scale` percent when given; keep_full:
    the uncropped screenshot is left at PATH.full.png."""
    full = path + ".full.png"
    _drawn()
    os.system(f"import -window root {full}")
    if keep_full:
        os.system(f"cp {full} {full}.kept.png")
    if region is None:
        os.system(f"convert {full} -resize {scale or 100}% {path}")
        os.remove(full)
        return
    x, y, wd, ht = region
    top = w.window().height - (y + ht)
    os.system(f"convert {full} -crop {wd}x{ht}+{x}+{top} +repage {path}")
    os.remove(full)


def pictures(r, out_dir, frame="32"):
    """The README's pictures: the panel, a bake in progress, the preview on, the authored and the
    baked pose at one frame side by side (each a PNG in out_dir)."""
    os.makedirs(out_dir, exist_ok=True)
    arm = rider_active()
    yield from sidebar()
    w.hover("VIEW_3D")
    yield
    w.key("NUMPAD_0")  # through the sample's camera, which rides with the car
    yield 0.3
    scene = bpy.context.scene
    scene.frame_set(int(frame))
    yield 0.5
    ui = w.region("VIEW_3D", "UI")
    view = w.area("VIEW_3D")
    panel = os.path.join(out_dir, "panel.png")
    _shot(panel, (ui.x, ui.y + ui.height - 720, ui.width, 720), keep_full=True)
    idle = _status_strip(panel + ".full.png.kept.png")
    os.remove(panel + ".full.png.kept.png")
    seen = watch_bake()
    yield from menu_search("bake ride")

    def halfway():
        """A shot while the bake is under way, kept once its status bar shows the progress: the
        status bar's text differs from its idle one (the keymap's hints). Tried again at every
        poll while the bake runs (a redraw may not have come yet)."""
        if seen and 0.15 < seen[-1][1] < 0.95 and not getattr(halfway, "done", False):
            path = os.path.join(out_dir, "bake_in_progress.png")
            _shot(path, scale=60, keep_full=True)
            kept = path + ".full.png.kept.png"
            halfway.done = _status_strip(kept) != idle
            os.remove(kept)
        return bool(seen) and seen[-1][1] >= 1.0

    yield w.until(halfway, 120, "the bake")
    # The picture must show what its caption says.
    if not getattr(halfway, "done", False):
        raise AssertionError("bake_in_progress.png shows no progress in the status bar")
    r["progress_shown"] = True
    yield 1.0
    scene.frame_set(int(frame))
    yield 0.5
    box = (view.x, view.y, view.width - ui.width, view.height)
    _shot(os.path.join(out_dir, "after.png"), box)
    with bpy.context.temp_override(window=w.window(), area=view):
        bpy.ops.ridealong.revert()
    scene.frame_set(int(frame))
    yield 0.5
    _shot(os.path.join(out_dir, "before.png"), box)
    a, b = (os.path.join(out_dir, n) for n in ("before.png", "after.png"))
    os.system(f"convert {a} {b} +append -resize 50% {os.path.join(out_dir, 'before_after.png')}")
    os.remove(a)
    os.remove(b)
    with bpy.context.temp_override(window=w.window(), area=view):
        bpy.ops.ridealong.show_bake()
        bpy.ops.ridealong.clear()
    yield from start_preview(r, arm)
    scene.frame_set(int(frame))
    yield 0.5
    _shot(os.path.join(out_dir, "preview.png"), scale=60)
    bpy.ops.ridealong.preview(mode="OFF")
    yield 0.3
    yield from _directing_picture(arm, os.path.join(out_dir, "directing.png"))
    r["pictures"] = sorted(f for f in os.listdir(out_dir) if f.endswith(".png"))


def _button_under(command, x_share=0.3, step=6):
    """The pointer moved down the sidebar until it is over the button of an operator, as a user
    looks for it: Ctrl+C over an operator's button copies its Python command."""
    wm = bpy.context.window_manager
    reg = w.region("VIEW_3D", "UI")
    x = reg.x + int(reg.width * x_share)
    seen = []
    for y in range(reg.y + reg.height - 40, reg.y + 10, -step):
        w.window().event_simulate(type="MOUSEMOVE", value="NOTHING", x=x, y=y)
        w.hover.at = (x, y)
        yield
        wm.clipboard = ""
        w.key("C", ctrl=True)
        yield
        seen.append(wm.clipboard)
        if wm.clipboard.startswith(command):
            return (x, y)
    raise RuntimeError(f"no button of {command!r} in the sidebar: {sorted(set(seen))[:20]}")


def controls_edit(r, bone="chest", angle="20"):
    """A Rigify rider baked with the Bake Ride button (onto its controls, the default), then its
    chest control turned with R in Pose Mode at a frame of the crash: where the deform chest,
    head and arms go."""
    yield from dismiss_autorun_warning()
    arm = rider_active()
    yield from sidebar()
    r["onto"] = arm.ridealong.bake_onto
    r["muted_before"] = [f"{pb.name}: {c.name}" for pb in arm.pose.bones for c in pb.constraints if c.mute]
    r["button"] = yield from _button_under("bpy.ops.ridealong.bake(")
    x, y = r["button"]
    before_action = arm.animation_data.action.name
    w.window().event_simulate(type="LEFTMOUSE", value="PRESS", x=x, y=y)
    w.window().event_simulate(type="LEFTMOUSE", value="RELEASE", x=x, y=y)
    yield w.until(lambda: arm.animation_data.action.name != before_action, 180, "the bake")
    yield 1.0
    r["reports"] = w.reports()
    r["muted"] = [f"{pb.name}: {c.name}" for pb in arm.pose.bones for c in pb.constraints if c.mute]
    scene = bpy.context.scene
    scene.frame_set(40)
    yield 0.3
    pb = arm.pose.bones

    def pose():
        bpy.context.view_layer.update()
        return {
            n: [list(row) for row in pb[n].matrix]
            for n in (
                "DEF-spine.003",
                "DEF-spine.006",
                "DEF-shoulder.L",
                "DEF-upper_arm.L",
                "DEF-shoulder.R",
                "DEF-upper_arm.R",
                "DEF-spine",
            )
        }

    r["before"] = pose()
    w.hover("VIEW_3D")
    yield
    w.key("TAB", ctrl=True)  # Pose Mode
    yield w.until(lambda: bpy.context.mode == "POSE", 10, "Pose Mode")
    for other in pb:
        (other if hasattr(other, "select") else other.bone).select = other.name == bone
    arm.data.bones.active = arm.data.bones[bone]
    yield 0.2
    w.key("R")
    yield 0.2
    w.type_text(angle)
    yield 0.1
    w.key("RET")
    yield 0.3
    r["after"] = pose()
    r["rotation"] = list(pb[bone].rotation_quaternion)


def _camera_box(view):
    """The scene camera's frame in the 3D View (looking through it), as a window box, or None."""
    from bpy_extras.view3d_utils import location_3d_to_region_2d

    scene, region = bpy.context.scene, next(rg for rg in view.regions if rg.type == "WINDOW")
    cam = scene.camera
    if cam is None or view.spaces.active.region_3d.view_perspective != "CAMERA":
        return None
    corners = [cam.matrix_world @ v for v in cam.data.view_frame(scene=scene)]
    pts = [location_3d_to_region_2d(region, view.spaces.active.region_3d, c) for c in corners]
    if any(p is None for p in pts):
        return None
    x0, x1 = min(p.x for p in pts), max(p.x for p in pts)
    y0, y1 = min(p.y for p in pts), max(p.y for p in pts)
    x0, y0 = max(int(x0), 0), max(int(y0), 0)
    x1, y1 = min(int(x1), region.width), min(int(y1), region.height)
    return (region.x + x0, region.y + y0, x1 - x0, y1 - y0)


def _directing_picture(arm, path, frames=(20, 28, 40)):
    """The guide's picture of directing a ride: the hold of the hand nearer the camera keyed (1 to
    frame 15, 0 from 16 to 30, 1 again from 31) and baked; the rider at three frames (held, let go, held again)
    over the hold's curve in the Graph Editor (the 3D View turned into one for the shot, its
    channels filtered to the hold, the frame shown marked)."""
    scene = bpy.context.scene
    props = arm.ridealong
    # The hand nearer the camera (the other is behind the body).
    cam = scene.camera.matrix_world.translation
    side = min("LR", key=lambda s: ((arm.matrix_world @ arm.pose.bones["hand." + s].tail) - cam).length)
    name = "hold_hand_" + side.lower()
    for f, v in ((15, 1.0), (16, 0.0), (30, 0.0), (31, 1.0)):
        setattr(props, name, v)
        props.keyframe_insert(name, frame=f)
    view = w.area("VIEW_3D")
    ui = w.region("VIEW_3D", "UI")
    with bpy.context.temp_override(window=w.window(), area=view):
        bpy.ops.ridealong.bake("EXEC_DEFAULT")
    yield 0.5
    box = _camera_box(view) or (view.x, view.y, view.width - ui.width, view.height)
    parts = []
    for f in frames:
        scene.frame_set(f)
        yield 0.5
        parts.append(f"{path}.{f}.png")
        _shot(parts[-1], box)
    view.ui_type = "FCURVES"
    yield 0.3
    space = view.spaces.active
    space.dopesheet.filter_text = "hold"
    space.dopesheet.show_only_selected = False
    scene.frame_set(frames[1])
    yield 0.3
    region = next(rg for rg in view.regions if rg.type == "WINDOW")
    with bpy.context.temp_override(window=w.window(), area=view, region=region):
        bpy.ops.graph.view_all()
    yield 0.5
    graph = f"{path}.graph.png"
    _shot(graph, (view.x, view.y, view.width, view.height))
    view.ui_type = "VIEW_3D"
    yield 0.3
    row = f"{path}.row.png"
    os.system(f"convert {' '.join(parts)} +append {row}")
    os.system(f"convert {graph} -resize 50%x35% {graph}")
    os.system(f"convert {row} {graph} -resize 1800x -append -resize 960x {path}")
    for f in parts + [row, graph]:
        os.remove(f)


SCENARIOS = {
    f.__name__: f
    for f in (
        panels,
        bake,
        esc,
        undo,
        preview,
        playback_fps,
        extension_toggle,
        autokey_while_playing,
        key_setting,
        controls_edit,
        pictures,
    )
}

if __name__ == "__main__":
    argv = sys.argv[sys.argv.index("--") + 1 :]
    w.run(SCENARIOS[argv[0]], argv[1], *argv[2:])
