"""The one owner of every rider's preview: its phase, its cache, the worker that refills it.

Every change of phase is made here, by `_enter`, and for one of two reasons: an event (what
happened, `post`ed by a handler, an operator or the properties) or a step of the work
(`work`). Per rider (RiderPreview.phase):

    stale     something may have changed: the next step compares the cache key (key.py) with
              what a bake would use now, and goes on to sampling, solving or showing
    sampling  a refill is sampling the animation (its steps change the scene; the rider shows
              the authored animation meanwhile)
    solving   a refill is simulating or writing the action to show (the previous one stays
              shown meanwhile)
    showing   the cache holds the simulation of the current key, and the rider shows it
    held      taken off for a bake or a revert (`suspended`); stale when given back
    failed    the last refill or look failed (`error` says why); stale again on the next event

Events: enabled, disabled, setting (a rider's setting changed), evaluated (Blender's
depsgraph updates, as plain tuples), saving, saved, loading, loaded, undoing, undone, playing,
stopped, rendering, rendered, worker_dropped, shutdown.

The worker (operators.RIDEALONG_OT_preview_worker, a modal timer operator) takes a ticket
from `worker_start` and ends when `work` has nothing left, when its ticket is cancelled
(`Ticket.cancel`), or when Blender drops it (a file load, a closed window: the operator's
cancel() posts worker_dropped); the next event that leaves work starts a new one. Headless
nothing starts it: `work()` is called instead (the bpy module fires no timers).
"""

from __future__ import annotations

import time
from collections import deque
from contextlib import contextmanager
from dataclasses import dataclass, field

import bpy

from ...solver.errors import RidealongError
from ...solver.steps import drain
from ..request import request_of
from . import key as cachekey
from . import refill, show

STALE, SAMPLING, SOLVING, SHOWING, HELD, FAILED = "stale", "sampling", "solving", "showing", "held", "failed"
PHASES = (STALE, SAMPLING, SOLVING, SHOWING, HELD, FAILED)
WORKING = (STALE, SAMPLING, SOLVING)  # phases with work left
MOVED_KEYS = "{n} keys set on the rider while it played were moved into its authored action"


@dataclass
class Event:
    kind: str
    uid: int | None = None
    updates: tuple = ()  # "evaluated": ("action", action) / ("object", uid, transform, geometry) / ("scene",)
    ticket: object = None  # "worker_dropped"


class RiderPreview:
    """One rider's preview: its phase, its cache (what the last refill made) and its refill."""

    def __init__(self, arm, scene):
        self.uid = arm.session_uid
        self.arm = arm
        self.scene_name = scene.name
        self.phase = STALE
        self.history = deque([STALE], maxlen=64)  # the last phases entered, for the tests
        self.resweep = True  # the next refill samples again, whatever the key says
        self.error = None  # why it failed
        self.note = None  # a warning for the panel that does not stop the preview
        self.held = 0  # how many `suspended` blocks hold it
        self.held_from = None  # the phase it was held in
        self.own_setting = False  # its setting changed: its next object update is that change
        # the cache
        self.made_from = None  # the inputs part of the key the inputs were sampled for
        self.settings = None  # the settings of the solution
        self.closure = set()  # session_uids of the objects whose motion reaches the inputs
        self.job = None  # the bake job the inputs were sampled with (job.Job)
        self.inputs = None  # job.Sampled: the solver inputs, the authored pose, a warning
        self.frames = None  # (start, end, fps)
        self.solution = None  # job.Solution
        self.channels = None  # what a bake keys: [(bone, location, quaternions, scale)] per frame
        self.bone_count = 0  # of the rider when its channels were made
        self.action = None  # the temporary action that shows them
        self.action_inputs = None  # the inputs it was made with
        self.written = None  # its keys when shown the active way (show.snapshot)
        # the refill under way
        self.task = None  # its generator
        self.target = None  # the CacheKey it will give
        self.sweeps = False  # it samples the inputs (else it only simulates)
        self.progress = 0.0
        self.stage = ""

    @property
    def key(self):
        """The CacheKey of the simulation the cache holds (None when it holds none)."""
        return None if self.solution is None else cachekey.CacheKey(self.made_from, self.settings)

    def rider(self):
        """The armature, found again by its session uid after an undo; None once deleted."""
        try:
            if self.arm.session_uid == self.uid:
                return self.arm
        except ReferenceError:
            pass
        for obj in bpy.data.objects:
            if obj.session_uid == self.uid:
                self.arm = obj
                return obj
        return None

    def valid(self) -> bool:
        return self.phase == SHOWING

    def status(self) -> str:
        """One line for the panel."""
        if self.phase == FAILED:
            return f"Preview stopped: {self.error}"
        if self.task is not None and self.phase in WORKING:
            what = "sampling the animation" if self.phase == SAMPLING or self.sweeps else "simulating"
            return f"Preview: {what} {100 * self.progress:.0f} %"
        if self.solution is None:
            return "Preview: waiting to simulate"
        start, end, _fps = self.frames
        return f"Preview: frames {start}-{end} simulated" + (" (changed: refilling)" if self.phase != SHOWING else "")


@dataclass
class Ticket:
    """A running worker's: cancelled, it ends at its next event."""

    cancelled: bool = False

    def cancel(self):
        self.cancelled = True


@dataclass
class Previews:
    """The owner. `riders`: session_uid -> RiderPreview."""

    riders: dict = field(default_factory=dict)
    busy: bool = False  # the preview's own changes are under way: the handlers ignore them
    rendering: bool = False
    playing: bool = False
    suspended_count: int = 0
    worker: Ticket | None = None
    kick: object = None  # the timer function that starts the worker
    draw: object = None  # the timeline's draw handler

    # -- events ----------------------------------------------------------------------------

    def post(self, kind, **data):
        """What happened; the one place that decides what it changes is `_handle`."""
        self._handle(Event(kind, **data))

    def _handle(self, ev):
        riders = self.riders
        k = ev.kind
        if k == "enabled":
            self.kick_worker()
        elif k == "setting":
            p = riders.get(ev.uid)
            if p is not None:
                p.own_setting = True
                self._changed(p)
                self.kick_worker()
        elif k == "evaluated":
            self._evaluated(ev.updates)
        elif k == "saving":
            self._abort_sweeps()
            with self.own(flush=False):
                for p in riders.values():
                    self._give_back(p)
        elif k in ("saved", "playing", "stopped"):
            if k == "playing":
                for p in riders.values():
                    p.note = None
            if k != "saved":
                self.playing = k == "playing"
            self._show_all()
        elif k == "loading":
            self.playing = False
            self._close_all()
            if self.worker is not None:  # Blender drops the modal handlers with the file
                self.worker.cancel()
                self.worker = None
        elif k == "loaded":
            self.repair()
        elif k == "undoing":
            self._abort_sweeps()
        elif k == "undone":
            # The undo step may hold the preview of another moment (or none): it is taken
            # off, and shown again from the cache with its action made anew.
            with self.own():
                for uid, p in list(riders.items()):
                    arm = p.rider()
                    if arm is None:
                        self._close(p)
                        del riders[uid]
                        continue
                    self._give_back(p, rescue=False)  # (its keys are those of the undo step)
                    p.action = None
                    self._changed(p)
                self.repair()
            self._show_all()
            self.kick_worker()
        elif k == "rendering":
            self._abort_sweeps()
            self.rendering = True
        elif k == "rendered":
            self.rendering = False
        elif k == "worker_dropped":
            if self.worker is ev.ticket:
                self.worker = None
            self.kick_worker()
        elif k == "shutdown":
            self._close_all()
        else:
            raise ValueError(f"unknown preview event {k!r}")

    def _evaluated(self, updates):
        # A setting of the rider changed since the last evaluation: the update Blender reports
        # for the rider then is that change (its add-on properties are the object's), not an edit.
        settings_only = set()
        for p in self.riders.values():
            if p.own_setting:
                settings_only.add(p.uid)
                p.own_setting = False
        if self.busy or not self.riders:
            return
        for p in self.riders.values():
            for u in updates:
                if u[0] == "action":
                    if show.action_ok(p.action) and u[1] == p.action:
                        # Not its own change (those are under own()): keys set while it plays
                        # (auto-keying) go into the preview's action, the active one then;
                        # they are moved into the authored action when it is given back.
                        continue
                    self._changed(p)
                elif u[0] == "object":
                    _kind, uid, transform, geometry = u
                    if uid == p.uid:
                        if transform and uid not in settings_only:
                            self._changed(p, resweep=True)
                    elif uid in p.closure and (transform or geometry):
                        self._changed(p, resweep=True)
                else:
                    self._changed(p)
        self.kick_worker()

    # -- the phases ------------------------------------------------------------------------

    @staticmethod
    def _enter(p, phase):
        if phase not in PHASES:
            raise ValueError(phase)
        if p.phase != phase:
            p.phase = phase
            p.history.append(phase)

    def _changed(self, p, resweep=False):
        """Something the cache may depend on changed: look again at the next step."""
        p.resweep |= resweep
        if p.phase != HELD:
            self._enter(p, STALE)

    def _fail(self, p, message):
        self._stop_task(p)
        p.error = message
        self._enter(p, FAILED)
        arm = p.rider()
        if arm is not None:
            with self.own():
                self._give_back(p)

    def _look(self, p, scene):
        """Compare what the cache (or the refill under way) is made from with what a bake
        would use now, and go on: a sweep of the inputs, a simulation only, or showing."""
        arm = p.rider()
        if arm is None:
            return
        try:
            rider, start, end = request_of(arm)
            now, objects = cachekey.of_request(scene, rider, start, end)
        except (RidealongError, ReferenceError) as e:
            self._fail(p, str(e))
            return
        failed, p.error = p.phase == FAILED or p.error is not None, None
        # A refill under way is compared by what it will give (a change it already takes in
        # does not start it again); the cache, by what it was made from.
        sweeping = p.task is not None and p.sweeps
        if sweeping:
            inputs0 = p.target.inputs
        else:
            inputs0 = p.made_from if p.inputs is not None else None
        settings0 = p.target.settings if p.task is not None else p.settings
        if p.resweep or now.inputs != inputs0:
            p.resweep = False
            self._start(p, refill.sweep(p, scene, rider, start, end, now.inputs, objects), True, now)
        elif now.settings != settings0 or failed:
            if not sweeping or p.phase == SOLVING:  # else the sweep simulates them when it has sampled
                # (while it plays its action is the active one, where the animator's keys go:
                # a new action then, so that they are kept, see _give_back)
                self._start(p, refill.resimulate(p, now.settings, in_place=not self.playing), False, now)
            p.target = now
        if p.task is not None:
            self._enter(p, SAMPLING if p.stage == refill.SAMPLING else SOLVING)
        elif p.key is not None and self._show(p):
            self._enter(p, SHOWING)

    def _start(self, p, gen, sweeps, target):
        self._stop_task(p)
        p.task, p.sweeps, p.target, p.progress = gen, sweeps, target, 0.0
        p.stage = refill.SAMPLING if sweeps else ""
        self._enter(p, SAMPLING if sweeps else SOLVING)

    def _stop_task(self, p):
        if p.task is not None:
            p.task.close()
            p.task = None
            self.orphans()

    def _step(self, p, scene):
        """One step of the refill under way; its end shows it."""
        # The steps of a sweep change the scene, from the one that starts it to the one that
        # ends its sampling: they are evaluated before the handlers see them. The others do
        # not, and the action they make is the preview's own.
        sampling = p.stage == refill.SAMPLING
        with self.own(flush=False):
            try:
                p.progress, p.stage = next(p.task)
            except StopIteration:
                p.task = None
            except RidealongError as e:
                self._fail(p, str(e))
            except ReferenceError:
                self._fail(p, "an object it uses was deleted; pick the vehicle again or turn the preview off")
            except Exception as e:
                self._fail(p, f"internal error ({type(e).__name__}: {e}); please report it")
                raise
            if sampling or p.stage == refill.SAMPLING:
                bpy.context.view_layer.update()
        if p.phase == FAILED:
            return
        if p.task is not None:
            self._enter(p, SAMPLING if p.stage == refill.SAMPLING else SOLVING)
            return
        with self.own():
            if self._show(p):
                self._enter(p, SHOWING)

    def _show(self, p) -> bool:
        """Show the cache on the rider; False when it cannot (failed, or stale when its bones
        changed)."""
        arm = p.rider()
        if arm is None or p.channels is None or p.held or p.phase == FAILED:
            return False
        if len(arm.pose.bones) != p.bone_count:  # bones added or deleted: wait for the refill
            self._changed(p)
            return False
        ad = arm.animation_data
        if ad is not None and (ad.use_tweak_mode or any(t.is_solo for t in ad.nla_tracks if t.name != show.TRACK)):
            self._fail(p, "the rider's NLA stack is in tweak mode or has a soloed track; leave it to preview")
            return False
        if not show.action_ok(p.action):  # an undo took it: made again at once
            p.action, p.action_inputs = drain(refill.action_steps(arm, p.channels, p.frames)), p.inputs
        way = "active" if self.playing else "strip"
        if show.way_of(arm) not in (None, way):
            self._give_back(p)
        written = show.install(arm, p.action, p.frames[0], p.job.keyed_names(), way)
        if written is not None:
            p.written = written
        self.orphans()
        return True

    def _give_back(self, p, rescue=True):
        """Take the preview off a rider; keys the animator set in its action meanwhile are moved
        into the authored action (and the cache looked at again: the animation changed)."""
        arm = p.rider()
        if arm is None:
            return
        moved = show.give_back(arm, p.written if rescue else None)
        p.written = None
        if moved:
            p.note = MOVED_KEYS.format(n=moved)
            self._changed(p)

    def _show_all(self):
        scene = bpy.context.scene
        with self.own():
            for p in self.riders.values():
                if p.scene_name == scene.name and not (p.task is not None and p.sweeps):
                    self._show(p)

    def _abort_sweeps(self):
        """Close the sweeps under way (their riders put back); they start again later."""
        for p in self.riders.values():
            if p.task is not None and p.sweeps:
                p.task.close()
                p.task = None
                self._changed(p, resweep=True)
        self.orphans()

    # -- what is shown -----------------------------------------------------------------------

    @contextmanager
    def own(self, flush=True):
        """Changes the preview makes itself: the handlers ignore them, and they are evaluated
        before the handlers see them (else they would read as the animator's edits)."""
        was = self.busy
        self.busy = True
        try:
            yield
            if flush:
                bpy.context.view_layer.update()
        finally:
            self.busy = was

    def orphans(self):
        """Remove the preview actions no preview shows or keeps (the one replaced by a refill,
        one left half made by a refill that was stopped, those of an undo step or an autosaved
        file)."""
        live = {p.action.name for p in self.riders.values() if show.action_ok(p.action)}
        for action in list(bpy.data.actions):
            if action.get(show.ACTION_TAG) is not None and action.name not in live and action.users == 0:
                bpy.data.actions.remove(action)

    def repair(self):
        """Give back what a preview changed on any rider that no longer has one (a file saved by
        autosave, an undo step from while it was on)."""
        live = set(self.riders)
        for obj in bpy.data.objects:
            if obj.type == "ARMATURE" and show.MARK in obj and obj.session_uid not in live:
                show.give_back(obj)
        self.orphans()

    def _close(self, p):
        self._stop_task(p)
        with self.own():
            self._give_back(p)
            if show.action_ok(p.action):
                bpy.data.actions.remove(p.action)
            p.action = None
            self.orphans()

    def _close_all(self):
        for p in list(self.riders.values()):
            self._close(p)
        self.riders.clear()

    # -- the public side ---------------------------------------------------------------------

    def enable(self, arm, scene):
        if arm.session_uid not in self.riders:
            self.riders[arm.session_uid] = RiderPreview(arm, scene)
        self.post("enabled", uid=arm.session_uid)

    def disable(self, arm) -> bool:
        p = self.riders.pop(arm.session_uid, None)
        if p is None:
            return False
        self._close(p)
        return True

    def pending(self) -> bool:
        return any(p.phase in WORKING for p in self.riders.values())

    def work(self, budget=None) -> bool:
        """Advance the pending refills for about `budget` seconds (all of them when None);
        returns whether work is left. The scene's current frame is the animator's after every
        step."""
        if self.rendering or self.suspended_count:
            return bool(self.riders)  # later: a render or a bake is under way
        scene = bpy.context.scene
        deadline = None if budget is None else time.perf_counter() + budget
        for uid, p in list(self.riders.items()):
            if p.rider() is None:
                self._close(p)
                del self.riders[uid]
                continue
            if p.scene_name != scene.name:
                continue  # it waits for its scene to be shown again
            if p.phase == STALE:
                self._look(p, scene)
            while p.task is not None and p.phase in (SAMPLING, SOLVING):
                self._step(p, scene)
                if deadline is not None and time.perf_counter() >= deadline:
                    return True
        return any(p.phase in WORKING and p.scene_name == scene.name for p in self.riders.values())

    def solution(self, job, start, end, fps):
        """The kept simulation of a bake job, when the preview shows exactly its key (the same
        inputs and settings) and the same analysis; else None (and the cache is looked at
        again)."""
        p = self.riders.get(job.armature.session_uid)
        shown = p is not None and (p.phase == SHOWING or (p.phase == HELD and p.held_from == SHOWING))
        if not shown or p.task is not None or p.key is None:
            return None
        try:
            now, _objects = cachekey.make(
                bpy.context.scene,
                job.armature,
                job.vehicle,
                job.vehicle_bone,
                job.collider_objects,
                job.manual_map,
                job.settings,
                start,
                end,
            )
        except RidealongError:
            return None
        same = now == p.key and p.frames == (start, end, fps) and job.structure() == p.solution.structure
        if not same:
            self._changed(p)
        return p.solution if same else None

    @contextmanager
    def suspended(self, armatures):
        """Take the preview off these riders for a while (a bake, a revert: nothing is shown on
        them and no refill runs meanwhile), and show it again after, at the current frame."""
        self._abort_sweeps()
        held = [self.riders[a.session_uid] for a in armatures if a is not None and a.session_uid in self.riders]
        with self.own():
            for p in held:
                if not p.held:
                    p.held_from = p.phase
                p.held += 1
                self._enter(p, HELD)
                self._give_back(p)
        self.suspended_count += 1
        try:
            yield
        finally:
            self.suspended_count -= 1
            for p in held:
                p.held -= 1
            with self.own():
                for p in held:
                    if p.held:
                        continue
                    # Shown again as it was, and looked at again at the next step (the bake
                    # may have changed what it depends on).
                    self._enter(p, STALE)
                    if not (p.task is not None and p.sweeps):
                        self._show(p)

    # -- the worker --------------------------------------------------------------------------

    def worker_start(self):
        """A ticket for a worker about to run, or None when one runs already."""
        if self.worker is not None:
            return None
        self.worker = Ticket()
        return self.worker

    def worker_end(self, ticket):
        if self.worker is ticket:
            self.worker = None

    def kick_worker(self):
        """In the UI, make sure a worker runs while there is work (it stops when it has
        nothing left to do, so that autosave is not held up)."""
        if not self.has_windows() or self.worker is not None or not self.pending():
            return
        if self.kick is None:

            def start():
                self.kick = None
                if self.worker is None and self.pending():
                    self.launch()
                return None

            self.kick = start
            bpy.app.timers.register(start, first_interval=0.0)

    @staticmethod
    def has_windows() -> bool:
        return not bpy.app.background

    @staticmethod
    def launch():
        """Start the worker in the first window."""
        wm = bpy.context.window_manager
        for win in wm.windows:
            with bpy.context.temp_override(window=win):
                bpy.ops.ridealong.preview_worker("INVOKE_DEFAULT")
            break


PREVIEWS = Previews()
