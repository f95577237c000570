"""Bake a rider's secondary motion from the command line (the checkout's entry point; the
command line itself is addon/cli.py, which the installed extension also registers as Blender's
`blender -b --command ridealong ...`).

With the bpy module:
    .venv/bin/python scripts/bake.py IN.blend --armature NAME --vehicle NAME --output OUT.blend
With a Blender binary:
    PYTHONPATH=CHECKOUT blender -b --python-use-system-env IN.blend --python scripts/bake.py -- --armature NAME ...

`--help` lists the options; addon/cli.py's docstring says what each does and how a batch
manifest is written.
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from addon import cli  # noqa: E402
from addon.cli import *  # noqa: E402, F403 - the command line's names, for the scripts that import bake

cli.SCRIPT = os.path.abspath(__file__)

if __name__ == "__main__":
    sys.exit(cli.main())
