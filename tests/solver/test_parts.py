"""The solver's parts on their own: body model, rotation fit, FABRIK, stiffening, interpolation."""

import math

import numpy as np
import pytest

from addon.solver import Settings, motion, simulate
from addon.solver.body import DE_LEVA
from addon.solver.integrate import effective_stiffness
from addon.solver.limits import SEGMENT_CONE
from addon.solver.pose import (
    joint_points,
    kabsch,
    make_continuous,
    matrix_from_quat,
    quat_from_matrix,
    shortest_arc,
    unit_geometry,
)
from addon.solver.strain import StrainLimiter, fit_rotation
from devkit import synthetic as syn

from .helpers import body_and_bones


def _axis_angle(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return matrix_from_quat(np.r_[math.cos(angle / 2), math.sin(angle / 2) * axis])


def test_metarig_body_has_the_closed_loops_and_leaves_fingers_alone():
    body, _, _ = body_and_bones("metarig")
    clusters = {body.names[u.bone] for u in body.units if len(u.points) > 1}
    assert clusters == {"spine", "spine.003", "shoulder.L", "shoulder.R"}, clusters
    for name in ("face", "f_index.01.L", "thumb.01.R"):
        assert body.unit_of_bone[body.bone_index(name)] == -1, f"{name} must not be simulated"
    # Connected bones share their parent's tail particle.
    assert body.head_particle[body.bone_index("spine.001")] == body.tail_particle[body.bone_index("spine")]
    assert body.head_particle[body.bone_index("thigh.L")] != body.tail_particle[body.bone_index("spine")]


def test_mixamo_body_detects_joints_without_connect_flags():
    body, _, _ = body_and_bones("mixamo")
    hips = body.bone_index("mixamorig:Hips")
    assert body.root_particle == body.head_particle[hips]
    assert body.unit_of_bone[body.bone_index("root")] == -1
    assert body.unit_of_bone[body.bone_index("mixamorig:LeftForeArmTwist")] == -1
    assert (
        body.head_particle[body.bone_index("mixamorig:LeftHand")]
        == body.tail_particle[body.bone_index("mixamorig:LeftForeArm")]
    )


@pytest.mark.parametrize("kind", ["metarig", "mixamo"])
def test_masses_follow_de_leva(kind):
    body, _, _ = body_and_bones(kind)
    assert abs(body.bone_mass.sum() - 1) < 1e-12 and abs(body.particle_mass.sum() - 1) < 1e-12
    thigh = body.bone_mass[body.bone_index(body.names[[r for r in body.roles].index("thigh.L")])]
    assert abs(thigh - DE_LEVA["thigh"]) < 1e-12, "a thigh is 14.2 % of the body"
    trunk = sum(m for m, r in zip(body.bone_mass, body.roles) if r in ("pelvis", "spine", "clavicle.L", "clavicle.R"))
    assert abs(trunk - DE_LEVA["trunk"]) < 1e-12


def test_fit_rotation_matches_svd_kabsch():
    rng = np.random.default_rng(3)
    for trial in range(300):
        n = int(rng.integers(2, 6))
        src = rng.normal(size=(n, 3))
        if trial % 3 == 0:
            src[:, 1:] *= 0.05  # nearly collinear, like a clavicle cluster
        rot = matrix_from_quat(rng.normal(size=4))
        dst = src @ rot.T + 0.05 * rng.normal(size=(n, 3))
        a = (dst - dst.mean(0)).T @ (src - src.mean(0))
        best = kabsch(src, dst)
        start = _axis_angle(rng.normal(size=3), rng.uniform(0, 1.0)) @ best
        got = np.array(fit_rotation(a.ravel().tolist(), tuple(start.ravel()))).reshape(3, 3)
        assert abs(np.linalg.det(got) - 1) < 1e-9 and np.abs(got @ got.T - np.eye(3)).max() < 1e-9
        gap = np.trace(best.T @ a) - np.trace(got.T @ a)
        assert gap < 1e-9 * max(1.0, np.trace(best.T @ a)), f"trial {trial}: objective short by {gap}"


def test_kabsch_never_returns_a_reflection():
    rng = np.random.default_rng(4)
    src = rng.normal(size=(50, 6, 3))
    dst = src * np.array([-1.0, 1.0, 1.0])  # a mirror image: the best proper rotation
    r = kabsch(src, dst)
    assert np.allclose(np.linalg.det(r), 1.0)


def test_shortest_arc_and_quaternions_round_trip():
    rng = np.random.default_rng(5)
    a = rng.normal(size=(100, 3))
    b = rng.normal(size=(100, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    b[0] = -a[0]
    r = shortest_arc(a, b)
    assert np.abs(np.einsum("nij,nj->ni", r, a) - b).max() < 1e-12
    axis = np.cross(a[1:], b[1:])
    assert np.abs(np.einsum("nij,nj->ni", r[1:], axis) - axis).max() < 1e-12, "the arc must not twist"
    q = quat_from_matrix(r)
    assert np.abs(matrix_from_quat(q) - r).max() < 1e-12
    series = np.tile(q[:1], (6, 1))
    series[1::2] *= -1
    cont = make_continuous(series)
    assert np.all(np.sum(cont[1:] * cont[:-1], -1) > 0), "sign flips must be undone"
    assert np.abs(np.abs(cont) - np.abs(series)).max() == 0, "only signs may change"


def _perturbed(kind, scale, seed=0):
    body, _, _ = body_and_bones(kind)
    world = body.rest[None]
    g = joint_points(body, world)
    xa = world[:, [u.bone for u in body.units]][..., :3, 0]
    gdir, glen, hinge = unit_geometry(body, g, xa)
    x = g[0] + np.random.default_rng(seed).normal(scale=scale, size=g[0].shape)
    return body, g[0], x, gdir[0], glen[0], hinge[0]


@pytest.mark.parametrize("kind", ["metarig", "mixamo"])
def test_fabrik_restores_lengths_shapes_and_contacts(kind):
    body, g, x, gdir, glen, hinge = _perturbed(kind, 0.03)
    lim = StrainLimiter(body, Settings())
    pos, iters, err = lim.solve(x.tolist(), g.tolist(), gdir.tolist(), glen.tolist(), hinge.tolist())
    pos = np.array(pos)
    for u in body.units:
        for c in u.points:
            want = np.linalg.norm(g[c] - g[u.head])
            got = np.linalg.norm(pos[c] - pos[u.head])
            assert abs(got / want - 1) < 1e-6, f"{body.names[u.bone]}: length off by {got / want - 1:.2e}"
        if len(u.points) > 1:  # clusters keep their whole shape
            idx = [u.head, *u.points]
            dg = np.linalg.norm(g[idx][:, None] - g[idx][None], axis=-1)
            dp = np.linalg.norm(pos[idx][:, None] - pos[idx][None], axis=-1)
            assert np.abs(dg - dp).max() < 1e-9, f"cluster {body.names[u.bone]} changed shape"
    for group, parts in body.contacts.items():
        if group != "pelvis":
            assert np.linalg.norm(pos[list(parts)] - g[list(parts)], axis=-1).max() < 1e-4, group
    tether = np.linalg.norm(pos[body.root_particle] - g[body.root_particle])
    assert tether <= Settings().tether_radius + 1e-12


def test_fabrik_leaves_a_solved_body_alone():
    body, g, _x, gdir, glen, hinge = _perturbed("metarig", 0.0)
    lim = StrainLimiter(body, Settings())
    pos, iters, err = lim.solve(g.tolist(), g.tolist(), gdir.tolist(), glen.tolist(), hinge.tolist())
    assert iters == 1 and np.abs(np.array(pos) - g).max() < 1e-12


def test_pin_strength_zero_lets_the_hands_go():
    body, g, x, gdir, glen, hinge = _perturbed("metarig", 0.03, seed=2)
    hand = body.contacts["hand.L"][1]
    held = StrainLimiter(body, Settings()).solve(x.tolist(), g.tolist(), gdir.tolist(), glen.tolist(), hinge.tolist())[
        0
    ]
    free = StrainLimiter(body, Settings(pin_hands=0.0)).solve(
        x.tolist(), g.tolist(), gdir.tolist(), glen.tolist(), hinge.tolist()
    )[0]
    assert np.linalg.norm(np.subtract(held[hand], g[hand])) < 1e-4
    assert np.linalg.norm(np.subtract(free[hand], g[hand])) > 1e-3, "an unpinned hand is not held"


def test_joint_limits_keep_a_knee_from_bending_backwards():
    body, g, _x, gdir, glen, hinge = _perturbed("metarig", 0.0)
    s = Settings(contact_feet=False)
    knee = body.tail_particle[body.bone_index("thigh.L")]
    ankle = body.tail_particle[body.bone_index("shin.L")]
    x = g.copy()
    # Throw the ankle to the far side of the knee's bend: a backward knee.
    thigh_dir = g[knee] - g[body.head_particle[body.bone_index("thigh.L")]]
    x[ankle] = g[knee] + 0.4 * thigh_dir / np.linalg.norm(thigh_dir) + np.array([0, 0, 0.3])
    x[body.tail_particle[body.bone_index("foot.L")]] = x[ankle] + [0, -0.1, 0]
    x[body.tail_particle[body.bone_index("toe.L")]] = x[ankle] + [0, -0.17, 0]
    for limits in (True, False):
        pos = np.array(
            StrainLimiter(body, s.replace(joint_limits=limits)).solve(
                x.tolist(), g.tolist(), gdir.tolist(), glen.tolist(), hinge.tolist()
            )[0]
        )
        thigh = pos[knee] - pos[body.head_particle[body.bone_index("thigh.L")]]
        shin = pos[ankle] - pos[knee]
        axis = hinge[body.unit_of_bone[body.bone_index("shin.L")]]
        bend = np.dot(np.cross(thigh, shin), axis) / np.linalg.norm(thigh) / np.linalg.norm(shin)
        if limits:
            assert bend > -math.sin(math.radians(6)), f"knee bent backwards with limits on ({bend:.3f})"
        else:
            assert bend < -0.1, "the test pose should bend the knee backwards without limits"


def test_stiffening_is_gaussian_and_never_softens():
    s = Settings()
    alpha = np.array([0.05, 0.9])
    a = effective_stiffness(alpha, np.array([0.0, s.calm_sigma, 10.0]), s)
    assert np.allclose(a[0], [s.calm_stiffness, 0.9]), "calm vehicle: alpha_calm, but never softer"
    expect = 0.05 + (s.calm_stiffness - 0.05) * math.exp(-0.5)
    assert abs(a[1, 0] - expect) < 1e-12
    assert abs(a[2, 0] - 0.05) < 1e-9, "large accelerations leave alpha as set"
    off = effective_stiffness(alpha, np.array([0.0]), s.replace(calm_enabled=False))
    assert np.array_equal(off[0], alpha)


def test_catmull_rom_is_exact_for_linear_and_smooth_for_quadratic():
    fps = 24.0
    t = np.arange(30) / fps
    lin = np.stack([3 * t + 1, -2 * t, 0 * t], -1)
    tk = np.arange(0, t[-1], 1 / 60)
    assert np.abs(motion.catmull_rom(lin, fps, tk) - np.stack([3 * tk + 1, -2 * tk, 0 * tk], -1)).max() < 1e-12
    quad = np.stack([0.5 * 8 * t**2, 0 * t, 0 * t], -1)
    acc = motion.acceleration(motion.catmull_rom(quad, fps, tk), 1 / 60, 0.0)[5:-60, 0]
    assert np.abs(acc - 8).max() < 0.5, "interpolated acceleration must not come as impulses"


def test_cuts_split_the_shot():
    fps = 24
    pos = np.outer(np.arange(48) / fps * 10, syn.FORWARD)
    pos[30:] += [50.0, 0, 0]  # a teleport
    veh = syn.translation_track(pos)
    assert motion.segment_starts(veh, 5.0, 45.0) == [0, 30]
    rot = syn.translation_track(np.outer(np.arange(48) / fps * 10, syn.FORWARD))
    rot[20:, :3, :3] = _axis_angle([0, 0, 1], math.radians(90))
    assert motion.segment_starts(rot, 5.0, 45.0) == [0, 20]


def test_a_cut_resets_the_body_onto_its_goals():
    from addon.solver import simulate

    body, head, _ = body_and_bones("metarig")
    fps = 24
    veh = syn.braking_vehicle(fps, duration=3.0)
    veh[40:, :3, 3] += [100.0, 0, 0]  # cut while braking hard
    r = simulate(body, Settings(), syn.static_inputs(body, veh), fps)
    assert 40 in r.cuts
    assert np.abs(r.positions[40] - r.goals[40]).max() < 1e-12, "a cut starts on the goals"
    assert np.abs(r.positions[39] - r.goals[39]).max() > 0.01, "before the cut the body was deflected"


def test_rotation_fit_returns_a_rotation_from_a_drifted_warm_start():
    """The warm start is reused and composed tick after tick, so rounding makes it drift; a fit
    already at its optimum (no Newton step taken) must still hand back a proper rotation."""
    rng = np.random.default_rng(21)
    src = rng.normal(size=(3, 3)) * [1.0, 0.05, 0.05]  # a nearly collinear cluster
    best = _axis_angle([0.3, 1.0, -0.2], 0.4)
    dst = src @ best.T
    a = (dst - dst.mean(0)).T @ (src - src.mean(0))
    drifted = best @ (np.eye(3) + 2e-6 * rng.normal(size=(3, 3)))
    m = np.array(fit_rotation(a.ravel().tolist(), tuple(drifted.ravel()))).reshape(3, 3)
    assert np.abs(m @ m.T - np.eye(3)).max() < 1e-12 and abs(np.linalg.det(m) - 1) < 1e-12
    assert np.abs(m - best).max() < 1e-5


def _bend_side(p, a, b, c):
    """Unit offset of joint b from the line a-c, (3,)."""
    ax = (p[c] - p[a]) / np.linalg.norm(p[c] - p[a])
    off = (p[b] - p[a]) - np.dot(p[b] - p[a], ax) * ax
    return off / np.linalg.norm(off)


def _half_cosines(body, pos):
    """Cosine of the angle between the two halves of every split limb bone, by second half."""
    out = {}
    for u in body.units:
        if u.limit_group == "segment":
            first = body.units[u.parent]
            a = pos[first.points[0]] - pos[first.head]
            b = pos[u.points[0]] - pos[u.head]
            out[body.names[u.bone]] = float(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b))
    return out


def _limbs(body):
    """(shoulder or hip, elbow or knee, wrist or ankle) particles of the four limbs, from the
    roles (a limb bone split in halves counts once)."""
    out = []
    for side in ("L", "R"):
        for upper, lower in (("upper_arm", "forearm"), ("thigh", "shin")):
            up = [u for u in body.units if body.roles[u.bone] == f"{upper}.{side}"]
            lo = [u for u in body.units if body.roles[u.bone] == f"{lower}.{side}"]
            out.append((up[0].head, lo[0].head, lo[-1].points[0]))
    return out


@pytest.mark.parametrize("kind", ["metarig", "mixamo", "split"])
def test_one_pass_reaches_every_held_limb_and_keeps_the_simulated_bend_side(kind):
    """A limb held at its end (arm to a wrist on the wheel, leg to an ankle on a pedal) is placed
    by a two-bone reach in the root-to-tip pass: one FABRIK iteration already holds the contacts,
    the elbow or knee stays on the side the integrated positions put it, and the halves of a
    split limb bone stay in line."""
    body, g, x, gdir, glen, hinge = _perturbed(kind, 0.01, seed=5)
    lim = StrainLimiter(body, Settings(fabrik_iterations=1, joint_limits=False))
    assert sum(r is not None for r in lim.reach) == 4, "two arms and two legs end at contacts"
    pos, iters, err = lim.solve(x.tolist(), g.tolist(), gdir.tolist(), glen.tolist(), hinge.tolist())
    pos = np.array(pos)
    assert iters == 1 and err < 1e-9, f"contacts off by {err:.2e} m after one pass"
    for a, b, c in _limbs(body):
        assert np.dot(_bend_side(pos, a, b, c), _bend_side(x, a, b, c)) > 0.9
    for name, cos in _half_cosines(body, pos).items():
        assert cos > 1 - 1e-12, name
    # Plain FABRIK (the same passes without the reach) needs more than one iteration here.
    plain = StrainLimiter(body, Settings(fabrik_iterations=1, joint_limits=False), reach=False)
    assert not any(plain.reach)
    assert plain.solve(x.tolist(), g.tolist(), gdir.tolist(), glen.tolist(), hinge.tolist())[2] > 1e-6


def test_a_straightened_limb_bends_to_the_side_of_the_goal_pose():
    """An arm pulled straight has no bend side of its own; when it has to bend again, it bends
    the way the goal pose does, not the way rounding happens to point."""
    body, g, _x, gdir, glen, hinge = _perturbed("metarig", 0.0)
    a, b, c = _limbs(body)[0]
    x = g.copy()
    # Straighten the limb in the integrated positions: the middle joint onto the line a-c.
    ax = (g[c] - g[a]) / np.linalg.norm(g[c] - g[a])
    noise = np.cross(ax, _bend_side(g, a, b, c))  # a quarter turn from the goal's side
    x[b] = g[a] + np.dot(g[b] - g[a], ax) * ax + 1e-6 * noise
    lim = StrainLimiter(body, Settings(joint_limits=False))
    pos = np.array(lim.solve(x.tolist(), g.tolist(), gdir.tolist(), glen.tolist(), hinge.tolist())[0])
    side = _bend_side(pos, a, b, c)
    assert np.dot(side, _bend_side(g, a, b, c)) > 0.95 and abs(np.dot(side, noise)) < 0.2


def test_dropping_the_joint_limits_starts_again_from_the_integrated_positions():
    """When the limits keep a contact out of reach, the iterations left run without them from the
    integrated positions, so the answer is the unlimited solve's, not a bend the limited passes
    invented (on the old way, continuing from them, a reach behind the shoulder threw the elbow
    up by 16 cm)."""
    body, g, x, gdir, glen, hinge = _perturbed("metarig", 0.005)
    goal = g.copy()
    wrist, tip = body.contacts["hand.L"]
    shoulder = _limbs(body)[0][0]
    goal[wrist] = g[shoulder] + [0.0, 0.35, 0.25]  # behind the shoulder, in reach
    goal[tip] = goal[wrist] + (g[tip] - g[wrist])
    args = (x.tolist(), goal.tolist(), gdir.tolist(), glen.tolist(), hinge.tolist())
    limited = StrainLimiter(body, Settings())
    pos, iters, err = limited.solve(*args)
    assert iters > Settings().fabrik_iterations // 3, "the limits must have kept the hand away"
    free, _it, _err = StrainLimiter(body, Settings(joint_limits=False)).solve(*args)
    assert err < 1e-4 and np.array_equal(np.array(pos), np.array(free))


def test_split_limb_halves_stay_in_line_and_hold_their_contacts():
    """Deform rigs split each limb bone in two. With the joint limits on, the reach lays the
    halves in line (within the split-segment cone) and holds the hands and feet, and does not
    bend a forearm between its halves."""
    body, g, x, gdir, glen, hinge = _perturbed("split", 0.005, seed=5)
    lim = StrainLimiter(body, Settings())
    pos, iters, err = lim.solve(x.tolist(), g.tolist(), gdir.tolist(), glen.tolist(), hinge.tolist())
    pos = np.array(pos)
    assert err < Settings().fabrik_tolerance
    assert iters <= Settings().fabrik_iterations // 3, "reached with the limits on"
    for name, cos in _half_cosines(body, pos).items():
        bend = math.degrees(math.acos(min(1.0, cos)))
        assert bend <= SEGMENT_CONE + 1e-6, f"{name} bent {bend:.1f} degrees off its first half"


def _controlled_rider():
    """metarig_rider's bones hung the way a generated Rigify rig hangs its deform bones: the
    pelvis under a root control, the thighs under an unsimulated hips bone, the clavicles and
    upper arms under unsimulated shoulder bones (not under each other)."""
    extra = [
        ("ctrl_root", None, (0, 0.3, 0.0), (0, 0.3, 0.3), "", False),
        ("ORG-hips", "ctrl_root", (0, 0.05, 0.55), (0, 0.04, 0.68), "", False),
        ("ORG-chest", "ORG-hips", (0, 0.05, 0.92), (0, 0.06, 1.08), "", False),
        ("ORG-shoulder.L", "ORG-chest", (0.02, 0.02, 1.04), (0.17, 0.05, 1.05), "", False),
    ]
    moved = {
        "spine": "ctrl_root",
        "thigh.L": "ORG-hips",
        "shoulder.L": "ORG-shoulder.L",
        "upper_arm.L": "ORG-shoulder.L",
    }
    bones = [(n, moved.get(n, p), h, t, r, c) for n, p, h, t, r, c in syn._metarig_bones()]
    return syn._build(syn._mirror(extra + bones))


def test_a_body_hung_off_control_bones_moves_as_one_hung_off_itself():
    """The solver's tree comes from the roles where Blender's parents reach no simulated bone:
    the same body moves the same whichever way its deform bones are parented."""
    plain, hung = syn.metarig_rider(), _controlled_rider()
    assert hung.role_parented[hung.bone_index("thigh.L")] and hung.role_parented[hung.bone_index("upper_arm.R")]
    assert hung.sim_parent[hung.bone_index("upper_arm.L")] == hung.bone_index("shoulder.L")
    assert hung.sim_parent[hung.bone_index("thigh.R")] == hung.bone_index("spine")
    for veh in (syn.braking_vehicle(24, duration=4.0), np.stack([syn.rotation_y(0.17)] * 30)):
        a = simulate(plain, Settings(), syn.static_inputs(plain, veh), 24)
        b = simulate(hung, Settings(), syn.static_inputs(hung, veh), 24)
        assert a.stats.balanced_frames == b.stats.balanced_frames
        for name in plain.names:
            i, j = plain.names.index(name), hung.names.index(name)
            d = np.abs(a.world[:, i] - b.world[:, j]).max()
            assert d < 1e-6, f"{name} differs by {d:.2e} when hung off control bones"
        head = plain.names.index("spine.006")
        assert np.abs(a.world[:, head] - plain.rest[head]).max() > 0.01, "the shot must move the head"
    # Its unsimulated control bones keep their authored place, and the local bases (against
    # the real Blender parents) rebuild the simulated pose.
    r = b.pose[:, hung.bone_index("ORG-shoulder.L")]
    assert np.abs(r - hung.rest[hung.bone_index("ORG-shoulder.L")]).max() < 1e-12
    from addon.solver.pose import forward_kinematics

    assert np.abs(forward_kinematics(hung, b.basis) - b.pose).max() < 1e-9


def test_the_bound_moves_exactly_the_particles_beyond_their_radius():
    """integrate.bound: a particle just beyond its radius (along a diagonal, along an axis) goes
    onto its sphere; one just inside it, and one well inside, are not touched."""
    from types import SimpleNamespace

    from addon.solver.integrate import bound

    goals = np.zeros((5, 3))
    radii = np.array([1.0, 1.0, 1.0, 2.0, 1.0])
    diag = np.ones(3) / math.sqrt(3.0)
    x = np.array([1.01 * diag, 0.99 * diag, [0.0, -1.01, 0.0], [0.3, 0.0, 0.0], [0.0, 0.0, 0.999]])
    state = SimpleNamespace(positions=x.copy())
    bound(state, goals, radii)
    np.testing.assert_allclose(np.linalg.norm(state.positions[[0, 2]], axis=1), 1.0, rtol=1e-12)
    np.testing.assert_array_equal(state.positions[[1, 3, 4]], x[[1, 3, 4]])
    inside = SimpleNamespace(positions=x[[1, 3, 4]].copy())
    bound(inside, goals[:3], radii[[1, 3, 4]])
    np.testing.assert_array_equal(inside.positions, x[[1, 3, 4]])


def test_the_last_guard_holds_back_a_joint_just_beyond_the_limit_only():
    """integrate.held_back: points all within the limit (one at 0.99 of it along a diagonal)
    come back as they are; a joint at 1.01 of it along a diagonal brings back the goals moved by
    the root's deviation."""
    from addon.solver.integrate import held_back

    goals = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    diag = np.ones(3) / math.sqrt(3.0)
    ok = goals + np.array([[0.01, 0.0, 0.0], [0.0, 0.0, 0.0], 0.99 * diag])
    assert held_back(ok, goals, 0, 1.0) is ok
    far = goals + np.array([[0.01, 0.0, 0.0], [0.0, 0.0, 0.0], 1.01 * diag])
    np.testing.assert_array_equal(held_back(far, goals, 0, 1.0), goals + [0.01, 0.0, 0.0])


def _continuous_eulers_by_numpy(e, order):
    """The definition of compatible_eulers, frame by frame in numpy: of the frame's angles and
    their other solution, each wrapped to within pi of the previous frame, the nearer (the sum
    of the absolute differences; the first on a tie)."""
    e = np.array(e, float)
    i, j, k = ("XYZ".index(a) for a in order)
    for f in range(1, len(e)):
        prev = e[f - 1]
        alt = e[f].copy()
        alt[..., i] += np.pi
        alt[..., j] = np.pi - alt[..., j]
        alt[..., k] += np.pi
        first = prev + (e[f] - prev + np.pi) % (2 * np.pi) - np.pi
        second = prev + (alt - prev + np.pi) % (2 * np.pi) - np.pi
        nearer = np.abs(second - prev).sum(axis=-1) < np.abs(first - prev).sum(axis=-1)
        e[f] = np.where(nearer[..., None], second, first)
    return e


@pytest.mark.parametrize("order", ["XYZ", "ZXY", "YZX", "XZY"])
def test_continuous_eulers_are_the_nearest_solution_frame_by_frame(order):
    """pose.compatible_eulers against its definition in numpy, bit for bit, on angles that jump
    by 2 pi and flip to their other solution (as euler_from_matrix gives them near gimbal lock),
    in (F, 3) and (F, 2, 3); the result is continuous and turns the same."""
    from addon.solver.pose import compatible_eulers, euler_from_matrix, matrix_from_euler

    rng = np.random.default_rng(7)
    smooth = np.cumsum(rng.normal(0.0, 0.15, (400, 2, 3)), axis=0)
    raw = euler_from_matrix(matrix_from_euler(smooth, order), order)  # wrapped and flipped
    raw[::37] += 2 * np.pi
    for e in (raw[:, 0], raw):
        got = compatible_eulers(e, order)
        np.testing.assert_array_equal(got, _continuous_eulers_by_numpy(e, order))
        np.testing.assert_allclose(matrix_from_euler(got, order), matrix_from_euler(e, order), atol=1e-12)
        assert np.abs(np.diff(got, axis=0)).max() < 1.0  # no jumps left
        assert np.abs(np.diff(e, axis=0)).max() > 3.0  # there were
    assert compatible_eulers(raw[:1, 0], order).shape == (1, 3)
