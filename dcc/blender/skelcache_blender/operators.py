"""The add-on's operators: import a rig stage, write the edit layer, bake the edit."""

from __future__ import annotations

import tempfile
import time
import uuid
from pathlib import Path

import bpy
from bpy.props import StringProperty
from bpy_extras.io_utils import ImportHelper

from . import command, layer, live


def _skinned_meshes(objects, armature):
    return [o for o in objects if o.type == "MESH" and any(m.type == "ARMATURE" and m.object == armature for m in o.modifiers)]


def import_rig(context, stage: Path):
    """Blender's USD importer for the armature, mesh, weights and shape keys; then the stage's
    detail model (through `skelcache export-model`) kept on the mesh, the joints' binds and
    hierarchy on the armature, so the blend file holds all that live detail needs."""
    stage = stage.absolute()
    if not stage.is_file():
        raise ValueError(f"{stage}: no such file")
    with tempfile.TemporaryDirectory(prefix="skelcache-") as folder:
        report = command.export_model(stage, Path(folder) / "model.skdetail")
        payload = (Path(folder) / "model.skdetail").read_bytes()
    before = set(bpy.data.objects)
    result = bpy.ops.wm.usd_import(filepath=str(stage))
    if "FINISHED" not in result:
        raise ValueError(f"{stage}: Blender's USD importer failed")
    new = [o for o in bpy.data.objects if o not in before]
    armatures = [o for o in new if o.type == "ARMATURE"]
    skeleton_name = report["skeleton_path"].rsplit("/", 1)[-1]
    armatures = [a for a in armatures if a.name.startswith(skeleton_name)] or armatures
    if len(armatures) != 1:
        raise ValueError(f"{stage}: Blender's importer made {len(armatures)} armatures, expected the one of {report['skeleton_path']}")
    armature = armatures[0]
    meshes = [m for m in _skinned_meshes(new, armature) if m.data.shape_keys]
    if len(meshes) != 1:
        raise ValueError(f"{stage}: Blender's importer made {len(meshes)} meshes with shape keys skinned to {armature.name}, expected {report['mesh_path']}")
    mesh = meshes[0]
    names = report["blend_shape_names"]
    blocks = mesh.data.shape_keys.key_blocks
    missing = [n for n in names if n not in blocks]
    if missing:
        raise ValueError(f"{stage}: {mesh.name} has no shape keys {', '.join(missing[:3])} of the detail blend shapes")
    # Blender clamps a shape key to its slider (0..1 by default), `bake` does not: an edit the model
    # extrapolates shows as it bakes.
    for name in names[1:]:
        blocks[name].slider_min, blocks[name].slider_max = -10.0, 10.0
    armature["skelcache"] = {
        "joints": report["joint_names"],
        "parents": report["parents"],
        "bind": [x for m in report["bind_transforms"] for row in m for x in row],
        "animation_path": report["animation_path"],
        "up_axis": report["up_axis"],
        "meters_per_unit": report["meters_per_unit"],
        "fps": report["fps"],
        "model_type": report["model_type"],
        "training_range": report["training_range"],
    }
    armature.skelcache_stage = str(stage)
    armature["skelcache_mesh"] = mesh
    mesh["skelcache_model"] = {
        "payload": payload,
        "parents": report["parents"],
        "source": str(stage),
        "mean_shape": names[0],
        "shapes": names[1:],
    }
    mesh["skelcache_model_id"] = uuid.uuid4().hex
    # The stage's rate: Blender's importer keeps the scene's.
    scene = context.scene
    fps = float(report["fps"])
    scene.render.fps = max(1, round(fps))
    scene.render.fps_base = scene.render.fps / fps
    live.rig_link(armature)  # every joint a bone, or the reason now
    return armature, mesh, report


class SKELCACHE_OT_import_rig(bpy.types.Operator, ImportHelper):
    """Import a skelcache rig stage: armature, mesh, shape keys and its detail model"""

    bl_idname = "skelcache.import_rig"
    bl_label = "Import skelcache Rig"
    bl_options = {"REGISTER", "UNDO"}
    filename_ext = ".usd"
    filter_glob: StringProperty(default="*.usd;*.usda;*.usdc", options={"HIDDEN"})

    def execute(self, context):
        try:
            armature, mesh, report = import_rig(context, Path(self.filepath))
        except (ValueError, OSError, command.CommandError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"{Path(self.filepath).name}: {armature.name} with {len(report['joint_names'])} joints, "
                              f"{mesh.name} with the {report['model_type']} detail model of {len(report['blend_shape_names'])} shapes")
        return {"FINISHED"}


def _armature(context):
    obj = context.object
    if obj is None or obj.type != "ARMATURE" or "skelcache" not in obj:
        return None
    return obj


def _default_path(armature, suffix: str) -> str:
    stage = Path(bpy.path.abspath(armature.skelcache_stage))
    return str(stage.with_name(f"{stage.stem}_blender{suffix}"))


class SKELCACHE_OT_write_layer(bpy.types.Operator):
    """Write the edited action as a USD override layer over the rig stage (for a farm to bake)"""

    bl_idname = "skelcache.write_layer"
    bl_label = "Write Edit Layer"
    filepath: StringProperty(subtype="FILE_PATH", description="The override layer (.usda)")

    @classmethod
    def poll(cls, context):
        return _armature(context) is not None

    def invoke(self, context, event):
        if not self.filepath:
            self.filepath = _default_path(_armature(context), "_edit.usda")
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        armature = _armature(context)
        path = self.filepath or _default_path(armature, "_edit.usda")
        try:
            written = layer.write_edit_layer(armature, context.scene, bpy.path.abspath(path))
        except (ValueError, OSError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"wrote {written}")
        return {"FINISHED"}


class SKELCACHE_OT_bake(bpy.types.Operator):
    """Write the edit layer and bake it with its detail into a point cache (skelcache bake)"""

    bl_idname = "skelcache.bake"
    bl_label = "Bake Edit"
    layer_path: StringProperty(subtype="FILE_PATH", description="The override layer to write (.usda)")
    filepath: StringProperty(subtype="FILE_PATH", description="The point cache to bake into (.usdc, .abc, .pc2, .mdd, .glb, ...)")

    _process = None
    _timer = None
    _started = 0.0
    _what = "the edit"

    @classmethod
    def poll(cls, context):
        return _armature(context) is not None

    def _start(self, context):
        armature = _armature(context)
        layer_path = bpy.path.abspath(self.layer_path or _default_path(armature, "_edit.usda"))
        output = bpy.path.abspath(self.filepath or _default_path(armature, "_baked.usdc"))
        written = layer.write_edit_layer(armature, context.scene, layer_path)
        self._what = f"{len(layer.edit_frames(armature, context.scene)[0])} frames of the edit into {Path(output).name}"
        self.report({"INFO"}, f"wrote {written}; baking {output}")
        return command.start("bake", str(written), "-o", output)

    def _finished(self, context, report: dict):
        low = report.get("low_confidence") or []
        message = f"baked {report['frames']} frames of {report['vertices']} vertices into {report['output']}"
        if low:
            self.report({"WARNING"}, f"{message}; {len(low)} frames move beyond the training motion (their detail is extrapolated)")
        else:
            self.report({"INFO"}, message)

    def execute(self, context):
        try:
            self._finished(context, command.finish(self._start(context)))
        except (ValueError, OSError, command.CommandError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return {"FINISHED"}

    def invoke(self, context, event):
        # Interactive: the bake runs beside Blender, its progress in the status bar.
        try:
            self._process = self._start(context)
        except (ValueError, OSError, command.CommandError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self._started = time.monotonic()
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.25, window=context.window)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        elapsed = time.monotonic() - self._started
        context.workspace.status_text_set(f"skelcache: baking {self._what} ({elapsed:.0f} s)")
        if self._process.poll() is None:
            return {"RUNNING_MODAL"}
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        context.workspace.status_text_set(None)
        try:
            self._finished(context, command.finish(self._process))
        except command.CommandError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return {"FINISHED"}


CLASSES = (SKELCACHE_OT_import_rig, SKELCACHE_OT_write_layer, SKELCACHE_OT_bake)
