"""skelcache for Blender: File > Import > skelcache rig opens a rig stage (Blender's own USD
importer, plus the stage's detail model); the armature's skelcache panel turns on live detail (the
model predicts the detail shape keys from the pose on every frame change and pose edit) and bakes
the edited action back (an override layer over the stage, then `skelcache bake`)."""

import bpy

from . import live, operators, ui

_CLASSES = operators.CLASSES + ui.CLASSES


def register():
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    ui.register_properties()
    bpy.types.TOPBAR_MT_file_import.append(ui.menu_import)
    live.register()


def unregister():
    live.unregister()
    bpy.types.TOPBAR_MT_file_import.remove(ui.menu_import)
    ui.unregister_properties()
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
