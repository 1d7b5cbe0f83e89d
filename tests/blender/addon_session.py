"""Runs inside Blender (the `bpy` wheel's Python): installs the built skelcache extension, imports a
rig stage with it and edits the animation as an artist would, then records what Blender shows.

    python addon_session.py JOB.json

JOB.json: {"extension": zip, "command": the skelcache console script, "stage": rig stage,
"cases": [case, ...], ...} (run it with BLENDER_USER_RESOURCES set to a folder of the test's: the
extension installs there); a case: {"name", "out" (npz),
"layer" (.usda), "baked" (point cache), "check_frames", and edits: "rotate" {"joint", "axis",
"degrees", "frames": [a, b]} (a rotation about the joint's head in armature space, keyed on every
frame a..b, as R in pose mode does it), "move" {"joint", "factor"} (edit mode: the bone from the
joint's parent to the joint made `factor` times longer, the joint's bone and its children moved
with it), "retime" {"factor", "fps"} (the action's keys scaled about its first frame, the scene's
rate changed), "pose" {"joint", "axis", "degrees", "frame"} (the bone turned at that frame and
not keyed; the case's frames are read without a frame change)}. Edits apply in the order move,
rotate, retime, pose. Then `refusals`: a pose edit undone (at job's "undo_frame"), an armature in
rest position and a stage moved on disk (job's "moved_stage"; "refusals": a JSON of what was seen).

Each case's npz: `frames`, `weights` (frames, shapes 1..k) the live shape-key values, `confidence`,
`points` (frames, vertices, 3) Blender's evaluated mesh in the stage's coordinates, `report`s."""

import json
import math
import os
import sys

import bpy
import numpy as np

from evaluate_usd import stage_points  # this folder is the script's: sys.path[0]


def install(extension: str) -> str:
    bpy.ops.extensions.package_install_files(filepath=extension, repo="user_default", enable_on_install=True)
    package = "bl_ext.user_default.skelcache"
    if package not in bpy.context.preferences.addons:
        raise SystemExit(f"{extension}: installed, but the add-on {package} is not enabled")
    return package


def pose_matrix(armature, joint: str) -> np.ndarray:
    evaluated = armature.evaluated_get(bpy.context.evaluated_depsgraph_get())
    return np.array(evaluated.pose.bones[joint].matrix, dtype=np.float64)


def move_joint(armature, joint: str, factor: float) -> list:
    """Edit mode: the joint's bone and its children moved so that the offset from the parent's head
    grows `factor` times; returns that move (armature space)."""
    bpy.context.view_layer.objects.active = armature
    bpy.ops.object.mode_set(mode="EDIT")
    bones = armature.data.edit_bones
    bone = bones[joint]
    delta = (factor - 1.0) * (bone.head - bone.parent.head)
    for b in [bone, *bone.children_recursive]:
        b.head += delta
        b.tail += delta
    bpy.ops.object.mode_set(mode="OBJECT")
    return list(delta)


def rotate_bone(armature, joint: str, axis, degrees: float) -> None:
    """The bone turned about its head, in armature space (R in pose mode)."""
    from mathutils import Matrix

    turn = np.array(Matrix.Rotation(math.radians(degrees), 3, axis), dtype=np.float64)
    m = pose_matrix(armature, joint)
    about = np.eye(4)
    about[:3, :3] = turn
    about[:3, 3] = m[:3, 3] - turn @ m[:3, 3]
    armature.pose.bones[joint].matrix = Matrix((about @ m).tolist())


def rotate_joint(armature, scene, joint: str, axis, degrees: float, frames) -> None:
    bone = armature.pose.bones[joint]
    for f in range(frames[0], frames[1] + 1):
        scene.frame_set(f)
        rotate_bone(armature, joint, axis, degrees)
        bpy.context.view_layer.update()
        bone.keyframe_insert("rotation_quaternion", frame=f)
        bone.keyframe_insert("location", frame=f)


def retime(armature, scene, factor: float, fps: float) -> None:
    from bpy_extras import anim_utils

    data = armature.animation_data
    bag = anim_utils.action_get_channelbag_for_slot(data.action, data.action_slot)
    first = min(k.co.x for fc in bag.fcurves for k in fc.keyframe_points)
    for fcurve in bag.fcurves:
        for key in fcurve.keyframe_points:
            for point in (key.co, key.handle_left, key.handle_right):
                point.x = first + (point.x - first) * factor
        fcurve.update()
    scene.render.fps, scene.render.fps_base = int(fps), 1.0
    scene.frame_end = int(math.floor(first + (scene.frame_end - first) * factor))


class TextLayout:
    """A stand-in for Blender's UILayout, which exists only with a window: what a panel's draw()
    puts in it, as lines of text."""

    def __init__(self, lines=None):
        self.lines = [] if lines is None else lines

    def column(self, **_):
        return self

    def row(self, **_):
        return self

    def label(self, text="", icon="NONE"):
        self.lines.append(f"{icon}: {text}" if icon != "NONE" else text)

    def prop(self, data, name, text=None, **_):
        self.lines.append(f"[{text or name}: {getattr(data, name)}]")

    def operator(self, idname, **_):
        self.lines.append(f"<{idname}>")


def panel_text(armature) -> list:
    from types import SimpleNamespace

    panel = next(c for c in bpy.types.Panel.__subclasses__() if c.__name__ == "SKELCACHE_PT_armature")
    bpy.context.view_layer.objects.active = armature
    layout = TextLayout()
    if panel.poll(bpy.context):
        panel.draw(SimpleNamespace(layout=layout), bpy.context)
    return layout.lines


def run_case(case: dict, stage: str) -> None:
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    result = bpy.ops.skelcache.import_rig(filepath=stage)
    assert "FINISHED" in result, result
    armature = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    body = armature["skelcache_mesh"]
    root = armature
    while root.parent is not None:
        root = root.parent
    bpy.context.view_layer.objects.active = armature
    record = {}
    if "move" in case:
        record["delta"] = move_joint(armature, case["move"]["joint"], case["move"]["factor"])
    if "rotate" in case:
        r = case["rotate"]
        rotate_joint(armature, scene, r["joint"], r["axis"], r["degrees"], r["frames"])
    if "retime" in case:
        retime(armature, scene, case["retime"]["factor"], case["retime"]["fps"])
    armature.skelcache_live = True
    from importlib import import_module
    if "pose" in case:
        # Posed at the current frame and not keyed: the depsgraph handler follows the edit.
        p = case["pose"]
        scene.frame_set(p["frame"])
        rotate_bone(armature, p["joint"], p["axis"], p["degrees"])
        bpy.context.view_layer.update()

    live = import_module("bl_ext.user_default.skelcache.live")
    blocks = body.data.shape_keys.key_blocks
    names = list(body["skelcache_model"]["shapes"])
    weights, confidence, points = [], [], []
    for f in case["check_frames"]:
        if "pose" not in case:
            scene.frame_set(f)
        weights.append([blocks[n].value for n in names])
        confidence.append(live.last_prediction[armature.name]["confidence"])
        points.append(stage_points(body, root))
    record["panel"] = panel_text(armature)
    result = bpy.ops.skelcache.bake(layer_path=case["layer"], filepath=case["baked"])
    assert "FINISHED" in result, result
    np.savez(case["out"], frames=np.asarray(case["check_frames"]), weights=np.asarray(weights, dtype=np.float64),
             confidence=np.asarray(confidence), points=np.stack(points), **{k: np.asarray(v) for k, v in record.items()})


def refusals(job: dict) -> None:
    """Undo of a pose edit, the blend file saved and opened again, and what the add-on says to an armature left in rest position and to a
    stage moved on disk."""
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.skelcache.import_rig(filepath=job["moved_stage"])
    armature = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    bpy.context.view_layer.objects.active = armature
    messages = {}

    def refused(key, operator, **kwargs):
        try:
            operator(**kwargs)
            messages[key] = None
        except RuntimeError as e:
            messages[key] = str(e)

    # Undo: a pose edit taken back takes its detail back with it.
    armature.skelcache_live = True
    scene = bpy.context.scene
    scene.frame_set(job["undo_frame"])
    bpy.ops.ed.undo_push(message="before the edit")
    rotate_bone(armature, "l_knee", "X", 30.0)
    bpy.context.view_layer.update()
    bpy.ops.ed.undo_push(message="the edit")
    body = armature["skelcache_mesh"]
    names = list(body["skelcache_model"]["shapes"])
    messages["edited"] = [body.data.shape_keys.key_blocks[n].value for n in names]
    bpy.ops.ed.undo()
    armature = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    body = armature["skelcache_mesh"]
    messages["undone"] = [body.data.shape_keys.key_blocks[n].value for n in names]
    # Saved and opened again: the blend file holds the model, live detail picks up where it was.
    folder = os.path.dirname(job["moved_stage"])
    blend = os.path.join(os.path.dirname(folder), "saved.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    bpy.ops.wm.open_mainfile(filepath=blend)
    bpy.context.scene.frame_set(job["undo_frame"] + 1)
    bpy.context.scene.frame_set(job["undo_frame"])
    armature = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    body = armature["skelcache_mesh"]
    messages["reopened"] = [body.data.shape_keys.key_blocks[n].value for n in names]
    armature.skelcache_live = False
    bpy.context.view_layer.objects.active = armature
    # A constraint moves a bone beyond its channels: the panel says live detail does not follow it.
    armature.pose.bones["l_elbow"].constraints.new("COPY_ROTATION")
    messages["constrained_panel"] = panel_text(armature)
    armature.data.pose_position = "REST"
    refused("rest", bpy.ops.skelcache.write_layer, filepath=os.path.join(folder, "rest.usda"))
    armature.data.pose_position = "POSE"
    os.rename(job["moved_stage"], job["moved_stage"] + ".moved")
    refused("moved", bpy.ops.skelcache.bake, layer_path=os.path.join(folder, "moved.usda"), filepath=os.path.join(folder, "moved.pc2"))
    # The model is in the blend file: live detail goes on without the stage.
    armature.skelcache_live = True
    bpy.context.scene.frame_set(3)
    live = __import__("bl_ext.user_default.skelcache.live", fromlist=["live"])
    messages["live_after_move"] = live.last_prediction[armature.name].get("confidence")
    messages["live_error"] = live.last_prediction[armature.name].get("error")
    messages["files"] = sorted(os.listdir(folder))
    json.dump(messages, open(job["refusals"], "w"))


def main(job_path: str) -> None:
    job = json.load(open(job_path))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    package = install(job["extension"])
    bpy.context.preferences.addons[package].preferences.command = job["command"]
    for case in job["cases"]:
        run_case(case, job["stage"])
    if "moved_stage" in job:
        refusals(job)


if __name__ == "__main__":
    main(sys.argv[-1])
