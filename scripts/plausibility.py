"""The rider's head against the powered-ragdoll envelopes (../shared/reference/occupant): 8 m/s^2
braking from 15 m/s and a 50 km/h crash with a half-sine pulse of 0.15 s, for the metarig
driver of devkit/synthetic.py seated in the car, at 24, 30 and 60 fps.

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
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
