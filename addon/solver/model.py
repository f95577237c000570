"""The solver's model, state and step.

Model: what is built once from a Body and Settings and never changes during a shot (the
stiffness of every particle, how far each may stray, the strain limiter's plan of passes with
its pins, cones and reaches). State: what changes every tick (positions, velocities, the
strain limiter's warm starts). step(): one tick, the only place the state advances: the
damped goal chase (integrate.py), the bound on how far a joint may stray, multi-chain FABRIK
(strain.py), the last guard, and the velocity fix-up that makes the strain limiting's
corrections part of the motion.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from itertools import chain

import numpy as np

from . import integrate
from .body import Body
from .collide import Collisions, NearCache
from .limits import chest_particle
from .settings import Settings
from .strain import StrainLimiter, WarmStarts


@dataclass(frozen=True)
class Model:
    """The static model of one body under one set of settings."""

    body: Body
    settings: Settings
    limiter: StrainLimiter
    alpha: np.ndarray  # (P,) stiffness of every particle, from its region's setting
    radii: np.ndarray  # (P,) m: how far each particle may be from its goal after the chase
    reach: float  # m: the farthest any joint may end a tick from its goal
    collisions: Collisions | None = None  # the body's capsules against the shot's colliders
    shapes: tuple = ()
    # The same model with other contact groups held (holds.py), made when a tick first needs them.
    variants: dict = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def build(cls, body: Body, settings: Settings, shapes=(), groups=None) -> Model:
        """shapes: the shot's colliders as collide.checked gives them (none: no collisions).
        groups: the contact groups held (the settings' by default, holds.constant_groups)."""
        limiter = StrainLimiter(body, settings, groups=groups)
        collisions = Collisions(body, settings, shapes, limiter) if shapes else None
        return cls(
            body=body,
            settings=settings,
            limiter=limiter,
            alpha=integrate.particle_stiffness(body, settings),
            radii=_belted(integrate.reach_radii(body), body, settings),
            reach=integrate.MAX_REACH * body.size,
            collisions=collisions,
            shapes=tuple(shapes),
        )

    def variant(self, groups: tuple) -> Model:
        """This model with the contact groups `groups` held (itself when they are its own)."""
        if tuple(groups) == self.limiter.groups:
            return self
        got = self.variants.get(tuple(groups))
        if got is None:
            limiter = StrainLimiter(self.body, self.settings, groups=groups)
            coll = Collisions(self.body, self.settings, self.shapes, limiter) if self.shapes else None
            got = self.variants[tuple(groups)] = replace(self, limiter=limiter, collisions=coll, variants={})
        return got


def _belted(radii, body, settings):
    """The reach radii with the shoulder belt's slack at the chest, when the rider wears one."""
    chest = chest_particle(body)
    if settings.shoulder_belt > 0 and chest is not None:
        radii = radii.copy()
        radii[chest] = min(radii[chest], settings.shoulder_belt)
    return radii


@dataclass
class State:
    """What changes tick by tick. positions, velocities: (P, 3) world, m and m/s; warm: the
    strain limiter's warm starts."""

    positions: np.ndarray
    velocities: np.ndarray
    warm: WarmStarts = field(default=None)
    touching: bool = False  # whether the last tick turned a body part out of a collider
    near: NearCache | None = None  # the capsule-shape pairs the ticks check (with colliders)

    @classmethod
    def start(cls, model: Model, goal0: np.ndarray, goal1: np.ndarray | None, h: float) -> State:
        """On the goals with their velocity (at the first tick and after every cut)."""
        v = (goal1 - goal0) / h if goal1 is not None else np.zeros_like(goal0)
        near = NearCache() if model.collisions is not None else None
        return cls(goal0.copy(), v, model.limiter.warm_starts(), near=near)


def step(
    model: Model,
    state: State,
    goals: np.ndarray,
    row: list,
    alpha: np.ndarray,
    ext: np.ndarray,
    h: float,
    beta: np.ndarray | None = None,
    goals_before: np.ndarray | None = None,
    shapes=None,
    terms_k=None,
    strength=None,
):
    """Advance the state by one tick of h seconds toward `goals` (P, 3) at its end; returns the
    strain limiting's iterations.

    row: the strain limiter's inputs at this tick (StrainLimiter.prepare); alpha: (P,) the
    stiffness at this tick; ext: (3,) or (P, 3) the external acceleration (the gravity the authored
    pose does not hold, motion.felt_gravity, and the user force), m/s^2; beta, goals_before:
    the damping of the return and the goals at the start of the tick (integrate.step).
    shapes: with colliders, (their matrices at the end and at the start of the tick, how deep
    the authored pose puts each capsule in each of them): the body is kept out of them inside
    the strain limiting, checked along its motion from the start of the tick, with friction
    where it touches them; state.touching says whether it did. terms_k: the tick's
    integrate.terms, when the caller made them for many ticks at once. strength: the contacts'
    pin strengths this tick (holds.Schedule.at), when they change over the shot.
    """
    before = integrate.step(state, goals, alpha, ext, h, beta, goals_before, terms_k)
    integrate.bound(state, goals, model.radii)
    P = model.body.n_particles
    contact = None
    if shapes is not None:
        now, then, allow = shapes
        contact = model.collisions.tick(now, then, before, state.positions, allow, state.near)
    solved, iterations, _err = model.limiter.solve_row(
        state.positions.tolist(), row, state.warm, collide=contact, strength=strength
    )
    x_new = np.fromiter(chain.from_iterable(solved), float, 3 * P).reshape(P, 3)
    x_new = integrate.held_back(x_new, goals, model.body.root_particle, model.reach)
    state.velocities = (x_new - before) / h  # the corrections become motion
    if contact is not None:
        state.touching = contact.touching
    state.positions = x_new
    return iterations
