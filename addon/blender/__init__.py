"""The Blender layer: the only package that imports bpy."""

from . import operators, panels, preview, properties

_MODULES = (properties, preview, operators, panels)


def register():
    for m in _MODULES:
        m.register()


def unregister():
    for m in reversed(_MODULES):
        m.unregister()
