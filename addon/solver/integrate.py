"""The damped goal-chasing step (talk eq. 1-2) and the Gaussian stiffening (talk section 1.3)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .body import REGIONS


@dataclass
class State:
    """Time-varying particle state. positions: (P, 3) m, world. velocities: (P, 3) m/s, world."""

    positions: np.ndarray
    velocities: np.ndarray


def particle_stiffness(body, settings) -> np.ndarray:
    """(P,) alpha per particle from the per-region stiffness settings."""
    by_region = np.array([getattr(settings, "stiffness_" + r) for r in REGIONS])
    return by_region[body.particle_region]


def effective_stiffness(alpha: np.ndarray, accel_norm: np.ndarray, settings) -> np.ndarray:
    """(K, P) alpha per tick and particle.

    alpha_eff = alpha + (alpha_calm - alpha) exp(-|a|^2 / (2 sigma^2)), where a is the smoothed
    vehicle acceleration at the seat. Stiffening never softens: a particle already stiffer than
    alpha_calm keeps its own alpha (so the rigid preset stays rigid).
    """
    alpha = np.asarray(alpha, float)
    if not settings.calm_enabled:
        return np.broadcast_to(alpha, (len(accel_norm), len(alpha))).copy()
    gauss = np.exp(-np.square(accel_norm) / (2.0 * settings.calm_sigma ** 2))
    return alpha + np.maximum(settings.calm_stiffness - alpha, 0.0) * gauss[:, None]


def step(state: State, goals: np.ndarray, alpha: np.ndarray, ext_accel: np.ndarray, h: float) -> np.ndarray:
    """Advance `state` in place by one tick and return the positions before the step.

    v(t+h) = alpha (g(t+h) - x(t)) / h + (1 - alpha) v(t) + h (1 - alpha) a_ext
    x(t+h) = x(t) + h v(t+h)

    goals: (P, 3) goal positions at the END of the step, so a goal moving at constant velocity is
    tracked with no lag. alpha: (P,). ext_accel: (3,) or (P, 3) external acceleration, m/s^2.
    The external term is weighted by (1 - alpha) so that a uniform acceleration deflects a
    particle exactly as far as the opposite acceleration of its goal would, and alpha = 1 stays
    exactly on the goal.
    """
    x, v = state.positions, state.velocities
    a = alpha[:, None]
    v_new = a * (goals - x) / h + (1.0 - a) * v + h * (1.0 - a) * ext_accel
    state.velocities = v_new
    state.positions = x + h * v_new
    return x
