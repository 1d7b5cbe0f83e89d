"""Writing the rig stage (docs/DESIGN.md, "The rig stage"): SkelRoot, Skeleton, SkelAnimation, the
bound Mesh with its detail blend shapes (sparse where a shape moves few points), and the
detail-model prim. Matrices come in the core's column-vector convention (translation in the last
column) and are transposed into Gf's row-vector one. Joint paths come from the core
(`model::rig_stage::usd_joint_paths`), which names joints once for both sides."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .._atomic import replacing, save_layer
from .errors import UsdInputError
from .plugin import DETAIL_MODEL_LINK, DETAIL_MODEL_TYPE

if TYPE_CHECKING:
    from . import DetailModelDict, RigDict

CHARACTER = "/Character"
SKELETON = CHARACTER + "/Skeleton"
ANIMATION = SKELETON + "/Anim"
BODY = CHARACTER + "/Body"
DETAIL_MODEL = CHARACTER + "/DetailModel"


def local_transforms(world: np.ndarray, parents) -> np.ndarray:
    """Parent-relative transforms (J,4,4) from world ones, column-vector convention."""
    local = np.array(world, dtype=np.float64, copy=True)
    for j, parent in enumerate(parents):
        if parent >= 0:
            local[..., j, :, :] = np.linalg.solve(world[..., parent, :, :], world[..., j, :, :])
    return local


def _gf_matrices(matrices: np.ndarray):
    from pxr import Gf, Vt

    return Vt.Matrix4dArray([Gf.Matrix4d(m.T.tolist()) for m in matrices])


def _check_rig(rig: dict) -> None:
    v = len(rig["rest_positions"])
    j = len(rig["joint_names"])
    if np.asarray(rig["joint_indices"]).shape != np.asarray(rig["joint_weights"]).shape:
        raise UsdInputError("rig: joint_indices and joint_weights differ in shape")
    if len(rig["joint_indices"]) != v:
        raise UsdInputError(f"rig: {len(rig['joint_indices'])} weight rows for {v} points")
    if np.asarray(rig["joint_world"]).shape[1:] != (j, 4, 4):
        raise UsdInputError(f"rig: joint_world must be (frames, {j}, 4, 4)")


def write_rig_stage(path: str | Path, rig: RigDict) -> Path:
    """Writes `rig` (a `RigDict`) as a UsdSkel stage at `path`,
    usda or usdc by extension, through a temporary file renamed at the end."""
    write_rig_stage_parts(path, rig)
    return Path(path)


def write_rig_stage_parts(path: str | Path, rig: RigDict) -> dict[str, int]:
    """`write_rig_stage`, returning the bytes of the values authored per part of the stage:
    skeleton_animation, mesh_weights, blend_shapes (offsets, point indices, weights) and model
    (the payload), and the file's own size as stage."""
    from pxr import Usd

    path = Path(path)
    if path.suffix not in (".usd", ".usda", ".usdc"):
        raise UsdInputError(f"{path}: a rig stage must be .usd, .usda or .usdc")
    _check_rig(rig)
    with replacing(path, expected_bytes=_expected_bytes(rig)) as tmp:
        stage = Usd.Stage.CreateNew(str(tmp))
        parts = _author(stage, rig)
        save_layer(stage.GetRootLayer(), path)
    parts["stage"] = path.stat().st_size
    return parts


def _expected_bytes(rig: dict) -> int:
    """About the stage's size (the arrays and bytes it holds), for a failed save's retry."""
    def size(value) -> int:
        if isinstance(value, dict):
            return sum(size(v) for v in value.values())
        if isinstance(value, (bytes, bytearray, memoryview)):
            return len(value)
        if isinstance(value, np.ndarray):
            return value.nbytes
        if isinstance(value, (list, tuple)) and value and not isinstance(value[0], str):
            return sum(size(v) for v in value)
        return 0

    return size(rig)


def _author(stage, rig: dict) -> dict:
    from pxr import Gf, Sdf, UsdGeom, UsdSkel, Vt

    fps = float(rig["fps"])
    start = float(rig["start_frame"])
    world = np.asarray(rig["joint_world"], dtype=np.float64)
    frames = world.shape[0]
    parents = [int(p) for p in rig["parents"]]
    bind = np.asarray(rig["bind_transforms"], dtype=np.float64)
    paths = [str(p) for p in rig["joint_paths"]]
    if len(paths) != len(parents):
        raise UsdInputError(f"rig: {len(paths)} joint paths for {len(parents)} joints")
    joints = Vt.TokenArray(paths)

    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(start)
    stage.SetEndTimeCode(start + frames - 1)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if str(rig["up_axis"]).upper() == "Z" else UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, float(rig.get("meters_per_unit") or 1.0))

    root = UsdSkel.Root.Define(stage, CHARACTER)
    stage.SetDefaultPrim(root.GetPrim())

    skeleton = UsdSkel.Skeleton.Define(stage, SKELETON)
    skeleton.CreateJointsAttr(joints)
    skeleton.CreateBindTransformsAttr(_gf_matrices(bind))
    skeleton.CreateRestTransformsAttr(_gf_matrices(local_transforms(bind, parents)))

    anim = UsdSkel.Animation.Define(stage, ANIMATION)
    anim.CreateJointsAttr(joints)
    parts = {"skeleton_animation": 2 * bind.nbytes, "mesh_weights": 0, "blend_shapes": 0, "model": 0}
    # The time samples (and the blend shapes, below) are authored at the Sdf level in one change
    # block, so the stage recomposes once rather than after every edit. Measured on a 10k x 175 rig
    # with 910 shapes, that saved little (the write 0.45-0.49 -> 0.44-0.46 s; the first pxr import
    # is half of it), but it keeps the cost flat in the number of shapes and frames.
    samples = [anim.CreateTranslationsAttr().GetPath(), anim.CreateRotationsAttr().GetPath(), anim.CreateScalesAttr().GetPath()]
    local = local_transforms(world, parents)
    layer = stage.GetRootLayer()
    with Sdf.ChangeBlock():
        for f in range(frames):
            for attr, value in zip(samples, UsdSkel.DecomposeTransforms(_gf_matrices(local[f]))):
                layer.SetTimeSample(attr, start + f, value)
    # float3 translations, quatf rotations, half3 scales per joint and frame.
    parts["skeleton_animation"] += frames * len(paths) * (12 + 16 + 6)
    binding = UsdSkel.BindingAPI.Apply(skeleton.GetPrim())
    binding.CreateAnimationSourceRel().SetTargets([anim.GetPath()])

    rest = np.asarray(rig["rest_positions"], dtype=np.float64)
    mesh = UsdGeom.Mesh.Define(stage, BODY)
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(rest.astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.asarray(rig["face_vertex_counts"], dtype=np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.asarray(rig["face_vertex_indices"], dtype=np.int32)))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*rest.min(axis=0)), Gf.Vec3f(*rest.max(axis=0))]))
    mesh_binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    mesh_binding.CreateSkeletonRel().SetTargets([skeleton.GetPath()])
    indices = np.asarray(rig["joint_indices"], dtype=np.int32)
    weights = np.asarray(rig["joint_weights"], dtype=np.float32)
    influences = indices.shape[1]
    mesh_binding.CreateJointIndicesPrimvar(False, influences).Set(Vt.IntArray.FromNumpy(indices.reshape(-1)))
    mesh_binding.CreateJointWeightsPrimvar(False, influences).Set(Vt.FloatArray.FromNumpy(weights.reshape(-1)))
    mesh_binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
    if rig.get("skinning_method") == "dualQuaternion":
        mesh_binding.CreateSkinningMethodAttr(UsdSkel.Tokens.dualQuaternion)

    parts["mesh_weights"] = 12 * len(rest) + 4 * (len(rig["face_vertex_counts"]) + len(rig["face_vertex_indices"])) + indices.nbytes + weights.nbytes
    parts["blend_shapes"] = _author_blend_shapes(stage, rig, mesh_binding, anim, start)
    if rig.get("detail_model") is not None:
        parts["model"] = _author_detail_model(stage, rig["detail_model"], skeleton, mesh, paths, start, frames)
    return parts


def _author_blend_shapes(stage, rig, mesh_binding, anim, start) -> int:
    """The detail blend shapes and their weights; returns the bytes authored."""
    from pxr import Sdf, Vt

    offsets = rig.get("blend_shape_offsets")
    if offsets is None or len(offsets) == 0:
        return 0
    point_count = len(rig["rest_positions"])
    shapes = sparse_blend_shapes(offsets, rig.get("blend_shape_point_indices"))
    weights = np.asarray(rig["blend_shape_weights"], dtype=np.float32)
    names = [f"Detail_{k}" for k in range(len(shapes))]
    targets = []
    authored = weights.nbytes
    layer = stage.GetRootLayer()
    body = layer.GetPrimAtPath(BODY)
    weights_attr = anim.CreateBlendShapeWeightsAttr().GetPath()
    with Sdf.ChangeBlock():
        for name, (points, offset) in zip(names, shapes):
            shape = Sdf.PrimSpec(body, name, Sdf.SpecifierDef, "BlendShape")
            authored += _author_offsets(shape, points, offset, point_count)
            targets.append(shape.path)
        for f, w in enumerate(weights):
            layer.SetTimeSample(weights_attr, start + f, Vt.FloatArray.FromNumpy(w))
    mesh_binding.CreateBlendShapesAttr(Vt.TokenArray(names))
    mesh_binding.CreateBlendShapeTargetsRel().SetTargets(targets)
    anim.CreateBlendShapesAttr(Vt.TokenArray(names))
    return authored


def sparse_blend_shapes(offsets, point_indices=None) -> list:
    """(point indices, offsets) of each blend shape of a rig dict, the points it does not move left
    out: `offsets` a list of (n_k, 3) arrays with `point_indices` their points (the core's form),
    or without them one dense (B, V, 3) array."""
    if point_indices is None:
        dense = np.asarray(offsets, dtype=np.float32)
        moved = [np.flatnonzero(np.any(o != 0.0, axis=1)) for o in dense]
        return [(m.astype(np.int32), dense[k, m]) for k, m in enumerate(moved)]
    shapes = []
    for points, values in zip(point_indices, offsets):
        points, values = np.asarray(points, dtype=np.int32), np.asarray(values, dtype=np.float32).reshape(-1, 3)
        keep = np.any(values != 0.0, axis=1)
        shapes.append((points[keep], values[keep]))
    return shapes


def _author_offsets(shape, points: np.ndarray, offsets: np.ndarray, point_count: int) -> int:
    """A shape's offsets (`offsets` at `points`, the points it moves) on its BlendShape prim spec
    `shape`, sparse (pointIndices) when that is smaller: an index and an offset cost 16 bytes
    against 12 for a dense offset, so sparse pays below three quarters of the points. The core has
    already left out the offsets it drops. The attributes are UsdSkel's: uniform vector3f[]
    offsets, uniform int[] pointIndices."""
    from pxr import Sdf, Vt

    def uniform(name, type_name, value):
        Sdf.AttributeSpec(shape, name, type_name, Sdf.VariabilityUniform).default = value

    if 4 * len(points) >= 3 * point_count:
        dense = np.zeros((point_count, 3), dtype=np.float32)
        dense[points] = offsets
        uniform("offsets", Sdf.ValueTypeNames.Vector3fArray, Vt.Vec3fArray.FromNumpy(dense))
        return 12 * point_count
    if len(points) == 0:
        # An empty pointIndices means "every point"; one zero offset says "none".
        points, offsets = np.zeros(1, dtype=np.int32), np.zeros((1, 3), dtype=np.float32)
    uniform("offsets", Sdf.ValueTypeNames.Vector3fArray, Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(offsets, dtype=np.float32)))
    uniform("pointIndices", Sdf.ValueTypeNames.IntArray, Vt.IntArray.FromNumpy(np.ascontiguousarray(points, dtype=np.int32)))
    return 16 * len(points)


def _author_detail_model(stage, model: dict, skeleton, mesh, paths, start, frames) -> int:
    """The detail-model prim; returns the payload's bytes."""
    from pxr import Sdf, Vt, Gf

    prim = stage.DefinePrim(DETAIL_MODEL, DETAIL_MODEL_TYPE)

    def uniform(name, type_name, value):
        prim.CreateAttribute(name, type_name, custom=False, variability=Sdf.VariabilityUniform).Set(value)

    uniform("skelcache:modelType", Sdf.ValueTypeNames.Token, str(model.get("model_type", "none")))
    uniform("skelcache:formatVersion", Sdf.ValueTypeNames.Int, 2)
    uniform("skelcache:vertexCount", Sdf.ValueTypeNames.Int, int(model["vertex_count"]))
    uniform("skelcache:joints", Sdf.ValueTypeNames.TokenArray, Vt.TokenArray(paths))
    uniform("skelcache:basisSize", Sdf.ValueTypeNames.Int, int(model["basis_size"]))
    uniform("skelcache:weightOffset", Sdf.ValueTypeNames.DoubleArray, Vt.DoubleArray(list(map(float, model["weight_offset"]))))
    uniform("skelcache:weightScale", Sdf.ValueTypeNames.DoubleArray, Vt.DoubleArray(list(map(float, model["weight_scale"]))))
    uniform("skelcache:rotationFeature", Sdf.ValueTypeNames.Token, str(model.get("rotation_feature", "expMap")))
    uniform("skelcache:history", Sdf.ValueTypeNames.Int, int(model.get("history", 1)))
    uniform("skelcache:residualSpace", Sdf.ValueTypeNames.Token, str(model.get("residual_space", "rest")))
    first, last = model.get("training_range", (start, start + frames - 1))
    uniform("skelcache:trainingRange", Sdf.ValueTypeNames.Double2, Gf.Vec2d(float(first), float(last)))
    uniform("skelcache:trainingRmsePct", Sdf.ValueTypeNames.Double, float(model.get("training_rmse_pct", 0.0)))
    prim.CreateRelationship("skelcache:skeleton", custom=False).SetTargets([skeleton.GetPath()])
    prim.CreateRelationship("skelcache:mesh", custom=False).SetTargets([mesh.GetPath()])
    # The mesh names its model too: a model prim deleted from under its blend shapes is then found
    # out, instead of a bake keeping their authored weights.
    mesh.GetPrim().CreateRelationship(DETAIL_MODEL_LINK, custom=True).SetTargets([prim.GetPath()])
    payload = np.frombuffer(bytes(model.get("payload", b"")), dtype=np.uint8)
    uniform("skelcache:payload", Sdf.ValueTypeNames.UCharArray, Vt.UCharArray.FromNumpy(payload))
    return len(payload)


def read_detail_model(prim) -> DetailModelDict:
    """The detail-model prim's attributes as a dict, read by name so it works without the plugin."""
    def get(name, default=None):
        attr = prim.GetAttribute(name)
        value = attr.Get() if attr and attr.HasAuthoredValue() else None
        return default if value is None else value

    payload = get("skelcache:payload", [])
    return {
        "model_type": str(get("skelcache:modelType", "none")),
        "vertex_count": int(get("skelcache:vertexCount", 0)),
        "joints": [str(j) for j in get("skelcache:joints", [])],
        "basis_size": int(get("skelcache:basisSize", 0)),
        "format_version": int(get("skelcache:formatVersion", 1)),
        "weight_offset": [float(x) for x in get("skelcache:weightOffset", [])],
        "weight_scale": [float(x) for x in get("skelcache:weightScale", [])],
        "rotation_feature": str(get("skelcache:rotationFeature", "expMap")),
        "history": int(get("skelcache:history", 1)),
        "residual_space": str(get("skelcache:residualSpace", "rest")),
        "training_range": tuple(get("skelcache:trainingRange", (0.0, 0.0))),
        "training_rmse_pct": float(get("skelcache:trainingRmsePct", 0.0)),
        "payload": np.asarray(payload, dtype=np.uint8).tobytes(),
    }
