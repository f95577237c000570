"""Ridealong: physically plausible secondary motion for riders of vehicles, baked as keys.

Only register()/unregister() live here. The Blender layer is imported inside them so that
`import addon.solver` works in plain Python without bpy. The version is written once, in
blender_manifest.toml, and read from there.
"""

import os
import tomllib


def version() -> str:
    """The extension's version, from blender_manifest.toml."""
    with open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "blender_manifest.toml"), "rb") as fh:
        return tomllib.load(fh)["version"]


_CLI = []  # the handle of the registered command line command, while registered


def register():
    from .blender import register as _register

    _register()
    import bpy

    # `blender -b --command ridealong bake IN.blend ...` (Blender 4.2 and later).
    if hasattr(bpy.utils, "register_cli_command") and not _CLI:
        from .cli import command

        _CLI.append(bpy.utils.register_cli_command("ridealong", command))


def unregister():
    import bpy

    from .blender import unregister as _unregister

    while _CLI:
        bpy.utils.unregister_cli_command(_CLI.pop())
    _unregister()
