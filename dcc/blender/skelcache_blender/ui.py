"""The armature's skelcache panel (Properties > Armature), the import menu entry and the add-on's
preferences."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, StringProperty

from . import live
from .pose import unfollowed
from .operators import SKELCACHE_OT_bake, SKELCACHE_OT_import_rig, SKELCACHE_OT_write_layer


def _live_changed(armature, context):
    try:
        live.set_live(armature, armature.skelcache_live)
    except ValueError as e:
        live.last_prediction[armature.name] = {"frame": context.scene.frame_current, "confidence": None, "error": str(e)}


class SKELCACHE_PT_armature(bpy.types.Panel):
    bl_label = "skelcache"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "data"

    @classmethod
    def poll(cls, context):
        obj = context.object
        return obj is not None and obj.type == "ARMATURE" and "skelcache" in obj

    def draw(self, context):
        armature = context.object
        info = armature["skelcache"]
        column = self.layout.column()
        column.prop(armature, "skelcache_stage", text="Stage")
        column.label(text=f"Detail model: {info['model_type']}, trained on frames {info['training_range'][0]:g}-{info['training_range'][1]:g}")
        column.prop(armature, "skelcache_live", text="Live Detail", toggle=True, icon="MOD_SMOOTH")
        state = live.last_prediction.get(armature.name)
        if armature.skelcache_live and state:
            if state.get("error"):
                column.label(text=state["error"], icon="ERROR")
            else:
                confidence = state["confidence"]
                row = column.row()
                row.label(text=f"Confidence at frame {state['frame']}: {confidence:.2f}")
                if confidence < live.LOW_CONFIDENCE:
                    column.label(text="This pose leaves the training motion: the detail is extrapolated", icon="ERROR")
        for what in unfollowed(armature):
            column.label(text=f"Not followed by live detail and the edit layer: {what}", icon="INFO")
        if armature.data.pose_position == "REST":
            column.label(text="Rest Position: switch to Pose Position to bake the animation", icon="INFO")
        row = column.row(align=True)
        row.operator(SKELCACHE_OT_write_layer.bl_idname, icon="FILE")
        row.operator(SKELCACHE_OT_bake.bl_idname, icon="RENDER_ANIMATION")


class SKELCACHE_Preferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    command: StringProperty(
        name="skelcache command",
        subtype="FILE_PATH",
        description="The skelcache console script of a Python environment with usd-core (reads the detail model, bakes)",
        default="",
    )

    def draw(self, context):
        self.layout.prop(self, "command")


def menu_import(self, context):
    self.layout.operator(SKELCACHE_OT_import_rig.bl_idname, text="skelcache rig (.usd/.usda/.usdc)")


CLASSES = (SKELCACHE_PT_armature, SKELCACHE_Preferences)


def register_properties():
    bpy.types.Object.skelcache_live = BoolProperty(
        name="Live Detail", description="Predict the detail shape keys from the pose on every frame change and pose edit",
        default=False, update=_live_changed)
    bpy.types.Object.skelcache_stage = StringProperty(
        name="Rig Stage", subtype="FILE_PATH", description="The rig stage this armature was imported from (edit layers sublayer it)")


def unregister_properties():
    del bpy.types.Object.skelcache_live
    del bpy.types.Object.skelcache_stage
