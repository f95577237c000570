"""An amount per body part: `amount_spine`, `amount_neck_head`, `amount_arms`, `amount_legs`.

A part at amount a keeps a of its own simulated motion: where each of its joints is, in the
frame of the body it hangs from (the nearest cluster above it, a chest or a pelvis, whose
points fix a turn), is a blend of where the simulation put it there and where the authored
pose has it there. At 0 the part keeps its authored turn on that body and rides along with it
(its lengths exact, a rigid copy of the authored part); the rest is simulated. Parts are done
root first, so an arm at 1 on a spine at 0 rides along with the spine's new place. Applied to
the particles at the frames, before the contacts and the bone lengths are restored, so held
hands and feet still hold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .body import REGION_OF, base_role
from .settings import PART_AMOUNTS


@dataclass(frozen=True)
class Part:
    """One body part hanging from the rest: its region's amount setting, the particle it hangs
    at (its top unit's head), the anchor cluster (head, points) whose turn it rides with, and
    its own particles."""

    setting: str
    pivot: int
    anchor: tuple
    particles: np.ndarray


def parts(body) -> list:
    """The body's parts, parents first (a spine before the arms on it)."""
    units = body.units
    region = [REGION_OF[base_role(body.roles[u.bone])] for u in units]
    below = [[] for _ in units]
    for i, u in enumerate(units):
        if u.parent >= 0:
            below[u.parent].append(i)
    out = []
    for i, u in enumerate(units):
        r = region[i]
        if r not in PART_AMOUNTS or u.parent < 0 or region[u.parent] == r:
            continue
        a = u.parent
        while a >= 0 and (len(units[a].points) < 2 or a in body.clusters_at_head or a in body.line_clusters):
            a = units[a].parent
        if a < 0:
            continue
        tree, todo = [], [i]
        while todo:
            k = todo.pop()
            tree.append(k)
            todo += [c for c in below[k] if region[c] == r]
        pts = sorted({p for k in tree for p in units[k].points})  # the joints the part's bones place
        out.append(Part(PART_AMOUNTS[r], u.head, (units[a].head, tuple(units[a].points)), np.array(pts, np.int64)))
    return out


def _turns(ref, now):
    """(F, 3, 3) the rotations that best take the offsets `ref` (F, N, 3) to `now` (Kabsch)."""
    h = np.einsum("fni,fnj->fij", ref, now)
    u, _s, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.einsum("fij,fjk->fik", u, vt)))
    fix = np.ones((len(h), 3))
    fix[:, 2] = d
    return np.einsum("fji,fj,fkj->fik", vt, fix, u)


def active(settings, curves) -> bool:
    """Whether any part's amount is below 1 anywhere in the shot."""
    for name in PART_AMOUNTS.values():
        v = (curves or {}).get(name)
        if (v is None and getattr(settings, name) < 1.0) or (v is not None and np.min(v) < 1.0):
            return True
    return False


def apply(body, settings, curves, positions, goals, authored, frames, held=()) -> tuple:
    """(the particles `positions` (n, P, 3) at the shot's frames `frames` with each part's
    amount applied, a copy; (n,) the frames where any moved). goals, authored: (n, P, 3) the
    goal and the authored joints there. held: the particles held on the vehicle somewhere in the
    shot: a part with one of them (a leg whose foot is on the pedal, an arm whose hand is on the
    wheel) is held at both ends, and keeps a of its deviation from its goals instead (at 0 its
    goal pose, which the contacts and the lengths are then restored from)."""
    out = positions.copy()
    n = len(positions)
    moved = np.zeros((n, body.n_particles), dtype=bool)
    held = set(held)
    for part in parts(body):
        v = (curves or {}).get(part.setting)
        a = np.full(n, getattr(settings, part.setting)) if v is None else np.asarray(v, float)[frames]
        if held.intersection(part.particles.tolist()):
            f = np.flatnonzero(a < 1.0)
            if len(f):
                p = part.particles
                g = goals[f][:, p]
                out[f[:, None], p[None]] = g + a[f][:, None, None] * (positions[f][:, p] - g)
                moved[f[:, None], p[None]] = True
            continue
        head, pts = part.anchor
        ring = [head, *pts, part.pivot]
        todo = (a < 1.0) | moved[:, ring].any(axis=1)
        if not todo.any():
            continue
        f = np.flatnonzero(todo)
        ref = authored[f][:, list(pts)] - authored[f][:, [head]]
        sim_turn = _turns(ref, positions[f][:, list(pts)] - positions[f][:, [head]])
        new_turn = _turns(ref, out[f][:, list(pts)] - out[f][:, [head]])
        own = positions[f][:, part.particles] - positions[f][:, [part.pivot]]
        local_sim = np.einsum("fji,fnj->fni", sim_turn, own)  # in the anchor's authored frame
        local_auth = authored[f][:, part.particles] - authored[f][:, [part.pivot]]
        w = a[f][:, None, None]
        local = local_auth + w * (local_sim - local_auth)
        out[f[:, None], part.particles[None]] = out[f][:, [part.pivot]] + np.einsum("fij,fnj->fni", new_turn, local)
        moved[f[:, None], part.particles[None]] = True
    return out, moved.any(axis=1)
