"""The damped goal-chasing step (talk eq. 1-2) and the Gaussian stiffening (talk section 1.3)."""

from __future__ import annotations

import numpy as np

from .body import REGIONS


def particle_stiffness(body, settings) -> np.ndarray:
    """(P,) alpha per particle from the per-region stiffness settings."""
    by_region = np.array([getattr(settings, "stiffness_" + r) for r in REGIONS])
    return by_region[body.particle_region]


def effective_stiffness(alpha: np.ndarray, accel_norm: np.ndarray, settings, calm=None) -> np.ndarray:
    """(K, P) alpha per tick and particle; alpha: (P,), or (K, P) when a stiffness is keyed.

    alpha_eff = alpha + (alpha_calm - alpha) exp(-|a|^2 / (2 sigma^2)), where a is the smoothed
    vehicle acceleration at the seat. Stiffening never softens: a particle already stiffer than
    alpha_calm keeps its own alpha (so the rigid preset stays rigid). calm: (K,) alpha_calm at
    the ticks when it is keyed, else the settings'.
    """
    alpha = np.asarray(alpha, float)
    if not settings.calm_enabled:
        return np.broadcast_to(alpha, (len(accel_norm), alpha.shape[-1])).copy()
    gauss = np.exp(-np.square(accel_norm) / (2.0 * settings.calm_sigma**2))
    if settings.calm_rise_time > 0 and len(gauss) > 1:
        # Rising by at most h / rise_time a tick, falling at once: w_k = min(gauss_k, w_(k-1) + c),
        # which is c k + the running minimum of gauss_j - c j.
        c = settings.tick / settings.calm_rise_time
        ramp = c * np.arange(len(gauss))
        gauss = np.minimum.accumulate(gauss - ramp) + ramp
    level = settings.calm_stiffness if calm is None else np.asarray(calm, float)[:, None]
    return alpha + np.maximum(level - alpha, 0.0) * gauss[:, None]


def damping(alpha: np.ndarray, settings) -> np.ndarray | None:
    """(K, P) the share of the velocity relative to the goal's that a tick removes, for the
    damping ratio `recovery_damping` of the spring that alpha makes (omega = sqrt(alpha) / h,
    so beta = 2 zeta sqrt(alpha), at most 1); None for the talk's own (1 - alpha)."""
    if settings.recovery_damping <= 0:
        return None
    return np.minimum(2.0 * settings.recovery_damping * np.sqrt(alpha), 1.0)


def terms(alpha, ext_accel, h, beta=None, goals=None, goals_before=None):
    """What `step` reads that does not depend on the positions, for K ticks at once: alpha (K, P),
    ext_accel (K, 3) or (K, P, 3) (or anything that broadcasts to (K, P, 3)), beta (K, P) with
    goals and goals_before (K, P, 3), or None. Returns (the share of the velocity kept (K, P, 1),
    the goals' velocity (K, P, 3) or None, the external term (K, P, 3)): the same arithmetic as
    step would do tick by tick, so the same numbers."""
    if beta is None:
        keep, vg = 1.0 - alpha[..., None], None
    else:
        keep, vg = 1.0 - beta[..., None], (goals - goals_before) / h
    return keep, vg, h * keep * ext_accel


def step(
    state,
    goals: np.ndarray,
    alpha: np.ndarray,
    ext_accel: np.ndarray,
    h: float,
    beta=None,
    goals_before=None,
    terms_k=None,
):
    """Advance `state` (a model.State: positions, velocities) in place by one tick and return
    the positions before the step.

    v(t+h) = alpha (g(t+h) - x(t)) / h + (1 - alpha) v(t) + h (1 - alpha) a_ext
    x(t+h) = x(t) + h v(t+h)

    goals: (P, 3) goal positions at the END of the step, so a goal moving at constant velocity is
    tracked with no lag. alpha: (P,). ext_accel: (3,) or (P, 3) external acceleration, m/s^2.
    The external term is weighted by (1 - alpha) so that a uniform acceleration deflects a
    particle exactly as far as the opposite acceleration of its goal would, and alpha = 1 stays
    exactly on the goal.

    beta: (P,) with goals_before (P, 3), the goals at the start of the step: the velocity
    relative to the goal's, vg = (goals - goals_before) / h, keeps (1 - beta) of itself instead
    of (1 - alpha),
        v(t+h) = vg + alpha (g(t) - x(t)) / h + (1 - beta) (v(t) - vg) + h (1 - beta) a_ext,
    which is the equation above when beta = alpha; beta = 2 zeta sqrt(alpha) makes the return a
    spring of damping ratio zeta (see `damping`). The external term takes (1 - beta) here, as
    the goal's acceleration does (its steady lag is (1 - beta) h^2 a / alpha), so a uniform
    acceleration still deflects a particle exactly as far as the opposite acceleration of its
    goal: a tilted vehicle pushes the body as the same acceleration would.

    terms_k: this tick's part of `terms` (made for many ticks at once by the caller; made here
    when None).
    """
    if terms_k is None:
        one = terms(
            alpha[None],
            np.asarray(ext_accel, float)[None],
            h,
            None if beta is None else beta[None],
            None if beta is None else goals[None],
            None if beta is None else goals_before[None],
        )
        terms_k = tuple(None if t is None else t[0] for t in one)
    keep, vg, push = terms_k
    x, v = state.positions, state.velocities
    a = alpha[:, None]
    if vg is None:
        v_new = a * (goals - x) / h + keep * v + push
    else:
        # The same pull, with its own damping of the velocity relative to the goal's: with
        # beta = alpha this is the line above.
        v_new = vg + a * (goals_before - x) / h + keep * (v - vg) + push
    state.velocities = v_new
    state.positions = x + h * v_new
    return x


# How far a joint may get from its goal, as shares of the body's stretched size (Body.size,
# about 2.5 m for an adult): the pelvis a fifth (50 cm), every other joint a half (1.25 m) after
# the step, and 60 % (1.5 m, less than the body's height) after strain limiting. Ordinary
# driving and a 50 km/h crash stay inside (the head folds about 1.1 m at most); a user force of
# 1e5 N, a stiffness of 0 with no pelvis contact, or a vehicle that jumps would otherwise fling
# the body out of the vehicle.
ROOT_REACH = 0.2
JOINT_REACH = 0.5
# No joint ends a tick farther than this share of Body.size from its goal (see `held_back`).
MAX_REACH = 0.6


def reach_radii(body) -> np.ndarray:
    """(P,) metres: how far each particle may be from its goal after the step."""
    r = np.full(body.n_particles, JOINT_REACH * body.size)
    r[body.root_particle] = ROOT_REACH * body.size
    return r


def bound(state, goals: np.ndarray, radii: np.ndarray) -> None:
    """Pull particles farther than `radii` (P,) from their goals (P, 3) back onto that sphere,
    in place. The velocity is made consistent by the caller's fix-up after strain limiting."""
    d = state.positions - goals
    if np.abs(d).max() <= 0.5 * radii.min():
        # Every particle well inside its sphere (the usual case: no coordinate farther than
        # half the least radius, so no distance farther than 0.87 of it): the exact test
        # below would move none.
        return
    n2 = np.einsum("ij,ij->i", d, d)
    over = n2 > radii * radii
    if over.any():
        k = radii[over] / np.sqrt(n2[over])
        state.positions = state.positions.copy()
        state.positions[over] = goals[over] + d[over] * k[:, None]


def held_back(points: np.ndarray, goals: np.ndarray, root: int, limit: float) -> np.ndarray:
    """The last guard on bounded motion: strain-limited points (P, 3) with a joint farther than
    `limit` (m) from its goal become the goal pose moved by the root's deviation, which keeps
    every bone length and brings every joint within ROOT_REACH of its goal. Only absurd input
    (a user force of tonnes, no stiffness and no contacts) gets here; the points are returned
    unchanged otherwise."""
    d = points - goals
    # The same test on the largest coordinate first (it passes the exact one with room to
    # spare), which is cheaper.
    if np.abs(d).max() <= 0.5 * limit or np.einsum("ij,ij->i", d, d).max() <= limit * limit:
        return points
    return goals + d[root]
