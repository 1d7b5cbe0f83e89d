"""Runs inside Blender (the `bpy` wheel's Python): installs the built skelcache extension, imports a
rig stage with it and edits the animation as an artist would, then records what Blender shows.

    python addon_session.py JOB.json

JOB.json: {"extension": zip, "command": the skelcache console script, "stage": rig stage,
"user": a folder for Blender's user resources, "cases": [case, ...]}; a case: {"name", "out" (npz),
"layer" (.usda), "baked" (point cache), "check_frames", and edits: "rotate" {"joint", "axis",
"degrees", "frames": [a, b]} (a rotation about the joint's head in armature space, keyed on every
frame a..b, as R in pose mode does it), "move" {"joint", "factor"} (edit mode: the bone from the
joint's parent to the joint made `factor` times longer, the joint's bone and its children moved
with it), "retime" {"factor", "fps"} (the action's keys scaled about its first frame, the scene's
rate changed)}. Edits apply in the order move, rotate, retime.

Each case's npz: `frames`, `weights` (frames, shapes 1..k) the live shape-key values, `confidence`,
`points` (frames, vertices, 3) Blender's evaluated mesh in the stage's coordinates, `report`s."""

import json
import math
import sys

import bpy
import numpy as np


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


def rotate_joint(armature, scene, joint: str, axis, degrees: float, frames) -> None:
    from mathutils import Matrix

    turn = np.array(Matrix.Rotation(math.radians(degrees), 4, axis), dtype=np.float64)
    bone = armature.pose.bones[joint]
    for f in range(frames[0], frames[1] + 1):
        scene.frame_set(f)
        m = pose_matrix(armature, joint)
        head = m[:3, 3].copy()
        about = np.eye(4)
        about[:3, :3] = turn[:3, :3]
        about[:3, 3] = head - turn[:3, :3] @ head
        bone.matrix = Matrix((about @ m).tolist())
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


def stage_points(body, root) -> np.ndarray:
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = body.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    co = np.empty(3 * len(mesh.vertices), dtype=np.float64)
    mesh.vertices.foreach_get("co", co)
    evaluated.to_mesh_clear()
    # Into the stage's own axes: undo the root's transform (the importer's Y-up to Z-up turn).
    to_stage = np.asarray(root.matrix_world.inverted() @ evaluated.matrix_world, dtype=np.float64)
    return co.reshape(-1, 3) @ to_stage[:3, :3].T + to_stage[:3, 3]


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

    live = import_module("bl_ext.user_default.skelcache.live")
    blocks = body.data.shape_keys.key_blocks
    names = list(body["skelcache_model"]["shapes"])
    weights, confidence, points = [], [], []
    for f in case["check_frames"]:
        scene.frame_set(f)
        weights.append([blocks[n].value for n in names])
        confidence.append(live.last_prediction[armature.name]["confidence"])
        points.append(stage_points(body, root))
    result = bpy.ops.skelcache.bake(layer_path=case["layer"], filepath=case["baked"])
    assert "FINISHED" in result, result
    np.savez(case["out"], frames=np.asarray(case["check_frames"]), weights=np.asarray(weights, dtype=np.float64),
             confidence=np.asarray(confidence), points=np.stack(points), **{k: np.asarray(v) for k, v in record.items()})


def main(job_path: str) -> None:
    job = json.load(open(job_path))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    package = install(job["extension"])
    bpy.context.preferences.addons[package].preferences.command = job["command"]
    for case in job["cases"]:
        run_case(case, job["stage"])


if __name__ == "__main__":
    main(sys.argv[-1])
