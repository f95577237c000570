"""The rider's head against the powered-ragdoll envelopes (../shared/reference/occupant): 8 m/s^2
braking from 15 m/s and a 50 km/h crash with a half-sine pulse of 0.15 s, for the metarig
driver of devkit/synthetic.py seated in the car, at 24, 30 and 60 fps; then the reference's
lateral and vertical manoeuvres at 60 fps (a lane change at 80 km/h, a 6 m/s^2 turn at
60 km/h, an 8 cm speed bump at 30 km/h), the car rolling and pitching as the reference's does,
with the peak of the same manoeuvre in a car kept level beside it.

    .venv/bin/python scripts/plausibility.py [--preset car_driver] [--set FIELD=VALUE ...]

Prints, per shot and frame rate, the head's peak forward excursion in the car's frame, the time
from the onset to the peak, the least excursion while the car brakes, the overshoot behind
rest, when it is back within 1 cm of rest for good, and its fastest return toward rest (from
60 fps samples), with the envelope each must meet; exit 1 if any 60 fps figure misses.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from addon.solver import pose as posemod
from addon.solver import preset, simulate
from addon.solver.settings import parse_value
from devkit import synthetic as syn

V_BRAKE, DECEL, T_ONSET = 15.0, 8.0, 1.0
V_CRASH, PULSE = 50 / 3.6, 0.15


def braking(fps, duration=5.0):
    t = np.arange(int(round(duration * fps)) + 1) / fps
    return t, syn.braking_distance(t, V_BRAKE, DECEL, T_ONSET), T_ONSET, T_ONSET + V_BRAKE / DECEL


def crash(fps, duration=3.5):
    """A half-sine deceleration pulse: a(t) = a0 sin(pi t / T), stopping V_CRASH in PULSE s."""
    t = np.arange(int(round(duration * fps)) + 1) / fps
    a0 = V_CRASH * np.pi / (2 * PULSE)
    tb = np.clip(t - T_ONSET, 0.0, PULSE)
    # v(tb) = V - a0 T/pi (1 - cos(pi tb/T)); d = V tb - a0 T/pi (tb - T/pi sin(pi tb/T))
    d_pulse = V_CRASH * tb - a0 * PULSE / np.pi * (tb - PULSE / np.pi * np.sin(np.pi * tb / PULSE))
    d = V_CRASH * np.minimum(t, T_ONSET) + d_pulse
    return t, d, T_ONSET, T_ONSET + PULSE


def head_excursion(settings, shot, fps):
    """(t, forward excursion of the head in the car's frame (m), onset, stop)."""
    t, d, onset, stop = shot(fps)
    body = syn.metarig_rider()
    vehicle = syn.translation_track(d[:, None] * syn.FORWARD)
    res = simulate(body, settings, syn.static_inputs(body, vehicle), fps)
    head = body.tail_particle[body.names.index("spine.006")]
    rel = (
        syn.relative_to_vehicle(res.positions, vehicle)[:, head] - syn.relative_to_vehicle(res.goals, vehicle)[:, head]
    )
    return t[settings.preroll_frames :], rel @ syn.FORWARD, onset, stop


def figures(t, x, onset, stop):
    i_peak = int(np.argmax(x))
    peak = float(x[i_peak])
    during = x[(t >= onset + 0.3) & (t <= stop)] if stop - onset > 0.5 else np.array([peak])
    after = t > t[i_peak]
    overshoot = float(max(0.0, -x[after].min())) if after.any() else 0.0
    far = np.flatnonzero(np.abs(x) > 0.01)
    settle = float(t[far[-1] + 1] - stop) if len(far) and far[-1] + 1 < len(t) else float("inf")
    v = -np.gradient(x, t)  # toward rest while x > 0
    ret = float(v[after].max()) if after.any() else 0.0
    return {
        "peak": peak,
        "t_peak": float(t[i_peak] - onset),
        "least_braking": float(during.min()),
        "overshoot": overshoot,
        "settle": settle,
        "return_speed": ret,
    }


ENVELOPES = {
    "braking": {
        "peak": (0.03, 0.15),
        "t_peak": (0.15, 0.8),
        "least_braking": (0.015, None),
        "overshoot": (None, "max(2.5 cm, peak/4)"),
        "settle": (None, 0.6),
        "return_speed": (None, 1.0),
    },
    "crash": {
        "peak": (0.20, 0.50),
        "t_peak": (0.10, 0.25),
        "overshoot": (None, 0.05),
        "settle": (None, 1.7 - PULSE),
        "return_speed": (None, 5.0),
    },
}


# -- lateral and vertical manoeuvres (REPORT.md, "Lateral and vertical manoeuvres") ---------------

V_LANE, A_LANE, LOBE = 80 / 3.6, 6.5, 0.75  # m/s, m/s^2, s: four sin^2 lobes (+, -, -, +)
V_TURN, A_TURN = 60 / 3.6, 6.0  # a 1 s raised-cosine ramp, 2 s held, a 1 s release
V_BUMP, BUMP_H, BUMP_T, WHEELBASE, BEHIND_FRONT = 30 / 3.6, 0.08, 0.25, 2.7, 1.4
SUSPENSION_HZ, SUSPENSION_ZETA = 1.3, 0.35
ROLL_PER_ACC = np.radians(0.55)  # rad of outward roll per m/s^2 of lateral acceleration
FINE = 1000.0  # Hz: the car's motion is integrated on this grid, then sampled at the frames
PIVOT_BELOW_HIP = 0.30  # m: the car's roll and pitch axes pass this far under the hip
DIVE_PER_DECEL = np.radians(3.5 / 9.0)  # rad of nose dive per m/s^2 of braking (3.5 deg at 9)


def _lobes(t):
    """Lane change: the lateral acceleration (m/s^2, + to the left) of four sin^2 lobes."""
    a = np.zeros_like(t)
    for k, sign in enumerate((1, -1, -1, 1)):
        u = (t - T_ONSET - k * LOBE) / LOBE
        on = (u >= 0) & (u < 1)
        a[on] += sign * A_LANE * np.sin(np.pi * u[on]) ** 2
    return a


def _cornering(t):
    """Steady cornering: a raised-cosine ramp to A_TURN over 1 s, held 2 s, released over 1 s."""
    up = np.clip(t - T_ONSET, 0, 1)
    down = np.clip(t - T_ONSET - 3, 0, 1)
    return A_TURN * 0.5 * ((1 - np.cos(np.pi * up)) - (1 - np.cos(np.pi * down)))


def _suspension(target, dt):
    return syn.suspension(target, dt, SUSPENSION_HZ, SUSPENSION_ZETA)


def _bump_wheel(t, t0):
    u = (t - t0) / BUMP_T
    return np.where((u >= 0) & (u < 1), BUMP_H * np.sin(np.pi * np.clip(u, 0, 1)), 0.0)


def car_motion(name, fps, duration=7.0, rotation=True):
    """(t, vehicle (F, 4, 4), lateral acceleration at the frames) of a manoeuvre, the car's
    forward -Y, left +X, up Z: its roll (outward, ROLL_PER_ACC per m/s^2) and pitch about
    axes under the rider's hip as the reference has them; rotation=False keeps it level (yaw
    only), the same path."""
    tf = np.arange(int(round(duration * FINE)) + 1) / FINE
    dt = 1.0 / FINE
    heave = np.zeros_like(tf)
    pitch = np.zeros_like(tf)  # + nose down
    along = None
    if name == "dive":
        # The braking shot (8 m/s^2 from 15 m/s) in a car that dives DIVE_PER_DECEL per m/s^2
        # of deceleration through the suspension.
        speed, ay = V_BRAKE, np.zeros_like(tf)
        decel = np.where((tf >= T_ONSET) & (tf < T_ONSET + V_BRAKE / DECEL), DECEL, 0.0)
        pitch = _suspension(DIVE_PER_DECEL * decel, dt)
        along = syn.braking_distance(tf, V_BRAKE, DECEL, T_ONSET)
    elif name == "lane_change":
        speed, ay = V_LANE, _lobes(tf)
    elif name == "cornering":
        speed, ay = V_TURN, _cornering(tf)
    else:
        speed, ay = V_BUMP, np.zeros_like(tf)
        front = _suspension(_bump_wheel(tf, T_ONSET), dt)
        rear = _suspension(_bump_wheel(tf, T_ONSET + WHEELBASE / V_BUMP), dt)
        heave = front + (rear - front) * BEHIND_FRONT / WHEELBASE
        pitch = np.arctan2(rear - front, WHEELBASE)
    roll = ROLL_PER_ACC * ay  # + lifts the left side: outward in a left turn
    yaw = np.concatenate([[0.0], np.cumsum(0.5 * (ay[1:] + ay[:-1]) / speed * dt)])
    vx, vy = speed * np.cos(yaw), speed * np.sin(yaw)  # the reference's x forward, y left
    if along is not None:
        vx = np.gradient(along, dt)
    px = np.concatenate([[0.0], np.cumsum(0.5 * (vx[1:] + vx[:-1]) * dt)])
    py = np.concatenate([[0.0], np.cumsum(0.5 * (vy[1:] + vy[:-1]) * dt)])
    t = np.arange(int(round(duration * fps)) + 1) / fps
    at = lambda v: np.interp(t, tf, v)  # noqa: E731
    body = syn.metarig_rider()
    hip = body.rest_points[body.root_particle]
    pivot = np.array([0.0, hip[1], hip[2] - PIVOT_BELOW_HIP])
    mats = np.empty((len(t), 4, 4))
    for i, (x, y, z, yw, r, p) in enumerate(zip(at(px), at(py), at(heave), at(yaw), at(roll), at(pitch))):
        c, s_ = np.cos(yw), np.sin(yw)
        m = np.array([[c, -s_, 0, y], [s_, c, 0, -x], [0, 0, 1, z], [0, 0, 0, 1.0]])
        m[:3, 3] += pivot
        if rotation:
            m = m @ syn.rotation_x(p) @ syn.rotation_y(-r)
        back = np.eye(4)
        back[:3, 3] = -pivot
        mats[i] = m @ back
    return t, mats, at(ay)


def head_motion(settings, name, fps, rotation=True):
    """(t, head CoM offset from where the authored pose has it, in the car's frame (F, 3),
    torso roll (rad, + toward the rider's left), lateral acceleration) of a manoeuvre."""
    t, vehicle, ay = car_motion(name, fps, rotation=rotation)
    body = syn.metarig_rider()
    inputs = syn.static_inputs(body, vehicle)
    res = simulate(body, settings, inputs, fps)
    authored = posemod.joint_points(body, inputs.armature[:, None] @ inputs.pose)
    hb = body.names.index("spine.006")
    mid = lambda pts: 0.5 * (pts[:, body.head_particle[hb]] + pts[:, body.tail_particle[hb]])  # noqa: E731
    rel_sim = syn.relative_to_vehicle(res.positions, vehicle[settings.preroll_frames :])
    rel_auth = syn.relative_to_vehicle(authored, vehicle)[settings.preroll_frames :]
    head = mid(rel_sim) - mid(rel_auth)
    c7 = body.tail_particle[body.names.index("spine.003")]
    lean = lambda rel: np.arctan2(  # noqa: E731
        rel[:, c7, 0] - rel[:, body.root_particle, 0], rel[:, c7, 2] - rel[:, body.root_particle, 2]
    )
    return t[settings.preroll_frames :], head, lean(rel_sim) - lean(rel_auth), ay[settings.preroll_frames :]


def _settle(t, disp, after):
    """Seconds after `after` until the 3-D displacement stays within 1 cm of its final rest."""
    rest = disp[t >= t[-1] - 0.5].mean(axis=0)
    far = np.flatnonzero((np.linalg.norm(disp - rest, axis=-1) > 0.01) & (t >= after))
    if not len(far):
        return 0.0
    return float(t[far[-1] + 1] - after) if far[-1] + 1 < len(t) else float("inf")


def lateral_figures(name, t, head, roll, ay):
    """The reference's figures of a lateral manoeuvre (lane_change, cornering): metres,
    seconds, m/s, degrees; 'outward' and 'roll_outward' as 1.0 or 0.0."""
    x = head[:, 0]  # + the rider's left
    on = t >= T_ONSET
    i_peak = int(np.flatnonzero(on)[np.argmax(np.abs(x[on]))])
    peak = float(abs(x[i_peak]))
    before = (t >= t[i_peak] - 0.6) & (t <= t[i_peak])
    drive = np.sign(ay[before].mean())  # the turn that drives the peak: + left
    outward = float(np.sign(x[i_peak]) == -drive)
    v = np.gradient(x, t)
    toward = -np.sign(x[i_peak]) * v
    after = t > t[i_peak]
    out = {"peak": peak, "outward": outward, "return_speed": float(toward[after].max(initial=0.0))}
    if name == "lane_change":
        lobe_peaks = T_ONSET + LOBE * (np.arange(4) + 0.5)
        signs = np.array([1, -1, -1, 1])
        cands = lobe_peaks[signs == drive]
        out["lag"] = float(t[i_peak] - cands[np.argmin(np.abs(cands - t[i_peak]))])
        last = T_ONSET + 3.5 * LOBE
        side = np.sign(x[np.searchsorted(t, last)])
        out["overshoot"] = float(max(0.0, (-side * x[t > last]).max(initial=0.0)))
        end = T_ONSET + 4 * LOBE
    else:
        hold = T_ONSET + 1.0
        reach = np.flatnonzero(np.abs(x) >= 0.95 * peak)
        out["t95"] = float(t[reach[0]] - hold)
        held = (t >= hold + 0.5) & (t <= hold + 2.0)
        out["held_share"] = float((np.abs(x[held]) / peak).min())
        release = hold + 2.0
        out["overshoot"] = float(max(0.0, (np.sign(x[i_peak]) * -x[t > release]).max(initial=0.0)))
        end = release + 1.0
    out["settle"] = _settle(t, head, end)
    i_roll = int(np.flatnonzero(on)[np.argmax(np.abs(roll[on]))])
    out["torso_roll"] = float(np.degrees(abs(roll[i_roll])))
    # Outward of the turn that drives the torso's own peak (in a lane change, not always the
    # head's).
    before_roll = (t >= t[i_roll] - 0.6) & (t <= t[i_roll])
    out["roll_outward"] = float(np.sign(roll[i_roll]) == -np.sign(ay[before_roll].mean()))
    return out


def bump_figures(t, head, roll, vehicle_seat_acc_peak):
    z, fore = head[:, 2], head[:, 1]
    on = t >= T_ONSET
    i_peak = int(np.flatnonzero(on)[np.argmax(np.abs(z[on]))])
    after = t > t[i_peak]
    v = np.gradient(z, t)
    leaves = T_ONSET + WHEELBASE / V_BUMP + BUMP_T
    return {
        "peak": float(abs(z[i_peak])),
        "fore_aft": float(np.abs(fore[on]).max()),
        "t_after_seat": float(t[i_peak] - vehicle_seat_acc_peak),
        "overshoot": float(max(0.0, (-np.sign(z[i_peak]) * z[after]).max(initial=0.0))),
        "return_speed": float((-np.sign(z[i_peak]) * v[after]).max(initial=0.0)),
        "settle": _settle(t, head, leaves),
        "lateral": float(np.abs(head[on, 0]).max()),
        "torso_roll": float(np.degrees(np.abs(roll[on]).max())),
    }


def seat_acceleration_peak(fps=60):
    """The time of the seat's largest vertical acceleration in the bump (from the car alone)."""
    t, vehicle, _ay = car_motion("bump", fps)
    body = syn.metarig_rider()
    seat = (vehicle @ np.append(body.rest_points[body.root_particle], 1.0))[:, :3]
    acc = np.gradient(np.gradient(seat[:, 2], t), t)
    return float(t[np.argmax(np.abs(acc))])


LATERAL_ENVELOPES = {
    "lane_change": {
        "peak": (0.06, 0.35),
        "outward": (1.0, None),
        "lag": (0.05, 0.40),
        "overshoot": (None, "max(6 cm, 30 % of the peak)"),
        "return_speed": (None, 1.6),
        "settle": (None, 1.2),
        "torso_roll": (3.0, 28.0),
        "roll_outward": (1.0, None),
    },
    "cornering": {
        "peak": (0.04, 0.25),
        "outward": (1.0, None),
        "t95": (-0.15, 0.50),
        "held_share": (0.5, None),
        "overshoot": (None, "max(2.5 cm, 15 % of the peak)"),
        "return_speed": (None, 0.6),
        "settle": (None, 1.0),
        "torso_roll": (2.0, 19.0),
        "roll_outward": (1.0, None),
    },
    "bump": {
        "peak": (None, 0.02),
        "fore_aft": (None, 0.04),
        "t_after_seat": (0.0, 0.8),
        "overshoot": (None, 0.01),
        "return_speed": (None, 0.3),
        "settle": (None, 1.0),
        "lateral": (None, 0.01),
        "torso_roll": (None, 3.0),
    },
}


def check_lateral(name, f):
    bad = []
    for k, (lo, hi) in LATERAL_ENVELOPES[name].items():
        if hi == "max(6 cm, 30 % of the peak)":
            hi = max(0.06, 0.3 * f["peak"])
        elif hi == "max(2.5 cm, 15 % of the peak)":
            hi = max(0.025, 0.15 * f["peak"])
        if (lo is not None and f[k] < lo) or (hi is not None and f[k] > hi):
            bad.append(f"{k} {f[k]:.3f} outside [{lo}, {hi}]")
    return bad


def manoeuvre_figures(settings, name, fps=60, rotation=True):
    t, head, roll, ay = head_motion(settings, name, fps, rotation)
    if name == "bump":
        return bump_figures(t, head, roll, seat_acceleration_peak(fps))
    return lateral_figures(name, t, head, roll, ay)


def check(name, f, belted=False):
    env = dict(ENVELOPES[name])
    if name == "crash" and belted:
        env["peak"] = (0.20, 0.35)
    bad = []
    for k, (lo, hi) in env.items():
        if hi == "max(2.5 cm, peak/4)":
            hi = max(0.025, f["peak"] / 4)
        if (lo is not None and f[k] < lo) or (hi is not None and f[k] > hi):
            bad.append(f"{k} {f[k]:.3f} outside [{lo}, {hi}]")
    return bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="car_driver")
    ap.add_argument("--set", dest="sets", action="append", default=[])
    args = ap.parse_args(argv)
    changes = dict((kv.split("=", 1)[0], parse_value(*kv.split("=", 1))) for kv in args.sets)
    settings = preset(args.preset).replace(**changes)
    belted = "belted" in args.preset
    failed = False
    print(f"preset {args.preset}: head forward excursion in the car's frame (m, s, m/s)")
    for name, shot in (("braking", braking), ("crash", crash)):
        peaks = {}
        for fps in (24, 30, 60):
            f = figures(*head_excursion(settings, shot, fps))
            peaks[fps] = f["peak"]
            bad = check(name, f, belted) if fps == 60 else []
            failed |= bool(bad)
            print(
                f"  {name:8} {fps:3d} fps: peak {f['peak']:.3f} at {f['t_peak']:.3f} s, least while braking "
                f"{f['least_braking']:.3f}, overshoot {f['overshoot']:.3f}, settled {f['settle']:.2f} s after the "
                f"stop, return {f['return_speed']:.2f} m/s" + ("" if not bad else "  MISSES: " + "; ".join(bad))
            )
        spread = (max(peaks.values()) - min(peaks.values())) / peaks[60]
        failed |= spread > 0.05
        print(f"  {name:8} frame rates agree within {spread * 100:.1f} % of the peak (at most 5 %)")
    t, head, _roll, _ay = head_motion(settings, "dive", 60)
    t_l, head_l, _r, _a = head_motion(settings, "dive", 60, rotation=False)
    dive, level = float((head[:, 1] * -1).max()), float((head_l[:, 1] * -1).max())
    failed |= not dive >= level > 0
    print(
        f"  braking in a car that dives {np.degrees(DIVE_PER_DECEL * DECEL):.1f} deg: head CoM forward {dive:.3f} "
        f"(level car {level:.3f}; must be forward and at least as far)"
    )
    print("  lateral and vertical (head CoM; 60 fps; the car rolling and pitching, and level):")
    for name in ("lane_change", "cornering", "bump"):
        f = manoeuvre_figures(settings, name)
        level = manoeuvre_figures(settings, name, rotation=False)
        bad = check_lateral(name, f)
        failed |= bool(bad)
        shown = ", ".join(f"{k} {v:.3f}" for k, v in f.items())
        print(f"  {name:11} {shown}" + ("" if not bad else "  MISSES: " + "; ".join(bad)))
        if name != "bump":
            failed |= level["peak"] > f["peak"]
        print(f"  {'':11} level car: peak {level['peak']:.3f}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
