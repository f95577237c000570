"""Balance IK (METHOD.md section 2, property 7)."""

import numpy as np
import pytest

from addon.solver import Settings, simulate
from addon.solver.balance import BalanceModel, _plane_axes
from addon.solver.pose import joint_points
from devkit import synthetic as syn

from .helpers import body_and_bones

RIGID = dict(stiffness_pelvis=1.0, stiffness_spine=1.0, stiffness_neck_head=1.0, stiffness_arms=1.0, stiffness_legs=1.0)
STANDING = dict(balance_mode="STANDING", contact_hands=False)


def _world(body, vehicle):
    inp = syn.static_inputs(body, vehicle)
    return inp.armature[:, None] @ inp.pose


def _still(matrix, frames=3):
    return np.broadcast_to(matrix, (frames, 4, 4)).copy()


def _horizontal_distance(model, world, vehicle, com):
    plane = _plane_axes(np.tile([0, 0, -1.0], (len(world), 1)))
    ref, _bad = model._reference(joint_points(model.body, world), model.com(world), vehicle, plane)
    return np.linalg.norm(ref - np.einsum("fij,fj->fi", plane, com), axis=-1)


def _random_pose(model, world, rng, scale=0.3):
    d = rng.normal(scale=scale, size=(len(world), model.n_units, 3))
    return model.rotate_subtrees(world, d, rng.normal(scale=0.05, size=(len(world), 3)))


@pytest.mark.parametrize("kind, mode", [("metarig", "SEATED"), ("mixamo", "SEATED"), ("metarig", "STANDING")])
def test_com_jacobian_matches_finite_differences(kind, mode):
    body, _, _ = body_and_bones(kind)
    model = BalanceModel(body, Settings(balance_mode=mode))
    rng = np.random.default_rng(11)
    world = _random_pose(model, _world(body, _still(np.eye(4), 20)), rng)  # 20 random poses
    jac = model.com_jacobian(world)
    eps = 1e-6
    U = model.n_units
    fd = np.empty_like(jac)
    for col in range(3 * U):
        d = np.zeros((len(world), U, 3))
        d[:, col // 3, col % 3] = eps
        fd[:, :, col] = (model.com(model.rotate_subtrees(world, d)) - model.com(model.rotate_subtrees(world, -d))) / (
            2 * eps
        )
    rel = np.linalg.norm(jac - fd, axis=(1, 2)) / np.linalg.norm(fd, axis=(1, 2))
    assert rel.max() < 1e-6, f"COM Jacobian off finite differences by {rel.max():.2e} (relative)"
    # Root translation moves the whole COM one for one.
    t = np.zeros((len(world), 3))
    t[:, 0] = eps
    zero = np.zeros((len(world), U, 3))
    dx = (model.com(model.rotate_subtrees(world, zero, t)) - model.com(model.rotate_subtrees(world, zero, -t))) / (
        2 * eps
    )
    assert np.abs(dx - [1, 0, 0]).max() < 1e-6


def test_contact_jacobian_matches_finite_differences():
    body, _, _ = body_and_bones("metarig")
    model = BalanceModel(body, Settings())
    world = _random_pose(model, _world(body, _still(np.eye(4), 5)), np.random.default_rng(12))
    pts = joint_points(body, world)[:, model.contacts]
    jac = model.contact_jacobian(world, pts)
    eps = 1e-6
    U = model.n_units
    for col in range(0, 3 * U, 5):
        d = np.zeros((len(world), U, 3))
        d[:, col // 3, col % 3] = eps
        plus = joint_points(body, model.rotate_subtrees(world, d))[:, model.contacts]
        minus = joint_points(body, model.rotate_subtrees(world, -d))[:, model.contacts]
        fd = ((plus - minus) / (2 * eps)).reshape(len(world), -1)
        assert np.abs(jac[:, :, col] - fd).max() < 1e-6, f"column {col}"


@pytest.mark.parametrize(
    "kind, extra", [("metarig", {}), ("mixamo", {}), ("standing", dict(STANDING, balance_reference="CLOSEST"))]
)
def test_balanced_pose_is_left_alone(kind, extra):
    """Level ground, no acceleration: the COM is over its reference, the pose must not change."""
    body = syn.standing_rider() if kind == "standing" else body_and_bones(kind)[0]
    yawed = _still(np.array([[0, -1, 0, 3], [1, 0, 0, -2], [0, 0, 1, 0.5], [0, 0, 0, 1.0]]))
    world = _world(body, yawed)
    res = BalanceModel(body, Settings(**extra)).solve(world, yawed, np.zeros((3, 3)))
    assert np.abs(res.world - world).max() < 1e-9, "a balanced pose must come out as it went in"
    assert not res.balanced.any() and not res.warnings


def test_balance_keeps_a_level_shot_exact_through_the_solver():
    """Property 1 with balance on: stiffness 1, constant velocity, level: the authored pose."""
    body, _, _ = body_and_bones("metarig")
    t = np.arange(49) / 24.0
    veh = syn.translation_track(np.outer(t * 15.0, syn.FORWARD))
    r = simulate(body, Settings(**RIGID), syn.static_inputs(body, veh), 24)
    assert np.abs(r.positions - r.goals).max() < 1e-9
    assert np.abs(r.pose - syn.static_inputs(body, veh).pose).max() < 1e-9
    assert r.stats.balanced_frames == 0


@pytest.mark.parametrize("reference", ["CENTROID", "AUTHORED"])
def test_standing_on_a_15_degree_slope(reference):
    body = syn.standing_rider()
    veh = _still(syn.rotation_x(np.radians(-15)))  # the front (-Y) pitched up: uphill ahead
    world = _world(body, veh)
    model = BalanceModel(body, Settings(**STANDING, balance_reference=reference))
    res = model.solve(world, veh, np.zeros((3, 3)))
    assert res.balanced.all() and not res.warnings, res.warnings
    before = _horizontal_distance(model, world, veh, model.com(world))
    after = _horizontal_distance(model, world, veh, model.com(res.world))
    assert np.all(after <= 0.1 * before), f"COM distance {before[0]:.3f} m -> {after[0]:.4f} m"
    p0, p1 = joint_points(body, world), joint_points(body, res.world)
    feet = model.contacts
    assert np.linalg.norm(p1[:, feet] - p0[:, feet], axis=-1).max() < 1e-3, "the feet slid"
    chest = body.tail_particle[body.bone_index("spine.003")]
    uphill = veh[0, :3, :3] @ syn.FORWARD
    uphill[2] = 0
    lean = (p1[:, chest] - p0[:, chest]) @ (uphill / np.linalg.norm(uphill))
    assert lean.min() > 0.05, f"the torso should lean uphill, moved {lean.min():.3f} m"


@pytest.mark.parametrize("kind", ["metarig", "mixamo"])
def test_seated_on_a_10_degree_side_slope(kind):
    """A seated rider that balances against what it feels (lean_into_acceleration 1) leans
    uphill on a side slope, as the talk's figure 3 shows."""
    body, head, chest = body_and_bones(kind)
    veh = _still(syn.rotation_y(np.radians(10)))  # the rider's left (+X) side down
    world = _world(body, veh)
    s = Settings(lean_into_acceleration=1.0)
    model = BalanceModel(body, s)
    res = model.solve(world, veh, np.zeros((3, 3)))
    assert res.balanced.all() and not res.warnings, res.warnings
    before = _horizontal_distance(model, world, veh, model.com(world))
    after = _horizontal_distance(model, world, veh, model.com(res.world))
    assert np.all(after < 0.5 * before), f"COM distance {before[0]:.3f} -> {after[0]:.3f} m"
    p0, p1 = joint_points(body, world), joint_points(body, res.world)
    pelvis = np.linalg.norm(p1[:, body.root_particle] - p0[:, body.root_particle], axis=-1)
    assert pelvis.max() <= s.tether_radius, "the pelvis left its tether"
    hands = list(body.contacts["hand.L"] + body.contacts["hand.R"])
    assert np.linalg.norm(p1[:, hands] - p0[:, hands], axis=-1).max() < 1e-3, "the hands left the wheel"
    uphill = veh[0, :3, :3] @ np.array([-1.0, 0, 0])  # toward the raised right side
    assert ((p1[:, head] - p0[:, head]) @ uphill).min() > 0.02, "the body should lean uphill"
    assert ((p1[:, chest] - p0[:, chest]) @ uphill).min() > 0.0


@pytest.mark.parametrize(
    "tilt", [syn.rotation_y(np.radians(10)), syn.rotation_x(np.radians(-8))], ids=["roll", "pitch"]
)
def test_a_seated_rider_keeps_its_posture_upright_in_its_vehicle(tilt):
    """Seated with lean_into_acceleration 0 (the car presets), the upright the balance holds
    the posture against is the vehicle's own: a car that rolls in a turn or dives when it brakes
    does not lean the rider into the turn or back (before, it straightened the upper body
    against world gravity, as on a slope)."""
    body, _head, _chest = body_and_bones("metarig")
    veh = _still(tilt)
    world = _world(body, veh)
    res = BalanceModel(body, Settings()).solve(world, veh, np.zeros((3, 3)))
    assert np.abs(res.world - world).max() < 1e-9 and not res.balanced.any()


def _left_turn(fps=24, radius=25.0, speed=8.0, duration=4.0):
    """A car driving a steady left-hand circle (the rider's left is +X, forward -Y)."""
    t = np.arange(int(duration * fps) + 1) / fps
    ang = speed * t / radius
    c, s = np.cos(ang), np.sin(ang)
    m = np.zeros((len(t), 4, 4))
    m[:, 0, 0], m[:, 0, 1], m[:, 1, 0], m[:, 1, 1] = c, -s, s, c
    m[:, 2, 2] = m[:, 3, 3] = 1
    m[:, 0, 3], m[:, 1, 3] = radius * (1 - c), -radius * s
    return m


def test_lean_into_acceleration_in_a_left_turn():
    body, head, _ = body_and_bones("metarig")
    veh = _left_turn()
    assert (veh[30, :3, 3] - veh[24, :3, 3]) @ [1, 0, 0] > 0, "the scenario must turn left"
    inputs = syn.static_inputs(body, veh)
    lean = {}
    for k in (0.0, 1.0):
        r = simulate(body, Settings(**RIGID, lean_into_acceleration=k), inputs, 24)
        rel = syn.relative_to_vehicle(r.positions, veh)[:, head]
        rel0 = syn.relative_to_vehicle(joint_points(body, inputs.armature[:, None] @ inputs.pose), veh)[:, head]
        lean[k] = (rel - rel0)[20:-20, 0]  # +X: the rider's left
    assert np.abs(lean[0.0]).max() < 1e-9, "without the lean factor a flat turn changes nothing"
    assert lean[1.0].min() > 0.05, f"the rider should lean left into the turn, got {lean[1.0].min():.3f} m"


def test_no_support_contact_degrades_with_a_warning():
    body, _, _ = body_and_bones("metarig")
    veh = _still(syn.rotation_y(np.radians(10)))
    world = _world(body, veh)
    res = BalanceModel(body, Settings(contact_feet=False, contact_pelvis=False)).solve(world, veh, np.zeros((3, 3)))
    assert np.array_equal(res.world, world) and res.warnings and "support" in res.warnings[0]


def test_degenerate_support_polygon_degrades_with_a_warning():
    # Feet pointing sideways along one line: the support polygon has no area.
    from addon.solver import Body

    b0 = syn.standing_rider()
    heads = np.array([b0.rest[i, :3, 3] for i in range(b0.n_bones)])
    tails = heads + b0.rest[:, :3, 1] * b0.lengths[:, None]
    for side, sx in (("L", 1), ("R", -1)):
        i, j, k = (b0.bone_index(f"{n}.{side}") for n in ("shin", "foot", "toe"))
        tails[i] = [sx * 0.11, 0.0, 0.02]
        heads[j], tails[j] = tails[i], [sx * 0.20, 0.0, 0.02]
        heads[k], tails[k] = tails[j], [sx * 0.26, 0.0, 0.02]
    body = Body.build(
        b0.names,
        b0.parents,
        heads,
        tails,
        b0.roles,
        connected=[b0.head_particle[i] == b0.tail_particle[max(b0.parents[i], 0)] for i in range(b0.n_bones)],
    )
    veh = _still(syn.rotation_x(np.radians(-15)))
    world = _world(body, veh)
    res = BalanceModel(body, Settings(**STANDING, balance_reference="CENTROID")).solve(world, veh, np.zeros((3, 3)))
    assert np.isfinite(res.world).all()
    assert np.array_equal(res.world, world), "a frame with no support polygon keeps the authored pose"
    assert any("degenerate" in w for w in res.warnings), res.warnings


@pytest.mark.parametrize("slope, max_shift, words", [(50, 0.6, "balance_max_shift"), (60, 10.0, "out of reach")])
def test_unreachable_reference_degrades_with_a_warning(slope, max_shift, words):
    body = syn.standing_rider()
    veh = _still(syn.rotation_x(np.radians(-slope)))
    world = _world(body, veh)
    res = BalanceModel(body, Settings(**STANDING, balance_max_shift=max_shift, balance_iterations=4)).solve(
        world, veh, np.zeros((3, 3))
    )
    assert np.isfinite(res.world).all()
    assert np.array_equal(res.world, world), "an impossible balance keeps the authored pose"
    assert any(words in w for w in res.warnings), res.warnings


def test_balance_feeds_the_goals_and_reports_warnings():
    body = syn.standing_rider()
    veh = np.broadcast_to(syn.rotation_x(np.radians(-15)), (25, 4, 4)).copy()
    r = simulate(body, Settings(**STANDING), syn.static_inputs(body, veh), 24)
    assert r.stats.balanced_frames == 25
    inp = syn.static_inputs(body, veh)
    authored = joint_points(body, inp.armature[:, None] @ inp.pose)
    assert np.abs(r.goals - authored).max() > 0.1, "the goals are the balanced pose"
    bad = simulate(body, Settings(**STANDING, contact_feet=False), syn.static_inputs(body, veh), 24)
    assert bad.warnings and np.isfinite(bad.positions).all()
