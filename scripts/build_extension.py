"""Build the installable extension zip from addon/ with Blender's own extension tool, and
validate it.

    .venv/bin/python scripts/build_extension.py [--output-dir out]

Uses `blender_ext.py` shipped inside the bpy wheel (or set BLENDER to a Blender binary to use
`blender --command extension build`). Prints the zip's path.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def extension_tool() -> list:
    binary = os.environ.get("BLENDER")
    if binary:
        return [binary, "--factory-startup", "--command", "extension"]
    import bpy

    tool = os.path.join(bpy.utils.system_resource("SCRIPTS"), "addons_core", "bl_pkg", "cli", "blender_ext.py")
    if not os.path.isfile(tool):
        sys.exit(f"build_extension.py: error: Blender's extension tool is not at {tool}")
    return [sys.executable, tool]


def manifest_version() -> tuple:
    import tomllib

    with open(os.path.join(ROOT, "addon", "blender_manifest.toml"), "rb") as fh:
        m = tomllib.load(fh)
    return m["id"], m["version"]


def build(output_dir: str) -> str:
    os.makedirs(output_dir, exist_ok=True)
    ext_id, version = manifest_version()
    out = os.path.join(os.path.abspath(output_dir), f"{ext_id}-{version}.zip")
    tool = extension_tool()
    subprocess.run(
        tool + ["build", "--source-dir", os.path.join(ROOT, "addon"), "--output-filepath", out],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    subprocess.run(tool + ["validate", out], check=True, stdout=subprocess.DEVNULL)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--output-dir", default=os.path.join(ROOT, "out"))
    args = ap.parse_args(argv)
    try:
        print(build(args.output_dir))
    except subprocess.CalledProcessError as e:
        print(f"build_extension.py: error: the extension tool failed ({e.returncode})", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
