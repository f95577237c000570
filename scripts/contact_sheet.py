"""A sample's contact sheet: every shot of it baked through the command line as samples.json
says (preset, `set`, loop), and its check frames rendered with Workbench, authored on top and
baked below, into OUT/NAME_contact_sheet.png.

    .venv/bin/python scripts/contact_sheet.py NAME [--out out]
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import bake as bake_cli
from demo import ROOT, contact_sheet


def main(argv=None) -> int:
    with open(os.path.join(ROOT, "blend_samples", "samples.json")) as fh:
        manifest = json.load(fh)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("name", choices=sorted(manifest))
    ap.add_argument("--out", default=os.path.join(ROOT, "out"))
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    info = manifest[args.name]
    src = os.path.join(ROOT, "blend_samples", info["file"])
    dst = os.path.join(args.out, f"{args.name}_baked.blend")
    for i, shot in enumerate(info["shots"]):
        code = bake_cli.main(
            ["bake.py", src if i == 0 else dst, "--armature", shot["armature"], "--vehicle", shot["vehicle"]]
            + ["--preset", shot["preset"], "--quiet"]
            + (["--output", dst] if i == 0 else ["--in-place"])
            + [a for kv in shot.get("set", []) for a in ("--set", kv)]
            + (["--loop"] if shot.get("loop") else [])
        )
        if code != 0:
            return code
    sheet = contact_sheet(src, dst, args.out, info["check_frames"], args.name)
    print(f"wrote {os.path.relpath(sheet, ROOT)}: top row authored, bottom row baked, frames {info['check_frames']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
