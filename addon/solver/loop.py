"""A seamless loop: the frame range is one cycle of a repeating ride, and what is baked is the
ride's periodic solution, found by simulating cycles until one repeats the one before it.

The cycle is the range's frames; the frame after its end starts the next cycle. The vehicle may
move on from one cycle to the next (a car drives forward, or round a circuit): the next cycle is
this one carried by the cycle's displacement D = V(end + 1) V(start)^-1, which must turn about the
vertical only (gravity is the same in every cycle). Before anything is solved, the shot is
checked to repeat: the vehicle's velocity, acceleration and turn in its own frame, its tilt
against gravity, the rider's place in it and the authored pose, compared between the range's
first frame and the frame after its end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from . import holds, motion
from . import pose as posemod
from .errors import InputError
from .timeline import FrameInputs, simulate

# What may differ between the range's first frame and the one after its end, for a shot to loop.
TOLERANCE = {
    "velocity": 0.05,  # m/s, the vehicle's, in its own frame
    "acceleration": 0.5,  # m/s^2, the vehicle's, in its own frame
    "turn": 1.0,  # degrees per second, the vehicle's rate of turn
    "tilt": 0.5,  # degrees, the vehicle's up axis against the world's
    "seat": 0.001,  # m, where the armature is in the vehicle
    "pose": 0.001,  # m, the authored pose's joints in the armature
    "setting": 1e-6,  # a setting's value (FrameInputs.curves)
}
# A cycle repeats the one before it when every particle, in the vehicle's frame, is this close
# to where it was a cycle earlier (m), at every frame.
SETTLED = 1e-4
FIRST_CYCLES = 3  # simulated at first (from rest, settled, the same again); doubled while not settled
MAX_CYCLES = 12
# Frames of the next cycle simulated after the last whole one: the frames' interpolation reads two
# frames ahead, so without them the last cycle would differ from the one before (0.28 mm here).
GUARD = 4


class LoopError(InputError):
    """A shot that does not loop, or a ride that does not settle into one."""


@dataclass
class Loop:
    """The periodic solution: `result` for the cycle's frames (as simulate gives for them),
    `cycles` simulated, `settled_after`: the cycle (1-based) that repeated the one before it,
    `seam`: how far any particle was from its place a cycle earlier at that cycle (m)."""

    result: object
    cycles: int
    settled_after: int
    seam: float


def _velocity(vehicle, f, fps):
    """The vehicle's velocity in its own frame at frame index f (forward difference), m/s."""
    r = motion.rotation_part(vehicle[f])
    return r.T @ (vehicle[f + 1, :3, 3] - vehicle[f, :3, 3]) * fps


def _acceleration(vehicle, f, fps):
    """The vehicle's acceleration in its own frame at frame index f (central difference), m/s^2."""
    r = motion.rotation_part(vehicle[f])
    p = vehicle[:, :3, 3]
    return r.T @ (p[f + 1] - 2.0 * p[f] + p[f - 1]) * fps * fps


def _turn_rate(vehicle, f, fps):
    """The vehicle's rate of turn in its own frame at frame index f, as a rotation vector, deg/s."""
    r0, r1 = motion.rotation_part(vehicle[f]), motion.rotation_part(vehicle[f + 1])
    rel = r0.T @ r1
    angle = math.acos(max(-1.0, min(1.0, (np.trace(rel) - 1.0) / 2.0)))
    axis = np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]])
    n = np.linalg.norm(axis)
    return np.degrees(angle) * fps * (axis / n if n > 1e-12 else axis)


def _angle(a, b):
    return math.degrees(math.acos(max(-1.0, min(1.0, float(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b))))))


def check_repeats(body, inputs: FrameInputs, start: int, n: int, fps: float, first_frame: int):
    """Refuse (LoopError, one line: what differs and by how much) a shot whose cycle of n frames
    from index `start` does not repeat at index start + n; inputs must hold frames up to
    start + n + 2. Returns the cycle's displacement D (4, 4)."""
    v, a = np.asarray(inputs.vehicle, float), np.asarray(inputs.armature, float)
    s, e = start, start + n
    if len(v) < e + 3:
        raise LoopError(f"a loop needs the vehicle two frames past the cycle's end ({len(v)} frames given)")
    there = f"frame {first_frame} and frame {first_frame + n} (the one after the range's end)"
    checks = (
        ("velocity", np.linalg.norm(_velocity(v, s, fps) - _velocity(v, e, fps)), "m/s", "the vehicle's velocity"),
        (
            "acceleration",
            np.linalg.norm(_acceleration(v, s + 1, fps) - _acceleration(v, e + 1, fps)),
            "m/s^2",
            "the vehicle's acceleration",
        ),
        ("turn", np.linalg.norm(_turn_rate(v, s, fps) - _turn_rate(v, e, fps)), "deg/s", "the vehicle's rate of turn"),
        (
            "tilt",
            _angle(motion.rotation_part(v[s]).T[:, 2], motion.rotation_part(v[e]).T[:, 2]),
            "deg",
            "the vehicle's tilt against gravity",
        ),
        (
            "seat",
            np.linalg.norm((np.linalg.inv(v[s]) @ a[s])[:3, 3] - (np.linalg.inv(v[e]) @ a[e])[:3, 3]),
            "m",
            "where the rider sits in the vehicle",
        ),
    )
    for key, diff, unit, what in checks:
        if diff > TOLERANCE[key]:
            raise LoopError(
                f"the shot does not loop: {what} differs by {diff:.3g} {unit} between {there}, more than "
                f"{TOLERANCE[key]:g} {unit}; make the range one cycle of the ride"
            )
    joints = posemod.joint_points(body, np.asarray(inputs.pose, float)[[s, e]])
    diff = float(np.linalg.norm(joints[0] - joints[1], axis=-1).max())
    if diff > TOLERANCE["pose"]:
        raise LoopError(
            f"the shot does not loop: the authored pose differs by {1000 * diff:.3g} mm between {there}, more than "
            f"{1000 * TOLERANCE['pose']:g} mm; key the authored animation as a cycle of the range"
        )
    # A setting keyed over the shot is tiled with the cycle: it must meet itself at the seam.
    for name, values in sorted((inputs.curves or {}).items()):
        diff = abs(float(values[s]) - float(values[e]))
        if diff > TOLERANCE["setting"]:
            raise LoopError(
                f"the shot does not loop: the setting {name!r} differs by {diff:.3g} between {there}; key it to "
                "end the cycle where it starts, or keep it constant"
            )
    d = v[e] @ np.linalg.inv(v[s])
    tilt = _angle(d[:3, 2], np.array([0.0, 0.0, 1.0]))
    if tilt > TOLERANCE["tilt"]:
        raise LoopError(
            f"the shot does not loop: from one cycle to the next the vehicle turns {tilt:.3g} degrees about a "
            "horizontal axis, so gravity would differ"
        )
    return d


def _tiled(inputs: FrameInputs, start: int, n: int, d: np.ndarray, cycles: int, guard: int = 0) -> FrameInputs:
    """The cycle's frames repeated `cycles` times, cycle k carried by D^k, and `guard` frames of
    the next cycle after them."""
    powers = [np.linalg.matrix_power(d, k) for k in range(cycles + (1 if guard else 0))]
    cyc = slice(start, start + n)
    total = cycles * n + guard

    def carried(m):
        m = np.asarray(m, float)[cyc]
        return np.concatenate([np.einsum("ij,f...jk->f...ik", p, m) for p in powers])[:total]

    def tiled(m):
        m = np.asarray(m)[cyc]
        return np.concatenate([m] * len(powers))[:total]

    force = None if inputs.user_force is None else tiled(inputs.user_force)
    colliders = tuple(replace(c, matrices=carried(c.matrices)) for c in inputs.colliders)
    curves = {k: tiled(v) for k, v in inputs.curves.items()} if inputs.curves else None
    return FrameInputs(carried(inputs.vehicle), carried(inputs.armature), tiled(inputs.pose), force, colliders, curves)


def _in_vehicle(points, vehicle):
    """(F, P, 3) world points in the vehicle's frame at each frame."""
    inv = np.linalg.inv(vehicle)
    return np.einsum("fij,fpj->fpi", inv[:, :3, :3], points) + inv[:, None, :3, 3]


def solve(body, settings, inputs: FrameInputs, start: int, n: int, fps: float, first_frame: int = 0) -> Loop:
    """The periodic solution of the cycle of n frames from index `start` of `inputs` (which hold
    two frames past the next cycle's first, for check_repeats): the cycles simulated from rest
    (FIRST_CYCLES, doubled up to MAX_CYCLES while no cycle repeats the one before it within
    SETTLED), and the cycle that settled, as the range's frames. Costs FIRST_CYCLES plain solves
    of the range when the ride settles within one cycle from rest, as rides with the presets'
    stiffness do."""
    d = check_repeats(body, inputs, start, n, fps, first_frame)
    settings = replace(settings, preroll_frames=0)
    cycles = FIRST_CYCLES
    while True:
        tiled = _tiled(inputs, start, n, d, cycles, GUARD)
        result = simulate(body, settings, tiled, fps, first_frame)
        whole = slice(0, cycles * n)
        rel = _in_vehicle(result.positions[whole], np.asarray(tiled.vehicle)[whole]).reshape(cycles, n, -1, 3)
        gaps = np.linalg.norm(rel[1:] - rel[:-1], axis=-1).max(axis=(1, 2))  # cycle k+1 against k
        settled = np.flatnonzero(gaps <= SETTLED)
        if len(settled):
            k = int(settled[0]) + 1  # the cycle (0-based) that repeated the one before it
            return Loop(_cycle(result, k, n, d, inputs, start), cycles, k + 1, float(gaps[k - 1]))
        if cycles >= MAX_CYCLES:
            raise LoopError(
                f"the ride did not settle into a loop in {cycles} cycles (a cycle still differed from the one "
                f"before by {1000 * gaps[-1]:.2f} mm, more than {1000 * SETTLED:g} mm): make the range one whole "
                "cycle, or raise the stiffness"
            )
        cycles = min(2 * cycles, MAX_CYCLES)


def _cycle(result, k, n, d, inputs, start):
    """Cycle k of a tiled Result, carried back to the range's own frames."""
    sl = slice(k * n, (k + 1) * n)
    back = np.linalg.matrix_power(np.linalg.inv(d), k)

    def world(points):
        return np.einsum("ij,fpj->fpi", back[:3, :3], points[sl]) + back[:3, 3]

    return replace(
        result,
        positions=world(result.positions),
        goals=world(result.goals),
        armature=np.asarray(inputs.armature, float)[start : start + n],
        pose=result.pose[sl],
        location=result.location[sl],
        rotation=result.rotation[sl],
        scale=result.scale[sl],
        cuts=(0,),
        contact_error=None if result.contact_error is None else result.contact_error[sl],
        contact_lost=None if result.contact_lost is None else result.contact_lost[sl],
        held=holds.window(result.held, k * n, (k + 1) * n),
    )


def closed(result):
    """A cycle's Result with its first frame again after its last (the next cycle's first): the
    frames a loop's keys are written at."""

    def more(a):
        return None if a is None else np.concatenate([a, a[:1]])

    return replace(
        result,
        positions=more(result.positions),
        goals=more(result.goals),
        armature=more(result.armature),
        pose=more(result.pose),
        location=more(result.location),
        rotation=posemod.make_continuous(more(result.rotation), axis=0),
        scale=more(result.scale),
        contact_error=more(result.contact_error),
        contact_lost=more(result.contact_lost),
    )
