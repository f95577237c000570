"""Shared scenarios for the solver tests: the test bodies, vehicle motions, measurements."""

import numpy as np

from addon.solver import Settings, simulate
from devkit import synthetic as syn

BODIES = {
    "metarig": (syn.metarig_rider, "spine.006", "spine.003"),
    "mixamo": (syn.mixamo_rider, "mixamorig:Head", "mixamorig:Spine3"),
    "split": (syn.split_limb_rider, "spine.006", "spine.003"),
}


def body_and_bones(kind):
    make, head, chest = BODIES[kind]
    body = make()
    return body, body.tail_particle[body.bone_index(head)], body.tail_particle[body.bone_index(chest)]


def run(body, vehicle, fps, settings=None, inputs=None):
    inputs = inputs or syn.static_inputs(body, vehicle)
    return simulate(body, settings or Settings(), inputs, fps)


def forward_excursion(result, vehicle, particle):
    """(F,) how far a particle is ahead of its goal along the vehicle's forward axis, metres."""
    sim = syn.relative_to_vehicle(result.positions, vehicle)[:, particle]
    goal = syn.relative_to_vehicle(result.goals, vehicle)[:, particle]
    return (sim - goal) @ syn.FORWARD


def steady_lag(alpha, h, accel):
    """The steady lag of a free particle behind a goal accelerating at `accel` (METHOD 1.2)."""
    return (1 - alpha) * h * h * accel / alpha


def pull_away_vehicle(fps, duration=4.0, accel=3.0, t_go=1.0):
    """A car that stands, then accelerates forward at `accel` m/s^2."""
    t = np.arange(int(round(duration * fps)) + 1) / fps
    d = 0.5 * accel * np.clip(t - t_go, 0, None) ** 2
    return syn.translation_track(d[:, None] * syn.FORWARD)


def crash_vehicle(fps, duration=2.0, v0=13.9, pulse=0.1, t_hit=0.5):
    """A car at v0 m/s that hits a wall at t_hit and stops over `pulse` seconds, then stands."""
    t = np.arange(int(duration * fps) + 1) / fps
    tb = np.clip(t - t_hit, 0, pulse)
    d = v0 * np.minimum(t, t_hit) + v0 * tb - 0.5 * (v0 / pulse) * tb**2
    return syn.translation_track(d[:, None] * syn.FORWARD)
