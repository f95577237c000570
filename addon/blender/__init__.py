"""The Blender layer: the only package that imports bpy."""

from . import operators, panels, properties

_MODULES = (properties, operators, panels)


def register():
    for m in _MODULES:
        m.register()


def unregister():
    for m in reversed(_MODULES):
        m.unregister()
