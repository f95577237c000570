"""The body in the vehicle's frame (issue 26): gravity felt along the vehicle's own axes, a
balance that answers what the body feels with a reaction time, and nothing that moves before
the vehicle does."""

import numpy as np
import pytest

from addon.solver import Settings, preset, simulate
from addon.solver.pose import joint_points
from devkit import synthetic as syn

from .helpers import body_and_bones, pull_away_vehicle

CAR_PRESETS = ["car_driver", "car_passenger", "car_driver_belted", "car_passenger_belted"]
ALL_PRESETS = CAR_PRESETS + ["motorbike_rider", "truck_bed_standing"]


def _smoothstep(t, t0, t1):
    u = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    return u * u * (3 - 2 * u)


def _deflection(body, vehicle, settings, fps, particle):
    """(F, 3) the particle's offset from its goal in the vehicle's frame."""
    r = simulate(body, settings, syn.static_inputs(body, vehicle), fps)
    return (
        syn.relative_to_vehicle(r.positions, vehicle)[:, particle]
        - syn.relative_to_vehicle(r.goals, vehicle)[:, particle]
    )


@pytest.mark.parametrize("axis", ["roll", "pitch"])
def test_a_tilted_vehicle_pushes_the_body_toward_its_low_side_as_the_same_acceleration_would(axis):
    """A standing car that tilts by 5 degrees (over a second, then held) against a level car
    that accelerates by g sin 5 degrees toward its high side over the same second: the head
    ends displaced the same way, by the same amount. Before, a tilt pushed nothing (only the
    gravity beyond 1 g acted, along the world's Z)."""
    fps = 24
    body, head, _chest = body_and_bones("metarig")
    t = np.arange(4 * fps + 1) / fps
    ramp = _smoothstep(t, 0.5, 1.5)
    angle = np.radians(5.0)
    if axis == "roll":
        tilted = np.stack([syn.rotation_y(angle * u) for u in ramp])  # the left (+X) side down
        low = np.array([1.0, 0.0, 0.0])
    else:
        tilted = np.stack([syn.rotation_x(angle * u) for u in ramp])  # the nose (-Y) down
        low = syn.FORWARD
    # The level car accelerates toward the high side: the body lags toward the low side.
    a = -9.81 * np.sin(angle) * low
    # Position of a ramped acceleration: integrate twice (trapezoids on a fine grid).
    fine = np.linspace(0, t[-1], 40 * len(t))
    acc = np.outer(_smoothstep(fine, 0.5, 1.5), a)
    vel = np.concatenate([[np.zeros(3)], np.cumsum(0.5 * (acc[1:] + acc[:-1]) * np.diff(fine)[:, None], axis=0)])
    pos = np.concatenate([[np.zeros(3)], np.cumsum(0.5 * (vel[1:] + vel[:-1]) * np.diff(fine)[:, None], axis=0)])
    level = syn.translation_track(np.stack([np.interp(t, fine, pos[:, k]) for k in range(3)], -1))
    settings = Settings(calm_enabled=False, balance_enabled=False)
    d_tilt = _deflection(body, tilted, settings, fps, head)[-24:].mean(axis=0)
    d_acc = _deflection(body, level, settings, fps, head)[-24:].mean(axis=0)
    assert d_acc @ low > 0.002, f"the accelerating car must push the head {d_acc @ low:.4f} m toward the low side"
    assert d_tilt @ low > 0, f"the tilted car's head moved {d_tilt @ low:.4f} m toward the low side"
    assert abs(d_tilt @ low - d_acc @ low) < 0.1 * (d_acc @ low), (d_tilt @ low, d_acc @ low)


def test_a_vehicle_that_does_not_tilt_feels_exactly_one_g():
    """The pose holds 1 g along the vehicle's down: a level car that only turns about its up
    axis and brakes adds no force along its up (the head's vertical offset from its goal in a
    flat turn is what it was with the old constant gravity term: none but float noise)."""
    fps = 24
    body, head, _chest = body_and_bones("metarig")
    t = np.arange(3 * fps + 1) / fps
    yaw = 0.4 * _smoothstep(t, 0.5, 2.0)
    veh = np.stack(
        [
            np.array([[np.cos(y), -np.sin(y), 0, 0], [np.sin(y), np.cos(y), 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
            for y in yaw
        ]
    )
    rigid = preset("rigid")
    r = simulate(body, rigid, syn.static_inputs(body, veh), fps)
    assert np.abs(r.positions - r.goals).max() < 1e-12


@pytest.mark.parametrize("name", ALL_PRESETS)
def test_nothing_moves_before_the_vehicle_does(name):
    """A vehicle that stands for a second and then pulls away at 3 m/s^2: every joint is on its
    authored place (within 0.01 mm) at every frame up to the last one at rest. Before, the
    centred smoothing of the acceleration let the balance of a rider that leans with it
    (motorbike_rider) lean back frames before the vehicle moved."""
    fps = 24
    body = syn.standing_rider() if name == "truck_bed_standing" else syn.metarig_rider()
    veh = pull_away_vehicle(fps, duration=3.0, accel=3.0, t_go=1.0)
    inputs = syn.static_inputs(body, veh)
    r = simulate(body, preset(name), inputs, fps)
    authored = joint_points(body, inputs.armature[:, None] @ inputs.pose)
    rest = int(np.flatnonzero(np.linalg.norm(veh[:, :3, 3] - veh[0, :3, 3], axis=-1) == 0)[-1])
    early = np.linalg.norm(r.positions[: rest + 1] - authored[: rest + 1], axis=-1).max()
    assert early < 1e-5, f"a joint moved {early * 1000:.3f} mm before the vehicle did"
    late = np.linalg.norm(r.positions[rest + 6 :] - authored[rest + 6 :], axis=-1).max()
    assert late > 1e-3, "the pull-away must move the body"


@pytest.mark.parametrize("name", ALL_PRESETS)
def test_a_shot_at_constant_velocity_stays_authored_to_its_last_frame(name):
    fps = 24
    body = syn.standing_rider() if name == "truck_bed_standing" else syn.metarig_rider()
    t = np.arange(3 * fps + 1) / fps
    veh = syn.translation_track(np.outer(t * 20.0, syn.FORWARD))
    inputs = syn.static_inputs(body, veh)
    r = simulate(body, preset(name), inputs, fps)
    authored = joint_points(body, inputs.armature[:, None] @ inputs.pose)
    assert np.linalg.norm(r.positions - authored, axis=-1).max() < 1e-5


def _turn(fps, accel, speed=10.0, duration=5.0, t_in=1.0, ramp=1.0):
    """(t, vehicle) a level car that turns left at `accel` m/s^2 (a raised-cosine ramp from
    t_in over `ramp` s, then held), forward -Y, left +X."""
    fine = np.arange(int(duration * 1000) + 1) / 1000.0
    u = np.clip((fine - t_in) / ramp, 0, 1)
    a = accel * 0.5 * (1 - np.cos(np.pi * u))
    yaw = np.concatenate([[0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) / speed * 0.001)])
    vx, vy = speed * np.cos(yaw), speed * np.sin(yaw)
    px = np.concatenate([[0.0], np.cumsum(0.5 * (vx[1:] + vx[:-1]) * 0.001)])
    py = np.concatenate([[0.0], np.cumsum(0.5 * (vy[1:] + vy[:-1]) * 0.001)])
    t = np.arange(int(duration * fps) + 1) / fps
    m = np.zeros((len(t), 4, 4))
    for i, (x, y, w) in enumerate(zip(np.interp(t, fine, px), np.interp(t, fine, py), np.interp(t, fine, yaw))):
        c, s = np.cos(w), np.sin(w)
        m[i] = [[c, -s, 0, y], [s, c, 0, -x], [0, 0, 1, 0], [0, 0, 0, 1]]
    return t, m


def test_a_standing_rider_leans_into_a_turn_bending_at_hips_and_ankles_with_whole_feet_held():
    """truck_bed_standing on a level bed in a 0.3 g left turn: the rider leans into the turn
    (the line from the ankles to the head by 4 to 20 degrees, as a person does), the legs and
    the trunk leaning by different angles (it bends at the hips and ankles, not as one piece
    about the ankles), and the heels, balls and toe tips stay on the bed (< 1 mm). Before, it
    leaned out of the turn (balancing against world gravity only), and leaning with the
    acceleration its toe tips slid: the foot was held at the ankle and the ball alone."""
    fps = 30
    body = syn.standing_rider()
    t, veh = _turn(fps, 0.3 * 9.81)
    inputs = syn.static_inputs(body, veh)
    r = simulate(body, preset("truck_bed_standing"), inputs, fps)
    sim = syn.relative_to_vehicle(r.positions, veh)
    auth = syn.relative_to_vehicle(joint_points(body, inputs.armature[:, None] @ inputs.pose), veh)

    def lean(a, b):
        """Degrees toward the rider's left (+X, into the turn) of the line a -> b, against authored."""
        d, d0 = sim[:, b] - sim[:, a], auth[:, b] - auth[:, a]
        return np.degrees(np.arctan2(d[:, 0], d[:, 2]) - np.arctan2(d0[:, 0], d0[:, 2]))

    pelvis, head = body.root_particle, body.tail_particle[body.bone_index("spine.006")]
    neck = body.tail_particle[body.bone_index("spine.003")]
    held = t > 3.0  # the turn held for a second and more
    for side in "LR":
        ankle = body.tail_particle[body.bone_index(f"shin.{side}")]
        whole, legs, trunk = lean(ankle, head)[held].mean(), lean(ankle, pelvis)[held].mean(), lean(pelvis, neck)[held]
        assert 4.0 <= whole <= 20.0, f"the rider leans {whole:.1f} degrees into the turn"
        assert abs(legs - trunk.mean()) > 3.0, f"one piece: legs {legs:.1f}, trunk {trunk.mean():.1f} degrees"
    feet = [body.head_particle[body.bone_index(f"foot.{s}")] for s in "LR"]
    feet += [body.tail_particle[body.bone_index(f"{n}.{s}")] for n in ("foot", "toe") for s in "LR"]
    slide = np.linalg.norm(sim[:, feet] - auth[:, feet], axis=-1).max()
    assert slide < 1e-3, f"a foot slid {slide * 1000:.1f} mm on the bed"


def test_head_level_keeps_the_head_toward_the_horizon_in_a_rolling_car():
    """The reference's 6 m/s^2 turn in a car that rolls 3.3 degrees out of it: with head_level 1
    the head bone's roll against the horizon is taken away (after its reaction time), with 0.5
    half of it; at 0 (the default) the head rolls out with the car."""
    import plausibility as pl

    t, veh, _ay = pl.car_motion("cornering", 60)
    body = syn.metarig_rider()
    inputs = syn.static_inputs(body, veh)
    b = body.bone_index("spine.006")
    hold = (t > 2.5) & (t < 4.0)
    roll = {}
    for level in (0.0, 0.5, 1.0):
        r = simulate(body, preset("car_driver", head_level=level), inputs, 60)
        axis = r.world[:, b, :3, 1]  # the head bone's own axis, up the head
        left = veh[:, :3, 0] - np.outer(veh[:, 2, 0], [0.0, 0.0, 1.0])  # the car's left, made level
        left /= np.linalg.norm(left, axis=-1, keepdims=True)
        roll[level] = np.degrees(np.arctan2(np.einsum("fi,fi->f", axis, left), axis[:, 2]))[hold].mean()
    assert roll[0.0] < -2.0, f"the head should roll out of the turn with the car, rolled {roll[0.0]:.2f} degrees"
    assert abs(roll[1.0]) < 0.3, f"head_level 1 leaves {roll[1.0]:.2f} degrees of roll"
    assert abs(roll[0.5] - roll[0.0] / 2) < 0.3, roll


def test_a_car_climbing_a_hill_for_the_whole_shot_presses_the_rider_back():
    """A car pitched 10 degrees nose up from the first frame to the last, driving on at constant
    speed: its own up axis is the upright (not the world's at the first frame), so the rider
    is pushed back toward the seat from the start, by as much as a level car accelerating at
    g sin 10 degrees would push it (the same settled lag)."""
    fps = 24
    body, head, _chest = body_and_bones("metarig")
    t = np.arange(3 * fps + 1) / fps
    climb = syn.rotation_x(-np.radians(10.0))  # the nose (-Y) up
    path = np.outer(t * 10.0, climb[:3, :3] @ syn.FORWARD)
    hill = syn.translation_track(path) @ climb
    settings = Settings(calm_enabled=False, balance_enabled=False)
    back = -(_deflection(body, hill, settings, fps, head)[-12:].mean(axis=0) @ syn.FORWARD)
    a = 9.81 * np.sin(np.radians(10.0))
    level = syn.translation_track(np.outer(0.5 * a * t**2, syn.FORWARD))
    lag = -(_deflection(body, level, settings, fps, head)[-12:].mean(axis=0) @ syn.FORWARD)
    assert back > 0.005, f"the climbing car pushed the head {back * 1000:.1f} mm back"
    assert abs(back - lag) < 0.1 * lag, (back, lag)
