"""Bake every sample and render check frames; compare them with the reference images.

    .venv/bin/python scripts/render_check.py [--only NAME] [--set FIELD=VALUE] [--update]

Each sample of blend_samples/samples.json is baked shot by shot with its preset (plus any
--set overrides), and its check frames are rendered with Workbench at 320x240 into
out/render_check/. Each image is compared with blend_samples/references/ using OpenImageIO,
with the thresholds of Blender's own render tests: a pixel fails when a channel differs by more
than 0.016, and an image fails when more than 1 % of its pixels fail. A failed image gets a
diff image beside it (the difference, amplified). --update writes the renders as the new
references instead of comparing. Exit 1 if any image failed.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

SAMPLES = os.path.join(ROOT, "blend_samples")
REFERENCES = os.path.join(SAMPLES, "references")
FAIL_PIXEL = 0.016
FAIL_PERCENT = 1.0
SIZE = (320, 240)


def load_manifest():
    with open(os.path.join(SAMPLES, "samples.json")) as fh:
        return json.load(fh)


def bake_sample(name, info, sets=(), colliders=True):
    """Open a sample and bake all its shots in place (in memory), each rider with its saved
    colliders (colliders=False: none); returns the reports."""
    import bpy

    from addon.blender import properties, request
    from addon.blender.bake import Rider, bake
    from addon.cli.options import build_settings

    own = not hasattr(bpy.types.Object, "ridealong")
    if own:
        properties.register()  # the riders' saved colliders
    try:
        bpy.ops.wm.open_mainfile(filepath=os.path.join(SAMPLES, info["file"]))
        reports = []
        for shot in info["shots"]:
            settings = build_settings(shot["preset"], list(shot.get("set", [])) + list(sets))
            arm = bpy.data.objects[shot["armature"]]
            shapes = request.colliders_of(arm) if colliders else ()
            rider = Rider(
                arm, bpy.data.objects[shot["vehicle"]], settings, colliders=shapes, loop=bool(shot.get("loop"))
            )
            reports.append(bake(bpy.context.scene, rider)[0])
    finally:
        if own:
            properties.unregister()
    return reports


def render_frames(name, frames, out_dir):
    import bpy

    scene = bpy.context.scene
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x, scene.render.resolution_y = SIZE
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    paths = []
    for f in frames:
        scene.frame_set(f)
        scene.render.filepath = os.path.join(out_dir, f"{name}_{f:04d}.png")
        bpy.ops.render.render(write_still=True)
        paths.append(scene.render.filepath)
    return paths


def compare(path, ref):
    """(failed, share of failing pixels in %, max error); writes a diff image on failure."""
    import OpenImageIO as oiio

    a, b = oiio.ImageBuf(path), oiio.ImageBuf(ref)
    if a.spec().width != b.spec().width or a.spec().height != b.spec().height:
        return True, 100.0, 1.0
    res = oiio.ImageBufAlgo.compare(a, b, FAIL_PIXEL, FAIL_PIXEL)
    pixels = a.spec().width * a.spec().height
    share = 100.0 * res.nfail / pixels
    failed = share > FAIL_PERCENT
    if failed:
        diff = oiio.ImageBufAlgo.absdiff(a, b)
        diff = oiio.ImageBufAlgo.mul(diff, 4.0)
        diff.write(path[:-4] + "_diff.png")
    return failed, share, res.maxerror


def run(only=None, sets=(), update=False, out_dir=None, log=print):
    """Bake, render and compare (or update); returns {image name: (failed, %, max error)}."""
    out_dir = out_dir or os.path.join(ROOT, "out", "render_check")
    os.makedirs(out_dir, exist_ok=True)
    os.makedirs(REFERENCES, exist_ok=True)
    results = {}
    for name, info in load_manifest().items():
        if only and name not in only:
            continue
        bake_sample(name, info, sets)
        for path in render_frames(name, info["check_frames"], out_dir):
            base = os.path.basename(path)
            ref = os.path.join(REFERENCES, base)
            if update:
                import shutil

                shutil.copyfile(path, ref)
                log(f"updated {base}")
                continue
            if not os.path.exists(ref):
                results[base] = (True, 100.0, 1.0)
                log(f"FAIL {base}: no reference (run with --update)")
                continue
            results[base] = compare(path, ref)
            failed, share, maxerr = results[base]
            log(f"{'FAIL' if failed else 'ok  '} {base}: {share:.2f} % of pixels off (max error {maxerr:.3f})")
    return results


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", action="append", help="check only this sample (repeatable)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="FIELD=VALUE")
    ap.add_argument("--update", action="store_true", help="write the renders as the new references")
    ap.add_argument("--out", default=None, help="where renders go (default out/render_check)")
    args = ap.parse_args(argv)
    results = run(args.only, args.sets, args.update, args.out)
    failed = [k for k, v in results.items() if v[0]]
    if not args.update:
        print(f"{len(results) - len(failed)} passed, {len(failed)} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
