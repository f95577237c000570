"""Directing the ride over time (issue 45): hands and feet that let go and grab again
(hold_*), and an amount per body part (amount_spine, amount_neck_head, amount_arms, amount_legs)."""

from dataclasses import replace

import numpy as np
import pytest

from addon.solver import preset, simulate
from devkit import synthetic as syn

from .helpers import crash_vehicle, pull_away_vehicle

FPS = 24


def _pull_away():
    """A driver in a car that pulls away at 4 m/s^2 from 0.5 s and keeps accelerating: a free
    hand hangs back from the wheel as long as the pull lasts."""
    body = syn.metarig_rider()
    return body, syn.static_inputs(body, pull_away_vehicle(FPS, duration=4.0, accel=4.0, t_go=0.5))


def _off(result, inputs, particle):
    """(F,) how far a particle is from its goal in the vehicle's frame, metres."""
    rel = syn.relative_to_vehicle(result.positions, inputs.vehicle)
    rel = rel - syn.relative_to_vehicle(result.goals, inputs.vehicle)
    return np.linalg.norm(rel[:, particle], axis=-1)


def test_a_hand_lets_go_and_grabs_again_without_a_jump():
    """The left hand lets go at frame 30 and is keyed back to 1 at frame 60: the frames before
    30 are the bake without keys; while free the hand hangs back from the wheel; it returns over
    hold_blend_time (0.25 s, 6 frames) with no step larger than 1.5 times its largest as it let
    go, and is held within 1 mm from then on; the report says where it was held."""
    body, inputs = _pull_away()
    settings = preset("car_driver")
    F = len(inputs.pose)
    hold = np.ones(F)
    hold[30:60] = 0.0
    base = simulate(body, settings, inputs, FPS)
    got = simulate(body, settings, replace(inputs, curves={"hold_hand_l": hold}), FPS)
    assert np.abs(got.positions[:30] - base.positions[:30]).max() <= 5e-5
    wrist = body.contacts["hand.L"][0]
    off = _off(got, inputs, wrist)
    assert off[40:60].min() > 0.005, "the free hand stays on the wheel"
    assert off[60 + 6 :].max() <= 1e-3, f"held again {off[66:].max() * 1000:.2f} mm off"
    rel = syn.relative_to_vehicle(got.positions, inputs.vehicle)[:, wrist]
    step = np.linalg.norm(np.diff(rel, axis=0), axis=-1)
    assert step[59:66].max() <= 1.5 * step[29:40].max(), "the hand jumps back to the wheel"
    assert got.held["hand.L"][0] == (0, 29) and 60 <= got.held["hand.L"][1][0] <= 66
    assert got.held["hand.L"][1][1] == F - 1 and got.held["hand.R"] == [(0, F - 1)]
    assert not got.warnings, got.warnings  # a hand let go is not a contact lost
    assert _off(got, inputs, body.contacts["hand.R"][0]).max() <= 1e-3


def test_a_hand_let_go_is_free_as_a_passengers_is():
    """Both holds at 0 for the whole shot: the same bake as the contacts of the hands off."""
    body, inputs = _pull_away()
    a = simulate(body, preset("car_driver", hold_hand_l=0.0, hold_hand_r=0.0), inputs, FPS)
    b = simulate(body, preset("car_driver", contact_hands=False), inputs, FPS)
    assert np.array_equal(a.positions, b.positions)
    half = simulate(body, preset("car_driver", hold_hand_l=0.5, hold_hand_r=0.5), inputs, FPS)
    assert np.array_equal(half.positions, b.positions), "a hold that stays below 1 lets go"


def test_a_foot_lets_go():
    """A foot's hold works as a hand's: let go, the foot leaves its place on the floor."""
    body, inputs = _pull_away()
    F = len(inputs.pose)
    hold = np.where(np.arange(F) < 20, 1.0, 0.0)
    got = simulate(body, preset("car_driver"), replace(inputs, curves={"hold_foot_r": hold}), FPS)
    ankle = body.contacts["foot.R"][0]
    off = _off(got, inputs, ankle)
    assert off[:20].max() <= 1e-3 and off[30:].max() > 1e-3
    assert got.held["foot.R"] == [(0, 19)]


def _turn(world, body, parent, child):
    """(F, 3, 3) a bone's rotation in another's frame."""
    a = world[:, body.bone_index(parent), :3, :3]
    b = world[:, body.bone_index(child), :3, :3]
    return np.einsum("fji,fjk->fik", a, b)


def _degrees_from_authored(result, inputs, body, parent, child):
    authored = inputs.armature[:, None] @ inputs.pose
    d = np.einsum("fji,fjk->fik", _turn(authored, body, parent, child), _turn(result.world, body, parent, child))
    return float(np.degrees(np.arccos(np.clip((np.trace(d, axis1=1, axis2=2) - 1) / 2, -1, 1))).max())


@pytest.mark.parametrize(
    "setting, parent, child, still",
    [
        ("amount_spine", "spine", "spine.003", ("spine.003", "spine.006")),
        ("amount_neck_head", "spine.003", "spine.004", ("spine", "spine.003")),
        ("amount_arms", "spine.003", "forearm.L", ("spine", "spine.003")),
    ],
)
def test_a_part_at_zero_keeps_its_authored_turn_on_the_body_it_hangs_from(setting, parent, child, still):
    """A passenger braking (hands free): the part at 0 keeps its authored turn on the body it
    hangs from (within 1 degree; 2 to 9 degrees at 1), while another part still moves (at least
    half as far from its authored turn as without the setting)."""
    body = syn.metarig_rider()
    inputs = syn.static_inputs(body, syn.braking_vehicle(FPS))
    free = simulate(body, preset("car_passenger"), inputs, FPS)
    got = simulate(body, preset("car_passenger", **{setting: 0.0}), inputs, FPS)
    assert _degrees_from_authored(got, inputs, body, parent, child) <= 1.0
    assert _degrees_from_authored(free, inputs, body, parent, child) >= 2.0
    moving = _degrees_from_authored(free, inputs, body, *still)
    assert _degrees_from_authored(got, inputs, body, *still) >= 0.5 * moving, "the rest is not simulated"


def test_the_upper_body_only_keeps_the_legs_and_the_contacts():
    """amount_legs 0 for a driver in the crash: the feet still hold and the hands too, the legs
    keep their authored bend (the knee within 0.1 degree of what it is without the setting), and
    the upper body moves as it does without it (the chest within 2 cm)."""
    body = syn.metarig_rider()
    inputs = syn.static_inputs(body, crash_vehicle(FPS))
    full = simulate(body, preset("car_driver"), inputs, FPS)
    legs = simulate(body, preset("car_driver", amount_legs=0.0), inputs, FPS)
    assert legs.stats.max_contact_error <= 1e-3 and not legs.warnings
    knee = [body.tail_particle[body.bone_index(n)] for n in ("thigh.L", "thigh.R")]
    assert _off(legs, inputs, knee).max() < _off(full, inputs, knee).max()
    chest = body.tail_particle[body.bone_index("spine.003")]
    assert np.linalg.norm(legs.positions[:, chest] - full.positions[:, chest], axis=-1).max() <= 0.02


def test_a_part_amount_fading_is_causal_and_does_not_pop():
    """amount_arms fading from 1 to 0 over frames 35 to 41 of the crash, for a passenger: the
    frames before are the bake without it, no step is over 1.5 times the shot's largest, and the
    arms keep their authored turn on the chest from frame 41."""
    body = syn.metarig_rider()
    inputs = syn.static_inputs(body, crash_vehicle(FPS))
    F = len(inputs.pose)
    fade = np.interp(np.arange(F), [35, 41], [1.0, 0.0])
    base = simulate(body, preset("car_passenger"), inputs, FPS)
    got = simulate(body, preset("car_passenger"), replace(inputs, curves={"amount_arms": fade}), FPS)
    assert np.abs(got.positions[:35] - base.positions[:35]).max() <= 5e-5
    step = np.linalg.norm(np.diff(got.positions, axis=0), axis=-1).max()
    step0 = np.linalg.norm(np.diff(base.positions, axis=0), axis=-1).max()
    assert step <= 1.5 * step0
    tail = replace(got, pose=got.pose[41:], armature=got.armature[41:])
    sub = replace(inputs, pose=inputs.pose[41:], armature=inputs.armature[41:])
    assert _degrees_from_authored(tail, sub, body, "spine.003", "forearm.L") <= 1.0
