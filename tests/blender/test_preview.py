"""The live preview (preview.py): the simulation shown as a temporary action on an NLA strip of its
own (the active action while playing), work() its refill (what the UI's modal timer calls), as
the bpy module fires no timers."""

import os
from dataclasses import replace

import bpy
import numpy as np
import pytest

import addon
from addon.blender import bake as bake_mod
from addon.blender import keys, preview, record
from addon.blender.operators import _rider_job

from .conftest import ROOT, fresh_scene
from .helpers import action_keys

SAMPLES = os.path.join(ROOT, "blend_samples")


@pytest.fixture
def registered(fresh):
    addon.register()
    yield
    addon.unregister()


def _open(name, rider="rider"):
    bpy.ops.wm.open_mainfile(filepath=os.path.join(SAMPLES, name + ".blend"))
    arm = bpy.data.objects[rider]
    for obj in bpy.context.view_layer.objects:
        obj.select_set(False)
    arm.select_set(True)
    bpy.context.view_layer.objects.active = arm
    return bpy.context.scene, arm


def _pose(arm, frames):
    """(F, B, 16) evaluated armature-space bone matrices at each frame, as Blender shows them."""
    scene = bpy.context.scene
    out = []
    for f in frames:
        scene.frame_set(int(f))
        ev = arm.evaluated_get(bpy.context.evaluated_depsgraph_get())
        buf = np.empty(16 * len(ev.pose.bones), dtype=np.float32)
        ev.pose.bones.foreach_get("matrix", buf)
        out.append(buf.reshape(-1, 16))
    return np.array(out)


def _state(arm):
    """What the preview must give back: the pose channels and the constraints' mute flags."""
    chans = {}
    for attr, n in (("location", 3), ("rotation_quaternion", 4), ("rotation_euler", 3), ("scale", 3)):
        buf = np.empty(n * len(arm.pose.bones), dtype=np.float32)
        arm.pose.bones.foreach_get(attr, buf)
        chans[attr] = buf
    mutes = [(pb.name, c.name, c.mute) for pb in arm.pose.bones for c in pb.constraints]
    action = keys.assigned(arm)[0]
    ad = arm.animation_data
    nla = (
        None
        if ad is None
        else (ad.action_influence, [(t.name, [s.action.name for s in t.strips]) for t in ad.nla_tracks])
    )
    leftovers = [a.name for a in bpy.data.actions if a.get(preview.ACTION_TAG) is not None and a.users == 0]
    return chans, (mutes, nla, leftovers), action.name if action is not None else None


def _same_state(a, b):
    assert a[1] == b[1] and a[2] == b[2]
    for k in a[0]:
        np.testing.assert_array_equal(a[0][k], b[0][k])


def _handler(name):
    """The preview's handler Blender calls for this event."""
    return next(fn for n, fn in preview.handlers.HANDLERS if n == name)


def _same_keys(got, want):
    assert got.keys() == want.keys()
    for k in got:
        np.testing.assert_array_equal(got[k], want[k])


def _frames(scene, step=1):
    return list(range(scene.frame_start, scene.frame_end + 1, step))


@pytest.mark.parametrize("sample", ["car_crash", "rigify_driver"])
def test_preview_shows_the_bake_and_off_restores_the_authored_pose(registered, sample):
    scene, arm = _open(sample)
    frames = _frames(scene, 3 if sample == "rigify_driver" else 1)
    scene.frame_set(frames[0])
    before = _state(arm)
    authored = _pose(arm, frames)

    assert bpy.ops.ridealong.preview() == {"FINISHED"}
    assert preview.get(arm).valid()
    shown = _pose(arm, frames)
    assert np.abs(shown - authored).max() > 1e-3  # it shows something else than the authored pose
    assert not any(a.get(bake_mod.BAKED_TAG) for a in bpy.data.actions)  # and keys nothing

    assert bpy.ops.ridealong.preview() == {"FINISHED"}  # off
    assert not preview.is_on(arm) and preview.MARK not in arm
    np.testing.assert_array_equal(_pose(arm, frames), authored)
    scene.frame_set(frames[0])
    _same_state(_state(arm), before)

    (rep,) = bake_mod.bake(scene, [_rider_job(arm)])  # a fresh bake of the same settings
    baked = _pose(arm, frames)
    if rep.onto == "deform":
        assert np.abs(shown - baked).max() <= 1e-6
    else:
        # Onto the controls (the Rigify rider): the preview shows the deform bones as the
        # simulation puts them, and the controls' keys put them there within controls.LIMIT.
        deform = [i for i, b in enumerate(arm.data.bones) if b.use_deform]
        heads = np.abs(shown[:, deform][..., 12:15] - baked[:, deform][..., 12:15]).max()
        assert heads <= 2e-3, f"the bake's deform bones are {heads * 1000:.2f} mm off the preview"
        bake_mod.revert(arm)
        bake_mod.bake(scene, [replace(_rider_job(arm), onto="deform")])
        assert np.abs(shown - _pose(arm, frames)).max() <= 1e-6, "the preview is not the deform bake"


def test_bake_from_the_cache_gives_the_keys_of_a_fresh_bake_bit_for_bit(registered):
    scene, arm = _open("car_crash")
    arm.ridealong.stiffness_spine = 0.07
    fresh = bake_mod.bake(scene, [_rider_job(arm)])[0]
    assert not any("live preview" in w for w in fresh.warnings)
    fresh_keys = action_keys(arm.animation_data.action)
    bake_mod.clear(arm)

    bpy.ops.ridealong.preview()
    cached = bake_mod.bake(scene, [_rider_job(arm)])[0]
    assert any("live preview" in w for w in cached.warnings), cached.warnings  # not simulated again
    assert cached.solver == fresh.solver | {k: cached.solver[k] for k in cached.solver if k.startswith("seconds")}
    _same_keys(action_keys(arm.animation_data.action), fresh_keys)
    assert preview.is_on(arm)  # the preview is back on after the bake
    p = preview.get(arm)
    kept = p.inputs
    preview.work()
    assert p.valid() and p.inputs is kept  # and did not sweep again: nothing it uses changed
    # A changed setting is not taken from the cache: the bake samples the authored animation
    # (the preview is not shown meanwhile) and simulates it.
    arm.ridealong.stiffness_spine = 0.2
    again = bake_mod.bake(scene, [_rider_job(arm)])[0]
    assert not any("live preview" in w for w in again.warnings)
    again_keys = action_keys(arm.animation_data.action)
    preview.disable(arm)
    bake_mod.clear(arm)
    bake_mod.bake(scene, [_rider_job(arm)])
    _same_keys(again_keys, action_keys(arm.animation_data.action))


def _previewed():
    """The crash sample with its preview on: (scene, rider, frames, the pose shown, preview)."""
    scene, arm = _open("car_crash")
    frames = _frames(scene, 4)
    bpy.ops.ridealong.preview()
    return scene, arm, frames, _pose(arm, frames), preview.get(arm)


def _is_the_bake(scene, arm, frames, shown):
    """The pose shown equals a fresh bake's of the same settings, with the preview off."""
    preview.disable(arm)
    bake_mod.bake(scene, [_rider_job(arm)])
    assert np.abs(shown - _pose(arm, frames)).max() <= 1e-6


def test_a_stiffness_change_refills_the_cache_in_steps_and_changes_the_pose(registered):
    scene, arm, frames, first, p = _previewed()

    here = frames[len(frames) // 2]
    scene.frame_set(here)
    arm.ridealong.stiffness_spine = 0.5
    arm.ridealong.stiffness_neck_head = 0.5
    assert not p.valid()
    calls, progress = 0, []
    while preview.work(0.0):  # the smallest slices the worker can be given
        calls += 1
        progress.append(p.progress)
    assert p.valid() and calls > 10, calls
    assert progress == sorted(progress)
    assert not p.sweeps  # only the solver ran again: the sampled inputs were kept
    # The frame on screen shows the new simulation at once, without a frame change.
    now = _evaluated(arm)
    second = _pose(arm, frames)
    np.testing.assert_array_equal(now, second[frames.index(here)])
    assert np.abs(second - first).max() > 1e-3

    # Again: the same curves are keyed, so the action shown is rewritten in place (no curve
    # added, no relations rebuilt), and the frame on screen shows it.
    kept = p.action
    scene.frame_set(here)
    arm.ridealong.stiffness_spine = 0.8
    while preview.work(0.0):
        bpy.context.view_layer.update()  # the UI evaluates the scene between timer events
    assert p.valid() and p.action == kept
    assert p.note is None  # its own rewrite is not taken for the animator's keys
    now = _evaluated(arm)
    third = _pose(arm, frames)
    np.testing.assert_array_equal(now, third[frames.index(here)])
    assert np.abs(third - second).max() > 1e-3
    _is_the_bake(scene, arm, frames, third)


def test_the_scene_evaluated_between_the_worker_steps_is_not_taken_for_an_edit(registered, monkeypatch):
    """In the UI Blender evaluates the scene after a setting changes and between timer events:
    a refill must not start again for that, nor sweep the inputs for a setting alone, while a
    real edit of the rider still sweeps them."""
    scene, arm = _open("car_crash")
    frames = _frames(scene, 6)
    bpy.ops.ridealong.preview()
    p = preview.get(arm)
    starts = []
    start = preview.PREVIEWS._start
    monkeypatch.setattr(
        preview.PREVIEWS,
        "_start",
        lambda p_, gen, sweeps, target: (starts.append(sweeps), start(p_, gen, sweeps, target)),
    )

    def ui_work():
        for _ in range(5000):
            if not preview.work(0.0):
                return
            bpy.context.view_layer.update()
        raise AssertionError("the refill does not end")

    preview.PREVIEWS.post("evaluated", updates=(("object", arm.session_uid, True, False),))  # an edit of the rider
    ui_work()
    assert starts == [True] and p.valid()
    kept, starts[:] = p.inputs, []
    for value in (0.5, 0.8):
        arm.ridealong.stiffness_spine = value
        bpy.context.view_layer.update()  # the UI evaluates the change at once
        ui_work()
    assert starts == [False, False] and p.inputs is kept and p.valid() and p.note is None

    starts[:] = []
    arm.location.z += 0.002  # the rider moved on its seat: what it rides from changed
    bpy.context.view_layer.update()
    ui_work()
    assert starts == [True] and p.inputs is not kept
    _is_the_bake(scene, arm, frames, _pose(arm, frames))


def _evaluated(arm):
    """(B, 16) evaluated bone matrices now, with no frame change."""
    ev = arm.evaluated_get(bpy.context.evaluated_depsgraph_get())
    now = np.empty(16 * len(ev.pose.bones), dtype=np.float32)
    ev.pose.bones.foreach_get("matrix", now)
    return now.reshape(-1, 16)


def _shown_way(arm, p):
    """How the rider shows the preview: 'active' (its action is the active action), 'strip'
    (on its NLA track, under the authored action, whose curves of the bones shown are muted),
    or None."""
    ad = arm.animation_data
    track = ad.nla_tracks.get(preview.TRACK)
    if ad.action == p.action and track is None and ad.action_influence == 1.0:
        return "active"
    if track is not None and track.strips[0].action == p.action and ad.action != p.action:
        return "strip" if ad.action_influence == 1.0 else None
    return None


def test_a_setting_and_a_bone_can_be_keyed_while_the_preview_shows(registered):
    """Blender refuses keys in an action at influence 0 ("Due to the NLA stack setup"): the
    preview keeps the authored action at full influence above its strip, with the curves of the
    bones it shows muted, so a keyed setting and a new key of a bone go in, and turning the
    preview off unmutes every curve it muted (and only those), their keys untouched."""
    scene, arm = _open("car_crash")
    authored = arm.animation_data.action
    mutes = {(fc.data_path, fc.array_index): fc.mute for fc in keys.fcurves_of(*keys.assigned(arm))}
    bpy.ops.ridealong.preview()
    while preview.work():
        pass
    assert arm.animation_data.nla_tracks.get(preview.TRACK) is not None
    arm.ridealong.stiffness_arms = 0.5
    assert arm.ridealong.keyframe_insert("stiffness_arms", frame=10)
    pb = arm.pose.bones["spine.004"]
    assert pb.keyframe_insert("rotation_quaternion", frame=12)
    preview.disable(arm)
    assert arm.animation_data.action == authored
    got = {(fc.data_path, fc.array_index): fc.mute for fc in keys.fcurves_of(*keys.assigned(arm))}
    assert {k: v for k, v in got.items() if k in mutes} == mutes
    assert ("ridealong.stiffness_arms", 0) in got


def test_playback_shows_the_action_as_the_active_one_and_stopping_puts_the_strip_back(registered, tmp_path):
    scene, arm = _open("car_crash")
    frames = _frames(scene, 4)
    scene.frame_set(frames[0])
    before = _state(arm)
    authored = arm.animation_data.action
    bpy.ops.ridealong.preview()
    p = preview.get(arm)
    stopped = _pose(arm, frames)
    assert _shown_way(arm, p) == "strip"

    _handler("animation_playback_pre")(scene, None)  # what Blender calls when playback starts
    assert _shown_way(arm, p) == "active"
    assert keys.assigned(arm)[0] == authored  # what the add-on (and its panel) sees
    assert bake_mod.authored_of(arm)[0] == authored
    playing = _pose(arm, frames)
    assert np.abs(playing - stopped).max() <= 1e-6

    # A setting changed while it plays: the refill shows its new action the same way.
    arm.ridealong.stiffness_spine = 0.5
    preview.work()
    assert p.valid() and not p.sweeps  # only simulated again: the authored action was seen
    assert _shown_way(arm, p) == "active"
    assert [a for a in bpy.data.actions if a.get(preview.ACTION_TAG) is not None] == [p.action]
    changed = _pose(arm, frames)
    assert np.abs(changed - playing).max() > 1e-3

    # A key set while it plays goes into the preview's action: the authored one is untouched
    # until playback stops (the preview's own rewrites above set no note).
    assert p.note is None
    authored_keys = action_keys(authored)
    arm.pose.bones["spine"].keyframe_insert("rotation_quaternion", frame=frames[1])
    bpy.context.view_layer.update()
    _same_keys(action_keys(authored), authored_keys)

    # Saved while it plays: the file has the authored action and no preview state.
    path = str(tmp_path / "playing.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path, copy=True)
    assert _shown_way(arm, p) == "active"

    _handler("animation_playback_post")(scene, None)
    assert _shown_way(arm, p) == "strip" and arm.animation_data.action == authored
    after = action_keys(authored)
    moved = [k for k in after if k not in authored_keys or not np.array_equal(after[k], authored_keys[k])]
    assert moved and all('"spine"' in k[0] for k in moved), moved  # the key moved into it
    preview.work()  # the authored animation changed: refilled
    assert p.valid()
    _handler("animation_playback_pre")(scene, None)
    assert bpy.ops.ridealong.preview() == {"FINISHED"}  # off while it plays
    scene.frame_set(frames[0])
    _same_state(_state(arm), before)
    assert arm.animation_data.action == authored and record.PREVIEW_AUTHORED not in arm
    _handler("animation_playback_post")(scene, None)

    name = authored.name
    bpy.ops.wm.open_mainfile(filepath=path)
    rider = bpy.data.objects["rider"]
    assert preview.MARK not in rider and rider.animation_data.action.name == name
    assert not [a.name for a in bpy.data.actions if a.get(preview.ACTION_TAG) is not None]


def test_a_file_autosaved_while_playing_opens_with_the_authored_action(registered, tmp_path):
    """Autosave calls no save handlers: the file holds the preview's action as the active one,
    and the authored action only through the record (which keeps it in the file)."""
    scene, arm = _open("rigify_driver")
    scene.frame_set(30)
    before = _state(arm)
    authored = arm.animation_data.action.name
    bpy.ops.ridealong.preview()
    _handler("animation_playback_pre")(scene, None)
    assert arm.animation_data.action.get(preview.ACTION_TAG) is not None
    assert bpy.data.actions[authored].users == 1  # the record is its user now
    path = _autosave(tmp_path)
    _handler("animation_playback_post")(scene, None)
    bpy.ops.wm.open_mainfile(filepath=path)
    rider = bpy.data.objects["rider"]
    assert preview.MARK not in rider and record.PREVIEW_AUTHORED not in rider
    assert not [a.name for a in bpy.data.actions if a.get(preview.ACTION_TAG) is not None]
    _same_state(_state(rider), before)
    assert rider.animation_data.action.name == authored


def test_an_edit_of_the_vehicle_animation_sweeps_the_inputs_again(registered):
    scene, arm, frames, first, p = _previewed()
    car = bpy.data.objects["car"]
    for fc in keys.fcurves_of(car.animation_data.action):
        if fc.data_path == "location" and fc.array_index == 1:
            for kp in fc.keyframe_points:  # the crash comes later: the stop is softer
                kp.co.y *= 0.5
                kp.handle_left.y *= 0.5
                kp.handle_right.y *= 0.5
            fc.update()
    bpy.context.view_layer.update()
    assert not p.valid()
    preview.work()
    assert p.valid()
    second = _pose(arm, frames)
    assert np.abs(second - first).max() > 1e-3
    _is_the_bake(scene, arm, frames, second)


def test_a_saved_file_has_no_preview_state(registered, tmp_path):
    scene, arm = _open("rigify_driver")
    scene.frame_set(40)
    plain = str(tmp_path / "plain.blend")
    bpy.ops.wm.save_as_mainfile(filepath=plain, copy=True)
    bpy.ops.ridealong.preview()
    scene.frame_set(40)
    shown = _pose(arm, [40])
    with_preview = str(tmp_path / "with_preview.blend")
    bpy.ops.wm.save_as_mainfile(filepath=with_preview)
    assert preview.is_on(arm) and preview.MARK in arm  # still on after the save
    np.testing.assert_array_equal(_pose(arm, [40]), shown)

    states = []
    for path in (plain, with_preview):
        bpy.ops.wm.open_mainfile(filepath=path)
        rider = bpy.data.objects["rider"]
        assert preview.MARK not in rider and not preview.is_on(rider)
        assert not [a.name for a in bpy.data.actions if a.get(preview.ACTION_TAG) is not None]
        states.append((_state(rider), _pose(rider, [40])))
    _same_state(states[1][0], states[0][0])
    np.testing.assert_array_equal(states[1][1], states[0][1])


def _autosave(tmp_path):
    """Save a copy as autosave does, calling no save handlers; returns its path."""
    path = str(tmp_path / "autosaved.blend")
    handler = _handler("save_pre")
    bpy.app.handlers.save_pre.remove(handler)
    try:
        bpy.ops.wm.save_as_mainfile(filepath=path, copy=True)
    finally:
        bpy.app.handlers.save_pre.append(handler)
    return path


def test_a_file_saved_with_the_preview_state_in_it_is_repaired_on_load(registered, tmp_path):
    """What autosave writes (it calls no save handlers): load_post gives the state back."""
    scene, arm = _open("rigify_driver")
    scene.frame_set(30)
    before = _state(arm)
    bpy.ops.ridealong.preview()
    scene.frame_set(30)
    assert any(m for _b, _c, m in _state(arm)[1][0] if m)  # the preview muted constraints
    path = _autosave(tmp_path)
    bpy.ops.wm.open_mainfile(filepath=path)
    rider = bpy.data.objects["rider"]
    assert preview.MARK not in rider
    assert not [a.name for a in bpy.data.actions if a.get(preview.ACTION_TAG) is not None]
    _same_state(_state(rider), before)


def test_deleting_the_vehicle_or_the_rider_and_switching_scenes(registered):
    scene, arm = _open("car_crash")
    frames = _frames(scene, 8)
    authored = _pose(arm, frames)
    bpy.ops.ridealong.preview()
    p = preview.get(arm)

    other = bpy.data.scenes.new("other")
    other.frame_set(5)
    win = bpy.context.window
    if win is not None:  # the bpy module may have no window to switch
        win.scene = other
        assert not preview.work()  # a refill waits for its scene
        win.scene = scene

    bpy.data.objects.remove(bpy.data.objects["car"])
    bpy.context.view_layer.update()
    preview.work()
    assert p.error and "vehicle" in p.error, p.error
    assert preview.MARK not in arm
    np.testing.assert_array_equal(_pose(arm, frames), authored)  # it shows the authored pose

    name = arm.name
    bpy.data.objects.remove(arm)
    bpy.context.view_layer.update()
    preview.work()
    assert not preview.PREVIEWS.riders, name
    scene.frame_set(3)


def test_disabling_the_addon_takes_the_preview_off(fresh):
    addon.register()
    try:
        scene, arm = _open("car_crash")
        frames = _frames(scene, 8)
        authored = _pose(arm, frames)
        bpy.ops.ridealong.preview()
        assert np.abs(_pose(arm, frames) - authored).max() > 1e-3
    finally:
        addon.unregister()
    assert preview.MARK not in arm and not preview.PREVIEWS.riders
    handlers = [f for name, f in preview.handlers.HANDLERS if f in getattr(bpy.app.handlers, name)]
    assert not handlers
    np.testing.assert_array_equal(_pose(arm, frames), authored)
    fresh_scene()


def test_undo_keeps_the_preview(registered):
    scene, arm = _open("car_crash")
    frames = _frames(scene, 8)
    bpy.ops.ridealong.preview()
    shown = _pose(arm, frames)
    bpy.ops.ed.undo_push(message="before")
    arm.ridealong.stiffness_spine = 0.6
    bpy.ops.ed.undo_push(message="stiffer")
    preview.work()
    changed = _pose(arm, frames)
    assert np.abs(changed - shown).max() > 1e-3
    if bpy.ops.ed.undo() != {"FINISHED"}:
        pytest.skip("undo is not available in this bpy build")
    arm = bpy.data.objects["rider"]
    assert preview.is_on(arm)
    preview.work()
    assert abs(arm.ridealong.stiffness_spine - 0.05) < 1e-6
    np.testing.assert_allclose(_pose(arm, frames), shown, atol=1e-6)


def _render(scene, out_dir, tag, frames):
    """Render an animation of these frames (Workbench, small) and return their pixels."""
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x, scene.render.resolution_y = 160, 120
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.frame_start, scene.frame_end = frames[0], frames[-1]
    scene.render.filepath = os.path.join(out_dir, tag + "_")
    bpy.ops.render.render(animation=True)
    out = []
    for f in frames:
        img = bpy.data.images.load(os.path.join(out_dir, f"{tag}_{f:04d}.png"))
        out.append(np.array(img.pixels[:]))
        bpy.data.images.remove(img)
    return np.array(out)


def test_rendering_an_animation_with_the_preview_on_renders_the_previewed_motion(registered, tmp_path):
    scene, arm = _open("car_crash")
    frames = [28, 30]
    bpy.ops.ridealong.preview()
    scene.frame_start, scene.frame_end = 1, 73  # the preview's range, kept while rendering less
    arm.ridealong.use_scene_range = False
    arm.ridealong.frame_start, arm.ridealong.frame_end = 1, 73
    preview.work()
    previewed = _render(scene, str(tmp_path), "preview", frames)
    preview.disable(arm)
    authored = _render(scene, str(tmp_path), "authored", frames)
    bake_mod.bake(scene, [_rider_job(arm)], 1, 73)
    baked = _render(scene, str(tmp_path), "baked", frames)
    assert np.abs(authored - baked).max() > 0.1  # the motion shows in the render
    np.testing.assert_array_equal(previewed, baked)


def test_the_panel_draws_the_preview_while_it_refills_and_when_it_stopped(registered):
    from types import SimpleNamespace

    from addon.blender import panels

    from .test_ui import _Layout

    scene, arm = _open("car_crash")
    bpy.ops.ridealong.preview()
    p = preview.get(arm)
    lines = []

    def draw():
        panels.RIDEALONG_PT_main.draw(SimpleNamespace(layout=_Layout()), bpy.context)
        lines.append(p.status())

    draw()
    arm.ridealong.stiffness_arms = 0.3
    preview.work(0.0)
    preview.work(0.0)
    assert p.task is not None
    draw()
    preview.work()
    bpy.data.objects.remove(bpy.data.objects["car"])
    bpy.context.view_layer.update()
    preview.work()
    draw()
    assert "simulated" in lines[0] and "%" in lines[1] and lines[2].startswith("Preview stopped"), lines

    _Layout.labels.clear()  # a warning that does not stop it is drawn whole
    p.note = preview.MOVED_KEYS.format(n=3)
    draw()
    assert p.note in " ".join(_Layout.labels), _Layout.labels


def test_the_worker_runs_the_refill_on_timer_events_and_ends_when_it_is_done(registered):
    """The UI's modal worker, driven here by stand-in events (no window runs it headless)."""
    from types import SimpleNamespace

    from addon.blender.operators import RIDEALONG_OT_preview_worker as Worker

    scene, arm = _open("car_crash")
    bpy.ops.ridealong.preview()
    arm.ridealong.stiffness_legs = 0.5
    p = preview.get(arm)
    redrawn = []
    area = SimpleNamespace(type="VIEW_3D", tag_redraw=lambda: redrawn.append(1))
    removed = []
    context = SimpleNamespace(
        screen=SimpleNamespace(areas=[area]),
        window_manager=SimpleNamespace(event_timer_remove=removed.append),
    )
    ticket = preview.PREVIEWS.worker_start()
    worker = SimpleNamespace(
        BUDGET=Worker.BUDGET, _timer="timer", _ticket=ticket, _end=lambda c: Worker._end(worker, c)
    )
    assert Worker.modal(worker, context, SimpleNamespace(type="MOUSEMOVE")) == {"PASS_THROUGH"}
    assert not p.valid()
    results = []
    while not results or results[-1] != {"FINISHED"}:
        results.append(Worker.modal(worker, context, SimpleNamespace(type="TIMER")))
        assert len(results) < 10000
    assert p.valid() and len(results) > 1 and redrawn
    assert removed == ["timer"] and preview.PREVIEWS.worker is None


def test_two_riders_are_previewed_and_baked_from_the_cache_together(registered):
    from devkit import demo_scene

    car, first = demo_scene.build_braking_scene(duration=2.0, rider_name="driver")
    second = demo_scene.add_metarig("passenger")
    second.parent = car
    second.location = first.location.copy()
    second.location.x += 0.7
    second.ridealong.stiffness_spine = 0.12
    for arm in (first, second):
        arm.select_set(True)
    bpy.context.view_layer.objects.active = first
    scene = bpy.context.scene
    frames = _frames(scene, 6)

    jobs = [_rider_job(first), _rider_job(second)]
    bake_mod.bake(scene, jobs)
    fresh = [action_keys(a.animation_data.action) for a in (first, second)]
    poses = [_pose(a, frames) for a in (first, second)]
    for a in (first, second):
        bake_mod.clear(a)

    bpy.ops.ridealong.preview()
    assert preview.is_on(first) and preview.is_on(second)
    for a, want in zip((first, second), poses):
        assert np.abs(_pose(a, frames) - want).max() <= 1e-6
    reports = bake_mod.bake(scene, [_rider_job(first), _rider_job(second)])
    assert all(any("live preview" in w for w in r.warnings) for r in reports)
    for a, want in zip((first, second), fresh):
        _same_keys(action_keys(a.animation_data.action), want)


def test_a_new_frame_range_sweeps_again(registered):
    scene, arm = _open("car_crash")
    bpy.ops.ridealong.preview()
    p = preview.get(arm)
    scene.frame_end = 60
    bpy.context.view_layer.update()
    assert not p.valid()
    preview.work()
    assert p.valid() and p.frames[:2] == (1, 60) and p.channels[0][1].shape[0] == 60
