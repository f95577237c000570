"""The properties of METHOD.md section 4 (1-6, 8, 9) on both test bodies."""

import numpy as np
import pytest

from addon.solver import Settings, integrate, preset, simulate, timeline
from addon.solver.pose import forward_kinematics, matrix_from_quat
from devkit import synthetic as syn

from .helpers import body_and_bones, crash_vehicle, forward_excursion, pull_away_vehicle, run, steady_lag

KINDS = ["metarig", "mixamo"]
V0, DECEL, T_BRAKE = 14.0, 8.0, 1.0
T_STOP = T_BRAKE + V0 / DECEL


@pytest.fixture(scope="module", params=KINDS)
def braking(request):
    """The braking shot at 24 fps with default settings, one per body."""
    body, head, chest = body_and_bones(request.param)
    veh = syn.braking_vehicle(24, v0=V0, decel=DECEL, t_brake=T_BRAKE)
    return body, head, chest, veh, run(body, veh, 24)


def _nodding_inputs(body, vehicle):
    """Authored animation that is not the rest pose: the head and spine nod over time."""
    F = len(vehicle)
    basis = np.broadcast_to(np.eye(4), (F, body.n_bones, 4, 4)).copy()
    t = np.arange(F) / 24.0
    for name in ("spine.002", "spine.006", "mixamorig:Spine1", "mixamorig:Head"):
        if name in body.names:
            ang = 0.3 * np.sin(2.0 * t)
            q = np.stack([np.cos(ang / 2), np.sin(ang / 2), 0 * t, 0 * t], -1)
            basis[:, body.names.index(name), :3, :3] = matrix_from_quat(q)
    inputs = syn.static_inputs(body, vehicle)
    return timeline.FrameInputs(
        vehicle=inputs.vehicle, armature=inputs.armature, pose=forward_kinematics(body, basis)
    ), basis


@pytest.mark.parametrize("kind", KINDS)
def test_rigid_reproduces_authored_pose(kind):
    body, _, _ = body_and_bones(kind)
    veh = syn.braking_vehicle(24)
    inputs, basis = _nodding_inputs(body, veh)
    r = simulate(body, preset("rigid"), inputs, 24)
    assert np.abs(r.positions - r.goals).max() < 1e-9, "stiffness 1 must stay on the goals"
    assert np.abs(r.basis - basis).max() < 1e-9, "stiffness 1 must give back the authored bases"
    assert np.abs(r.pose - inputs.pose).max() < 1e-9, "stiffness 1 must give back the authored pose"


@pytest.mark.parametrize("kind", KINDS)
def test_constant_velocity_is_tracked_with_no_lag(kind):
    body, _, _ = body_and_bones(kind)
    t = np.arange(121) / 24.0
    veh = syn.translation_track(np.outer(t * 20.0, syn.FORWARD + [0.3, 0, 0.05]))
    r = run(body, veh, 24)
    err = np.abs(r.positions - r.goals).max()
    assert err < 1e-9, f"a vehicle at constant velocity must be tracked exactly, off by {err:.3g} m"


def test_goal_taken_at_start_of_step_would_be_caught(monkeypatch):
    """The same check fails for the classic mistake of chasing g(t) instead of g(t+h)."""
    body, _, _ = body_and_bones("metarig")
    t = np.arange(49) / 24.0
    speed = 20.0
    veh = syn.translation_track(np.outer(t * speed, syn.FORWARD))
    real_step = integrate.step
    last = {}

    def lagging_step(state, goals, alpha, ext, h, beta=None, goals_before=None, terms_k=None):
        # terms_k (made from the goals on time) is dropped: the step makes its own from the lagged ones.
        prev, prev_before = last.get("g", goals), last.get("b", goals_before)
        last["g"], last["b"] = goals.copy(), goals_before
        return real_step(state, prev, alpha, ext, h, beta, prev_before)

    monkeypatch.setattr(integrate, "step", lagging_step)
    r = run(body, veh, 24)
    err = np.abs(r.positions - r.goals).max()
    assert err > 0.5 * speed / 60.0, f"the lagging step should be off by about V*h, got {err:.3g} m"


def test_pose_returns_to_authored_after_the_stop(braking):
    body, head, chest, veh, r = braking
    t = np.arange(len(veh)) / 24.0
    late = t > T_STOP + 2.0
    err = np.abs(r.positions[late] - r.goals[late]).max()
    assert err < 1e-4, f"two seconds after the stop the body should be back on the authored pose, off by {err:.3g} m"
    assert np.abs(r.positions[-1] - r.goals[-1]).max() < 1e-6


def test_braking_throws_head_and_chest_forward_by_centimetres(braking):
    body, head, chest, veh, r = braking
    s = Settings()
    t = np.arange(len(veh)) / 24.0
    fh = forward_excursion(r, veh, head)
    fc = forward_excursion(r, veh, chest)
    during = (t > T_BRAKE + 0.5) & (t < T_STOP)
    # The smooth interpolation of inputs reaches one frame ahead, not more.
    assert np.all(np.abs(fh[t < T_BRAKE - 1.5 / 24]) < 1e-9), "nothing moves before the braking"
    assert fh[during].min() > 0 and fc[during].min() > 0, "head and chest must be ahead during braking"
    lag = steady_lag(s.stiffness_neck_head, s.tick, DECEL)
    mean = fh[during].mean()
    assert 0.4 * lag < mean < 2.5 * lag, f"head excursion {mean:.4f} m vs free-particle lag {lag:.4f} m"
    assert fh.max() > 0.02, f"the default rider's head should move by centimetres, got {fh.max():.4f} m"
    assert fh.max() > fc.max() > 0, "the head swings farther than the chest"


def test_pulling_away_throws_head_back():
    body, head, chest = body_and_bones("metarig")
    veh = pull_away_vehicle(24)
    r = run(body, veh, 24)
    t = np.arange(len(veh)) / 24.0
    fh = forward_excursion(r, veh, head)
    assert fh[t > 1.5].max() < 0, "accelerating forward must leave the head behind"
    assert fh.min() < -0.005, f"head moved back only {-fh.min():.4f} m"


def test_frame_rate_does_not_change_the_motion():
    body, head, _ = body_and_bones("metarig")
    curves = {}
    for fps in (24, 30, 60):
        veh = syn.braking_vehicle(fps)
        curves[fps] = forward_excursion(run(body, veh, fps), veh, head)
    # Times shared by all three rates: multiples of 1/6 s.
    common = {fps: c[:: fps // 6] for fps, c in curves.items()}
    n = min(len(c) for c in common.values())
    peak = max(np.abs(c).max() for c in curves.values())
    for fps in (24, 30):
        diff = np.abs(common[fps][:n] - common[60][:n]).max()
        assert diff < 0.05 * peak, f"{fps} fps differs from 60 fps by {diff:.4f} m (peak {peak:.4f} m)"


def test_contacts_held_and_values_finite(braking):
    body, head, chest, veh, r = braking
    assert all(np.isfinite(getattr(r, k)).all() for k in ("positions", "world", "basis", "rotation"))
    for group, parts in body.contacts.items():
        if group == "pelvis":
            d = np.linalg.norm(r.positions[:, parts[0]] - r.goals[:, parts[0]], axis=-1)
            assert d.max() <= Settings().tether_radius + 1e-9, "the pelvis left its tether"
            continue
        err = np.linalg.norm(r.positions[:, list(parts)] - r.goals[:, list(parts)], axis=-1).max()
        assert err < 1e-3, f"contact {group} drifted {err * 1000:.3f} mm"
    assert r.stats.max_contact_error < 1e-3
    assert r.stats.max_length_error < 1e-6, "strain limiting must restore every bone length"


def test_baked_bases_rebuild_the_simulated_skeleton(braking):
    """FK of the output bases puts every simulated joint where the particles are."""
    body, head, chest, veh, r = braking
    world = r.world
    fk = np.asarray(syn.static_inputs(body, veh).armature)[:, None] @ forward_kinematics(body, r.basis)
    assert np.abs(fk - world).max() < 1e-9, "the local bases do not rebuild the world matrices"
    sim = body.sim_bones
    heads = world[:, sim][..., :3, 3]
    tails = heads + world[:, sim][..., :3, 1] * body.lengths[sim][None, :, None]
    assert np.abs(heads - r.positions[:, body.head_particle[sim]]).max() < 2e-4
    assert np.abs(tails - r.positions[:, body.tail_particle[sim]]).max() < 2e-4
    lengths = np.linalg.norm(tails - heads, axis=-1)
    assert np.abs(lengths / body.lengths[sim] - 1).max() < 1e-9, "baked bones changed length"


def test_baked_quaternions_are_sign_continuous(braking):
    r = braking[-1]
    dots = np.sum(r.rotation[1:] * r.rotation[:-1], axis=-1)
    assert dots.min() >= 0, "neighbouring quaternion keys must not flip sign"


def _after_stop(kind, calm, **settings):
    body, head, _ = body_and_bones(kind)
    veh = syn.braking_vehicle(24, duration=6.0)
    r = run(body, veh, 24, Settings(calm_enabled=calm, **settings))
    t = np.arange(len(veh)) / 24.0
    f = forward_excursion(r, veh, head)
    return f, f[t > T_STOP]


@pytest.mark.parametrize("kind", KINDS)
def test_stiffening_halves_the_rebound_after_a_stop(kind):
    """On the talk's own equation (no recovery damping), where a stop makes the body swing."""
    f_on, after_on = _after_stop(kind, True, recovery_damping=0.0, calm_rise_time=0.0)
    f_off, after_off = _after_stop(kind, False, recovery_damping=0.0, calm_rise_time=0.0)
    rebound_on, rebound_off = -after_on.min(), -after_off.min()
    assert rebound_off > 0.005, f"without stiffening the body should swing back, got {rebound_off:.4f} m"
    assert rebound_on <= 0.5 * rebound_off, f"rebound {rebound_on:.4f} m vs {rebound_off:.4f} m unstiffened"

    def crossings(x):
        s = np.sign(np.where(np.abs(x) < 1e-3, 0, x))
        s = s[s != 0]
        return int(np.sum(s[1:] != s[:-1]))

    assert crossings(after_on) < crossings(after_off), "stiffening should leave fewer swings"
    assert abs(f_on.max() - f_off.max()) < 0.1 * f_off.max(), "the peak response to braking stays"


@pytest.mark.parametrize("kind", KINDS)
def test_the_defaults_rebound_less_than_half_of_the_undamped_unstiffened_body(kind):
    """The shipped defaults (recovery damping, the stiffening rising over calm_rise_time) keep
    the no-wobble property against the talk's equation without stiffening."""
    f_def, after_def = _after_stop(kind, True)
    f_off, after_off = _after_stop(kind, False, recovery_damping=0.0, calm_rise_time=0.0)
    rebound_def, rebound_off = -after_def.min(), -after_off.min()
    assert rebound_off > 0.005, f"the undamped, unstiffened body should swing back, got {rebound_off:.4f} m"
    assert rebound_def <= 0.5 * rebound_off, f"rebound {rebound_def:.4f} m vs {rebound_off:.4f} m undamped"
    assert f_def.max() > 0.3 * f_off.max(), "the braking must still throw the head forward"


@pytest.mark.parametrize("kind", KINDS)
def test_same_input_same_output_bit_for_bit(kind):
    body, _, _ = body_and_bones(kind)
    veh = syn.braking_vehicle(30, duration=3.0)
    a, b = run(body, veh, 30), run(body, veh, 30)
    for name in ("positions", "world", "basis", "rotation", "location"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), f"{name} differs between runs"


@pytest.mark.parametrize("kind", KINDS)
def test_random_stiffness_and_a_crash_stay_bounded(kind):
    body, head, _ = body_and_bones(kind)
    fps = 60
    veh = crash_vehicle(fps, v0=29.4, pulse=0.1)  # METHOD property 9: 30 g for 0.1 s (106 km/h)
    rng = np.random.default_rng(7)
    trials = [Settings()]
    for _ in range(3):
        alphas = rng.uniform(0.0, 1.0, 5)
        trials.append(
            Settings(
                stiffness_pelvis=alphas[0],
                stiffness_spine=alphas[1],
                stiffness_neck_head=alphas[2],
                stiffness_arms=alphas[3],
                stiffness_legs=alphas[4],
            )
        )
    for trial, s in enumerate(trials):
        r = run(body, veh, fps, s)
        assert np.isfinite(r.positions).all() and np.isfinite(r.rotation).all()
        dev = np.linalg.norm(r.positions - r.goals, axis=-1).max()
        assert dev < 2.0, f"trial {trial}: a joint flew {dev:.2f} m from its goal"
        assert r.stats.max_contact_error < 1e-3, f"trial {trial}: hands or feet let go in the crash"


@pytest.mark.parametrize("kind", KINDS)
def test_a_crash_at_24_fps_keeps_hands_and_lengths_at_the_frames(kind):
    """Between ticks fast-turning bones shorten; the frames must still hold the contacts."""
    body, _head, _ = body_and_bones(kind)
    fps = 24
    veh = crash_vehicle(fps, pulse=0.15)
    r = run(body, veh, fps)
    hands = [p for g, parts in body.contacts.items() if g.startswith("hand") for p in parts]
    err = np.linalg.norm(r.positions[:, hands] - r.goals[:, hands], axis=-1).max()
    assert err < 1e-3, f"hands {err * 1000:.2f} mm off the wheel at a frame"
    sim = body.sim_bones
    heads = r.world[:, sim][..., :3, 3]
    assert np.abs(heads - r.positions[:, body.head_particle[sim]]).max() < 1e-6, (
        "the baked skeleton must pass through the particles"
    )
