"""Runs inside Blender (the bpy wheel's Python) for bench/blender_live.py: installs the built
extension, imports a rig stage with it, and times live detail frame by frame.

    python blender_live_session.py EXTENSION.zip SKELCACHE STAGE OUT.json

OUT.json: per frame, milliseconds of the add-on's live update alone (reading the pose and the
action's look-back, predicting, setting the shape keys), and of a whole frame change (Blender's
animation and depsgraph evaluation, the mesh with its shape keys and armature) with live detail
off and on."""

import json
import statistics
import sys
import time

import bpy


def frame_change_ms(scene, body, frames) -> list:
    out = []
    for f in frames:
        start = time.perf_counter()
        scene.frame_set(f)
        # Evaluate the mesh as a viewport would draw it.
        body.evaluated_get(bpy.context.evaluated_depsgraph_get()).data.vertices[0].co
        out.append(1e3 * (time.perf_counter() - start))
    return out


def main(extension, command, stage, out) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.extensions.package_install_files(filepath=extension, repo="user_default", enable_on_install=True)
    bpy.context.preferences.addons["bl_ext.user_default.skelcache"].preferences.command = command
    bpy.ops.skelcache.import_rig(filepath=stage)
    live = __import__("bl_ext.user_default.skelcache.live", fromlist=["live"])
    armature = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    body = armature["skelcache_mesh"]
    scene = bpy.context.scene
    frames = list(range(scene.frame_start + 1, scene.frame_end + 1, 3))
    off = frame_change_ms(scene, body, frames)
    armature.skelcache_live = True
    on = frame_change_ms(scene, body, frames)
    update = []
    for f in frames:
        scene.frame_set(f)
        start = time.perf_counter()
        live.apply(armature)
        update.append(1e3 * (time.perf_counter() - start))
    json.dump({
        "vertices": len(body.data.vertices),
        "shape_keys": len(body.data.shape_keys.key_blocks) - 1,
        "model": armature["skelcache"]["model_type"],
        "frames": len(frames),
        "update_ms": statistics.median(update),
        "update_ms_max": max(update),
        "frame_off_ms": statistics.median(off),
        "frame_on_ms": statistics.median(on),
    }, open(out, "w"))


if __name__ == "__main__":
    main(*sys.argv[-4:])
