"""Hands and feet that let go and grab again: the contacts' hold over a shot, tick by tick.

A contact group (a hand, a foot) is held with a strength per tick: the share of the way from
where the step put its points to where the authored pose holds them that the strain limiting
takes (StrainLimiter's pins). Constant settings give every tick the group's pin (`pin_hands`,
`pin_feet`). With `hold_*` or the pins keyed (FrameInputs.curves), the strength changes:

- the hold (0 to 1, per frame, read linearly at the ticks) is followed by a grip that falls
  with it at once (a hand lets go) and rises no faster than 1 over `hold_blend_time`;
- the grip eased (smoothstep, S) is how much of the way back to the contact the limb has come:
  each tick takes the share of what is left that keeps the limb's offset from its contact at
  (1 - S) of where the grip started (1 - (1 - S_k) / (1 - S_k-1)), so the limb comes back
  without a jump and is held exactly (strength 1) once the grip is 1;
- a grip that does not rise (0, or stopped below 1) leaves the group free: it is not a contact
  at that tick at all, and the limb moves as a free one does (a passenger's hand).

The strain limiter's plan depends on which groups are contacts (which chains reach a held
point), so a tick picks the Model variant for its held groups (Model.variant).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .body import base_role
from .settings import HOLDS

_PINS = {"hand": "pin_hands", "foot": "pin_feet"}
_ON = {"hand": "contact_hands", "foot": "contact_feet"}
_CURVED = tuple(HOLDS.values()) + ("pin_hands", "pin_feet", "pin_pelvis")


def enabled_groups(body, settings) -> list:
    """The hand and foot groups whose contacts the settings turn on, in the body's order."""
    return [g for g in body.contacts if base_role(g) in _ON and getattr(settings, _ON[base_role(g)])]


def hold_of(settings, group) -> float:
    """A group's constant hold (1 for a group without a hold setting)."""
    return getattr(settings, HOLDS[group]) if group in HOLDS else 1.0


def pin_of(settings, group) -> float:
    """A group's constant pin strength."""
    return getattr(settings, _PINS[base_role(group)])


def constant_groups(body, settings) -> tuple:
    """The groups held with constant settings: on, a pin above 0 and a hold of 1 (a hold kept
    below 1 leaves the limb free)."""
    return tuple(g for g in enabled_groups(body, settings) if pin_of(settings, g) > 0 and hold_of(settings, g) >= 1.0)


def varies(curves) -> bool:
    """Whether any hold or pin is keyed."""
    return bool(curves) and any(n in curves for n in _CURVED)


def eased(g):
    """Smoothstep of the grip."""
    return g * g * (3.0 - 2.0 * g)


def grip(hold, h, blend):
    """The grip at every tick from the hold read at the ticks: down with it at once, up no
    faster than h / blend a tick (starting where the hold starts)."""
    up = h / blend
    out = np.empty(len(hold))
    prev = float(hold[0])
    for k, w in enumerate(hold.tolist()):
        prev = w if w <= prev else min(w, prev + up)
        out[k] = prev
    return out


def strength_from_grip(g):
    """(K,) the share a tick takes of the way to the contact, from the grip at every tick."""
    s = eased(np.clip(g, 0.0, 1.0))
    before = np.concatenate([s[:1], s[:-1]])
    left = 1.0 - before
    out = np.where(s >= 1.0, 1.0, 0.0)
    rising = (s < 1.0) & (s > before) & (left > 0)
    out[rising] = 1.0 - (1.0 - s[rising]) / left[rising]
    return out


@dataclass(frozen=True)
class Schedule:
    """The contacts over one segment's K ticks: held[k] the groups held at tick k (a tuple,
    Model.variant's key), strength[g] (K,) each group's strength, pelvis (K,) the pelvis pin."""

    held: list
    strength: dict
    pelvis: np.ndarray | None

    def at(self, k, pins_of) -> tuple:
        """(per pin entry of the variant's limiter, its strength; the pelvis pin or None) at
        tick k; pins_of: the group of every pin entry of that limiter."""
        return [float(self.strength[g][k]) for g in pins_of], None if self.pelvis is None else float(self.pelvis[k])


def schedule(body, settings, at_ticks, h, at_frames=None) -> Schedule | None:
    """The contacts' schedule for a segment, or None when no hold or pin is keyed (the
    constant plan holds). at_ticks(name): (K,) a keyed setting at the segment's ticks, read
    linearly between the frames, or None; at_frames(name): the same held from each frame to
    the next. A hold that falls acts from the frame it has fallen at (the frames before it keep
    their grip: max of the two), one that rises as it rises between the frames."""
    strength = {}
    K = None
    for g in enabled_groups(body, settings):
        pin = at_ticks(_PINS[base_role(g)])
        hold = at_ticks(HOLDS[g]) if g in HOLDS else None
        if hold is not None and at_frames is not None:
            hold = np.maximum(hold, at_frames(HOLDS[g]))
        K = K or next((len(v) for v in (pin, hold) if v is not None), None)
        strength[g] = (pin, hold)
    pelvis = at_ticks("pin_pelvis")
    K = K or (None if pelvis is None else len(pelvis))
    if K is None:
        return None
    out = {}
    for g, (pin, hold) in strength.items():
        p = np.full(K, pin_of(settings, g)) if pin is None else np.clip(pin, 0.0, 1.0)
        w = np.full(K, hold_of(settings, g)) if hold is None else hold
        out[g] = p * strength_from_grip(grip(np.clip(w, 0.0, 1.0), h, settings.hold_blend_time))
    held = [tuple(g for g in out if out[g][k] > 0) for k in range(K)]
    return Schedule(held, out, pelvis)


def frame_mask(sched_or_none, groups, frame_ticks) -> np.ndarray | None:
    """(F, len(groups)) whether each group is held exactly (strength 1) at every frame: at the
    tick at or before it and the one after (a frame is read between the two), or None when the
    schedule is None."""
    if sched_or_none is None:
        return None
    out = []
    for g in groups:
        s = sched_or_none.strength[g]
        out.append((s[frame_ticks] >= 1.0) & (s[np.minimum(frame_ticks + 1, len(s) - 1)] >= 1.0))
    return np.stack(out, -1)


def window(held: dict, a: int, b: int) -> dict:
    """Result.held's stretches cut to output frames [a, b) and counted from a."""
    return {g: [(max(s, a) - a, min(e, b - 1) - a) for s, e in r if e >= a and s < b] for g, r in held.items()}
