"""How long mapping a big rig takes: rig_mapping.detect() on rigs of several hundred bones.

    .venv/bin/python scripts/bench_mapping.py [--repeats 5]

Rigs: a Daz-Genesis-8-named humanoid padded with face and finger bones to 500 bones (the
general mapper on names), the same with anonymous names (the general mapper on the shape
alone), and Blender's Rigify human metarig generated (706 bones; the exact Rigify deform
family). Prints the best of --repeats runs of each, in milliseconds (the target is 50 ms for
500 bones).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def padded(rows, total, anonymous=False):
    """Bone rows padded with chains of face bones under the head up to `total` bones."""
    out = list(rows)
    head = next(r for r in rows if r[4] == "head")
    k = 0
    while len(out) < total:
        parent = head[0]
        for j in range(5):
            name = f"face_{k}_{j}"
            h = (0.01 * (k % 7), -0.05, 1.3 + 0.001 * j)
            out.append((name, parent, h, (h[0], h[1] - 0.01, h[2]), ""))
            parent = name
            if len(out) >= total:
                break
        k += 1
    if anonymous:
        names = {r[0]: f"b{i:03d}" for i, r in enumerate(out)}
        out = [(names[n], names.get(p) if p else None, h, t, r) for n, p, h, t, r in out]
    return out


def timed(arm, repeats):
    from addon.blender import rig_mapping

    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        m = rig_mapping.detect(arm)
        best = min(best, time.perf_counter() - t0)
    return best * 1000, m


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    import bpy
    import rigify_scene

    from tests.blender.helpers import build_armature
    from tests.blender.test_naming import SCHEMES, skeleton

    print(f"Blender {bpy.app.version_string}; best of {args.repeats}, ms")
    for label, anonymous in (("Daz Genesis 8 names", False), ("anonymous names", True)):
        bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
        rows = padded(skeleton(SCHEMES["daz_genesis8"]), 500, anonymous)
        arm = build_armature("rig", [(n, p, h, t, False) for n, p, h, t, _r in rows])
        ms, m = timed(arm, args.repeats)
        print(
            f"  {len(arm.data.bones)} bones, {label}: {ms:7.2f} ms ({m.family}, "
            f"{sum(1 for r in m.roles if r)} simulated)"
        )
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    rig = rigify_scene.generate_rig()
    ms, m = timed(rig, args.repeats)
    print(
        f"  {len(rig.data.bones)} bones, generated Rigify rig: {ms:7.2f} ms ({m.family}, "
        f"{sum(1 for r in m.roles if r)} simulated)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
