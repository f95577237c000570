"""The Blender layer: the only package that imports bpy. Operators and panels come later."""

_classes: list = []


def register():
    import bpy
    for cls in _classes:
        bpy.utils.register_class(cls)


def unregister():
    import bpy
    for cls in reversed(_classes):
        bpy.utils.unregister_class(cls)
