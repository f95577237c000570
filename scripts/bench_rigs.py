"""The real rigs of tests/data/rigs (other people's, imported with Blender's glTF importer and
nothing else done to them) baked as riders, and what they show (issue 27):

    .venv/bin/python scripts/bench_rigs.py [--out out/rigs] [RIG.glb ...]

Per rig: the roles mapped; the head's peak excursion standing on a truck bed braking at 8 m/s^2
(truck_bed_standing, against the synthetic standing rider on the same bed; and how far it goes
with the braking's pull and the most it goes back), the same after
Object > Apply > All Transforms, and the same rider not leaning back (lean_into_acceleration 0); the head's peak in the
crash car with its colliders (car_driver) against the sample's own driver; the farthest the hands
and feet get from where they are held; and under the rigid preset the worst turn of a mapped
bone and the farthest a skinned vertex moves. The head point is the centroid of the vertices
the head bone moves most, fixed in that bone.
"""

from __future__ import annotations

import argparse
import glob
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RIGS = sorted(glob.glob(os.path.join(ROOT, "tests", "data", "rigs", "*.glb")))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("rigs", nargs="*", default=RIGS)
    ap.add_argument("--out", default=os.path.join(ROOT, "out", "rigs"))
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    from devkit import imported

    driver = imported.sample_driver(args.out)
    print(f"sample driver (car_crash.blend): seated crash head peak {driver['head_peak'] * 100:.1f} cm")
    stander = imported.synthetic_stander()
    print(f"synthetic standing rider on the same bed: head peak {stander['head_peak'] * 100:.1f} cm")
    head = (
        "| rig | roles mapped | standing head peak (x synthetic) | forward, back | after Apply | not leaning back "
        "| seated crash head peak (x driver) | hands / feet held (max) | rigid: worst bone turn | rigid: mesh |"
    )
    rows = [head, "|" + "---|" * 10]
    for rig in args.rigs:
        m = imported.measure(rig, args.out)
        st, ap_, se = m["standing"], m["applied"], m["seated"]
        held = max(se["hands"], se["feet"], st["feet"])
        turn = max(m["standing rigid"]["turn"], m["seated rigid"]["turn"])
        mesh = max(m["standing rigid"]["mesh"], m["seated rigid"]["mesh"])
        rows.append(
            f"| {os.path.basename(rig)} | {len(m['roles'])} ({', '.join(m['missing']) or 'none'} missing) "
            f"| {st['head_peak'] * 100:.2f} cm ({st['head_peak'] / stander['head_peak']:.2f}) "
            f"| {st['head_forward'] * 100:.1f} cm, {st['head_back'] * 100:.1f} cm "
            f"| {ap_['head_peak'] * 100:.2f} cm | {m['standing thrown']['head_peak'] * 100:.2f} cm "
            f"| {se['head_peak'] * 100:.1f} cm ({se['head_peak'] / driver['head_peak']:.2f}) "
            f"| {held * 1000:.3f} mm | {turn:.3f} deg | {mesh * 1000:.4f} mm |"
        )
        print(rows[-1], flush=True)
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
