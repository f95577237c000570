"""A seeded generator of random riders, settings and violent vehicles, and the fuzz checks.

Each case is made from one integer seed, so a failure is reproduced by its seed alone. The
bodies are humanoids of random size and proportions, with optional clavicles, toes, split limb
bones (deform rigs), a root bone above the pelvis, unsimulated helpers (fingers, twist bones, a
face), connect flags kept or dropped, random bone rolls, and the bones in a random order (the
armature's order need not put parents first). Settings take any value inside their documented
ranges. Vehicles crash, spin, roll over, vibrate, teleport and drive at 300 km/h.

The checks measure the result themselves (from the particle positions and goals the solver
returns), not through the solver's own statistics.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from addon.solver import Body, FrameInputs, RidealongError, Settings, simulate
from addon.solver.body import base_role
from addon.solver.pose import forward_kinematics, matrix_from_quat
from addon.solver.settings import describe_fields

FPS_CHOICES = (12.0, 23.976, 24.0, 25.0, 29.97, 30.0, 48.0, 50.0, 60.0, 120.0)
# Ticks a case may take, and ticks times the FABRIK iteration cap (a tick whose contacts are out
# of reach runs every iteration), so a fuzz of hundreds of cases stays within a couple of minutes.
TICK_BUDGET = 240
ITERATION_BUDGET = 2400


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _jitter(rng, d, amount):
    return _unit(np.asarray(d, float) + rng.normal(scale=amount, size=3))


def random_body(rng, lines=None):
    """A random humanoid Body (rest pose seated or standing) and its bone-table description.

    lines: a Generator, or None. With one, some spine and neck bones and the clavicles get a
    child that starts off their tail, nearly on their line (a few centimetres along it, up to
    0.15 of the bone's length across it), as the metarig's shoulders and some imported spines
    have: clusters whose fit cannot tell their turn about that line (Body.line_clusters). It
    draws from its own stream, so the bodies of `rng` are the same with or without it."""
    size = float(rng.uniform(0.4, 2.3)) / 1.75  # a toddler to a giant
    seated = bool(rng.random() < 0.6)
    jit = float(rng.uniform(0.0, 0.15))
    bones = []  # (name, parent, head, tail, role)

    def add(name, parent, head, direction, length, role):
        tail = np.asarray(head, float) + size * length * _jitter(rng, direction, jit)
        bones.append((name, parent, np.asarray(head, float), tail, role))
        return tail

    def off_line(tail):
        """Where a child of the last bone added starts: its tail, or with `lines` (half the
        time) a point near the bone's line past or short of the tail."""
        if lines is None or lines.random() < 0.5:
            return tail
        h = bones[-1][2]
        d = (tail - h) / np.linalg.norm(tail - h)
        across = np.cross(d, _unit(lines.normal(size=3)))
        across /= np.linalg.norm(across)
        length = float(np.linalg.norm(tail - h))
        return tail + d * size * lines.uniform(-0.01, 0.04) + across * length * lines.uniform(0.0, 0.15)

    root = None
    if rng.random() < 0.4:
        bones.append(("root", None, np.zeros(3), np.array([0.0, 0.1 * size, 0.0]), ""))
        root = "root"
    hip_z = (0.55 if seated else 1.0) * size
    top = add("pelvis", root, (0.0, 0.05 * size, hip_z), (0, -0.05, 1), 0.12, "pelvis")
    pelvis_head = bones[-1][2]
    n_spine = int(rng.integers(1, 5))
    parent = "pelvis"
    for i in range(n_spine):
        top = add(f"spine{i}", parent, top, (0, 0.05, 1), 0.42 / n_spine, "spine")
        parent = f"spine{i}"
        if i < n_spine - 1:
            top = off_line(top)
    chest, chest_top = parent, top
    n_neck = int(rng.integers(0, 3))
    for i in range(n_neck):
        top = add(f"neck{i}", parent, off_line(top), (0, -0.1, 1), 0.12 / n_neck, "neck")
        parent = f"neck{i}"
    add("head", parent, top, (0, -0.05, 1), 0.2, "head")
    if rng.random() < 0.5:
        add("face", "head", bones[-1][2] + size * np.array([0, -0.05, 0.08]), (0, -1, 0), 0.07, "")
    split = rng.random() < 0.3
    clavicles = rng.random() < 0.8
    toes = rng.random() < 0.7
    hands_fwd = seated and rng.random() < 0.7

    def limb(side, sx, name, parent, head, direction, length, role, extra_twist=False):
        """One limb bone, or two halves of it (the second continues the role)."""
        if split:
            mid = add(name + side, parent, head, direction, length / 2, role + side)
            return add(name + ".001" + side, name + side, mid, direction, length / 2, role + side), name + ".001" + side
        tail = add(name + side, parent, head, direction, length, role + side)
        if extra_twist:
            h = np.asarray(head, float)
            bones.append((name + "_twist" + side, name + side, h + 0.5 * (tail - h), tail, ""))
        return tail, name + side

    for side, sx in ((".L", 1.0), (".R", -1.0)):
        shoulder = chest_top + size * np.array([0.02 * sx, -0.01, -0.04])
        par = chest
        if clavicles:
            shoulder = add("clavicle" + side, chest, shoulder, (sx, 0.1, 0.02), 0.16, "clavicle" + side)
            par = "clavicle" + side
            shoulder = shoulder + size * np.array([0.01 * sx, 0.0, -0.01]) * float(rng.random() < 0.5)
            shoulder = off_line(shoulder)
        arm_dir = (0.2 * sx, -0.7, -0.6) if hands_fwd else (0.1 * sx, 0.0, -1.0)
        fore_dir = (-0.05 * sx, -0.9, 0.3) if hands_fwd else (0.05 * sx, -0.1, -1.0)
        t, par = limb(side, sx, "upper_arm", par, shoulder, arm_dir, 0.29, "upper_arm")
        t, par = limb(side, sx, "forearm", par, t, fore_dir, 0.27, "forearm", extra_twist=True)
        t = add("hand" + side, par, t, fore_dir, 0.09, "hand" + side)
        for f in range(int(rng.integers(0, 3))):
            add(f"finger{f}" + side, "hand" + side, t, fore_dir, 0.03, "")
        hip = pelvis_head + size * np.array([0.1 * sx, 0.0, -0.02])
        thigh_dir = (0.02 * sx, -0.97, -0.1) if seated else (0.02 * sx, 0.0, -1.0)
        shin_dir = (0.0, -0.3, -0.95) if seated else (0.0, 0.05, -1.0)
        t, par = limb(side, sx, "thigh", "pelvis", hip, thigh_dir, 0.43, "thigh")
        t, par = limb(side, sx, "shin", par, t, shin_dir, 0.43, "shin")
        t = add("foot" + side, par, t, (0, -0.8, -0.5), 0.14, "foot" + side)
        if toes:
            add("toe" + side, "foot" + side, t, (0, -1, 0), 0.07, "toe" + side)

    # A random order: parents need not come first.
    order = rng.permutation(len(bones))
    bones = [bones[i] for i in order]
    names = [b[0] for b in bones]
    parents = [names.index(b[1]) if b[1] else -1 for b in bones]
    heads = np.array([b[2] for b in bones])
    tails = np.array([b[3] for b in bones])
    roles = [b[4] for b in bones]
    keep_flags = rng.random() < 0.6
    connected = [
        bool(keep_flags and p >= 0 and np.linalg.norm(heads[i] - tails[p]) < 1e-9) for i, p in enumerate(parents)
    ]
    rolls = rng.uniform(-math.pi, math.pi, len(bones)) if rng.random() < 0.5 else np.zeros(len(bones))
    from addon.solver.body import matrix_from_head_tail

    rest = np.stack([matrix_from_head_tail(heads[i], tails[i], rolls[i]) for i in range(len(bones))])
    body = Body.build(names, parents, heads, tails, roles, connected=connected, rest_matrices=rest)
    return body, seated


def random_settings(rng, seated, frames):
    """Settings with every field, at random, either its default or any value in its range."""
    changes = {}
    mix = float(rng.uniform(0.1, 0.9))
    for f in describe_fields():
        if rng.random() > mix:
            continue
        name = f["name"]
        if f["type"] == "bool":
            changes[name] = bool(rng.random() < 0.5)
        elif f["choices"]:
            changes[name] = str(rng.choice(f["choices"]))
        else:
            lo, hi = f["min"], f["max"]
            if name == "preroll_frames":
                hi = max(0, min(frames - 1, 30))
            if name.startswith("hold_") and name != "hold_blend_time":
                changes[name] = float(rng.random() < 0.7)  # held or let go (between is let go too)
                continue
            if lo > 0 and hi / lo > 100 and rng.random() < 0.7:
                v = math.exp(rng.uniform(math.log(lo), math.log(hi)))
            elif rng.random() < 0.15:
                v = float(rng.choice([lo, hi]))  # the ends of the range
            else:
                v = float(rng.uniform(lo, hi))
            changes[name] = int(round(v)) if f["type"] == "int" else float(v)
    if "balance_mode" not in changes:
        changes["balance_mode"] = "SEATED" if seated else "STANDING"
    return Settings(**changes)


def _rot(axis, angle):
    axis = _unit(axis)
    q = np.concatenate([np.cos(angle / 2)[..., None], np.sin(angle / 2)[..., None] * axis], -1)
    return matrix_from_quat(q)


def random_vehicle(rng, fps, n):
    """(n, 4, 4) world matrices of a violent vehicle motion sampled at fps; and its kind."""
    t = np.arange(n) / fps
    kind = str(
        rng.choice(
            ["crash", "speed", "rollover", "spin", "vibration", "teleport", "near_cut", "slope", "noise", "brake"]
        )
    )
    pos = np.zeros((n, 3))
    rot = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    fwd = np.array([0.0, -1.0, 0.0])
    if kind == "crash":
        v0 = rng.uniform(5, 30)
        g = rng.uniform(5, 30) * 9.81
        pulse = v0 / g
        th = rng.uniform(0, max(t[-1], 1e-3))
        tb = np.clip(t - th, 0, pulse)
        d = v0 * np.minimum(t, th) + v0 * tb - 0.5 * g * tb**2
        pos = d[:, None] * fwd
    elif kind == "speed":
        pos = (rng.uniform(30, 83.4) * t)[:, None] * fwd
    elif kind == "rollover":
        rot = _rot(fwd, rng.uniform(0.5, 2.0) * 2 * math.pi * t)
        pos = (15 * t)[:, None] * fwd + np.array([0, 0, 1.0])
    elif kind == "spin":
        rot = _rot([0, 0, 1], rng.uniform(0.5, 2.0) * 2 * math.pi * t)
    elif kind == "vibration":
        amp = rng.uniform(0.005, 0.05)
        pos = np.stack([0 * t, 0 * t, amp * np.sin(2 * math.pi * 30 * t)], -1)
    elif kind in ("teleport", "near_cut"):
        at = int(rng.integers(1, max(n, 2)))
        jump = 20.0 if kind == "teleport" else rng.uniform(1.0, 4.99)
        pos[at:] += _unit(rng.normal(size=3)) * jump
    elif kind == "slope":
        rot = np.broadcast_to(_rot(rng.normal(size=3), rng.uniform(0, math.radians(35))), (n, 3, 3)).copy()
    elif kind == "noise":
        pos = np.cumsum(rng.normal(scale=0.05, size=(n, 3)), axis=0)
        rot = _rot(rng.normal(size=3), np.cumsum(rng.normal(scale=0.05, size=n)))
    else:
        v0, dec = rng.uniform(5, 40), rng.uniform(3, 12)
        tb = np.clip(t - 0.3, 0, v0 / dec)
        pos = (v0 * np.minimum(t, 0.3) + v0 * tb - 0.5 * dec * tb**2)[:, None] * fwd
    m = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    m[:, :3, :3] = rot
    m[:, :3, 3] = pos
    return m, kind


def vibration_vehicle(rng, fps, n):
    """(n, 4, 4) a vehicle that stands, then vibrates at 15 to 60 Hz by 0.5 to 5 cm along any
    axis: what a solver of 10 to 24 Hz sees aliased into large accelerations (issue 30)."""
    t = np.arange(n) / fps
    freq, amp = rng.uniform(15.0, 60.0), rng.uniform(0.005, 0.05)
    start = float(rng.uniform(0.0, 0.5)) * t[-1] if n > 1 else 0.0
    wave = amp * np.sin(2 * math.pi * freq * np.clip(t - start, 0.0, None))
    m = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    m[:, :3, 3] = wave[:, None] * _unit(rng.normal(size=3))
    return m, f"vibration {freq:.0f} Hz {amp * 100:.1f} cm"


def aliasing_settings(rng, seated, frames):
    """random_settings with the solver rate low, 10 to 24 Hz."""
    return random_settings(rng, seated, frames).replace(solver_rate=float(rng.uniform(10.0, 24.0)))


def pelvis_free_settings(rng, seated, frames):
    """random_settings with the pelvis free (contact_pelvis off): nothing holds the body's root."""
    return random_settings(rng, seated, frames).replace(contact_pelvis=False)


def preset_settings(rng, seated, frames):
    """The preset a user would pick for the body: a car driver when seated, else standing."""
    from addon.solver import preset

    return preset("car_driver" if seated else "truck_bed_standing")


def random_case(seed, settings_maker=random_settings, vehicle_maker=None, lines=False):
    """(body, settings, inputs, fps, description) for one seed. settings_maker(rng, seated,
    frames): random_settings (any value in range) or preset_settings; vehicle_maker(rng, fps,
    frames): random_vehicle by default; lines: bodies with clusters near a line (random_body)."""
    rng = np.random.default_rng(seed)
    body, seated = random_body(rng, np.random.default_rng(seed + 7) if lines else None)
    fps = float(rng.choice(FPS_CHOICES))
    probe = settings_maker(np.random.default_rng(seed + 1), seated, 2)
    # Frames: from one to as many as the tick budget allows at this solver rate.
    ticks = min(TICK_BUDGET, ITERATION_BUDGET / probe.fabrik_iterations)
    max_frames = max(1, int(ticks / probe.solver_rate * fps))
    n = int(rng.integers(1, max_frames + 1)) if rng.random() < 0.9 else 1
    settings = settings_maker(np.random.default_rng(seed + 1), seated, n)
    vehicle, kind = (vehicle_maker or random_vehicle)(rng, fps, n)
    # The authored pose: the rest pose with a gentle animation of the spine and head, parented
    # to the vehicle with a random offset (scaled armatures too).
    basis = np.broadcast_to(np.eye(4), (n, body.n_bones, 4, 4)).copy()
    t = np.arange(n) / fps
    for b, role in enumerate(body.roles):
        if base_role(role) in ("spine", "neck", "head") and rng.random() < 0.5:
            ang = rng.uniform(0, 0.3) * np.sin(2 * math.pi * rng.uniform(0.1, 2) * t)
            basis[:, b, :3, :3] = _rot(rng.normal(size=3), ang)
    pose = forward_kinematics(body, basis)
    off = np.eye(4)
    off[:3, :3] = _rot(rng.normal(size=3), rng.uniform(0, 0.3)) * (rng.uniform(0.5, 2.0) if rng.random() < 0.2 else 1.0)
    off[:3, 3] = rng.normal(scale=0.3, size=3)
    inputs = FrameInputs(vehicle=vehicle, armature=vehicle @ off, pose=pose)
    return body, settings, inputs, fps, f"seed {seed}: {kind}, {n} frames at {fps} fps"


def body_size(body):
    """The body stretched out, metres: the longest path between two joints through the
    skeleton (all-pairs shortest paths over the bones, written apart from Body.size)."""
    P = body.n_particles
    dist = np.full((P, P), np.inf)
    np.fill_diagonal(dist, 0.0)
    for u in body.units:
        for c in u.points:
            d = np.linalg.norm(body.rest_points[c] - body.rest_points[u.head])
            dist[u.head, c] = dist[c, u.head] = d
    for k in range(P):
        dist = np.minimum(dist, dist[:, k : k + 1] + dist[k : k + 1, :])
    return float(dist.max())


def held_contacts(body, settings):
    """Particles of the contacts that are held exactly (enabled, pin strength 1)."""
    out = []
    for group, parts in body.contacts.items():
        role = base_role(group)
        hold = getattr(settings, f"hold_{role}_{group[-1].lower()}", 1.0)  # a hold below 1 lets go
        if hold == 1.0 and (
            (role == "hand" and settings.contact_hands and settings.pin_hands == 1.0)
            or (role == "foot" and settings.contact_feet and settings.pin_feet == 1.0)
        ):
            out += list(parts)
    return sorted(set(out))


@dataclasses.dataclass
class Outcome:
    """What one case showed. problem: None when every check held."""

    description: str
    problem: str | None = None
    refused: str | None = None
    length_error: float = 0.0
    contact_error: float = 0.0  # worst on frames the solver says the contacts are held
    goal_distance: float = 0.0  # worst joint distance from its goal / (0.6 body size)
    key_error: float = 0.0  # m, the farthest a joint of the keys (the channels played by FK) is from the solver's
    lost_frames: int = 0  # frames the solver reports as letting go of a contact


def key_error(result, body) -> float:
    """The farthest (m, world) any simulated joint of the keys (location, rotation and scale
    channels, played by forward kinematics as Blender plays them) is from where the solver put
    it."""
    from addon.solver import pose as posemod

    w, x, y, z = np.moveaxis(result.rotation, -1, 0)
    rot = np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )
    basis = np.zeros(result.location.shape[:-1] + (4, 4))
    basis[..., :3, :3] = rot * result.scale[..., None, :]
    basis[..., :3, 3] = result.location
    basis[..., 3, 3] = 1.0
    world = result.armature[:, None] @ posemod.forward_kinematics(body, basis)
    return float(np.linalg.norm(posemod.joint_points(body, world) - result.positions, axis=-1).max())


def check_case(seed, settings_maker=random_settings, vehicle_maker=None, lines=False):
    """Run one case and measure it; never raises."""
    try:
        body, settings, inputs, fps, desc = random_case(seed, settings_maker, vehicle_maker, lines)
    except RidealongError as e:  # the generator made something invalid
        return Outcome(f"seed {seed}", refused=f"generator: {e}")
    out = Outcome(desc)
    try:
        result = simulate(body, settings, inputs, fps)
    except RidealongError as e:
        out.refused = str(e)
        return out
    except Exception as e:  # noqa: BLE001 - the fuzz reports any other exception as a failure
        out.problem = f"{type(e).__name__}: {e}"
        return out
    x, g = result.positions, result.goals
    if not (np.isfinite(x).all() and np.isfinite(result.rotation).all() and np.isfinite(result.location).all()):
        out.problem = "non-finite output"
        return out
    heads = np.array([u.head for u in body.units for _ in u.points])
    pts = np.array([c for u in body.units for c in u.points])
    got = np.linalg.norm(x[:, pts] - x[:, heads], axis=-1)
    want = np.linalg.norm(g[:, pts] - g[:, heads], axis=-1)
    out.length_error = float(np.abs(got / want - 1.0).max())
    held = held_contacts(body, settings)
    if held:
        err = np.linalg.norm(x[:, held] - g[:, held], axis=-1).max(axis=1)
        claimed = ~result.contact_lost
        out.lost_frames = int(result.contact_lost.sum())
        out.contact_error = float(err[claimed].max(initial=0.0))
    # The promise: no joint farther from its goal than 60 % of the body's stretched length
    # (1.5 m for an adult, less than the body's height), in metres of the world: the body's
    # rest is in the armature's units, which its object's scale makes metres.
    scale = float(np.linalg.norm(np.asarray(inputs.armature)[0, :3, :3], axis=0).mean())
    out.goal_distance = float(np.linalg.norm(x - g, axis=-1).max() / (0.6 * body_size(body) * scale))
    out.key_error = key_error(result, body)
    problems = []
    if out.key_error > 1e-3:
        problems.append(f"the keys put a joint {out.key_error * 1000:.2f} mm from the solver's")
    if out.length_error > 1e-6:
        problems.append(f"bone length error {out.length_error:.2e}")
    if out.contact_error > 1e-3:
        problems.append(f"contact error {out.contact_error * 1000:.2f} mm on a frame reported held")
    if out.goal_distance > 1.0:
        problems.append(f"a joint {out.goal_distance:.2f} times the allowed distance from its goal")
    out.problem = "; ".join(problems) or None
    return out
