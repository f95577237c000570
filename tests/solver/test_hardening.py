"""Valid input the solver used to crash on or mishandle, and the seeded fuzz (issue 19).

Every case here is inside the documented ranges of the settings: the solver must not raise
anything but its own errors, must keep its promises (lengths exact, contacts held or reported,
joints bounded), and must keep a jump, a giant force or a missing stiffness from flinging the
body out of the vehicle.
"""

import math

import numpy as np
import pytest

from addon.solver import Body, Settings, preset, simulate
from addon.solver.body import base_role
from addon.solver.timeline import CONTACT_TOLERANCE
from devkit import synthetic as syn

from . import fuzzgen
from .helpers import crash_vehicle


def _reordered(body, first_roles=("thigh", "shin", "foot", "toe")):
    """The same body with its bones in another armature order: legs first (as CMU files have
    them), the rest after, parents not necessarily before children."""
    legs = [b for b in range(body.n_bones) if base_role(body.roles[b]) in first_roles]
    rest = [b for b in range(body.n_bones) if b not in legs]
    order = legs + rest[::-1]
    where = {b: i for i, b in enumerate(order)}
    heads = body.rest[:, :3, 3]
    tails = heads + body.rest[:, :3, 1] * body.lengths[:, None]
    rebuilt = Body.build(
        [body.names[b] for b in order],
        [where[body.parents[b]] if body.parents[b] >= 0 else -1 for b in order],
        heads[order],
        tails[order],
        [body.roles[b] for b in order],
        rest_matrices=body.rest[order],
    )
    return rebuilt, order


def _side_slope(frames, angle=math.radians(10)):
    return np.stack([syn.rotation_y(angle)] * frames)


def _length_error(body, r):
    heads = np.array([u.head for u in body.units for _ in u.points])
    pts = np.array([c for u in body.units for c in u.points])
    got = np.linalg.norm(r.positions[:, pts] - r.positions[:, heads], axis=-1)
    want = np.linalg.norm(r.goals[:, pts] - r.goals[:, heads], axis=-1)
    return np.abs(got / want - 1).max()


@pytest.mark.parametrize("make", [syn.metarig_rider, syn.mixamo_rider, syn.standing_rider])
def test_bone_order_does_not_matter_on_a_slope(make):
    """Legs before arms used to index the balance solve's contacts wrongly (IndexError)."""
    body = make()
    # Seated, a rider balancing against what it feels: the slope needs the balance.
    settings = preset("truck_bed_standing") if make is syn.standing_rider else Settings(lean_into_acceleration=1.0)
    veh = _side_slope(24)
    a = simulate(body, settings, syn.static_inputs(body, veh), 24)
    other, order = _reordered(body)
    b = simulate(other, settings, syn.static_inputs(other, veh), 24)
    assert b.stats.balanced_frames == a.stats.balanced_frames > 0, "the slope must need balance"
    for name in ("spine.006", "mixamorig:Head", "hand.L", "mixamorig:LeftHand"):
        if name in body.names:
            i, j = body.names.index(name), other.names.index(name)
            d = np.abs(a.world[:, i] - b.world[:, j]).max()
            # The balance solve stops at a micron, so the order of its sums shows at that size.
            assert d < 1e-5, f"{name} moves by {d:.2e} m when the bones come in another order"


@pytest.mark.parametrize(
    "changes",
    [
        {"fabrik_iterations": 200},
        {"cone_spine": 0.0, "cone_neck": 0.0, "fabrik_iterations": 200},
        {"user_force_x": 1e5, "user_force_z": -1e5, "body_mass": 1.0},
        {"gravity_scale": 10.0, "fabrik_iterations": 200, "hinge_max": 1.0},
        {"stiffness_spine": 0.0, "stiffness_neck_head": 0.0, "stiffness_arms": 0.0, "calm_enabled": False},
    ],
)
def test_extreme_settings_in_a_120_fps_crash_keep_the_promises(changes):
    body = syn.metarig_rider()
    veh = crash_vehicle(120, duration=1.2, v0=13.9, pulse=0.05)  # a 28 g pulse
    r = simulate(body, Settings(**changes), syn.static_inputs(body, veh), 120)
    assert np.isfinite(r.positions).all() and np.isfinite(r.rotation).all()
    err = _length_error(body, r)
    assert err < 1e-6, f"{changes}: a bone length drifts by {err:.2e}"
    reach = np.linalg.norm(r.positions - r.goals, axis=-1).max()
    assert reach < 0.6 * body.size, f"{changes}: a joint is {reach:.2f} m from its goal"
    held = fuzzgen.held_contacts(body, Settings(**changes))
    measured = np.linalg.norm(r.positions[:, held] - r.goals[:, held], axis=-1).max(axis=1)
    assert np.array_equal(measured > CONTACT_TOLERANCE, r.contact_lost), (
        "the frames reported as letting go must be exactly those that do"
    )
    assert r.contact_lost.any() == any("let go" in w for w in r.warnings)


def test_a_jump_just_under_the_cut_distance_is_a_cut_at_120_fps():
    body = syn.metarig_rider()
    pos = np.zeros((120, 3))
    pos[60:] += [0.0, -4.9, 0.0]  # 4.9 m in 1/120 s: 588 m/s
    veh = syn.translation_track(pos)
    r = simulate(body, Settings(), syn.static_inputs(body, veh), 120)
    assert 60 in r.cuts, f"the jump must be a cut, cuts are {r.cuts}"
    assert np.linalg.norm(r.positions - r.goals, axis=-1).max() < 1e-6, "after a cut the body starts settled"
    # The old threshold alone: no cut, and the body was thrown metres.
    r = simulate(body, Settings(cut_acceleration=1e7), syn.static_inputs(body, veh), 120)
    assert 60 not in r.cuts
    assert np.linalg.norm(r.positions - r.goals, axis=-1).max() < 0.6 * body.size


def test_a_cut_by_speed_is_not_repeated_on_the_frame_after_it():
    body = syn.metarig_rider()
    t = np.arange(100) / 24.0
    pos = np.outer(t * 20.0, syn.FORWARD)
    pos[50:] += [3.0, 0.0, 0.0]
    r = simulate(body, Settings(), syn.static_inputs(body, syn.translation_track(pos)), 24)
    assert r.cuts == (0, 50), r.cuts


def test_no_stiffness_no_pelvis_contact_and_a_push_cannot_throw_the_rider_out():
    body = syn.metarig_rider()
    veh = syn.braking_vehicle(24, duration=4.0)
    settings = Settings(
        stiffness_pelvis=0.0,
        contact_pelvis=False,
        contact_feet=False,
        contact_hands=False,
        user_force_y=2000.0,
        calm_enabled=False,
    )
    r = simulate(body, settings, syn.static_inputs(body, veh), 24)
    root = body.root_particle
    off = np.linalg.norm(r.positions[:, root] - r.goals[:, root], axis=-1).max()
    assert off <= 0.2 * body.size + 1e-9, f"the pelvis left its place by {off:.2f} m"
    assert off > 0.1 * body.size, "the push does move the pelvis"


def test_bent_split_limb_halves_stay_exact_with_the_rigid_preset():
    """Deform rigs whose limb halves are not in line: the two-bone reach used to straighten
    them (3.9 mm off with the rigid preset)."""
    body = syn.split_limb_rider(bend=0.03)
    veh = syn.braking_vehicle(24)
    r = simulate(body, preset("rigid"), syn.static_inputs(body, veh), 24)
    assert np.abs(r.positions - r.goals).max() < 1e-9
    r = simulate(body, Settings(), syn.static_inputs(body, veh), 24)
    assert r.stats.max_contact_error < 1e-9 and r.stats.mean_iterations < 1.01, (
        "the reach holds bent halves on their contacts in one iteration"
    )


# The seeded fuzz. Each case is fuzzgen.check_case(seed): own bodies (any bone order), settings
# anywhere in range or a user's preset, violent vehicles. scripts/fuzz_solver.py runs thousands.
FUZZ_RANDOM = range(0, 200)
FUZZ_PRESETS = range(10000, 10120)


# Issue 30's neighbourhood: solver rates of 10 to 24 Hz against vibrations of 15 to 60 Hz.
FUZZ_ALIASING = range(20000, 20060)
# Issue 43's: bodies whose spine, neck and clavicles have children starting nearly on their line
# (4 of these 200 put a joint of the keys 2.0 to 4.9 mm from the solver's before such clusters kept
# their twist; 65 of 2000 in scripts/fuzz_solver.py --lines).
FUZZ_LINES = range(0, 200)


@pytest.mark.parametrize(
    "maker, seeds",
    [("random", FUZZ_RANDOM), ("presets", FUZZ_PRESETS), ("aliasing", FUZZ_ALIASING), ("lines", FUZZ_LINES)],
)
def test_seeded_fuzz(maker, seeds):
    make = {"presets": fuzzgen.preset_settings, "aliasing": fuzzgen.aliasing_settings}.get(
        maker, fuzzgen.random_settings
    )
    vehicle = fuzzgen.vibration_vehicle if maker == "aliasing" else None
    problems, refused = [], 0
    for seed in seeds:
        out = fuzzgen.check_case(seed, make, vehicle, lines=maker == "lines")
        refused += out.refused is not None
        if out.problem:
            problems.append(f"{out.description}: {out.problem}")
    assert not problems, "\n".join(problems)
    assert refused <= len(seeds) // 20, f"{refused} of {len(seeds)} valid cases refused"


def test_fuzz_checks_catch_what_they_look_for():
    """The fuzz's own measurements fail on a broken result (so a pass means something)."""
    body, settings, inputs, fps, _ = fuzzgen.random_case(3, fuzzgen.preset_settings)
    good = simulate(body, settings, inputs, fps)
    bad = good.positions.copy()
    bad[:, body.units[3].points[0]] += 0.01
    heads = np.array([u.head for u in body.units for _ in u.points])
    pts = np.array([c for u in body.units for c in u.points])
    got = np.linalg.norm(bad[:, pts] - bad[:, heads], axis=-1)
    want = np.linalg.norm(good.goals[:, pts] - good.goals[:, heads], axis=-1)
    assert np.abs(got / want - 1).max() > 1e-5
    assert fuzzgen.body_size(body) == pytest.approx(body.size, rel=1e-12)


def test_a_vibration_faster_than_the_solver_rate_can_follow_is_warned_about():
    """Issue 30: a 25 Hz shake at 60 fps seen by a 10 Hz solver is aliased; the bake says so and
    how to fix it. The same shake at 60 Hz, a 3 Hz sway at 10 Hz and a braking car are quiet."""
    body = syn.metarig_rider()
    fps, n = 60, 180
    t = np.arange(n) / fps

    def shaking(freq):
        m = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
        m[:, 2, 3] = 0.02 * np.sin(2 * np.pi * freq * t)
        return m

    def warned(vehicle, rate):
        r = simulate(body, Settings(solver_rate=rate), syn.static_inputs(body, vehicle), fps)
        return [w for w in r.warnings if "solver rate" in w]

    got = warned(shaking(25.0), 10)
    assert len(got) == 1 and "25 Hz" in got[0] and "solver_rate to 50 Hz" in got[0], got
    assert warned(shaking(25.0), 60) == []
    assert warned(shaking(3.0), 10) == []
    assert warned(syn.braking_vehicle(fps), 10) == []


def test_issue_30s_case_as_described_stays_within_the_bound():
    """The case of issue 30 as its text gives it (its seed is not given, and no seed of this
    fuzz generator makes it): a seated body with split limbs, three spine bones and no neck,
    2.92 m stretched; 28 frames at 29.97 fps of a 30 Hz, 4.2 cm vibration from rest; a 10 Hz
    solver and the listed settings. No joint ends farther from its goal than the bound."""
    for seed in range(1000):
        body, seated = fuzzgen.random_body(np.random.default_rng(seed))
        names = set(body.names)
        if seated and "spine2" in names and not {"spine3", "neck0"} & names and "upper_arm.001.L" in names:
            break
    body = body.scaled(2.92 / body.size)
    fps, n = 29.97, 28
    vehicle = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    vehicle[:, 2, 3] = 0.042 * np.sin(2 * np.pi * 30.0 * np.arange(n) / fps)
    settings = Settings(
        solver_rate=10,
        balance_enabled=False,
        stiffness_spine=0.588,
        stiffness_neck_head=1.0,
        stiffness_arms=0.966,
        stiffness_legs=0.658,
        calm_sigma=0.0232,
        accel_smoothing=0.292,
        lean_into_acceleration=0.57,
    )
    r = simulate(body, settings, syn.static_inputs(body, vehicle), fps)
    far = np.linalg.norm(r.positions - r.goals, axis=-1).max()
    assert far <= 0.6 * body.size, f"a joint {far:.2f} m from its goal (bound {0.6 * body.size:.2f} m)"
