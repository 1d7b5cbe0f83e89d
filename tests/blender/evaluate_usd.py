"""Runs inside Blender (the `bpy` wheel's Python): imports a USD stage with Blender's own USD
importer and writes Blender's evaluated mesh at the frames asked for, in the stage's coordinates.

    python evaluate_usd.py STAGE OUT.npz FRAME [FRAME ...]

OUT.npz holds `points` (frames, vertices, 3) float64 (the mesh after shape keys and the armature
modifier, as Blender draws it, with the importer's up-axis rotation of the root undone), `frames`,
and `shape_keys` (frames, keys) with the value of each shape key (after Blender's clamping to its
slider range) and `slider` (keys, 2) with each key's slider range. Blender's USD support is inside
Blender; this script imports nothing of skelcache and no pxr.
"""

import sys

import bpy
import numpy as np


def stage_points(body, root) -> np.ndarray:
    """`body`'s evaluated mesh (V, 3) float64 in the stage's coordinates, as Blender draws it now."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = body.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    co = np.empty(3 * len(mesh.vertices), dtype=np.float64)
    mesh.vertices.foreach_get("co", co)
    evaluated.to_mesh_clear()
    # Into the stage's own axes: undo the root's transform (the importer's Y-up to Z-up turn).
    to_stage = np.asarray(root.matrix_world.inverted() @ evaluated.matrix_world, dtype=np.float64)
    return co.reshape(-1, 3) @ to_stage[:3, :3].T + to_stage[:3, 3]


def main(stage: str, out: str, frames: list[float]) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.usd_import(filepath=stage)
    meshes = [o for o in bpy.data.objects if o.type == "MESH" and any(m.type == "ARMATURE" for m in o.modifiers)]
    if len(meshes) != 1:
        raise SystemExit(f"{stage}: Blender imported {len(meshes)} skinned meshes, expected 1")
    body = meshes[0]
    root = body
    while root.parent is not None:
        root = root.parent
    scene = bpy.context.scene
    keys = body.data.shape_keys.key_blocks[1:] if body.data.shape_keys else []
    points, values = [], []
    for frame in frames:
        scene.frame_set(int(round(frame)))
        points.append(stage_points(body, root))
        values.append([k.value for k in keys])
    slider = np.asarray([[k.slider_min, k.slider_max] for k in keys], dtype=np.float64).reshape(-1, 2)
    np.savez(out, points=np.stack(points), frames=np.asarray(frames), shape_keys=np.asarray(values, dtype=np.float64), slider=slider)


if __name__ == "__main__":
    args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    main(args[0], args[1], [float(f) for f in args[2:]])
