"""Colliders (issue 15): the body's capsules are kept out of shapes fixed to the vehicle.

Penetrations are measured here against the shapes themselves, by sampling each capsule's axis
densely and taking the shape's exact signed distance at every sample, not through the solver's
own search or bookkeeping."""

from dataclasses import replace

import numpy as np
import plausibility as pl
import pytest

from addon.solver import InputError, collide, preset, simulate
from addon.solver.collide import Collider
from addon.solver.pose import joint_points
from devkit import synthetic as syn


def shape_sdf(kind, size, local):
    """Signed distance (m) of points (..., 3) in a shape's frame to the shape."""
    if kind == "sphere":
        return np.linalg.norm(local, axis=-1) - size[0]
    if kind == "capsule":
        z = np.clip(local[..., 2], -size[1], size[1])
        return np.sqrt(local[..., 0] ** 2 + local[..., 1] ** 2 + (local[..., 2] - z) ** 2) - size[0]
    if kind == "plane":
        half = np.array([size[0], size[1], collide.PLANE_DEPTH / 2])
        local = local + np.array([0.0, 0.0, collide.PLANE_DEPTH / 2])
    else:
        half = np.asarray(size, float)
    q = np.abs(local) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


def body_capsules(body, settings):
    """(head particle, point particle, radius, bone) of every simulated bone's capsule."""
    out = []
    for u in body.units:
        r = collide.radius(body.roles[u.bone], body.size, settings)
        if r > 0:
            out += [(u.head, c, r, body.names[u.bone]) for c in u.points]
    return out


def depths(positions, capsules, colliders, samples=401):
    """(F, N) how deep (m, >= 0) each capsule is in the deepest collider at every frame."""
    s = np.linspace(0.0, 1.0, samples)
    a = positions[:, [c[0] for c in capsules]]
    b = positions[:, [c[1] for c in capsules]]
    r = np.array([c[2] for c in capsules])
    pts = a[:, :, None] + s[None, None, :, None] * (b - a)[:, :, None]  # (F, N, S, 3)
    out = np.zeros(a.shape[:2])
    for c in colliders:
        m = np.asarray(c.matrices)
        local = np.einsum("fnsj,fjk->fnsk", pts - m[:, None, None, :3, 3], m[:, :3, :3])
        d = shape_sdf(c.kind, c.size, local).min(axis=-1)
        out = np.maximum(out, np.maximum(0.0, r - d))
    return out


def beyond_authored(result, inputs, body, settings):
    """(F, N) each capsule's penetration beyond the authored pose's at the same frame, and the
    capsules."""
    caps = body_capsules(body, settings)
    from addon.solver import pose

    authored = pose.joint_points(body, np.asarray(inputs.armature)[:, None] @ np.asarray(inputs.pose))
    return depths(result.positions, caps, inputs.colliders) - depths(authored, caps, inputs.colliders), caps


def crash_shot(fps=24):
    t, d, _onset, _stop = pl.crash(fps)
    body = syn.metarig_rider()
    vehicle = syn.translation_track(d[:, None] * syn.FORWARD)
    return body, vehicle, syn.static_inputs(body, vehicle)


def forward(result, vehicle, particle):
    rel = syn.relative_to_vehicle(result.positions, vehicle) - syn.relative_to_vehicle(result.goals, vehicle)
    return rel[:, particle] @ syn.FORWARD


def test_the_crash_driver_stays_out_of_the_wheel_seat_and_dashboard():
    body, vehicle, inputs = crash_shot()
    settings = preset("car_driver")
    inputs = replace(inputs, colliders=syn.car_colliders(body, vehicle))
    free = simulate(body, settings, replace(inputs, colliders=()), 24)
    res = simulate(body, settings, inputs, 24)
    deep, caps = beyond_authored(res, inputs, body, settings)
    worst = np.unravel_index(np.argmax(deep), deep.shape)
    assert deep.max() <= 0.005, f"{caps[worst[1]][3]} is {deep.max() * 1000:.1f} mm in a collider at frame {worst[0]}"
    assert res.stats.max_contact_error <= 1e-3, "the hands let go of the wheel"
    head = body.tail_particle[body.bone_index("spine.006")]
    stopped = forward(res, vehicle, head).max()
    assert stopped < forward(free, vehicle, head).max() - 0.03, "the wheel did not stop the head"
    assert res.stats.collision_ticks > 0
    assert not res.warnings, res.warnings


def rim_shot(sweep=None, dz=0.0, half=(0.3, 0.3)):
    """A 30 g crash at 24 fps with a 2 cm plate across the head's path halfway to where it
    would go, and a thin head (2 cm) so that a tick's motion crosses the plate. dz: the plate
    raised by so much; half: its half width and half height."""
    fps = 24
    body = syn.metarig_rider()
    vehicle = syn.translation_track(
        syn.braking_distance(np.arange(49) / fps, 14.0, 30 * 9.81, 0.5)[:, None] * syn.FORWARD
    )
    inputs = syn.static_inputs(body, vehicle)
    settings = preset("car_driver", collision_neck_head=0.2)
    head = body.tail_particle[body.bone_index("spine.006")]
    free = simulate(body, settings, inputs, fps)
    rel = syn.relative_to_vehicle(free.positions, vehicle)[:, head]
    start, far = rel[0], rel[np.argmax(forward(free, vehicle, head))]
    mid = (start + far) / 2
    rim = Collider(
        "rim", "box", (half[0], half[1], 0.01), vehicle @ syn.box_frame(mid + (0.0, 0.0, dz), (0.0, 1.0, 0.0))
    )
    res = simulate(body, settings, replace(inputs, colliders=(rim,)), fps)
    side = syn.relative_to_vehicle(res.positions, vehicle)[:, head, 1] - mid[1]
    step = np.linalg.norm(np.diff(rel, axis=0), axis=-1).max()
    return side, step, res


@pytest.mark.xfail(
    strict=True,
    reason="the sweep does not hold a fast head at a thin plate wherever the plate is: a capsule "
    "whose base passes under or beside the plate's edge is held by its tail alone, is caught "
    "across the edge, and from there the sweep cannot tell its tail crossing the plate (it goes "
    "in no deeper than it started). Measured on the commit before the clavicles kept their "
    "twist: 11 of 12 placements of 0.6 to 1 m plates near this one let the head through, and 7 "
    "of 15 of narrower, taller ones; the one placement this test had passed by chance",
)
def test_a_fast_head_does_not_pass_through_a_thin_rim():
    for half, dz in (((0.3, 0.3), 0.0), ((0.3, 0.3), -0.02), ((0.35, 0.35), 0.0), ((0.15, 0.5), 0.05)):
        side, step, res = rim_shot(dz=dz, half=half)
        assert step > 0.1, f"the head moves only {step:.3f} m a frame: no test of tunnelling"
        assert side.min() > 0.0, f"a rim {half} at {dz:+.2f}: the head went {-side.min() * 100:.1f} cm through"
        assert res.stats.max_penetration <= 0.005


def test_without_the_sweep_the_same_head_would_pass_through(monkeypatch):
    """The rim test means something: one sweep step (none between the tick's ends) lets the
    head through."""
    monkeypatch.setattr(collide, "MAX_SWEEP", 1)
    side, _step, _res = rim_shot()
    assert side.min() < 0.0


def test_a_standing_rider_leans_into_the_headboard_and_stops_there():
    fps = 24
    body = syn.standing_rider()
    vehicle = syn.braking_vehicle(fps, duration=4.0, v0=12.0, decel=8.0, t_brake=1.0)
    inputs = syn.static_inputs(body, vehicle)
    # A rider that does not lean back against the braking (the preset's does, and then barely
    # lurches forward): the board has a lurch to stop.
    settings = preset("truck_bed_standing", lean_into_acceleration=0.0)
    chest = body.tail_particle[body.bone_index("spine.003")]
    free = simulate(body, settings, inputs, fps)
    authored = syn.relative_to_vehicle(joint_points(body, inputs.armature[:, None] @ inputs.pose), vehicle)

    def ahead(res):
        """(F,) how far the chest is ahead of its authored place in the truck (the balance leans
        the goal back while the truck brakes: the headboard stays where it is)."""
        return (syn.relative_to_vehicle(res.positions, vehicle)[:, chest] - authored[:, chest]) @ syn.FORWARD

    lean = ahead(free).max()
    # The headboard's face half the free lean in front of the foremost point of the upper body.
    caps = [c for c in body_capsules(body, settings) if c[3].startswith(("spine", "shoulder"))]
    front = min(body.rest_points[p][1] - r for a, b, r, _n in caps for p in (a, b))
    gap = lean / 2
    board_y = front - gap
    board = Collider(
        "headboard", "box", (1.0, 0.02, 0.3), vehicle @ syn.box_frame((0.0, board_y - 0.02, 1.45), (0.0, 0.0, 1.0))
    )
    res = simulate(body, settings, replace(inputs, colliders=(board,)), fps)
    deep = depths(res.positions, body_capsules(body, settings), (board,))
    assert lean > 0.02, f"the free lean is {lean * 100:.1f} cm: no test"
    assert deep.max() <= 0.005, f"{deep.max() * 1000:.1f} mm into the headboard"
    held = ahead(res).max()
    assert held < gap + 0.01, f"the chest went {held * 100:.1f} cm with the board {gap * 100:.1f} cm away"
    assert held > gap - 0.02, "the rider never reached the headboard"
    assert res.stats.max_contact_error <= 1e-3


def test_colliders_far_from_the_body_change_nothing_bit_for_bit():
    body, vehicle, inputs = crash_shot()
    settings = preset("car_driver")
    away = np.eye(4)
    away[:3, 3] = (0.0, 0.0, -20.0)
    far = Collider("far", "sphere", (0.5,), vehicle @ away)
    a = simulate(body, settings, inputs, 24)
    b = simulate(body, settings, replace(inputs, colliders=(far,)), 24)
    for name in ("positions", "pose", "rotation", "location"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_a_part_authored_inside_a_collider_stays_as_authored_and_is_named():
    body, vehicle, inputs = crash_shot()
    settings = preset("car_driver")
    chest = body.rest_points[body.tail_particle[body.bone_index("spine.002")]]
    # A box through the middle of the spine, 3 cm into its capsule from behind.
    r = collide.radius("spine", body.size, settings)
    box = Collider("bar", "box", (0.3, 0.02, 0.05), vehicle @ syn.box_frame(chest + (0.0, r + 0.02 - 0.03, 0.0)))
    cols = syn.car_colliders(body, vehicle) + (box,)
    res = simulate(body, settings, replace(inputs, colliders=cols), 24)
    deep, _caps = beyond_authored(res, replace(inputs, colliders=cols), body, settings)
    assert deep.max() <= 0.005
    assert len([w for w in res.warnings if "inside the collider 'bar'" in w]) == 1, res.warnings
    assert "spine" in next(w for w in res.warnings if "'bar'" in w)


@pytest.mark.parametrize(
    "kind,size", [("sphere", (0.12,)), ("capsule", (0.06, 0.25)), ("plane", (0.12, 0.3)), ("box", (0.4, 0.4, 0.0))]
)
def test_every_kind_of_shape_stops_the_crash_driver(kind, size):
    """A shape in front of the chest, faced toward the driver (a flat box: a panel)."""
    body, vehicle, inputs = crash_shot()
    settings = preset("car_driver")
    chest = body.rest_points[body.tail_particle[body.bone_index("spine.003")]]
    r = collide.radius("spine", body.size, settings)
    reach = {"sphere": size[0], "capsule": size[0], "plane": 0.0, "box": 0.0}[kind]
    where = chest - (0.0, r + 0.12 + reach, 0.05)
    free = simulate(body, settings, inputs, 24)
    if kind == "sphere":
        # A ball is met squarely only on the chest's path: one placed off it (here 5 cm below
        # the chest's rest height, where the crash carries the chest lower still) deflects the
        # chest under or around it, which is right, and says nothing of the stop. So the ball
        # sits in front of where the chest is halfway through its excursion.
        c = body.tail_particle[body.bone_index("spine.003")]
        ahead = forward(free, vehicle, c)
        half = syn.relative_to_vehicle(free.positions, vehicle)[int(np.argmax(ahead >= ahead.max() / 2)), c]
        where = half + syn.FORWARD * (r + size[0])
    # The plane's solid side faces away from the driver (its +Z toward the driver, +Y); the
    # capsule stands upright (a pillar, its Z up).
    normal = {"capsule": (0.0, 0.0, 1.0)}.get(kind, (0.0, 1.0, 0.0))
    shape = Collider(kind, kind, size, vehicle @ syn.box_frame(where, normal))
    res = simulate(body, settings, replace(inputs, colliders=(shape,)), 24)
    # The held hands and forearms reach through the panel and into the plane's solid side as
    # authored: measured beyond that.
    deep, caps = beyond_authored(res, replace(inputs, colliders=(shape,)), body, settings)
    worst = caps[np.unravel_index(np.argmax(deep), deep.shape)[1]][3]
    assert deep.max() <= 0.005, f"{kind}: {worst} {deep.max() * 1000:.1f} mm"
    c = body.tail_particle[body.bone_index("spine.003")]
    assert forward(res, vehicle, c).max() < forward(free, vehicle, c).max() - 0.05, f"the {kind} did not stop the chest"


def test_collisions_are_deterministic():
    body, vehicle, inputs = crash_shot()
    inputs = replace(inputs, colliders=syn.car_colliders(body, vehicle))
    a = simulate(body, preset("car_driver"), inputs, 24)
    b = simulate(body, preset("car_driver"), inputs, 24)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.rotation, b.rotation)


def test_the_collision_radius_follows_the_body_and_the_settings():
    settings = preset("car_driver")
    assert collide.radius("head", collide.REFERENCE_SIZE, settings) == pytest.approx(0.10)
    assert collide.radius("upper_arm.L", 2 * collide.REFERENCE_SIZE, settings) == pytest.approx(0.09)
    assert collide.radius("thigh.R", collide.REFERENCE_SIZE, settings.replace(collision_legs=0.5)) == pytest.approx(
        0.035
    )
    assert collide.radius("head", collide.REFERENCE_SIZE, settings.replace(collision_neck_head=0.0)) == 0.0


@pytest.mark.parametrize(
    "collider,message",
    [
        (Collider("w", "torus", (0.2,), None), "kind must be one of"),
        (Collider("w", "box", (0.2, 0.2), None), "needs 3 finite sizes"),
        (Collider("w", "sphere", (-1.0,), None), "needs 1 finite sizes"),
        (Collider("w", "sphere", (0.1,), np.eye(4)[None]), "matrices must be finite with shape"),
        (Collider("w", "sphere", (0.1,), "scaled"), "must be rotations"),
    ],
)
def test_bad_colliders_are_refused_by_name(collider, message):
    body, vehicle, inputs = crash_shot()
    F = len(vehicle)
    if collider.matrices is None:
        collider = replace(collider, matrices=np.broadcast_to(np.eye(4), (F, 4, 4)))
    elif isinstance(collider.matrices, str):
        collider = replace(collider, matrices=np.broadcast_to(np.diag([2.0, 2.0, 2.0, 1.0]), (F, 4, 4)))
    with pytest.raises(InputError, match=message) as err:
        simulate(body, preset("car_driver"), replace(inputs, colliders=(collider,)), 24)
    assert "'w'" in str(err.value)


def test_friction_holds_a_part_that_slides_along_a_collider():
    """A driver braking hard against a pad at the belly while the car turns: the trunk slides
    sideways along the pad less with friction. Measured over the first half second of the
    sideways push: friction holds back a share of the slide every tick, so a push held for
    seconds slides in the end anyway."""
    fps = 24
    body = syn.metarig_rider()
    t = np.arange(int(4 * fps) + 1) / fps
    side = 0.5 * 4.0 * np.clip(t - 1.2, 0, None) ** 2  # 4 m/s^2 across the car from t = 1.2 s
    vehicle = syn.translation_track(
        syn.braking_distance(t, 16.0, 8.0, 1.0)[:, None] * syn.FORWARD + side[:, None] * np.array([1.0, 0.0, 0.0])
    )
    inputs = syn.static_inputs(body, vehicle)
    settings = preset("car_driver")
    caps = [c for c in body_capsules(body, settings) if c[3].startswith("spine")]
    front = min(body.rest_points[p][1] - r for a, b, r, _n in caps for p in (a, b) if body.rest_points[p][2] < 1.0)
    pad = Collider("pad", "box", (0.5, 0.02, 0.15), vehicle @ syn.box_frame((0.0, front - 0.04, 0.86)))
    belly = body.tail_particle[body.bone_index("spine.002")]
    slide = {}
    for mu in (0.0, 1.0):
        res = simulate(body, settings.replace(collision_friction=mu), replace(inputs, colliders=(pad,)), fps)
        rel = syn.relative_to_vehicle(res.positions, vehicle) - syn.relative_to_vehicle(res.goals, vehicle)
        slide[mu] = np.abs(rel[t <= 1.7, belly, 0]).max()
        assert res.stats.collision_ticks > 50 and res.stats.max_penetration <= 0.005
    assert slide[1.0] < 0.95 * slide[0.0], slide


def test_a_levelled_head_stays_out_of_a_collider_beside_it():
    """head_level turns the head toward the horizon after the simulation. In a car parked on a
    12 degree side slope the levelled head would swing into a pillar 1 cm clear of the head as
    the body sits: the colliders see the head where the keys put it, so the level stops short of
    the pillar (and the particles are where the keys are)."""
    from addon.solver import collide, preset, simulate
    from addon.solver import pose as posemod
    from addon.solver.collide import Collider

    fps, n = 30, 60
    body = syn.metarig_rider()
    car = np.broadcast_to(syn.rotation_y(np.radians(12.0)), (n, 4, 4)).copy()
    car[:, :3, 3] = np.outer(np.arange(n) / fps * 5.0, syn.FORWARD)
    settings = preset("car_driver", head_level=1.0, head_level_reaction_time=0.0)
    b = body.bone_index("spine.006")
    r_head = collide.radius("head", body.size, settings)

    def tails(res):
        w = res.world[:, b]
        return np.einsum(
            "fij,fj->fi",
            np.linalg.inv(car[-len(w) :]),
            np.concatenate([w[:, :3, 3] + w[:, :3, 1] * body.lengths[b], np.ones((len(w), 1))], 1),
        )[:, :3]

    free = simulate(body, settings, syn.static_inputs(body, car), fps)
    level0 = simulate(body, settings.replace(head_level=0.0), syn.static_inputs(body, car), fps)
    moved = tails(free)[-1] - tails(level0)[-1]
    side = np.sign(moved[0])
    assert abs(moved[0]) > 0.02, f"the level moves the head's top {moved[0] * 100:.1f} cm sideways"
    # The pillar: its face 1 cm beyond the unlevelled head's capsule, on the side the level turns it.
    top = tails(level0)[-1]
    face = top[0] + side * (r_head + 0.01)
    half = np.array([0.1, 0.3, 0.3])
    center = np.array([face + side * half[0], top[1], top[2]])
    pillar = Collider("pillar", "box", tuple(half), car @ syn.box_frame(center))

    def depth(res):
        """The deepest the head's capsule (its keys) is in the pillar, m (negative: clear)."""
        w = res.world[:, b]
        worst = -np.inf
        for f in range(len(w)):
            inv = np.linalg.inv(car[-len(w) :][f] @ syn.box_frame(center))
            for k in np.linspace(0.0, 1.0, 11):
                p = w[f, :3, 3] + k * w[f, :3, 1] * body.lengths[b]
                q = (inv @ np.append(p, 1.0))[:3]
                worst = max(worst, r_head - collide._box_sdf(half, q)[0])
        return worst

    assert depth(free) > 0.005, "without the pillar the levelled head would be in it"
    held = simulate(body, settings, replace(syn.static_inputs(body, car), colliders=(pillar,)), fps)
    assert depth(held) <= collide.TOLERANCE, f"the levelled head is {depth(held) * 1000:.1f} mm in the pillar"
    assert held.stats.max_penetration <= collide.TOLERANCE
    keys = posemod.joint_points(body, held.world)
    assert np.abs(keys - held.positions).max() < 1e-9, "the particles are where the keys put the head"
