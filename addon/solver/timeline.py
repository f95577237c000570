"""The fixed solver clock and the solver's one public entry, `simulate`.

Per-frame inputs are interpolated to solver ticks (a fixed period h, default 1/60 s), the
particles are stepped and strain-limited tick by tick, and the result is sampled back at the
frame times. The same shot at 24, 30 or 60 fps therefore gives the same motion. Work that does
not depend on the simulated state (interpolation, goal directions, stiffness, pose out) is done
for all ticks or frames at once.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from . import collide, holds, motion, parts, pose, stepping
from .balance import BalanceModel, rotation_vectors_to_matrices
from .body import REGIONS, Body, base_role
from .errors import InputError
from .integrate import damping, effective_stiffness, held_back, terms
from .model import Model, State, step
from .settings import KEYABLE, Settings, field_metadata
from .steps import drain, stages


@dataclass(frozen=True)
class FrameInputs:
    """What the scene gives the solver, one entry per frame (preroll frames first).

    vehicle: (F, 4, 4) world matrices of the vehicle, metres.
    armature: (F, 4, 4) world matrices of the armature object.
    pose: (F, B, 4, 4) authored pose matrices in armature space (Blender's PoseBone.matrix).
    user_force: optional (F, 3) whole-body force in newtons, world axes; replaces the settings'
    constant user force when given (it is keyframable in Blender).
    colliders: collide.Collider shapes (their matrices over the same frames) the body is kept
    out of; none by default.
    curves: {settings field: (F,) its value at every frame} for the settings of settings.KEYABLE that
    change over the shot (keyed in Blender); between frames the solver's ticks read them linearly
    interpolated. A field not given keeps the Settings' value (a flat curve, the same numbers).
    """

    vehicle: np.ndarray
    armature: np.ndarray
    pose: np.ndarray
    user_force: np.ndarray | None = None
    colliders: tuple = ()
    curves: dict | None = None


@dataclass(frozen=True)
class Result:
    """The simulated motion at the output frames (preroll frames dropped).

    positions, goals: (F, P, 3) simulated and goal particle positions, world, metres.
    armature: (F, 4, 4) the armature's world matrices. pose: (F, B, 4, 4) new bone matrices in
    armature space (world, derived, gives them in world space).
    basis (derived): (F, B, 4, 4) local bases (PoseBone.matrix_basis).
    location (F, B, 3), rotation (F, B, 4) sign-continuous quaternions (w, x, y, z),
    scale (F, B, 3): the bases decomposed.
    cuts: output frame indices where the state was reset (the first frame included).
    stats: diagnostics: worst contact error at the output frames (m), worst relative
    bone-length and cluster-shape error after strain limiting (ticks and frames), FABRIK
    iterations, seconds spent.
    contact_error: (F,) per output frame, the farthest a held contact (hand or foot with its
    contact on and pin strength 1) is from where it is held, metres (zeros when none is held).
    contact_lost: (F,) frames where that is more than CONTACT_TOLERANCE; warnings say so.
    held: where each hand and foot is held, when keyed holds let them go.
    """

    positions: np.ndarray
    goals: np.ndarray
    armature: np.ndarray
    pose: np.ndarray
    location: np.ndarray
    rotation: np.ndarray
    scale: np.ndarray
    cuts: tuple
    stats: Stats = field(default_factory=lambda: Stats())
    warnings: tuple = ()
    contact_error: np.ndarray | None = None
    contact_lost: np.ndarray | None = None
    # {contact group: [(first, last) output frame of each stretch it is held]}, when the holds or
    # pins are keyed (empty otherwise: the contacts on are held throughout).
    held: dict = field(default_factory=dict)
    # A standing rider's steps: (foot group, first and last output frame of its swing, length m).
    steps: tuple = ()

    body: Body | None = None

    @property
    def basis(self) -> np.ndarray:
        """(F, B, 4, 4) local bases (PoseBone.matrix_basis), derived from pose."""
        return pose.local_bases(self.body, self.pose)

    @property
    def world(self) -> np.ndarray:
        """(F, B, 4, 4) new bone world matrices (the armature's world matrix times pose)."""
        return self.armature[:, None] @ self.pose


def _validate(body: Body, inputs: FrameInputs, fps) -> int:
    if not isinstance(fps, (int, float)) or not math.isfinite(fps) or fps <= 0:
        raise InputError(f"fps must be a positive number, got {fps!r}")
    pose_m = np.asarray(inputs.pose)
    if pose_m.ndim != 4 or pose_m.shape[1:] != (body.n_bones, 4, 4):
        raise InputError(f"pose must have shape (frames, {body.n_bones}, 4, 4), got {pose_m.shape}")
    F = pose_m.shape[0]
    if F == 0:
        raise InputError("no frames to simulate")
    for name in ("vehicle", "armature"):
        arr = np.asarray(getattr(inputs, name))
        if arr.shape != (F, 4, 4):
            raise InputError(f"{name} matrices must have shape ({F}, 4, 4), got {arr.shape}")
        bad = np.flatnonzero(~np.isfinite(arr).all(axis=(1, 2)))
        if len(bad):
            raise InputError(f"the {name} matrix of frame {bad[0]} is not finite")
    bad = np.argwhere(~np.isfinite(pose_m).all(axis=(2, 3)))
    if len(bad):
        f, b = bad[0]
        raise InputError(f"the authored pose of bone {body.names[b]!r} is not finite at frame {f}")
    bad = np.argwhere(~np.isfinite(pose.affine_inverse(pose_m)).all(axis=(2, 3)))
    if len(bad):
        f, b = bad[0]
        raise InputError(f"the authored pose of bone {body.names[b]!r} is scaled to zero at frame {f}")
    bad = np.flatnonzero(~np.isfinite(pose.affine_inverse(np.asarray(inputs.armature, float))).all(axis=(1, 2)))
    if len(bad):
        raise InputError(f"the armature object is scaled to zero at frame {bad[0]}")
    if inputs.user_force is not None:
        uf = np.asarray(inputs.user_force)
        if uf.shape != (F, 3) or not np.isfinite(uf).all():
            raise InputError(f"user_force must be finite with shape ({F}, 3)")
    _validate_curves(inputs.curves or {}, F)
    return F


def _validate_curves(curves, F):
    """A curve of an unknown setting, of another length than the shot, not finite or outside
    its setting's range is refused, naming it and the first frame that is wrong."""
    for name, values in curves.items():
        if name not in KEYABLE:
            raise InputError(f"the setting {name!r} cannot change over a shot; these can: {', '.join(KEYABLE)}")
        v = np.asarray(values, float)
        if v.shape != (F,):
            raise InputError(f"the curve of {name!r} must have one value a frame ({F}), got shape {v.shape}")
        meta = field_metadata(name)
        lo, hi = meta["min"], meta["max"]
        bad = np.flatnonzero(~np.isfinite(v) | (v < lo) | (v > hi))
        if len(bad):
            raise InputError(
                f"the curve of {name!r} is {v[bad[0]]:g} at frame {bad[0]}, outside its range {lo:g} to {hi:g}"
            )


# An armature object's scale within this of 1 is taken as 1 (the rig is simulated as it is).
_UNIT_SCALE = 1e-6
# Column norms of the armature's world matrices that differ by more than this share are an
# uneven (or changing) scale.
_EVEN_SCALE = 1e-4


def armature_scale(armature, what: str = "the armature object") -> float:
    """The armature object's world scale (metres of the world per armature unit: 0.01 for an
    FBX in centimetres), one number for the whole shot; an InputError for a scale that is not
    even along its axes, mirrors, or changes over the shot."""
    m = np.asarray(armature, float)[:, :3, :3]
    norms = np.linalg.norm(m, axis=1)  # (F, 3) the length of each axis
    s = float(norms[0].mean())
    if np.abs(norms / s - 1.0).max() > _EVEN_SCALE:
        f = int(np.argmax(np.abs(norms / s - 1.0).max(axis=1)))
        x, y, z = norms[f]
        if np.abs(norms[f] / norms[f].mean() - 1.0).max() > _EVEN_SCALE:
            raise InputError(
                f"{what} is scaled unevenly (X {x:.4g}, Y {y:.4g}, Z {z:.4g} at frame {f}): the rider "
                "would be simulated with the wrong shape; apply its scale (Object > Apply > Scale) or scale it the "
                "same along every axis"
            )
        raise InputError(
            f"{what}'s scale changes over the shot (from {s:.4g} to {norms[f].mean():.4g} at frame {f}): "
            "the rider needs one size; keep the armature's scale constant"
        )
    if (np.linalg.det(m) < 0).any():
        raise InputError(f"{what} is mirrored (a negative scale): apply its scale (Object > Apply > Scale) first")
    return 1.0 if abs(s - 1.0) <= _UNIT_SCALE else s


def _in_metres(inputs: FrameInputs, s: float) -> FrameInputs:
    """The inputs of an armature object scaled by s as those of a rig in metres: the pose's
    translations (armature space) times s, the armature's world matrices without their scale.
    World positions are unchanged."""
    pose_m = np.array(inputs.pose, float)
    pose_m[..., :3, 3] *= s
    arm = np.array(inputs.armature, float)
    arm[:, :3, :3] /= s
    return replace(inputs, pose=pose_m, armature=arm)


def _in_armature_units(result: Result, body: Body, armature, s: float) -> Result:
    """A Result simulated in metres (see _in_metres) given back in the armature's own units."""
    pose_m = result.pose.copy()
    pose_m[..., :3, 3] /= s
    pre = len(armature) - len(pose_m)
    return replace(
        result, pose=pose_m, location=result.location / s, armature=np.asarray(armature, float)[pre:], body=body
    )


_BLOCK = 256  # ticks per block of plain-list inputs in the per-tick loop
_YIELD_TICKS = 2  # simulate_steps yields every this many ticks
_POSE_BLOCK = 8  # frames per block of the pose out: a step of simulate_steps (the live preview)
# simulate() (run to its end, nothing to yield to) takes bigger blocks: the pose out of a frame
# does not depend on its block, and each block costs the same numpy calls whatever its length.
_POSE_BLOCK_WHOLE = _BLOCK
# A held contact farther than this from its place at an output frame is reported as let go.
CONTACT_TOLERANCE = 1e-3


def _contact_report(positions, goals, held, first_frame, mask=None):
    """(F,) worst held-contact error per frame, (F,) frames beyond CONTACT_TOLERANCE, and the
    warning naming them (or None). mask: (F, len(held)) where each is held, when that changes
    over the shot (holds.py)."""
    F = len(positions)
    if not held:
        return np.zeros(F), np.zeros(F, dtype=bool), None
    err = np.linalg.norm(positions[:, held] - goals[:, held], axis=-1)
    err = (err if mask is None else np.where(mask, err, 0.0)).max(axis=1)
    lost = err > CONTACT_TOLERANCE
    if not lost.any():
        return err, lost, None
    worst = int(np.argmax(err))
    return (
        err,
        lost,
        (
            f"hands or feet let go of their contacts on {int(lost.sum())} of {F} frames "
            f"(worst {err[worst] * 1000:.1f} mm at frame {first_frame + worst}): the "
            "body cannot reach them within its joint limits and the pelvis tether; "
            "lower the stiffness, widen tether_radius or check the authored pose"
        ),
    )


def _collision_report(model, shapes, positions, out, allow, first_frame, stats) -> tuple:
    """The deepest penetration at the output frames into stats, and the warning naming the
    body part the authored pose puts deepest inside a collider (it is kept there), if any."""
    if model.collisions is None:
        return ()
    coll = model.collisions
    frames = np.arange(out.start, out.start + len(positions))
    allow = allow[out]
    stats.max_penetration = float(
        coll.frame_depths(positions, allow, collide.at_frames(shapes, frames)).max(initial=0.0)
    )
    # The parts the strain limiting turns out of colliders (held hands and feet are on them by
    # definition).
    mine = sorted({ci for cis in coll.unit_caps if cis is not None for ci in cis})
    deep = allow[:, mine].max(axis=0) if mine else np.zeros((0, len(shapes)))
    if not (deep > collide.AUTHORED_REPORT).any():
        return ()
    n, sh = np.unravel_index(int(np.argmax(deep)), deep.shape)
    first = int(np.argmax(allow[:, mine[n], sh] > collide.AUTHORED_REPORT))
    others = int((deep > collide.AUTHORED_REPORT).sum()) - 1
    return (
        f"the authored pose puts {coll.capsule_names[mine[n]]!r} {deep[n, sh] * 1000:.0f} mm inside the collider "
        f"{coll.names[sh]!r} (first at frame {first_frame + first})"
        + (f", and {others} other part(s) in colliders" if others else "")
        + ": it is kept as authored there; move the collider or the pose, or lower that region's collision radius",
    )


def _length_error(body: Body, points: np.ndarray, goal: np.ndarray) -> float:
    """Worst relative error of every unit's head-to-point distance against the goal pose's."""
    heads = np.array([u.head for u in body.units for _ in u.points])
    pts = np.array([c for u in body.units for c in u.points])
    got = np.linalg.norm(points[:, pts] - points[:, heads], axis=-1)
    want = np.linalg.norm(goal[:, pts] - goal[:, heads], axis=-1)
    return float(np.abs(got / want - 1.0).max())


def _restore_frames(model: Model, positions, goals, x_axes, tolerance=1e-6, shapes_at=None, allow=None):
    """Give interpolated frames their exact bone lengths back, in place; a generator that
    yields after each frame it solves again, and returns how many it did.

    Between ticks the deviation is interpolated linearly, which shortens bones that turn fast
    (a crash), and the baked rotations would carry that error down the chain into the hands.
    Frames whose lengths drift by more than `tolerance` (relative) are strain-limited again,
    holding the contacts and the pelvis where the ticks put them. With colliders (shapes_at:
    the shapes' matrices at these frames, collide.at_frames; allow: the authored penetrations
    there, (F, N, C)), a frame where a capsule is inside a collider is strain-limited again
    too, with the collisions.
    """
    body, limiter = model.body, model.limiter
    heads = np.array([u.head for u in body.units for _ in u.points])
    pts = np.array([c for u in body.units for c in u.points])
    got = np.linalg.norm(positions[:, pts] - positions[:, heads], axis=-1)
    want = np.linalg.norm(goals[:, pts] - goals[:, heads], axis=-1)
    drift = np.abs(got / want - 1.0).max(axis=1) > tolerance
    coll = model.collisions
    if coll is not None:
        drift |= coll.frame_depths(positions, allow, shapes_at) > collide.TOLERANCE
    bad = np.flatnonzero(drift)
    if not len(bad):
        return 0
    gdir, glen, hinge = pose.unit_geometry(body, goals[bad], x_axes[bad], limiter.hinges)
    rows = limiter.prepare(goals[bad], gdir, glen, hinge).tolist()
    warm = limiter.warm_starts()
    for i, f in enumerate(bad):
        contact = None if coll is None else coll.tick(shapes_at[f], None, None, positions[f], allow[f].tolist())
        solved, _it, _err = limiter.solve_row(positions[f].tolist(), rows[i], warm, hold=True, collide=contact)
        positions[f] = held_back(np.array(solved), goals[f], body.root_particle, model.reach)
        yield
    return len(bad)


@dataclass
class Stats:
    """What a simulation reports of itself. Errors are relative for lengths, metres for
    contacts; seconds are wall-clock."""

    ticks: int = 0  # solver ticks simulated (preroll included)
    max_length_error: float = 0.0  # worst relative bone-length or cluster-shape error (ticks, frames)
    max_iterations: int = 0  # FABRIK iterations of the worst tick
    mean_iterations: float = 0.0
    balance_iterations: int = 0  # of the balance solve's worst frame
    balanced_frames: int = 0  # output frames the balance IK changed
    frames_restored: int = 0  # output frames strain-limited again (see _restore_frames)
    max_penetration: float = 0.0  # m, the deepest a body capsule is in a collider at a frame (beyond the authored)
    collision_ticks: int = 0  # ticks where a capsule was pushed out of a collider
    max_contact_error: float = 0.0  # m, the farthest a held contact is from its place
    body_size: float = 0.0  # m, Body.size in metres (toe to fingertip through the skeleton)
    tone_scale: float = 1.0  # the size Settings.sized sized the tone to (1: the adult's, or sized_tone off)
    seconds_balance: float = 0.0
    seconds_loop: float = 0.0  # the per-tick loop: chase, bound, strain limiting
    seconds_pose_out: float = 0.0
    seconds_total: float = 0.0

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class _Clock:
    """One continuous segment [s, e) of frames: its K solver ticks at times tk (seconds from its
    first frame), the vehicle's smoothed acceleration at the seat at those ticks, and the
    vehicle's own up axis and the rider's left-right axis (fixed in the vehicle; None when the
    body has no sides) in the world there (K, 3)."""

    s: int
    e: int
    K: int
    tk: np.ndarray
    acc: np.ndarray
    up: np.ndarray
    across: np.ndarray | None = None


def _seat(vehicle, root, s, e):
    """(e - s, 3) the seat over frames s to e: the authored pelvis at frame s (root: (F, 3)
    world), fixed in the vehicle's frame."""
    seat_local = np.linalg.solve(vehicle[s], np.append(root[s], 1.0))
    return (vehicle[s:e] @ seat_local)[:, :3]


def _axis_at_ticks(frames, fps, tk):
    """(K, 3) an axis fixed in the vehicle at the ticks: the frames' interpolated and made unit,
    or the frames' own when it never turns (so a vehicle that does not tilt feels exactly 1 g)."""
    if (frames == frames[:1]).all():
        return np.broadcast_to(frames[0], (len(tk), 3)).copy()
    axis = motion.catmull_rom(frames, fps, tk)
    return axis / np.linalg.norm(axis, axis=-1, keepdims=True)


# Roles whose left and right bones give the rider's left-right axis, in order of preference.
_SIDE_PAIRS = (("thigh.L", "thigh.R"), ("upper_arm.L", "upper_arm.R"), ("clavicle.L", "clavicle.R"))


def _across(body, world, vehicle, up_local):
    """(3,) the rider's left-right axis in the vehicle's frame, level in it (from its hips, or
    its shoulders, at the first frame), or None when the body has no sides."""
    for left, right in _SIDE_PAIRS:
        if left in body.roles and right in body.roles:
            d = world[0, body.roles.index(left), :3, 3] - world[0, body.roles.index(right), :3, 3]
            d = motion.rotation_part(vehicle[0]).T @ d
            d = d - (d @ up_local) * up_local
            n = float(np.linalg.norm(d))
            if n > 1e-9:
                return d / n
    return None


def _clocks(body, settings, vehicle, world, fps, starts, F, across=None, curves=None):
    """The solver clock of each continuous segment, and the vehicle's smoothed acceleration at
    the seat (the authored pelvis, fixed in the vehicle's frame) at its ticks and at the frames.
    across: the rider's left-right axis in the vehicle's frame (`_across`), for the sway."""
    h = settings.tick
    authored_root = world[:, body.sim_bones[0], :3, 3]
    up_local = motion.upright_axis(vehicle)
    up_frames = motion.rotation_part(vehicle) @ up_local
    sway = (curves or {}).get("lateral_sway")
    if sway is None:
        across = across if settings.lateral_sway != 1.0 else None
    else:
        across = across if np.any(np.asarray(sway, float) != 1.0) else None
    across_frames = None if across is None else motion.rotation_part(vehicle) @ across
    bounds = starts + [F]
    clocks = []
    accel_frames = np.zeros((F, 3))
    for s, e in zip(bounds[:-1], bounds[1:]):
        n = e - s
        K = int(math.ceil((n - 1) / fps / h - 1e-9)) + 1
        tk = np.arange(K) * h
        seat = motion.catmull_rom(_seat(vehicle, authored_root, s, e), fps, tk)
        acc = motion.acceleration(seat, h, settings.accel_smoothing)
        tf = np.arange(n) / fps
        accel_frames[s:e] = np.stack([np.interp(tf, tk, acc[:, k]) for k in range(3)], -1)
        lateral = None if across is None else _axis_at_ticks(across_frames[s:e], fps, tk)
        clocks.append(_Clock(s, e, K, tk, acc, _axis_at_ticks(up_frames[s:e], fps, tk), lateral))
    return clocks, accel_frames


# The vehicle's acceleration is aliased when at least this share of it (its energy, over the
# shot's frames) lies above half the solver rate and that part is stronger than this (m/s^2, RMS).
_ALIASED_SHARE = 0.5
_ALIASED_RMS = 1.0


def _aliasing_warning(settings, vehicle, world, body, fps, starts, F):
    """A warning when the solver ticks too rarely for the vehicle's motion that the frames hold
    (a vibration faster than half the solver rate): the solver then sees it aliased, as a slower
    shake, and the body answers that. Measured at the seat, per continuous segment."""
    rate = settings.solver_rate
    if rate >= fps:
        return ()
    root = world[:, body.sim_bones[0], :3, 3]
    worst = None
    for s, e in zip(starts, starts[1:] + [F]):
        if e - s < 8:
            continue
        acc = np.diff(_seat(vehicle, root, s, e), n=2, axis=0) * fps * fps
        spec = np.abs(np.fft.rfft(acc - acc.mean(axis=0), axis=0)) ** 2
        freq = np.fft.rfftfreq(len(acc), 1.0 / fps)
        high = freq > rate / 2
        total, above = spec.sum(), spec[high].sum()
        rms = math.sqrt(2 * above / len(acc) ** 2)
        if total > 0 and above / total >= _ALIASED_SHARE and rms > _ALIASED_RMS:
            peak = float(freq[high][np.argmax(spec[high].sum(axis=1))])
            worst = max(worst or peak, peak)
    if worst is None:
        return ()
    return (
        f"the vehicle shakes at about {worst:.0f} Hz, faster than the solver rate of {rate:g} Hz can follow "
        f"(it sees the shake aliased into a slower one); raise solver_rate to {2 * worst:.0f} Hz or more",
    )


def _at_ticks(curves, name, clock, fps):
    """(K,) a keyed setting's curve read linearly at a segment's ticks, or None when it is not
    keyed."""
    if not curves or name not in curves:
        return None
    return np.interp(clock.tk * fps, np.arange(clock.e - clock.s), np.asarray(curves[name], float)[clock.s : clock.e])


def _held_at_ticks(curves, name, clock, fps):
    """(K,) a keyed setting at a segment's ticks, each tick reading the frame at or before it,
    or None when it is not keyed."""
    if not curves or name not in curves:
        return None
    n = clock.e - clock.s
    f = np.minimum(np.floor(clock.tk * fps + 1e-9).astype(np.int64), n - 1)
    return np.asarray(curves[name], float)[clock.s : clock.e][f]


def _schedule(curves, body, settings, clock, fps):
    """holds.schedule for one segment's clock."""
    return holds.schedule(
        body,
        settings,
        lambda name: _at_ticks(curves, name, clock, fps),
        settings.tick,
        lambda name: _held_at_ticks(curves, name, clock, fps),
    )


def _sized_values(v, tone_scale, settings):
    """A stiffness's values sized to the body as Settings.sized sizes it (Python's float power,
    so a flat curve gives the constant's numbers)."""
    if settings.sized_tone and abs(tone_scale - 1.0) >= 1e-12 and tone_scale > 0:
        return np.array([1.0 - (1.0 - x) ** (1.0 / tone_scale) for x in v.tolist()])
    return v


def _stiffness_at_ticks(model, curves, clock, fps, tone_scale):
    """(K, P) every particle's stiffness at the segment's ticks: its region's setting, or its
    curve read linearly between the frames, sized to the body as Settings.sized sizes it."""
    body, settings = model.body, model.settings
    frames = clock.tk * fps  # the ticks in frames from the segment's start
    by_region = []
    for r in REGIONS:
        name = "stiffness_" + r
        if name in curves:
            v = _sized_values(_at_ticks(curves, name, clock, fps), tone_scale, settings)
        else:
            v = np.full(len(frames), getattr(settings, name))
        by_region.append(v)
    return np.stack(by_region, -1)[:, body.particle_region]


def _run_segment(
    model: Model, clock: _Clock, goals, x_axes, user_force, fps, stats: Stats, shapes=(), allow=None, curves=None,
    tone_scale=1.0, allow_of=None, sched=None,
):  # fmt: skip
    """Simulate one continuous segment tick by tick; a generator that yields after each tick and
    returns the particles' deviation from their goals at every tick, (K, P, 3), and the FABRIK
    iterations. shapes, allow: the colliders (collide.checked) and how deep
    the authored pose puts each capsule in each of them at every frame (F, N, C). curves: the
    settings that change over the shot (FrameInputs.curves), with the tone's size. allow_of: a
    Model variant's `allow` (its own capsules), when holds or pins are keyed; sched: the
    segment's holds.Schedule then (_Run.schedule_of)."""
    body, settings, limiter = model.body, model.settings, model.limiter
    h, K, tk = settings.tick, clock.K, clock.tk
    seg_goals, seg_axes = goals[clock.s : clock.e], x_axes[clock.s : clock.e]

    def block(ticks):
        """Goals and unit geometry at some ticks: made a block at a time, so memory stays flat
        however long the shot."""
        g = motion.catmull_rom(seg_goals, fps, tk[ticks])
        return (g,) + pose.unit_geometry(body, g, motion.catmull_rom(seg_axes, fps, tk[ticks]), limiter.hinges)

    stiff = curves and any(n.startswith("stiffness_") for n in curves)
    alpha = model.alpha if not stiff else _stiffness_at_ticks(model, curves, clock, fps, tone_scale)
    calm = _at_ticks(curves, "calm_stiffness", clock, fps)
    calm = None if calm is None else _sized_values(calm, tone_scale, settings)
    alpha_k = effective_stiffness(alpha, np.linalg.norm(clock.acc, axis=-1), settings, calm)
    beta_k = damping(alpha_k, settings)
    if user_force is not None:
        force = motion.catmull_rom(np.asarray(user_force, float)[clock.s : clock.e], fps, tk)
    else:
        force = np.broadcast_to(np.array(settings.user_force, float), (K, 3))
    gravity = _at_ticks(curves, "gravity_scale", clock, fps)
    felt = motion.felt_gravity(clock.up, settings.gravity_scale if gravity is None else gravity[:, None])
    ext = felt + force / settings.body_mass
    sway = None
    if clock.across is not None:
        # The trunk (the pelvis on the cushion, the spine, the neck and head) sways across the
        # rider `lateral_sway` times as far as fore and aft: the sideways part of what it feels
        # (the tilt's gravity less the vehicle's acceleration) loads it that many times. The
        # limbs, held at the wheel and the pedals or hanging from them, take it once.
        trunk = np.isin(body.particle_region, [REGIONS.index(r) for r in ("pelvis", "spine", "neck_head")])
        side = np.einsum("kj,kj->k", felt - clock.acc, clock.across)
        ls = _at_ticks(curves, "lateral_sway", clock, fps)
        ls = settings.lateral_sway if ls is None else ls[:, None]
        sway = (trunk[:, None].astype(float), (ls - 1.0) * side[:, None] * clock.across)

    dev = np.zeros((K,) + goals.shape[1:])
    g01 = block(slice(0, 2))[0]
    state = State.start(model, g01[0], g01[1] if K > 1 else None, h)
    held_now = model.limiter.groups
    goal_before = g01[0]
    iterations = 0
    coll = model.collisions
    if coll is not None:
        seg_shapes = np.stack([m[clock.s : clock.e] for _n, _c, _s, m in shapes], 1)
        shapes_before = collide.interpolated(seg_shapes, fps, tk[:1])[0]
    at = None
    for k in range(1, K):
        j = (k - 1) % _BLOCK
        if j == 0:
            b = slice(k, min(k + _BLOCK, K))
            gk, gdir, glen, hinge = block(b)
            # The loop reads plain lists (see strain.py).
            if sched is None:
                rows = limiter.prepare(gk, gdir, glen, hinge).tolist()
            else:
                # Each tick's row from the plan of the groups it holds.
                rows, models = [None] * len(gk), [None] * len(gk)
                for key in dict.fromkeys(sched.held[b]):
                    mv = model.variant(key)
                    idx = [i for i, kk in enumerate(sched.held[b]) if kk == key]
                    for i, r in zip(idx, mv.limiter.prepare(gk[idx], gdir[idx], glen[idx], hinge[idx]).tolist()):
                        rows[i], models[i] = r, mv
            # What the step reads that does not depend on the positions, for the block.
            ext_b = ext[b][:, None] if sway is None else ext[b][:, None] + sway[0][None] * sway[1][b][:, None]
            if beta_k is None:
                keep, vg, push = terms(alpha_k[b], ext_b, h)
            else:
                before_b = np.concatenate([goal_before[None], gk[:-1]])
                keep, vg, push = terms(alpha_k[b], ext_b, h, beta_k[b], gk, before_b)
            if coll is not None:
                shapes_now = collide.interpolated(seg_shapes, fps, tk[b])
                # A tick may go as deep as the authored pose does at the frames either side.
                f0 = np.minimum(np.floor(tk[b] * fps + 1e-9).astype(np.int64), clock.e - clock.s - 1) + clock.s
                f1 = np.minimum(f0 + 1, clock.e - 1)
                if sched is None:
                    allow_k = np.maximum(allow[f0], allow[f1]).tolist()
                else:  # each plan has its own capsules (a held hand's is not measured)
                    allow_b = {}
                    for key in dict.fromkeys(sched.held[b]):
                        a = allow_of(model.variant(key))
                        allow_b[key] = np.maximum(a[f0], a[f1]).tolist()
        mk, strength = model, None
        if sched is not None:
            mk = models[j]
            strength = sched.at(k, mk.limiter.pin_groups)
            if sched.held[k] != held_now:
                held_now = sched.held[k]
                if state.near is not None:
                    state.near = collide.NearCache()  # the pairs of the other plan's capsules
        if coll is not None:
            now = shapes_now[j]
            at = (now, shapes_before, allow_k[j] if sched is None else allow_b[held_now][j])
            shapes_before = now
        terms_k = (keep[j], None if vg is None else vg[j], push[j])
        if beta_k is None:
            iters = step(
                mk, state, gk[j], rows[j], alpha_k[k], ext_b[j], h, shapes=at, terms_k=terms_k, strength=strength
            )
        else:
            iters = step(
                mk, state, gk[j], rows[j], alpha_k[k], ext_b[j], h, beta_k[k], goal_before, at, terms_k, strength
            )
            goal_before = gk[j]
        stats.collision_ticks += state.touching
        dev[k] = state.positions - gk[j]
        iterations += iters
        stats.max_iterations = max(stats.max_iterations, iters)
        if j == len(gk) - 1:
            stats.max_length_error = max(stats.max_length_error, _length_error(body, gk + dev[b], gk))
        yield
    stats.ticks += K - 1
    return dev, iterations


def _at_frames(goals, dev, n, fps, h):
    """The deviation sampled at the frame times (linear between ticks) added to the exact goals
    of those frames: (n, P, 3) positions."""
    K = len(dev)
    kf = np.arange(n) / fps / h
    k0 = np.clip(np.floor(kf + 1e-9).astype(np.int64), 0, max(K - 2, 0))
    w = (kf - k0)[:, None, None]
    k1 = np.minimum(k0 + 1, K - 1)
    return goals + (1 - w) * dev[k0] + w * dev[k1]


def _head_level(body, settings, amount, positions, authored_points, vehicle, across, fps, starts, head_level=None):
    """{head bone: (F, 3, 3) world rotations} that take `head_level` of the head's roll away
    from the horizon, a first-order lag of `head_level_reaction_time` late; {} when off.

    The roll is the lean of the head bone (from its head to its tail particle) toward the
    rider's left, about the horizontal forward axis, in the world, less the lean the authored
    pose gives it in the vehicle: a head authored upright in its seat is kept toward the
    world's upright, whatever the car's roll and the body's sway. amount, head_level: (F,) their
    values at the frames when they are keyed, else None (the settings')."""
    s = (settings.head_level if head_level is None else head_level) * (settings.amount if amount is None else amount)
    heads = [b for b in body.sim_bones if base_role(body.roles[b]) == "head"]
    if np.all(s <= 0) or across is None or not heads:
        return {}
    b = heads[0]
    ph, pt = body.head_particle[b], body.tail_particle[b]
    rot_v = motion.rotation_part(vehicle)
    side_v = rot_v @ across
    up_v = rot_v @ motion.upright_axis(vehicle)
    up = np.array([0.0, 0.0, 1.0])

    def roll(points, side, upward):
        u = points[:, pt] - points[:, ph]
        return np.arctan2(np.einsum("fi,fi->f", u, side), np.einsum("fi,fi->f", u, upward))

    side_w = side_v - np.outer(side_v @ up, up)
    side_w /= np.maximum(np.linalg.norm(side_w, axis=-1, keepdims=True), 1e-12)
    lean = roll(positions, side_w, np.broadcast_to(up, side_w.shape)) - roll(authored_points, side_v, up_v)
    tau = settings.head_level_reaction_time
    if tau > 0:
        c = 1.0 - math.exp(-1.0 / (fps * tau))
        bounds = list(starts) + [len(lean)]
        for a, e in zip(bounds[:-1], bounds[1:]):
            lean[a:e] = motion.lagged(lean[a:e], c)
    axis = np.cross(side_w, up)
    axis /= np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-12)
    return {b: axis * (s * lean)[:, None]}


def _levelled(body, positions, level, share=None, rotations=None):
    """The particles with the head levelled: each levelled bone's points turned about its head
    particle by its rotation vectors (F, 3) (times `share` (F,), when given, or by `rotations`,
    their matrices, when the caller has them), as the keys turn the bone."""
    out = positions.copy()
    for b, vec in level.items():
        unit = body.units[body.unit_of_bone[b]]
        if rotations is not None:
            rot = rotations[b]
        else:
            rot = rotation_vectors_to_matrices(vec if share is None else vec * share[:, None])
        head = positions[:, unit.head]
        for p in unit.points:
            out[:, p] = head + np.einsum("fij,fj->fi", rot, positions[:, p] - head)
    return out


def _level_clear(model, shapes, level, positions, frames, allow, steps=10):
    """The head level at every frame turned back as far as it must be (a share found by
    bisection) so that the levelled head goes no deeper into a collider than the unlevelled one:
    the colliders see the head where the keys put it."""
    coll = model.collisions
    mats = collide.at_frames(shapes, frames)
    before = coll.frame_depths(positions, allow, mats)
    limit = np.maximum(before, 0.0) + collide.TOLERANCE
    full = coll.frame_depths(_levelled(model.body, positions, level), allow, mats) <= limit
    if full.all():
        return level
    lo = np.where(full, 1.0, 0.0)
    hi = np.ones(len(positions))
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        ok = coll.frame_depths(_levelled(model.body, positions, level, mid), allow, mats) <= limit
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    return {b: vec * lo[:, None] for b, vec in level.items()}


def _pose_out(body, goal_world, positions, goals, armature, extra=None, block=_POSE_BLOCK):
    """The bones' armature-space matrices and keyable channels from the particles, a block of
    frames at a time (flat memory on long shots; a generator that yields after each block of
    matrices and each bone based again): returns pose (F, B, 4, 4), location, sign-continuous
    quaternions, scale."""
    Fo, B = goal_world.shape[:2]
    pose_arm = np.empty((Fo, B, 4, 4))
    loc, quat, scale = np.empty((Fo, B, 3)), np.empty((Fo, B, 4)), np.empty((Fo, B, 3))
    arm_inv = pose.affine_inverse(armature)
    keyed = np.asarray(body.unit_of_bone) >= 0
    for c in range(0, Fo, block):
        sl = slice(c, c + block)
        part = None if not extra else {b: r[sl] for b, r in extra.items()}
        world_c = pose.pose_from_particles(body, goal_world[sl], positions[sl], goals[sl], part)
        pose_arm[sl] = arm_inv[sl][:, None] @ world_c
        yield
    for c in range(0, Fo, _BLOCK):
        sl = slice(c, c + _BLOCK)
        loc[sl], quat[sl], scale[sl] = yield from pose.keyable_channel_steps(body, pose_arm[sl], keyed)
        yield
    return pose_arm, loc, pose.make_continuous(quat, axis=0), scale


def simulate(body: Body, settings: Settings, inputs: FrameInputs, fps: float, first_frame: int = 0) -> Result:
    """Simulate the rider over the given frames and return the baked motion (simulate_steps
    run to its end)."""
    return drain(simulate_steps(body, settings, inputs, fps, first_frame, pose_block=_POSE_BLOCK_WHOLE))


def simulate_steps(
    body: Body, settings: Settings, inputs: FrameInputs, fps: float, first_frame: int = 0, pose_block=_POSE_BLOCK
):
    """`simulate` as a generator of (fraction done, stage) whose value is the Result: it yields
    after each tick, each frame strain-limited again and each block of the pose out, so a caller
    (the live preview) can spread a simulation over short slices of time. Running it to its end
    gives the same Result as simulate, bit for bit.

    The first `settings.preroll_frames` frames are simulated but not returned. The state starts
    on the goals with their velocity, and resets the same way at every cut. first_frame: the
    scene frame number of the first returned frame, for messages. pose_block: frames per step
    of the pose out (simulate takes bigger ones; the result does not depend on it).

    The stages: the cuts, each segment's clock and the balance IK (the goal pose leaned over its
    support: _prepare); the tick loop of every segment (model.step) and the deviation at the
    frames, with exact bone lengths restored (_simulate_segments); the head level, the pose out
    and the reports (_finish).
    """
    F = _validate(body, inputs, fps)
    s = armature_scale(inputs.armature)
    if s != 1.0:
        return _in_armature_units(
            (yield from simulate_steps(body.scaled(s), settings, _in_metres(inputs, s), fps, first_frame, pose_block)),
            body,
            inputs.armature,
            s,
        )
    # The body's tone and lengths sized to it (Settings.sized; the body is in metres here).
    tone_scale = body.size / collide.REFERENCE_SIZE if settings.sized_tone else 1.0
    settings = settings.sized(tone_scale)
    if settings.preroll_frames >= F:
        raise InputError(f"preroll_frames ({settings.preroll_frames}) leaves no frame to bake out of {F}")
    t_start = time.perf_counter()
    yield 0.0, "preparing"
    run = yield from _prepare(body, settings, inputs, fps, F, tone_scale)
    positions = yield from _simulate_segments(run, inputs, fps)
    return (yield from _finish(run, positions, first_frame, pose_block, t_start))


@dataclass
class _Run:
    """What the stages of simulate_steps hand on: the inputs made ready for the tick loop.
    vehicle, armature: (F, 4, 4); world: (F, B, 4, 4) the authored bone world matrices;
    goal_world: (F, B, 4, 4) the balanced goal pose, goals: (F, P, 3) its particles; x_axes: the
    hinge units' bone X axes (F, H, 3); allow: the authored penetrations (F, N, C) or None."""

    body: Body
    settings: Settings
    fps: float
    tone_scale: float
    model: Model
    shapes: tuple
    vehicle: np.ndarray
    armature: np.ndarray
    world: np.ndarray
    starts: list
    across: object
    clocks: list
    balanced: object
    goal_world: np.ndarray
    goals: np.ndarray
    x_axes: np.ndarray
    allow: object
    stats: Stats
    curves: dict | None = None
    authored: np.ndarray | None = None  # (F, P, 3) the authored joints (before the balance)
    _allow: dict = field(default_factory=dict)
    _schedules: dict = field(default_factory=dict)
    holds: dict = field(default_factory=dict)  # _held_frames' stretches, for the Result
    parts: bool = False  # whether a body part's amount is below 1 somewhere (parts.py)
    frame_holds: list | None = None  # _frame_holds, once made
    steps: list = field(default_factory=list)  # stepping.plan's steps (frames of the shot)

    def schedule_of(self, clock) -> holds.Schedule | None:
        """The contacts' strengths at a segment's ticks when a hold or a pin is keyed (holds.py),
        made once for the tick loop and the frames' report; None otherwise."""
        if not holds.varies(self.curves):
            return None
        if clock.s not in self._schedules:
            self._schedules[clock.s] = _schedule(self.curves, self.body, self.settings, clock, self.fps)
        return self._schedules[clock.s]

    def allow_of(self, model: Model) -> np.ndarray:
        """How deep the authored pose puts each of a Model variant's capsules in each collider,
        (F, N, C): the base model's `allow`, or made for the variant's own capsules."""
        if model is self.model:
            return self.allow
        key = model.limiter.groups
        if key not in self._allow:
            F = len(self.authored)
            self._allow[key] = model.collisions.allowances(self.authored, collide.at_frames(self.shapes, np.arange(F)))
        return self._allow[key]


def _prepare(body, settings, inputs, fps, F, tone_scale):
    """The cuts, the clocks and the balanced goal pose (a generator yielding around the balance
    solve); returns the _Run."""
    vehicle = np.asarray(inputs.vehicle, float)
    armature = np.asarray(inputs.armature, float)
    world = armature[:, None] @ np.asarray(inputs.pose, float)
    starts = motion.segment_starts(vehicle, settings.cut_distance, settings.cut_angle, fps, settings.cut_acceleration)
    # The rider's left-right axis in the vehicle's frame: the sway's and the head level's.
    across = _across(body, world, vehicle, motion.upright_axis(vehicle))
    clocks, accel_frames = _clocks(body, settings, vehicle, world, fps, starts, F, across, inputs.curves)

    # A standing rider's steps (stepping.py): planned from the pull, they raise what the
    # balance holds once the feet have stepped, and carry the feet's goals along their swings.
    steps = stepping.plan(body, settings, world, vehicle, accel_frames, fps, starts, across, inputs.curves)
    yield 0.02, "balancing"
    t_bal = time.perf_counter()
    amount = (inputs.curves or {}).get("amount")
    balanced = BalanceModel(body, settings).solve(
        world,
        vehicle,
        accel_frames,
        fps,
        starts,
        across,
        amount,
        stepping.with_caught(steps, settings, inputs.curves, F),
    )
    t_bal = time.perf_counter() - t_bal
    yield 0.04, "balancing"
    goal_world = balanced.world
    facing = None if across is None else np.cross(across, motion.upright_axis(vehicle))
    goal_world = stepping.moved(body, goal_world, vehicle, steps, world, facing)
    goals = pose.joint_points(body, goal_world)
    shapes = collide.checked(inputs.colliders, F)
    model = Model.build(body, settings, shapes)
    allow = None
    authored = pose.joint_points(body, world)
    if shapes:
        # How deep the authored pose (before the balance leans it) puts each capsule in each
        # collider: kept there, never deeper.
        allow = model.collisions.allowances(authored, collide.at_frames(shapes, np.arange(F)))
    # The bone X axes of the hinge units (their bend axis where the limb is straight).
    x_axes = goal_world[:, [body.units[u].bone for u in model.limiter.hinges]][..., :3, 0]
    x_axes = x_axes / np.linalg.norm(x_axes, axis=-1, keepdims=True)
    stats = Stats(
        balance_iterations=balanced.iterations,
        balanced_frames=int(balanced.balanced[settings.preroll_frames :].sum()),
        body_size=float(body.size),
        tone_scale=float(tone_scale),
        seconds_balance=t_bal,
    )
    return _Run(
        body=body,
        settings=settings,
        fps=fps,
        tone_scale=tone_scale,
        model=model,
        shapes=shapes,
        vehicle=vehicle,
        armature=armature,
        world=world,
        starts=starts,
        across=across,
        clocks=clocks,
        balanced=balanced,
        goal_world=goal_world,
        goals=goals,
        x_axes=x_axes,
        allow=allow,
        stats=stats,
        curves=inputs.curves,
        authored=authored,
        parts=parts.active(settings, inputs.curves),
        steps=steps.steps,
    )


def _simulate_segments(run, inputs, fps):
    """Every segment's tick loop (a generator yielding every _YIELD_TICKS ticks and each frame
    strain-limited again); returns the particles at every frame (F, P, 3)."""
    settings, model, stats, goals, x_axes = run.settings, run.model, run.stats, run.goals, run.x_axes
    allow, shapes = run.allow, run.shapes
    positions = np.empty_like(goals)
    iter_total = 0
    total_ticks = max(sum(c.K for c in run.clocks), 1)
    done_ticks = 0
    yield 0.05, "simulating"
    for clock in run.clocks:
        t0 = time.perf_counter()
        seg = _run_segment(
            model, clock, goals, x_axes, inputs.user_force, fps, stats, shapes, allow, inputs.curves, run.tone_scale,
            run.allow_of, run.schedule_of(clock),
        )  # fmt: skip
        k = 0
        while True:
            try:
                next(seg)
            except StopIteration as done:
                dev, iterations = done.value
                break
            k += 1
            if k % _YIELD_TICKS == 0:
                stats.seconds_loop += time.perf_counter() - t0
                yield 0.05 + 0.8 * (done_ticks + k) / total_ticks, "simulating"
                t0 = time.perf_counter()
        done_ticks += clock.K
        stats.seconds_loop += time.perf_counter() - t0
        iter_total += iterations
        s, e = clock.s, clock.e
        # The amount before the lengths and contacts are restored, so they hold at any amount.
        if inputs.curves and "amount" in inputs.curves:
            a = np.interp(clock.tk * fps, np.arange(e - s), np.asarray(inputs.curves["amount"], float)[s:e])
            dev = a[:, None, None] * dev
        elif settings.amount != 1.0:
            dev = settings.amount * dev
        positions[s:e] = _at_frames(goals[s:e], dev, e - s, fps, settings.tick)
        shapes_at = collide.at_frames(shapes, np.arange(s, e)) if shapes else None

        def restore(s=s, e=e, shapes_at=shapes_at):
            return _restore_frames(
                model,
                positions[s:e],
                goals[s:e],
                x_axes[s:e],
                shapes_at=shapes_at,
                allow=None if allow is None else allow[s:e],
            )

        at = 0.05 + 0.8 * done_ticks / total_ticks
        stats.frames_restored += yield from stages(restore(), at, "simulating")
        if run.parts:
            # Each body part's amount on the restored frames, then the held contacts and the
            # lengths of what it moved restored again (parts.py).
            ever = [p for g in holds.enabled_groups(run.body, settings) for p in run.body.contacts[g]]
            positions[s:e], moved = parts.apply(
                run.body, settings, inputs.curves, positions[s:e], goals[s:e], run.authored[s:e], np.arange(s, e), ever
            )
            yield from stages(_hold_contacts(run, positions, np.flatnonzero(moved) + s), at, "simulating")
            stats.frames_restored += yield from stages(restore(), at, "simulating")
    stats.mean_iterations = iter_total / max(stats.ticks, 1)
    return positions


def _frame_holds(run):
    """(F,) per frame of the shot the contact groups held exactly there (a tuple), or None when
    the holds and pins do not change."""
    if not holds.varies(run.curves):
        return None
    if run.frame_holds is not None:
        return run.frame_holds
    settings = run.settings
    groups = holds.enabled_groups(run.body, settings)
    out = [()] * len(run.goals)
    for clock in run.clocks:
        sched = run.schedule_of(clock)
        ticks = np.minimum(np.floor(np.arange(clock.e - clock.s) / run.fps / settings.tick + 1e-9), clock.K - 1)
        mask = holds.frame_mask(sched, groups, ticks.astype(np.int64))
        for i, row in enumerate(mask.tolist()):
            out[clock.s + i] = tuple(g for g, on in zip(groups, row) if on)
    run.frame_holds = out
    return out


def _hold_contacts(run, positions, frames):
    """The held hands and feet taken back to their contacts at `frames` (in place), the lengths
    restored with them: after the parts' amounts moved a limb rigidly (a generator yielding a
    frame at a time)."""
    if not len(frames):
        return 0
    model, body = run.model, run.body
    keys = _frame_holds(run)
    for f in frames.tolist():
        mv = model if keys is None else model.variant(keys[f])
        lim = mv.limiter
        exact = [j for j, p in lim.pins if p >= 1.0]
        if not exact or np.abs(positions[f][exact] - run.goals[f][exact]).max() <= 1e-7:
            continue  # nothing held was moved: the lengths are restored with the rest
        gdir, glen, hinge = pose.unit_geometry(body, run.goals[f : f + 1], run.x_axes[f : f + 1], lim.hinges)
        row = lim.prepare(run.goals[f : f + 1], gdir, glen, hinge).tolist()[0]
        strength = ([1.0 if p >= 1.0 else 0.0 for _j, p in lim.pins], 0.0)
        solved, _it, _err = lim.solve_row(positions[f].tolist(), row, lim.warm_starts(), strength=strength)
        positions[f] = held_back(np.array(solved), run.goals[f], body.root_particle, model.reach)
        yield
    return len(frames)


def _held_frames(run):
    """The particles held exactly, where each is held at every output frame ((F, N) or None when
    it does not change), and {contact group: [(first, last) output frame of each stretch held]}
    (empty when the holds and pins are constant)."""
    keys = _frame_holds(run)
    if keys is None:
        return run.model.limiter.held, None, {}
    groups = holds.enabled_groups(run.body, run.settings)
    held = np.array([[g in k for g in groups] for k in keys[run.settings.preroll_frames :]], bool)
    held = held.reshape(-1, len(groups))
    stretches = {}
    for i, g in enumerate(groups):
        on = np.flatnonzero(np.diff(np.concatenate([[0], held[:, i].astype(np.int8), [0]])))
        stretches[g] = [(int(a), int(b) - 1) for a, b in zip(on[::2], on[1::2])]
    parts_ = [(p, i) for i, g in enumerate(groups) for p in run.body.contacts[g]]
    return [p for p, _i in parts_], held[:, [i for _p, i in parts_]], stretches


def _finish(run, positions, first_frame, pose_block, t_start):
    """The preroll cut off, the head levelled, the pose out and the reports (a generator
    yielding in the pose out); returns the Result."""
    body, settings, model, stats, shapes, allow = run.body, run.settings, run.model, run.stats, run.shapes, run.allow
    pre, F = settings.preroll_frames, len(positions)
    out = slice(pre, F)
    goal_world, goals, positions = run.goal_world[out], run.goals[out], positions[out]
    arm_out = run.armature[out]
    t1 = time.perf_counter()
    yield 0.85, "pose out"
    amount = (run.curves or {}).get("amount")
    neck = (run.curves or {}).get("amount_neck_head")
    if neck is not None or settings.amount_neck_head != 1.0:  # the head's levelling is the head's own motion
        a = np.full(F, settings.amount) if amount is None else np.asarray(amount, float)
        amount = a * (np.full(F, settings.amount_neck_head) if neck is None else np.asarray(neck, float))
    level = _head_level(
        body,
        settings,
        None if amount is None else np.asarray(amount, float)[out],
        positions,
        run.authored[out],
        run.vehicle[out],
        run.across,
        run.fps,
        [max(c - pre, 0) for c in run.starts if c >= pre] or [0],
        None if "head_level" not in (run.curves or {}) else np.asarray(run.curves["head_level"], float)[out],
    )
    if level and model.collisions is not None:
        level = _level_clear(model, shapes, level, positions, np.arange(pre, F), allow[out])
    rotations = {b: rotation_vectors_to_matrices(vec) for b, vec in level.items()}
    pose_arm, loc, quat, scale = yield from stages(
        _pose_out(body, goal_world, positions, goals, arm_out, rotations, pose_block), 0.85, "pose out"
    )
    if level:  # the particles where the keys put the levelled head
        positions = _levelled(body, positions, level, rotations=rotations)
    t2 = time.perf_counter()
    held, mask, run.holds = _held_frames(run)
    contact_error, contact_lost, lost = _contact_report(positions, goals, held, first_frame, mask)
    collided = _collision_report(model, shapes, positions, out, allow, first_frame, stats)
    stats.max_contact_error = float(contact_error.max(initial=0.0))
    stats.max_length_error = max(stats.max_length_error, _length_error(body, positions, goals))
    stats.seconds_pose_out = t2 - t1
    stats.seconds_total = t2 - t_start
    cuts = tuple(c - pre for c in run.starts if c >= pre) or (0,)
    return Result(
        positions=positions,
        goals=goals,
        armature=arm_out,
        pose=pose_arm,
        body=body,
        location=loc,
        rotation=quat,
        scale=scale,
        cuts=cuts,
        stats=stats,
        warnings=run.balanced.warnings
        + ((lost,) if lost else ())
        + collided
        + _aliasing_warning(settings, run.vehicle, run.world, body, run.fps, run.starts, F),
        contact_error=contact_error,
        contact_lost=contact_lost,
        held=run.holds,
        steps=tuple((g, max(a - pre, 0), e - pre, length) for g, a, e, length in run.steps if e >= pre),
    )
