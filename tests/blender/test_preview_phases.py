"""The preview's phases (preview/owner.py): each transition, from the events that cause it and
the work steps, as its history records them; the worker's ticket, dropped and started again;
and the animator's keys set while the preview plays, moved into the authored action."""

import bpy
import numpy as np
import pytest

import addon
from addon.blender import keys, preview, record
from addon.blender.preview import FAILED, HELD, SAMPLING, SHOWING, SOLVING, STALE

from .helpers import action_keys
from .test_preview import _handler, _open

PREVIEWS = preview.PREVIEWS


@pytest.fixture
def registered(fresh):
    addon.register()
    yield
    addon.unregister()


def _shown(frames=24):
    """The car crash's rider previewed over its first frames, refilled: (scene, arm, p)."""
    scene, arm = _open("car_crash")
    scene.frame_end = scene.frame_start + frames
    bpy.ops.ridealong.preview()
    p = preview.get(arm)
    assert p.phase == SHOWING
    return scene, arm, p


def _since(p, mark):
    return list(p.history)[mark:]


def test_a_first_refill_samples_then_solves_then_shows(registered):
    scene, arm = _open("car_crash")
    scene.frame_end = scene.frame_start + 24
    preview.enable(arm, scene)
    p = preview.get(arm)
    assert p.phase == STALE and PREVIEWS.pending()
    seen = []
    while preview.work(0.0):
        seen.append(p.phase)
    assert seen[0] == SAMPLING and SOLVING in seen and p.phase == SHOWING
    assert list(p.history) == [STALE, SAMPLING, SOLVING, SHOWING]
    assert not PREVIEWS.pending() and preview.MARK in arm


def test_a_setting_solves_again_without_sampling(registered):
    _scene, arm, p = _shown()
    mark = len(p.history)
    arm.ridealong.stiffness_arms = 0.25
    assert p.phase == STALE
    preview.work()
    assert _since(p, mark) == [STALE, SOLVING, SHOWING]


def test_an_edit_of_the_rider_samples_again_and_an_unrelated_one_does_nothing(registered):
    _scene, arm, p = _shown()
    other = bpy.data.objects.new("unrelated", None)
    bpy.context.scene.collection.objects.link(other)
    bpy.context.view_layer.update()
    preview.work()
    mark = len(p.history)
    other.location.x += 1.0
    bpy.context.view_layer.update()
    assert p.phase == SHOWING and not PREVIEWS.pending()
    arm.location.z += 0.002
    bpy.context.view_layer.update()
    assert p.phase == STALE and p.resweep
    preview.work()
    assert _since(p, mark) == [STALE, SAMPLING, SOLVING, SHOWING]


def test_a_bake_holds_the_preview_and_writes_its_cache(registered):
    scene, arm, p = _shown()
    kept = p.solution
    seen = []
    with preview.suspended([arm]):
        seen.append(p.phase)
        job = addon.blender.job.prepare(scene, [addon.blender.request.request_of(arm)[0]])[0][0]
        edit = addon.blender.edit.RiderEdit(arm)
        edit.begin()
        try:
            job.analyse()
            start, end, fps = p.frames
            seen.append(preview.solution(job, start, end, fps) is kept)
        finally:
            edit.rollback()
    assert seen == [HELD, True]
    assert p.phase == STALE  # looked at again after it: the bake may have changed something
    preview.work()
    assert p.phase == SHOWING and p.solution is kept  # nothing had: not simulated again


def test_a_failure_stops_it_and_the_next_change_looks_again(registered):
    _scene, arm, p = _shown()
    car = bpy.data.objects["car"]
    arm.ridealong.vehicle = arm  # refused: a rider cannot ride itself
    preview.work()
    assert p.phase == FAILED and p.error and not PREVIEWS.pending()
    assert preview.MARK not in arm  # given back
    arm.ridealong.vehicle = car
    assert p.phase == STALE
    preview.work()
    assert p.phase == SHOWING and p.error is None


def test_a_save_during_sampling_stops_the_sweep_and_it_samples_again(registered, tmp_path):
    _scene, arm, p = _shown()
    arm.location.z += 0.002
    bpy.context.view_layer.update()
    preview.work(0.0)
    preview.work(0.0)
    assert p.phase == SAMPLING and p.task is not None
    mark = len(p.history)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "saved.blend"), copy=True)
    assert p.task is None and p.phase == STALE and p.resweep
    preview.work()
    assert _since(p, mark) == [STALE, SAMPLING, SOLVING, SHOWING]


def test_a_dropped_worker_is_started_again_and_a_file_load_frees_its_place(registered, monkeypatch):
    """Blender drops a modal operator's handler (calling its cancel()) on a file load or when
    its window closes: the owner forgets its ticket, and the next work starts another."""
    from types import SimpleNamespace

    from addon.blender.operators import RIDEALONG_OT_preview_worker as Worker

    _scene, arm, p = _shown()
    launched = []
    monkeypatch.setattr(PREVIEWS, "has_windows", lambda: True)
    monkeypatch.setattr(PREVIEWS, "launch", lambda: launched.append(1))
    ticket = PREVIEWS.worker_start()
    assert ticket is not None and PREVIEWS.worker_start() is None  # one at a time
    removed = []
    context = SimpleNamespace(window_manager=SimpleNamespace(event_timer_remove=removed.append))
    worker = SimpleNamespace(_ticket=ticket, _timer="timer")
    worker._end = lambda c: Worker._end(worker, c)
    arm.ridealong.stiffness_arms = 0.3  # work to do, and a worker holds the place
    assert PREVIEWS.kick is None
    Worker.cancel(worker, context)  # what Blender calls when it drops the handler
    assert removed == ["timer"] and PREVIEWS.worker is None
    assert PREVIEWS.kick is not None  # a start is pending (a timer, in the UI)
    PREVIEWS.kick()
    assert launched == [1]

    ticket = PREVIEWS.worker_start()
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)  # load_pre: modal handlers go
    assert ticket.cancelled and PREVIEWS.worker is None and not PREVIEWS.riders
    again = SimpleNamespace(_ticket=ticket, _timer=None)
    again._end = lambda c: Worker._end(again, c)
    assert Worker.modal(again, context, SimpleNamespace(type="TIMER")) == {"CANCELLED"}  # it ends itself


def test_keys_set_while_it_plays_are_moved_into_the_authored_action(registered):
    """Auto-keying during playback puts keys into the active action, the preview's then: when
    playback stops they are in the authored action, on a simulated bone and on a bone the
    preview does not key, and stay there once the preview is off."""
    scene, arm, p = _shown()
    authored = keys.assigned(arm)[0]
    before = action_keys(authored)
    simulated = "spine"
    other = next(b.name for b in arm.pose.bones if b.name not in p.job.keyed_names())
    f = scene.frame_start + 7
    _handler("animation_playback_pre")(scene, None)
    assert arm.animation_data.action == p.action  # the active way
    scene.frame_set(f)
    pb = arm.pose.bones[simulated]
    pb.rotation_quaternion = (0.9, 0.3, 0.1, 0.0)
    pb.keyframe_insert("rotation_quaternion", frame=f)
    arm.pose.bones[other].location = (0.0, 0.01, 0.0)
    arm.pose.bones[other].keyframe_insert("location", index=1, frame=f)
    bpy.context.view_layer.update()
    now = action_keys(authored)
    assert now.keys() == before.keys() and all(np.array_equal(now[k], before[k]) for k in before)  # not yet
    _handler("animation_playback_post")(scene, None)
    assert arm.animation_data.action == authored
    after = action_keys(authored)

    def key_at(path, index):
        k = after[(keys.bone_path(path[0]) + path[1], index)]
        return k[k[:, 0] == f][:, 1]

    q = np.array([0.9, 0.3, 0.1, 0.0], dtype=np.float32)
    assert [float(key_at((simulated, "rotation_quaternion"), i)[0]) for i in range(4)] == q.tolist()
    assert key_at((other, "location"), 1).tolist() == [np.float32(0.01)]
    changed = {k for k in after if k not in before or not np.array_equal(after[k], before[k])}
    assert changed == {(keys.bone_path(simulated) + "rotation_quaternion", i) for i in range(4)} | {
        (keys.bone_path(other) + "location", 1)
    }
    assert p.note == preview.MOVED_KEYS.format(n=5)  # the 4 of the rotation, 1 of the location
    preview.work()
    preview.disable(arm)
    assert action_keys(keys.assigned(arm)[0]).keys() == after.keys() and record.PREVIEW_AUTHORED not in arm
