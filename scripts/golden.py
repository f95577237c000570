"""Golden results: save the solver's outputs and every sample's baked keys, or compare with them.

    .venv/bin/python scripts/golden.py save out/golden.npz      # before a change
    .venv/bin/python scripts/golden.py compare out/golden.npz   # after it: bit for bit

What is saved: the Result arrays (positions, goals, pose, rotation, location, scale) of the
synthetic riders in a few shots (braking, a crash, a slope, standing), and the keys of every
curve of every baked action of every sample in blend_samples/ with its preset, baked without
colliders ("colliders" as the third argument: the samples with their saved colliders only). A
refactoring must leave all of them bit-identical; compare prints each array that differs and by how much,
and exits 1 if any does.
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def solver_arrays() -> dict:
    from addon.solver import Settings, preset, simulate
    from devkit import synthetic as syn

    out = {}
    shots = {
        "braking": lambda fps: syn.braking_vehicle(fps),
        "crash": lambda fps: syn.translation_track(
            (syn.braking_distance(np.arange(int(2.5 * fps)) / fps, 13.9, 13.9 / 0.12, 1.0))[:, None] * syn.FORWARD
        ),
        "slope": lambda fps: np.stack([syn.rotation_y(0.2) @ syn.rotation_x(-0.15)] * int(2 * fps)),
    }
    riders = {
        "metarig": (syn.metarig_rider, Settings()),
        "split": (syn.split_limb_rider, Settings()),
        "mixamo": (syn.mixamo_rider, Settings()),
        "standing": (syn.standing_rider, preset("truck_bed_standing")),
    }
    for rname, (make, settings) in riders.items():
        body = make()
        for sname, vehicle in shots.items():
            for fps in (24.0, 60.0):
                veh = vehicle(fps)
                r = simulate(body, settings, syn.static_inputs(body, veh), fps)
                for field in ("positions", "goals", "pose", "rotation", "location", "scale"):
                    out[f"solver/{rname}/{sname}/{fps:g}/{field}"] = getattr(r, field)
    return out


def sample_keys(colliders=False) -> dict:
    import bpy
    import render_check

    from addon.blender import keys
    from addon.blender.bake import BAKED_TAG

    out = {}
    manifest = render_check.load_manifest()
    for name, info in manifest.items():
        render_check.bake_sample(name, info, colliders=colliders)
        for action in sorted((a for a in bpy.data.actions if a.get(BAKED_TAG)), key=lambda a: a.name):
            for fc in keys.fcurves_of(action):
                out[f"sample/{name}/{action.name}/{fc.data_path}/{fc.array_index}"] = keys.curve_keys(fc)
    return out


def collect(which) -> dict:
    data = {}
    if which in ("all", "solver"):
        data.update(solver_arrays())
    if which in ("all", "samples"):
        data.update(sample_keys())
    if which == "colliders":
        data.update(sample_keys(colliders=True))
    return data


def main(argv) -> int:
    if len(argv) < 3 or argv[1] not in ("save", "compare"):
        print(__doc__)
        return 2
    which = argv[3] if len(argv) > 3 else "all"
    data = collect(which)
    path = argv[2]
    if argv[1] == "save":
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        np.savez_compressed(path, **data)
        print(f"saved {len(data)} arrays to {path}")
        return 0
    old = np.load(path)
    names = sorted(set(old.files) | set(data))
    bad = []
    for n in names:
        if n not in old.files or n not in data:
            bad.append((n, "missing " + ("before" if n not in old.files else "after")))
        elif old[n].shape != data[n].shape:
            bad.append((n, f"shape {old[n].shape} -> {data[n].shape}"))
        elif not np.array_equal(old[n], data[n]):
            bad.append((n, f"max difference {np.abs(old[n] - data[n]).max():.3g}"))
    for n, why in bad:
        print(f"DIFFERS {n}: {why}")
    print(json.dumps({"compared": len(names), "differ": len(bad)}))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
