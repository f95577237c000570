"""Synthetic riders and vehicle motions for tests, the demo and benchmarks (no Blender).

Axes as in Blender's Rigify metarig: Z up, the rider faces -Y, X is the rider's left. The
rest pose of these riders is already seated, so the authored pose is the rest pose on every
frame and the armature rides the vehicle with an identity offset.
"""

from __future__ import annotations

import numpy as np

from addon.solver.body import Body, base_role
from addon.solver.timeline import FrameInputs

FORWARD = np.array([0.0, -1.0, 0.0])


def _mirror(bones):
    """Add the .R / Right copy of every left-side bone, mirrored in X."""
    out = []
    for b in bones:
        out.append(b)
        name, parent, head, tail, role, conn = b
        for left, right in ((".L", ".R"), ("Left", "Right")):
            if left in name:
                mname = name.replace(left, right)
                mparent = parent.replace(left, right) if parent else parent
                mrole = role.replace(".L", ".R") if role else role
                out.append((mname, mparent, (-head[0], head[1], head[2]), (-tail[0], tail[1], tail[2]), mrole, conn))
                break
    return out


def _build(bones, connect_flags=True):
    names = [b[0] for b in bones]
    parents = [names.index(b[1]) if b[1] else -1 for b in bones]
    heads = np.array([b[2] for b in bones], float)
    tails = np.array([b[3] for b in bones], float)
    roles = [b[4] for b in bones]
    connected = [bool(b[5]) and connect_flags for b in bones]
    return Body.build(names, parents, heads, tails, roles, connected=connected)


def metarig_rider() -> Body:
    """A seated car driver with the topology of Blender's Rigify human metarig.

    Pelvis `spine`, spine `spine.001`-`.003`, neck `spine.004`-`.005`, head `spine.006`; the
    shoulders and thighs hang off the chest and pelvis disconnected (the closed loops); a face
    bone and finger bones are present but not simulated. Hands on a wheel, feet on pedals.
    """
    return _build(_mirror(_metarig_bones()))


def split_limb_rider(bend: float = 0.0) -> Body:
    """metarig_rider with every upper arm, forearm, thigh and shin split in two halves, as the
    deform bones of a generated Rigify rig are (the second half continues the role). bend: how
    far (m) the joint between the halves leaves the straight line, in the bone's plane with X."""
    out, split = [], set()
    for name, parent, head, tail, role, conn in _metarig_bones():
        if parent in split:
            parent += ".001"  # children hang off the second half
        if base_role(role) in ("upper_arm", "forearm", "thigh", "shin"):
            d = np.subtract(tail, head)
            side = np.cross(d, [1.0, 0.0, 0.0])
            mid = tuple((np.add(head, tail) / 2 + bend * side / np.linalg.norm(side)).tolist())
            out += [(name, parent, head, mid, role, conn), (name + ".001", name, mid, tail, role, True)]
            split.add(name)
        else:
            out.append((name, parent, head, tail, role, conn))
    return _build(_mirror(out))


def _metarig_bones():
    """The left half and the middle of metarig_rider: (name, parent, head, tail, role, connected)."""
    L = [
        ("spine", None, (0, 0.05, 0.55), (0, 0.04, 0.68), "pelvis", False),
        ("spine.001", "spine", (0, 0.04, 0.68), (0, 0.045, 0.80), "spine", True),
        ("spine.002", "spine.001", (0, 0.045, 0.80), (0, 0.05, 0.92), "spine", True),
        ("spine.003", "spine.002", (0, 0.05, 0.92), (0, 0.06, 1.08), "spine", True),
        ("spine.004", "spine.003", (0, 0.06, 1.08), (0, 0.05, 1.16), "neck", True),
        ("spine.005", "spine.004", (0, 0.05, 1.16), (0, 0.035, 1.22), "neck", True),
        ("spine.006", "spine.005", (0, 0.035, 1.22), (0, 0.03, 1.42), "head", True),
        ("face", "spine.006", (0, -0.02, 1.30), (0, -0.09, 1.30), "", False),
        ("shoulder.L", "spine.003", (0.02, 0.02, 1.04), (0.17, 0.05, 1.05), "clavicle.L", False),
        ("upper_arm.L", "shoulder.L", (0.19, 0.05, 1.03), (0.25, -0.16, 0.86), "upper_arm.L", False),
        ("forearm.L", "upper_arm.L", (0.25, -0.16, 0.86), (0.22, -0.42, 0.96), "forearm.L", True),
        ("hand.L", "forearm.L", (0.22, -0.42, 0.96), (0.21, -0.50, 0.98), "hand.L", True),
        ("f_index.01.L", "hand.L", (0.21, -0.50, 0.98), (0.21, -0.53, 0.975), "", True),
        ("f_index.02.L", "f_index.01.L", (0.21, -0.53, 0.975), (0.21, -0.55, 0.97), "", True),
        ("thumb.01.L", "hand.L", (0.20, -0.45, 0.97), (0.19, -0.48, 0.985), "", False),
        ("thigh.L", "spine", (0.10, 0.05, 0.53), (0.12, -0.38, 0.56), "thigh.L", False),
        ("shin.L", "thigh.L", (0.12, -0.38, 0.56), (0.12, -0.47, 0.13), "shin.L", True),
        ("foot.L", "shin.L", (0.12, -0.47, 0.13), (0.12, -0.60, 0.07), "foot.L", True),
        ("toe.L", "foot.L", (0.12, -0.60, 0.07), (0.12, -0.67, 0.07), "toe.L", True),
    ]
    return L


def standing_rider() -> Body:
    """A rider standing upright (on a truck bed or the ground), Rigify-metarig topology.

    Feet flat at z = 0 and pointing forward (-Y), arms hanging; the hands hold nothing.
    """
    return _build(_mirror(_standing_bones()))


def _standing_bones():
    """The left half and the middle of standing_rider."""
    return [
        ("spine", None, (0, 0.02, 1.00), (0, 0.01, 1.12), "pelvis", False),
        ("spine.001", "spine", (0, 0.01, 1.12), (0, 0.015, 1.24), "spine", True),
        ("spine.002", "spine.001", (0, 0.015, 1.24), (0, 0.02, 1.36), "spine", True),
        ("spine.003", "spine.002", (0, 0.02, 1.36), (0, 0.03, 1.50), "spine", True),
        ("spine.004", "spine.003", (0, 0.03, 1.50), (0, 0.02, 1.58), "neck", True),
        ("spine.005", "spine.004", (0, 0.02, 1.58), (0, 0.01, 1.64), "neck", True),
        ("spine.006", "spine.005", (0, 0.01, 1.64), (0, 0.01, 1.84), "head", True),
        ("shoulder.L", "spine.003", (0.02, 0.0, 1.46), (0.17, 0.03, 1.47), "clavicle.L", False),
        ("upper_arm.L", "shoulder.L", (0.19, 0.03, 1.45), (0.22, 0.04, 1.17), "upper_arm.L", False),
        ("forearm.L", "upper_arm.L", (0.22, 0.04, 1.17), (0.24, 0.0, 0.92), "forearm.L", True),
        ("hand.L", "forearm.L", (0.24, 0.0, 0.92), (0.245, -0.01, 0.84), "hand.L", True),
        ("thigh.L", "spine", (0.10, 0.02, 0.98), (0.11, 0.0, 0.53), "thigh.L", False),
        ("shin.L", "thigh.L", (0.11, 0.0, 0.53), (0.115, 0.03, 0.09), "shin.L", True),
        ("foot.L", "shin.L", (0.115, 0.03, 0.09), (0.12, -0.12, 0.02), "foot.L", True),
        ("toe.L", "foot.L", (0.12, -0.12, 0.02), (0.12, -0.19, 0.02), "toe.L", True),
    ]


def rotation_x(angle: float) -> np.ndarray:
    """4x4 rotation about X by `angle` radians (negative pitches the front, -Y, up)."""
    c, s = np.cos(angle), np.sin(angle)
    m = np.eye(4)
    m[1:3, 1:3] = [[c, -s], [s, c]]
    return m


def rotation_y(angle: float) -> np.ndarray:
    """4x4 rotation about Y by `angle` radians (positive rolls the left side, +X, down)."""
    c, s = np.cos(angle), np.sin(angle)
    m = np.eye(4)
    m[0, 0], m[0, 2], m[2, 0], m[2, 2] = c, s, -s, c
    return m


def mixamo_rider() -> Body:
    """A seated rider with Mixamo-like names and another topology.

    An unsimulated `root` bone above the hips, four spine bones, forearm twist bones (not
    simulated), no connect flags at all (as Mixamo imports come), a head-top leaf.
    """
    p = "mixamorig:"
    L = [
        ("root", None, (0, 0.1, 0.0), (0, 0.1, 0.2), "", False),
        (p + "Hips", "root", (0, 0.08, 0.58), (0, 0.08, 0.66), "pelvis", False),
        (p + "Spine", p + "Hips", (0, 0.08, 0.66), (0, 0.075, 0.76), "spine", False),
        (p + "Spine1", p + "Spine", (0, 0.075, 0.76), (0, 0.075, 0.86), "spine", False),
        (p + "Spine2", p + "Spine1", (0, 0.075, 0.86), (0, 0.08, 0.97), "spine", False),
        (p + "Spine3", p + "Spine2", (0, 0.08, 0.97), (0, 0.085, 1.10), "spine", False),
        (p + "Neck", p + "Spine3", (0, 0.085, 1.10), (0, 0.07, 1.21), "neck", False),
        (p + "Head", p + "Neck", (0, 0.07, 1.21), (0, 0.06, 1.40), "head", False),
        (p + "HeadTop_End", p + "Head", (0, 0.06, 1.40), (0, 0.06, 1.45), "", False),
        (p + "LeftShoulder", p + "Spine3", (0.04, 0.08, 1.06), (0.16, 0.09, 1.07), "clavicle.L", False),
        (p + "LeftArm", p + "LeftShoulder", (0.16, 0.09, 1.07), (0.22, -0.10, 0.87), "upper_arm.L", False),
        (p + "LeftForeArm", p + "LeftArm", (0.22, -0.10, 0.87), (0.24, -0.36, 0.95), "forearm.L", False),
        (p + "LeftForeArmTwist", p + "LeftForeArm", (0.23, -0.23, 0.91), (0.235, -0.29, 0.93), "", False),
        (p + "LeftHand", p + "LeftForeArm", (0.24, -0.36, 0.95), (0.245, -0.44, 0.96), "hand.L", False),
        (p + "LeftHandIndex1", p + "LeftHand", (0.245, -0.44, 0.96), (0.245, -0.47, 0.955), "", False),
        (p + "LeftUpLeg", p + "Hips", (0.09, 0.08, 0.56), (0.11, -0.34, 0.60), "thigh.L", False),
        (p + "LeftLeg", p + "LeftUpLeg", (0.11, -0.34, 0.60), (0.12, -0.44, 0.15), "shin.L", False),
        (p + "LeftFoot", p + "LeftLeg", (0.12, -0.44, 0.15), (0.12, -0.56, 0.08), "foot.L", False),
        (p + "LeftToeBase", p + "LeftFoot", (0.12, -0.56, 0.08), (0.12, -0.62, 0.08), "toe.L", False),
    ]
    return _build(_mirror(L), connect_flags=False)


def translation_track(positions: np.ndarray) -> np.ndarray:
    """(F, 4, 4) world matrices of a vehicle that translates along the given (F, 3) positions."""
    m = np.broadcast_to(np.eye(4), (len(positions), 4, 4)).copy()
    m[:, :3, 3] = positions
    return m


def braking_distance(t: np.ndarray, v0: float, decel: float, t_brake: float) -> np.ndarray:
    """Distance travelled at times t: cruise at v0, brake at `decel` from t_brake to a stop."""
    t = np.asarray(t, float)
    t_stop = t_brake + v0 / decel
    tb = np.clip(t - t_brake, 0.0, t_stop - t_brake)
    return v0 * np.minimum(t, t_brake) + v0 * tb - 0.5 * decel * tb**2


def ramped_braking_distance(t, v0: float, decel: float, t_brake: float, ramp: float) -> np.ndarray:
    """Distance travelled at times t: cruise at v0, then a braking that ramps up to `decel` over
    `ramp` s from t_brake, holds, and ramps down to the stop at t_brake + v0 / decel + ramp (ramps
    of equal length), integrated on a 1 kHz grid from t = 0."""
    t = np.asarray(t, float)
    t_end = t_brake + v0 / decel  # the speed lost is decel * (t_end - t_brake)
    fine = np.arange(int(round(t.max() * 1000)) + 1) / 1000.0
    acc = decel * (np.clip((fine - t_brake) / ramp, 0, 1) - np.clip((fine - t_end) / ramp, 0, 1))
    vel = v0 - np.concatenate([[0.0], np.cumsum(0.5 * (acc[1:] + acc[:-1]) / 1000.0)])
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (vel[1:] + vel[:-1]) / 1000.0)])
    return np.interp(t, fine, dist)


def climbing_bed(fps: float, degrees: float = 8.0, ramp: float = 0.3, hold: float = 3.0, speed: float = 3.0):
    """(t, (F, 4, 4) bed matrices, hold) a flatbed driving forward (-Y) at `speed` m/s that
    pitches nose up onto a climb of `degrees` over `ramp` s from t = 1 s (a smoothstep), holds it
    for `hold` s and pitches back as fast, then drives on level for 2 s; hold: (F,) the frames
    from a quarter second after it reaches the slope to when it starts to leave it."""
    t = np.arange(int(round((1.0 + 2 * ramp + hold + 2.0) * fps)) + 1) / fps

    def step(a, b):
        x = np.clip((t - a) / (b - a), 0.0, 1.0)
        return x * x * (3 - 2 * x)

    top = 1.0 + ramp
    pitch = -np.radians(degrees) * (step(1.0, top) - step(top + hold, top + hold + ramp))
    dt = np.diff(t, prepend=t[0])
    heading = np.stack([0.0 * t, -np.cos(pitch), -np.sin(pitch)], -1)
    path = np.cumsum(heading * (speed * dt)[:, None], axis=0)
    bed = np.stack([translation_track(path[i : i + 1])[0] @ rotation_x(pitch[i]) for i in range(len(t))])
    return t, bed, (t >= top + 0.25) & (t <= top + hold)


def braking_vehicle(
    fps: float, duration: float = 6.0, v0: float = 14.0, decel: float = 8.0, t_brake: float = 1.0
) -> np.ndarray:
    """(F, 4, 4) a car driving forward (-Y) at v0 m/s that brakes at `decel` m/s^2 and stops."""
    t = np.arange(int(round(duration * fps)) + 1) / fps
    d = braking_distance(t, v0, decel, t_brake)
    return translation_track(d[:, None] * FORWARD)


def static_inputs(body: Body, vehicle: np.ndarray, offset=None) -> FrameInputs:
    """Inputs for a rider whose authored pose is its (seated) rest pose, parented to `vehicle`.

    offset: optional 4x4 matrix of the armature in the vehicle's space (identity by default).
    """
    F = len(vehicle)
    off = np.eye(4) if offset is None else np.asarray(offset, float)
    armature = vehicle @ off
    pose = np.broadcast_to(body.rest, (F,) + body.rest.shape).copy()
    return FrameInputs(vehicle=vehicle, armature=armature, pose=pose)


def relative_to_vehicle(points: np.ndarray, vehicle: np.ndarray) -> np.ndarray:
    """(F, P, 3) world points expressed in the vehicle's frame at each frame."""
    inv = np.linalg.inv(vehicle)
    return np.einsum("fij,fpj->fpi", inv[:, :3, :3], points) + inv[:, None, :3, 3]


def box_frame(center, normal=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(4, 4) a rigid frame at `center` whose Z is `normal` (its X as near world X as it can be)."""
    z = np.asarray(normal, float) / np.linalg.norm(normal)
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-6 else np.array([0.0, 1.0, 0.0])
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, np.cross(z, x), z, center
    return m


WHEEL_RADIUS = 0.25
WHEEL_NORMAL = (0.0, 0.9, -0.45)  # the wheel faces the driver (+Y), tilted up


def car_colliders(body: Body, vehicle: np.ndarray, settings=None) -> tuple:
    """The colliders of a car for a seated metarig_rider, as the car samples have them: a
    steering wheel (a disc 3 cm thick held at ten to two by the wrists), the seat (its top 1 cm
    under the pelvis's capsules), the seat back (1 cm behind the back's) and the dashboard (1 cm
    in front of the toes'), riding `vehicle` (F, 4, 4)."""
    from addon.solver.collide import Collider, capsules
    from addon.solver.settings import Settings

    caps = capsules(body, settings or Settings())
    pts = body.rest_points

    def extreme(axis, sign, names=None):
        vals = [sign * pts[p][axis] + r for a, b, r, n in caps if names is None or n in names for p in (a, b)]
        return sign * max(vals)

    wrists = pts[[body.head_particle[body.bone_index(n)] for n in ("hand.L", "hand.R")]]
    normal = np.asarray(WHEEL_NORMAL) / np.linalg.norm(WHEEL_NORMAL)
    up = np.cross(normal, [1.0, 0.0, 0.0])
    up = up if up[2] > 0 else -up
    half = float(np.linalg.norm(wrists[0] - wrists[1]) / 2)
    center = wrists.mean(axis=0) + np.array([0.0, -0.03, 0.0]) - np.sqrt(WHEEL_RADIUS**2 - half**2) * up
    seat_top = extreme(2, -1, {"spine", "thigh.L", "thigh.R"}) - 0.01
    back = extreme(1, 1, {n for n in body.names if n.startswith("spine")}) + 0.01
    toes = extreme(1, -1, {"toe.L", "toe.R"}) - 0.01

    def track(m):
        return vehicle @ m

    return (
        Collider("wheel", "box", (WHEEL_RADIUS, WHEEL_RADIUS, 0.015), track(box_frame(center, normal))),
        Collider("seat", "box", (0.25, 0.25, seat_top / 2), track(box_frame((0.0, 0.05, seat_top / 2)))),
        Collider("seat_back", "box", (0.25, 0.04, 0.35), track(box_frame((0.0, back + 0.04, seat_top + 0.36)))),
        Collider("dashboard", "box", (0.75, 0.15, 0.3), track(box_frame((0.0, toes - 0.15, 0.35)))),
    )


def suspension(target: np.ndarray, dt: float, hz: float = 1.3, zeta: float = 0.35) -> np.ndarray:
    """A car body's answer through its suspension to `target` (a wheel's height, or the roll or
    pitch the load asks for) sampled every dt s: a linear second-order system of `hz` and
    damping ratio `zeta`, integrated semi-implicitly (keep dt small: a millisecond)."""
    w = 2 * np.pi * hz
    z, v = 0.0, 0.0
    out = np.empty(len(target))
    rate = np.gradient(np.asarray(target, float), dt)
    for i, x in enumerate(np.asarray(target, float)):
        v += dt * (w * w * (x - z) + 2 * zeta * w * (rate[i] - v))
        z += dt * v
        out[i] = z
    return out


def standing_holding_rider() -> Body:
    """standing_rider with both hands on a rail in front of it at the height of its elbows'
    rest (y = -0.43, z = 1.17), the arms reaching forward and down: a passenger holding a bed's
    front rail or a bus's grab bar. The hands are its contacts."""
    L = [b for b in _standing_bones() if not b[0].startswith(("upper_arm", "forearm", "hand"))]
    L += [
        ("upper_arm.L", "shoulder.L", (0.19, 0.03, 1.45), (0.23, -0.15, 1.25), "upper_arm.L", False),
        ("forearm.L", "upper_arm.L", (0.23, -0.15, 1.25), (0.22, -0.37, 1.17), "forearm.L", True),
        ("hand.L", "forearm.L", (0.22, -0.37, 1.17), (0.22, -0.45, 1.16), "hand.L", True),
    ]
    return _build(_mirror(L))
