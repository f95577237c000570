"""The live preview: the bake's simulation shown on the rider while scrubbing and playing, with
no keys written and the authored action untouched.

What is kept, per previewed rider (in memory only, never in the file):

- the sampled inputs (one frame sweep of the authored animation, the vehicle and the colliders),
  sampled again when the animation, the vehicle, the colliders, the mapping or the frame range
  change;
- the solution of the current settings, simulated again from the kept inputs when only a
  setting changes, and the channel values a bake would key, per frame.

What is shown: the channels a bake would key, as a temporary action (tagged
``ridealong_preview_action``), with the constraints a bake would mute muted, in one of two ways:

- stopped (the "strip" way): the action on an NLA strip of its own at the top of the rider's
  stack, with the rider's active action (the authored one, still assigned and editable: the
  editors show it and the animator's keys go into it) above it at full influence, its curves of
  the bones shown muted so the strip shows through (at influence 0 Blender would refuse every
  key: "Due to the NLA stack setup"), and unmuted when the preview is taken away;
- playing (the "active" way, between the animation_playback_pre and _post handlers): the action
  is the rider's active action, as a bake's is, so a frame costs what a bake's frame costs; the
  action it replaced is kept in the ``ridealong_preview_authored`` property (a user, so an
  autosave keeps it), and keys.assigned() answers with it. Keys the animator sets meanwhile go
  into the preview's action and are moved into the authored one when playback stops (or the
  file is saved, or the preview is turned off).

Renders show it either way. What it changes is recorded on the rider (``ridealong_preview``),
so whatever takes the preview away puts it back: turning it off, saving, an undo step, a file
saved by autosave or a crash (load_post repairs it), disabling the add-on.

The package:

- owner.py: the one owner (PREVIEWS): every rider's phase, the events that change it, the
  work steps, the worker's ticket; the only place where a phase changes;
- key.py: the cache key (what a simulation is made from), compared in one place;
- refill.py: the refills as generators of steps (sample, simulate, write the action);
- show.py: what is changed on a rider to show the action and how it is given back;
- handlers.py: Blender's handlers, which only post events, and the timeline's bar.

In the UI a modal timer operator (operators.RIDEALONG_OT_preview_worker) calls work(budget);
headless, work() runs the refill to its end (the bpy module fires no timers).
"""

from __future__ import annotations

from . import handlers
from .owner import (  # noqa: F401
    FAILED,
    HELD,
    MOVED_KEYS,
    PHASES,
    PREVIEWS,
    SAMPLING,
    SHOWING,
    SOLVING,
    STALE,
    Ticket,
)
from .show import ACTION_TAG, MARK, TRACK, give_back  # noqa: F401


def is_on(arm) -> bool:
    return arm is not None and arm.session_uid in PREVIEWS.riders


def get(arm):
    """The rider's RiderPreview, or None."""
    return PREVIEWS.riders.get(arm.session_uid) if arm is not None else None


def enable(arm, scene):
    """Start previewing a rider (its refill is pending: see work())."""
    PREVIEWS.enable(arm, scene)


def disable(arm) -> bool:
    """Stop previewing a rider: it shows exactly what it showed before."""
    return PREVIEWS.disable(arm)


def changed(arm):
    """A setting of the rider changed (the properties' update callback)."""
    PREVIEWS.post("setting", uid=arm.session_uid)


def pending() -> bool:
    return PREVIEWS.pending()


def work(budget=None) -> bool:
    """Advance the pending refills for about `budget` seconds (all of them when None); returns
    whether work is left."""
    return PREVIEWS.work(budget)


def solution(job, start, end, fps):
    """The kept simulation of a bake job, when the preview holds exactly it (bake_steps)."""
    return PREVIEWS.solution(job, start, end, fps)


def suspended(armatures):
    """A context: the preview taken off these riders for a bake or a revert."""
    return PREVIEWS.suspended(armatures)


def repair():
    PREVIEWS.repair()


def shutdown():
    """Everything off: every rider shows what it showed before the preview."""
    PREVIEWS.post("shutdown")


register = handlers.register
unregister = handlers.unregister
