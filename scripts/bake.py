"""Bake a rider's secondary motion from the command line (the checkout's entry point; the
command line itself is the package addon/cli, which the installed extension also registers as
Blender's `blender -b --command ridealong ...`).

With the bpy module, the options alone or a subcommand (bake, detect, batch, shot, gather,
settings, presets) first:
    .venv/bin/python scripts/bake.py IN.blend --armature NAME --vehicle NAME --output OUT.blend
    .venv/bin/python scripts/bake.py detect IN.blend --armature NAME
With a Blender binary:
    PYTHONPATH=CHECKOUT blender -b --python-use-system-env IN.blend --python scripts/bake.py -- --armature NAME ...

`--help` (or SUBCOMMAND --help) lists the options; addon/cli/__init__.py's docstring says what
each does, addon/cli/manifest.py how a batch manifest is written.
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from addon.cli import Manifest, build_settings, main  # noqa: E402, F401 - what the scripts import
from addon.cli.errors import NAMES, CliError  # noqa: E402, F401

NAMES.script = os.path.abspath(__file__)

if __name__ == "__main__":
    sys.exit(main())
