"""Standing riders in a hard stop, against what people do (issue 37): a rider standing on a level
flatbed that brakes from 14 m/s at 1, 2.5 and 8 m/s^2 (0.3 s ramps in and out), feet held, with
nothing to hold, and holding a rail in front of it. The envelopes come from sled tests with
standing volunteers (Krasna et al. 2021: feet in place under 1.0 m/s^2, a step needed at 2.5) and
from what a person can hold (Palacio et al. 2009: about 1.5 m/s^2 with a handgrip).

    .venv/bin/python scripts/standing.py [--preset truck_bed_standing] [--set FIELD=VALUE ...]
        [--scale S]

Prints a row per case: the head's peak forward excursion in the bed's frame (its centre, the
midpoint of the head bone), the most it goes behind its place in the first 0.25 s and while the
bed decelerates, the body's lean (ankles to neck, degrees back) over the hold and its worst, the
lean 1.5 s after the stop, how far the feet and the held hands move, with each envelope; exit 1
if one misses.
"""

from __future__ import annotations

# Issue 47: standing riders step (the free cases above 1 m/s^2): each step's foot, length, lift
# and time, the largest slide of a planted foot, and the stance at the end, with their envelopes.
import argparse
import sys

import numpy as np

from addon.solver import preset, simulate
from addon.solver.settings import parse_value
from devkit import synthetic as syn

V0, T_BRAKE, RAMP, FPS = 14.0, 1.0, 0.3, 60
AFTER = 3.0  # s simulated after the stop


def bed_motion(decel, fps=FPS, v0=V0, t_brake=T_BRAKE, ramp=RAMP, after=AFTER):
    """(t, (F, 4, 4) bed matrices, stop time): forward (-Y) at v0, then a braking ramp of `ramp`
    s up to `decel`, held, and a ramp down to the stop, `after` s simulated after it."""
    stop = t_brake + v0 / decel + ramp
    t = np.arange(int(round((stop + after) * fps)) + 1) / fps
    dist = syn.ramped_braking_distance(t, v0, decel, t_brake, ramp)
    return t, syn.translation_track(dist[:, None] * syn.FORWARD), stop


def _lean_back(points, ankle, neck):
    """Degrees the line ankle -> neck leans back (+Y, the rider faces -Y) from the vertical."""
    d = points[:, neck] - points[:, ankle]
    return np.degrees(np.arctan2(d[:, 1], d[:, 2]))


def run(settings, decel, body=None, scale=1.0):
    """The figures of one case (a dict), lengths in metres."""
    body = body if body is not None else syn.standing_rider()
    t, bed, stop = bed_motion(decel)
    # The armature object scaled by `scale`, as a child's or a giant's rig is.
    offset = np.diag([scale, scale, scale, 1.0])
    res = simulate(body, settings, syn.static_inputs(body, bed, offset), FPS)
    t = t[settings.preroll_frames :]
    bed = bed[settings.preroll_frames :]
    pos = syn.relative_to_vehicle(res.positions, bed)
    # Before the bed brakes the rider stands in its authored pose (the bed cruises level).
    rest = np.broadcast_to(pos[:1], pos.shape)
    names = body.names
    hb = names.index("spine.006")
    head = 0.5 * (pos[:, body.head_particle[hb]] + pos[:, body.tail_particle[hb]])
    head0 = 0.5 * (rest[:, body.head_particle[hb]] + rest[:, body.tail_particle[hb]])
    fwd = (head - head0) @ syn.FORWARD
    ank = [body.head_particle[names.index(n)] for n in ("foot.L", "foot.R")]
    neck = body.head_particle[names.index("spine.004")]
    mid = pos[:, ank].mean(axis=1, keepdims=True)
    mid0 = rest[:, ank].mean(axis=1, keepdims=True)
    lean = _lean_back(np.concatenate([mid, pos[:, [neck]]], 1), 0, 1)
    lean -= _lean_back(np.concatenate([mid0, rest[:, [neck]]], 1), 0, 1)
    feet = [p for g, parts in body.contacts.items() if g.startswith("foot") for p in parts]
    hands = [p for g, parts in body.contacts.items() if g.startswith("hand") for p in parts]
    onset = T_BRAKE
    braking = (t >= onset) & (t <= stop)
    hold = (t >= onset + RAMP) & (t <= stop - RAMP)
    first = (t >= onset) & (t <= onset + 0.25)
    # The steps (issue 47): each foot's lifts (its ankle 2 cm or more over where it stood),
    # where it lifted and planted along the facing, and how far a planted foot slides.
    steps, slide, crossed = [], 0.0, False
    for g in ("foot.L", "foot.R"):
        a = body.contacts[g][0]
        rise = (pos[:, a] - rest[:, a]) @ np.array([0.0, 0.0, 1.0])
        up = rise > 0.02 * scale
        planted = np.abs(rise) <= 0.002 * scale
        along = pos[:, a] @ syn.FORWARD
        for i0, i1 in _runs(up):
            before = max(i0 - 1, 0)
            after = min(i1 + 1, len(t) - 1)
            while after < len(t) - 1 and not planted[after]:
                after += 1
            steps.append((g, float(t[i0] - onset), float(rise[i0 : i1 + 1].max()), float(along[after] - along[before])))
        for i0, i1 in _runs(planted):
            seg = pos[i0 : i1 + 1, a]
            slide = max(slide, float(np.linalg.norm(seg - seg[0], axis=-1).max()))
    left, right = (body.contacts[g][0] for g in ("foot.L", "foot.R"))
    side = np.cross(np.array([0.0, 0.0, 1.0]), syn.FORWARD)
    crossed = bool(
        np.any(np.sign((pos[:, left] - pos[:, right]) @ side) != np.sign((rest[0, left] - rest[0, right]) @ side))
    )
    under = float(max(0.0, -min((pos[:, p, 2] - rest[:, p, 2]).min() for p in feet)))
    end = np.argmin(np.abs(t - (stop + 2.5)))
    forward_steps = [st for st in steps if st[3] >= 0.10 * scale]
    return {
        "steps": steps,
        "stepped": float(len(forward_steps)),
        "first_lift": min((st[1] for st in steps), default=np.inf),
        "slide": slide,
        "under_bed": under,
        "crossed": float(crossed),
        "stance_after": float(np.linalg.norm(pos[end, feet] - rest[end, feet], axis=-1).max()),
        "peak": float(fwd.max()),
        "t_peak": float(t[int(np.argmax(fwd))] - onset),
        "behind_first": float(max(0.0, -fwd[first].min())),
        "behind_braking": float(max(0.0, -fwd[braking].min())),
        "lean_hold": float(lean[hold].mean()) if hold.any() else 0.0,
        "lean_back_max": float(lean[t >= onset].max()),
        "lean_after": float(np.abs(lean[np.argmin(np.abs(t - (stop + 1.5)))])),
        "feet": float(np.linalg.norm(pos[:, feet] - rest[:, feet], axis=-1).max()),
        "hands": float(np.linalg.norm(pos[:, hands] - rest[:, hands], axis=-1).max()) if hands else 0.0,
        "contacts_held": bool(settings.contact_hands and hands),
    }


def _runs(mask):
    """[(first, last)] of every stretch of True in a boolean array."""
    d = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return list(zip(d[::2], d[1::2] - 1))


# The step figures of issue 47: at least one step forward (a foot lifts 2 cm or more and plants
# 10 cm or more ahead), the first lift within 1 s of the onset, a planted foot sliding 2 mm at
# most, no foot into the bed, the feet never crossed, both back in the stance (1 cm) 2.5 s after
# the braking ends.
STEPPING = {
    "stepped": (1.0, None),
    "first_lift": (None, 1.0),
    "slide": (None, 0.002),
    "under_bed": (None, 0.001),
    "crossed": (None, 0.0),
    "stance_after": (None, 0.01),
}

# (case, decel, holding on): the envelope of each figure, (low, high), None for unbounded.
ENVELOPES = {
    ("free", 1.0): {
        "behind_first": (None, 0.01),
        "feet": (None, 0.001),
        "peak": (None, 0.06),
        "lean_hold": (1.0, 9.0),
        "lean_after": (None, 1.0),
    },
    ("free", 2.5): {
        "behind_first": (None, 0.01),
        "peak": (None, 0.25),
        "lean_back_max": (None, 12.0),
        **STEPPING,
    },
    ("free", 8.0): {
        "behind_first": (None, 0.01),
        "peak": (0.15, 0.70),
        "behind_braking": (None, 0.05),
        **STEPPING,
    },
    ("holding", 1.0): {
        "behind_first": (None, 0.01),
        "feet": (None, 0.001),
        "hands": (None, 0.001),
        "peak": (None, None),
    },
    ("holding", 2.5): {
        "behind_first": (None, 0.01),
        "feet": (None, 0.001),
        "hands": (None, 0.001),
        "peak": (None, None),
    },
    ("holding", 8.0): {"feet": (None, 0.001), "peak": (None, 0.15), "hands": (None, 0.001)},
}


CLIMB = (4.0, 12.0)  # degrees forward through the hold of an 8 degree climb


def climb(settings, fps=60, ramp=0.3, degrees=8.0, body=None):
    """The lean forward (degrees, ankles to neck, against the authored stance in the bed's frame)
    of a rider standing on a bed that pitches onto a climb (synthetic.climbing_bed): its mean,
    least and most through the hold."""
    from addon.solver.pose import joint_points

    body = body if body is not None else syn.standing_rider()
    _t, bed, hold = syn.climbing_bed(fps, degrees, ramp)
    inputs = syn.static_inputs(body, bed)
    res = simulate(body, settings, inputs, fps)
    names = body.names
    feet = [body.head_particle[names.index(f)] for f in ("foot.L", "foot.R")]
    neck = body.head_particle[names.index("spine.004")]

    def forward(points):
        d = points[:, neck] - points[:, feet].mean(axis=1)
        return np.degrees(np.arctan2(-d[:, 1], d[:, 2]))  # the rider faces -Y

    auth = joint_points(body, inputs.armature[:, None] @ inputs.pose)
    lean = forward(syn.relative_to_vehicle(res.positions, bed)) - forward(syn.relative_to_vehicle(auth, bed))
    h = hold[settings.preroll_frames :]
    return {"mean": float(lean[h].mean()), "least": float(lean[h].min()), "most": float(lean[h].max())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="truck_bed_standing")
    ap.add_argument("--holding-preset", default="standing_holding_on")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="FIELD=VALUE")
    ap.add_argument("--scale", type=float, default=1.0, help="scale the rider by this (its size)")
    args = ap.parse_args(argv)
    changes = {}
    for item in args.sets:
        k, v = item.split("=", 1)
        changes[k] = parse_value(k, v)
    ok = True
    print(f"{'case':<16} {'figure':<15} {'measured':>10}   envelope")
    for (case, decel), env in ENVELOPES.items():
        name = args.preset if case == "free" else args.holding_preset
        body = syn.standing_rider() if case == "free" else syn.standing_holding_rider()
        # Stepping (issue 47) is on for these cases; it is not yet in the presets.
        f = run(preset(name, **{"step": True, **changes}), decel, body, args.scale)
        for g, at, lift, length in f["steps"]:
            label = f"{case} {decel:g}"
            what = f"lifts {lift * 100:.1f} cm, {at:.2f} s after the onset"
            print(f"{label:<16} {'step ' + g:<15} {length * 100:>7.1f} cm   {what}")
        for key, (lo, hi) in env.items():
            v = f[key]
            good = (lo is None or v >= lo) and (hi is None or v <= hi)
            ok &= good
            if key in ("stepped", "crossed"):
                print(
                    f"{case + ' ' + f'{decel:g}':<16} {key:<15} {v:>10.0f}   "
                    f"{'at least ' + format(lo, 'g') if lo is not None else 'at most ' + format(hi, 'g')}"
                    f"{'' if good else '   MISSES'}"
                )
                continue
            if key == "first_lift":
                print(
                    f"{case + ' ' + f'{decel:g}':<16} {key:<15} {v:>8.2f} s   at most {hi:g} s after the onset"
                    f"{'' if good else '   MISSES'}"
                )
                continue
            if key in ("slide", "under_bed", "stance_after"):
                print(
                    f"{case + ' ' + f'{decel:g}':<16} {key:<15} {v * 1000:>7.2f} mm   at most {hi * 1000:g} mm"
                    f"{'' if good else '   MISSES'}"
                )
                continue
            cm = key not in ("lean_hold", "lean_back_max", "lean_after")
            show = f"{v * 100:.1f} cm" if cm and key not in ("feet", "hands") else f"{v:.1f} deg"
            if key in ("feet", "hands"):
                show = f"{v * 1000:.2f} mm"
            rng = " to ".join("-" if b is None else (f"{b * 100:g} cm" if cm else f"{b:g} deg") for b in (lo, hi))
            if key in ("feet", "hands"):
                rng = f"at most {hi * 1000:g} mm"
            print(f"{case + ' ' + f'{decel:g}':<16} {key:<15} {show:>10}   {rng}{'' if good else '   MISSES'}")
        print(f"{'':<16} {'(t_peak)':<15} {f['t_peak']:>8.2f} s")
    lo, hi = CLIMB
    for ramp in (0.3, 0.6):
        for fps in (24, 60):
            c = climb(preset(args.preset, **changes), fps, ramp)
            good = lo <= c["least"] and c["most"] <= hi
            ok &= good
            label = f"climb 8 deg {ramp:g} s"
            print(
                f"{label:<16} {f'lean {fps} fps':<15} {c['mean']:>6.1f} deg   {lo:g} to {hi:g} deg through the hold "
                f"(least {c['least']:.1f}, most {c['most']:.1f}){'' if good else '   MISSES'}"
            )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
