"""Ridealong: physically plausible secondary motion for riders of vehicles, baked as keys.

Only register()/unregister() live here. The Blender layer is imported inside them so that
`import addon.solver` works in plain Python without bpy.
"""


def register():
    from .blender import register as _register

    _register()


def unregister():
    from .blender import unregister as _unregister

    _unregister()
