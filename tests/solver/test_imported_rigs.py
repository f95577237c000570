"""Rigs as importers leave them (issue 27), in the solver: an armature object scaled and rotated
(FBX in centimetres, a x100 glTF) is simulated in metres of the world, as its applied twin is."""

import numpy as np
import pytest

from addon.solver import Settings, simulate
from addon.solver.body import Body
from addon.solver.errors import InputError
from addon.solver.timeline import FrameInputs
from devkit import synthetic as syn

from .helpers import crash_vehicle


def _object_transform(scale, angle_x):
    """(4, 4) an armature object's transform: rotated about X, then scaled evenly."""
    m = syn.rotation_x(angle_x).copy()
    m[:3, :3] *= scale
    return m


def _twin(body: Body, obj: np.ndarray) -> Body:
    """The rig as an importer leaves it under the object transform `obj`: its rest in the
    object's own units and axes (bone matrices rigid), so that obj times it is the rig."""
    inv = np.linalg.inv(obj)
    s = np.cbrt(np.linalg.det(obj[:3, :3]))
    rest = inv @ body.rest @ np.diag([s, s, s, 1.0])
    heads = rest[:, :3, 3]
    tails = heads + rest[:, :3, 1] * (body.lengths / s)[:, None]
    return Body.build(body.names, body.parents, heads, tails, body.roles, connected=None, rest_matrices=rest)


def _twin_inputs(inputs: FrameInputs, obj: np.ndarray) -> FrameInputs:
    inv = np.linalg.inv(obj)
    s = np.cbrt(np.linalg.det(obj[:3, :3]))
    return FrameInputs(
        vehicle=inputs.vehicle,
        armature=inputs.armature @ obj,
        pose=inv @ inputs.pose @ np.diag([s, s, s, 1.0]),
        colliders=inputs.colliders,
    )


CASES = {
    "seated crash with the car's colliders": (syn.metarig_rider, lambda fps: crash_vehicle(fps), True),
    "standing on a braking bed": (
        syn.standing_rider,
        lambda fps: syn.braking_vehicle(fps, duration=3.0, t_brake=0.5),
        False,
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize(
    "scale, angle",
    [(0.01, np.pi / 2), (100.0, 0.0), (1.0, -np.pi / 2), (0.01, 0.0)],
    ids=["fbx-cm", "x100", "rotated", "cm"],
)
def test_a_scaled_and_rotated_armature_object_moves_as_its_applied_twin(case, scale, angle):
    make, vehicle_of, colliders = CASES[case]
    fps = 30
    body = make()
    vehicle = vehicle_of(fps)
    base = syn.static_inputs(body, vehicle)
    if colliders:
        base = FrameInputs(base.vehicle, base.armature, base.pose, colliders=syn.car_colliders(body, vehicle))
    obj = _object_transform(scale, angle)
    twin = _twin(body, obj)
    a = simulate(body, Settings(), base, fps)
    b = simulate(twin, Settings(), _twin_inputs(base, obj), fps)
    tol = 1e-4 * body.size
    worst = np.abs(a.positions - b.positions).max()
    assert worst < tol, f"{case}, scale {scale}: joints differ by {worst * 1000:.3f} mm from the applied twin"
    # The same bones in the world: the twin's pose through its object's matrix.
    wa, wb = a.world, b.world
    rot_b = wb[..., :3, :3] / scale
    assert np.abs(wa[..., :3, :3] - rot_b).max() < 1e-6, "the bones turn differently"
    assert np.abs(wa[..., :3, 3] - wb[..., :3, 3]).max() < tol
    # The keys: the same rotations, the twin's locations in its own units.
    assert np.abs(b.location * scale - a.location).max() < tol, "the twin's keyed locations are not in its units"
    dots = np.abs(np.sum(a.rotation * b.rotation, axis=-1))
    assert dots.min() > 1 - 1e-9, "the twin's keyed rotations differ"
    assert a.stats.max_penetration == pytest.approx(b.stats.max_penetration, abs=1e-6)
    moved = np.abs(a.positions - a.goals).max()
    assert moved > 0.02, f"{case}: the body barely moved ({moved * 1000:.1f} mm), the test shows nothing"


def test_an_uneven_mirrored_or_changing_armature_scale_is_refused_by_name():
    body = syn.metarig_rider()
    vehicle = syn.braking_vehicle(30, duration=1.0)
    base = syn.static_inputs(body, vehicle)
    for m, words in (
        (np.diag([1.0, 2.0, 1.0, 1.0]), "scaled unevenly"),
        (np.diag([-1.0, -1.0, -1.0, 1.0]), "mirrored"),
    ):
        with pytest.raises(InputError, match=words) as e:
            simulate(body, Settings(), FrameInputs(base.vehicle, base.armature @ m, base.pose), 30)
        assert "Apply > Scale" in str(e.value)
    grow = base.armature.copy()
    grow[:, :3, :3] *= np.linspace(1.0, 1.5, len(grow))[:, None, None]
    with pytest.raises(InputError, match="scale changes over the shot"):
        simulate(body, Settings(), FrameInputs(base.vehicle, grow, base.pose), 30)


# -- bones of any length and orientation ---------------------------------------------------------


def _frame(y, roll_from):
    """(3, 3) a rotation whose Y axis is y, its X as near roll_from as it can be."""
    y = y / np.linalg.norm(y)
    x = roll_from - np.dot(roll_from, y) * y
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(y, [0.0, 0.0, 1.0]) if abs(y[2]) < 0.9 else np.cross(y, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def _retailed(body: Body, kind: str, seed: int = 0):
    """The same skeleton as an importer may leave it: every bone's head where it was, its tail
    (and so its axes) changed. kind: 'short' (1 mm tails pointing anywhere, as a glTF rig's),
    'past' (tails three times as far as the child, off its line), 'axes' (full length, square
    to the bone, as a rig built along X and read along Y). Returns the Body and, per bone, the
    change of its rest frame (the old rest's inverse times the new)."""
    rng = np.random.default_rng(seed)
    heads = body.rest[:, :3, 3]
    tails = heads + body.rest[:, :3, 1] * body.lengths[:, None]
    new_tails, rest = tails.copy(), body.rest.copy()
    for b in range(body.n_bones):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        if kind == "short":
            y, length = d, 1e-3
        elif kind == "past":
            y, length = tails[b] - heads[b] + 0.3 * body.lengths[b] * d, 3.0 * body.lengths[b]
        else:  # along an axis square to the bone, as a rig laid along X read as along Y
            along = body.rest[b, :3, 1]
            y, length = d - np.dot(d, along) * along, body.lengths[b]
        r = _frame(np.asarray(y, float), rng.normal(size=3))
        rest[b, :3, :3] = r
        new_tails[b] = heads[b] + r[:, 1] * length
    twin = Body.build(body.names, body.parents, heads, new_tails, body.roles, rest_matrices=rest)
    change = np.linalg.inv(body.rest) @ rest
    return twin, change


def _tails_where_carried(body: Body) -> Body:
    """The same rig with proper tails, as the issue asks the solver to read it: a bone whose
    simulated children all start at one point ends there, a leaf under a tenth of its parent's
    length ends at half that length along its own axis; the bone's axes turned to its tail."""
    heads = body.rest[:, :3, 3]
    tails = heads + body.rest[:, :3, 1] * body.lengths[:, None]
    rest = body.rest.copy()
    sim = [b for b in range(body.n_bones) if body.roles[b]]
    kids = {b: [c for c in sim if body.parents[c] == b] for b in sim}
    for b in sim:  # parents first: a leaf's parent is fixed before it
        starts = [heads[c] for c in kids[b]]
        if starts and all(np.linalg.norm(p - starts[0]) < 1e-9 for p in starts):
            tails[b] = starts[0]
        elif not starts and body.parents[b] >= 0:
            reach = np.linalg.norm(tails[body.parents[b]] - heads[body.parents[b]])
            if body.lengths[b] < 0.1 * reach:
                tails[b] = heads[b] + body.rest[b, :3, 1] * 0.5 * reach
        rest[b, :3, :3] = _frame(tails[b] - heads[b], body.rest[b, :3, 0])
    return Body.build(body.names, body.parents, heads, tails, body.roles, rest_matrices=rest)


def _nudged(body: Body) -> Body:
    """The same rig with its rest heads and tails moved by 1e-15 m (rounding)."""
    heads = body.rest[:, :3, 3] + 1e-15
    tails = heads + body.rest[:, :3, 1] * body.lengths[:, None]
    rest = body.rest.copy()
    rest[:, :3, 3] = heads
    return Body.build(body.names, body.parents, heads, tails, body.roles, rest_matrices=rest)


def _pivot_chest(body: Body):
    """A BVH-style skeleton: a bone of (almost) no length inserted at the top of the spine, with
    the neck and both clavicles starting at its head."""
    names, parents = list(body.names), list(body.parents)
    heads = body.rest[:, :3, 3].copy()
    tails = heads + body.rest[:, :3, 1] * body.lengths[:, None]
    roles = list(body.roles)
    chest = max((b for b in range(body.n_bones) if roles[b] == "spine"), key=lambda b: heads[b][2])
    top = tails[chest]
    p = len(names)
    names.append("Spine1")
    parents.append(chest)
    heads = np.vstack([heads, top])
    tails = np.vstack([tails, top + [0.0, 0.0, 1e-5]])
    roles.append("spine")
    for b in range(body.n_bones):
        if parents[b] == chest and np.linalg.norm(heads[b] - top) < 0.06:
            parents[b] = p
            heads[b] = top  # neck and clavicles start at the pivot's head
    return Body.build(names, parents, heads, tails, roles)


def _rig_case(body, fps=30, rigid=False, **changes):
    """The rider braking on a slope: seated with the default settings, standing with the truck
    bed preset (or both rigid), with `changes` to the settings."""
    from addon.solver import preset

    veh = syn.braking_vehicle(fps, duration=2.5, t_brake=0.5) @ syn.rotation_y(0.1)
    base = syn.static_inputs(body, veh)
    standing = body.rest_points[:, 2].min() < 0.05
    settings = preset("rigid") if rigid else preset("truck_bed_standing") if standing else Settings()
    return simulate(body, settings.replace(**changes), base, fps), base


def _angles(a, b):
    """(...,) degrees between rotation matrices a and b."""
    r = np.swapaxes(a, -1, -2) @ b
    c = np.clip((np.trace(r, axis1=-2, axis2=-1) - 1) / 2, -1, 1)
    return np.degrees(np.arccos(c))


@pytest.mark.parametrize("kind", ["short", "past", "axes"])
@pytest.mark.parametrize("make", [syn.metarig_rider, syn.standing_rider], ids=["seated", "standing"])
def test_bones_of_any_length_and_axis_keep_the_authored_pose_under_rigid_and_never_flip(make, kind):
    body = make()
    twin, change = _retailed(body, kind, seed=3)
    r, base = _rig_case(twin, rigid=True)
    # rigid: the authored animation back, every bone (no turn about its own axis either).
    worst = _angles(r.pose[..., :3, :3], base.pose[..., :3, :3]).max()
    assert worst < 0.05, f"{kind} tails: a bone turned {worst:.3f} degrees under the rigid preset"
    # The mesh: points 10 cm out along each of a bone's axes move with it, within 0.1 mm.
    probe = 0.1 * np.eye(3)
    moved = np.einsum("fbij,kj->fbki", r.pose[..., :3, :3] - base.pose[..., :3, :3], probe)
    moved += (r.pose[..., :3, 3] - base.pose[..., :3, 3])[:, :, None]
    assert np.linalg.norm(moved, axis=-1).max() < 1e-4
    # The same motion as the rig with its tails put where it carries them, as near as rounding
    # allows: the straight-legged stance carries a change in the last bit of the rest up to
    # millimetres at the knees (4 mm seen), so the proper-tailed rig nudged by 1e-15 m sets the
    # bar. Without the balance: its solve stops within 1e-7 m of convergence, which differs with
    # the bone axes.
    fixed = _tails_where_carried(twin)
    got, _ = _rig_case(twin, balance_enabled=False)
    ref, _ = _rig_case(fixed, balance_enabled=False)
    nudged, _ = _rig_case(_nudged(fixed), balance_enabled=False)
    fr = _rig_case(fixed, rigid=True)[0]

    def turned(res, rigid_res):
        return (res.world[..., :3, :3] @ np.swapaxes(rigid_res.world[..., :3, :3], -1, -2))[:, body.sim_bones]

    off = _angles(turned(got, r), turned(ref, fr))
    noise = _angles(turned(nudged, fr), turned(ref, fr)).max()
    worst = body.names[body.sim_bones[np.unravel_index(np.argmax(off), off.shape)[1]]]
    assert off.max() < max(0.05, 3 * noise), (
        f"{kind} tails: {worst} turns {off.max():.2f} degrees away from its proper-tailed twin "
        f"(rounding alone: {noise:.2f})"
    )
    moved = np.abs(got.positions - ref.positions).max()
    assert moved < max(1e-6, 3 * np.abs(nudged.positions - ref.positions).max())
    # With the balance on, the keys never flip between frames.
    got, _ = _rig_case(twin)
    steps = np.abs(np.sum(got.rotation[1:] * got.rotation[:-1], axis=-1))
    assert np.degrees(2 * np.arccos(np.clip(steps.min(), -1, 1))) < 10.0


def test_a_bone_of_no_length_whose_children_start_at_its_head_keeps_its_pose():
    body = _pivot_chest(syn.metarig_rider())
    r, base = _rig_case(body, rigid=True)
    assert _angles(r.pose[..., :3, :3], base.pose[..., :3, :3]).max() < 0.05
    got, _ = _rig_case(body)
    b = body.bone_index("Spine1")
    turned = _angles(got.pose[:, b, :3, :3], base.pose[:, b, :3, :3])
    steps = _angles(got.pose[1:, b, :3, :3], got.pose[:-1, b, :3, :3])
    # No flip: between frames it turns no more than the chest it hangs from does.
    p = body.parents[b]
    chest_steps = _angles(got.pose[1:, p, :3, :3], got.pose[:-1, p, :3, :3])
    assert (steps - chest_steps).max() < 0.05, f"the pivot bone jumps {(steps - chest_steps).max():.2f} degrees"
    assert turned.max() < 30.0, f"the pivot bone turned {turned.max():.1f} degrees"
