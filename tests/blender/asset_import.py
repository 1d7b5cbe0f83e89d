"""Runs inside Blender (the `bpy` wheel's Python): imports a USD stage with Blender's own USD
importer and writes, as JSON, what it made of every mesh: its name, its UV maps (names and the
UV of every loop), its material slots (material names) and its evaluated vertices at the frame
asked for, in Blender's world space (the importer's own up-axis and unit conversion included: two
stages imported alike compare directly).

    python asset_import.py STAGE OUT.json FRAME

Blender's USD support is inside Blender; this script imports nothing of skelcache and no pxr.
"""

import json
import sys

import bpy
import numpy as np


def main(stage: str, out: str, frame: float) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.usd_import(filepath=stage)
    scene = bpy.context.scene
    scene.frame_set(int(round(frame)), subframe=float(frame - int(round(frame))) if frame != round(frame) else 0.0)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    meshes = {}
    for obj in bpy.data.objects:
        if obj.type != "MESH":
            continue
        evaluated = obj.evaluated_get(depsgraph)
        mesh = evaluated.to_mesh()
        co = np.empty(3 * len(mesh.vertices), dtype=np.float64)
        mesh.vertices.foreach_get("co", co)
        to_world = np.asarray(evaluated.matrix_world, dtype=np.float64)
        uv_maps = {}
        for layer in mesh.uv_layers:
            uv = np.empty(2 * len(layer.data), dtype=np.float64)
            layer.data.foreach_get("uv", uv)
            uv_maps[layer.name] = uv.reshape(-1, 2).tolist()
        meshes[obj.name] = {
            "uv_maps": uv_maps,
            "materials": [slot.material.name if slot.material else None for slot in obj.material_slots],
            # The size of every image a material's nodes read: a texture that loaded has pixels.
            "textures": sorted({tuple(node.image.size) for slot in obj.material_slots if slot.material and slot.material.node_tree
                                for node in slot.material.node_tree.nodes if node.type == "TEX_IMAGE" and node.image}),
            "points": (co.reshape(-1, 3) @ to_world[:3, :3].T + to_world[:3, 3]).tolist(),
            "armature": any(m.type == "ARMATURE" for m in obj.modifiers),
        }
        evaluated.to_mesh_clear()
    with open(out, "w") as f:
        json.dump(meshes, f)


if __name__ == "__main__":
    args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    main(args[0], args[1], float(args[2]))
