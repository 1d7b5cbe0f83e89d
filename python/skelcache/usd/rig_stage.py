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
from .asset import MESHES_REL, apply, apply_linear, relative_transform, unique_child_name
from .errors import UsdInputError
from .plugin import DETAIL_MODEL_LINK, DETAIL_MODEL_TYPE

if TYPE_CHECKING:
    from . import DetailModelDict, RigDict

CHARACTER = "/Character"
BODY = CHARACTER + "/Body"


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
        parts = _author(stage, rig, path.with_name(path.stem + "_textures"))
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


def frame_times(rig: dict, frames: int) -> list[float]:
    """The time code of each of the rig dict's `frames` frames: its "times", else one per time code
    from its start_frame."""
    times = rig.get("times")
    if times is None:
        start = float(rig["start_frame"])
        return [start + f for f in range(frames)]
    times = [float(t) for t in times]
    if len(times) != frames:
        raise UsdInputError(f"rig: {len(times)} times for {frames} frames")
    return times


class _BoundMesh:
    """A mesh the rig binds: its prim path, its run of the rig's points, and its geomBindTransform
    (row-vector 4x4: its bind-time transform into the SkelRoot's space, where the rig lives)."""

    def __init__(self, path: str, first: int, count: int, geom_bind: np.ndarray):
        self.path, self.first, self.count, self.geom_bind = path, first, count, geom_bind
        # The detail blend shapes on this mesh (_author_blend_shapes): names and prim paths.
        self.shape_names: list[str] = []
        self.shape_targets: list = []

    @property
    def points(self) -> slice:
        return slice(self.first, self.first + self.count)


def _author(stage, rig: dict, textures_dir: Path | None = None) -> dict:
    from pxr import Sdf, UsdGeom, UsdSkel, Vt

    fps = float(rig["fps"])
    world = np.asarray(rig["joint_world"], dtype=np.float64)
    frames = world.shape[0]
    times = frame_times(rig, frames)
    parents = [int(p) for p in rig["parents"]]
    bind = np.asarray(rig["bind_transforms"], dtype=np.float64)
    paths = [str(p) for p in rig["joint_paths"]]
    if len(paths) != len(parents):
        raise UsdInputError(f"rig: {len(paths)} joint paths for {len(parents)} joints")
    joints = Vt.TokenArray(paths)

    layer = stage.GetRootLayer()
    source = rig.get("source")
    if source:
        root_path = _copy_source_asset(stage, rig)
    else:
        root_path = CHARACTER
        stage.SetDefaultPrim(UsdSkel.Root.Define(stage, CHARACTER).GetPrim())
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(float(rig.get("frames_per_second") or fps))
    stage.SetStartTimeCode(times[0])
    stage.SetEndTimeCode(times[-1])
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if str(rig["up_axis"]).upper() == "Z" else UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, float(rig.get("meters_per_unit") or 1.0))

    skeleton_path = Sdf.Path(root_path).AppendChild(unique_child_name(stage, root_path, "Skeleton"))
    skeleton = UsdSkel.Skeleton.Define(stage, skeleton_path)
    skeleton.CreateJointsAttr(joints)
    skeleton.CreateBindTransformsAttr(_gf_matrices(bind))
    skeleton.CreateRestTransformsAttr(_gf_matrices(local_transforms(bind, parents)))

    anim = UsdSkel.Animation.Define(stage, skeleton_path.AppendChild("Anim"))
    anim.CreateJointsAttr(joints)
    parts = {"skeleton_animation": 2 * bind.nbytes, "mesh_weights": 0, "blend_shapes": 0, "model": 0}
    # The time samples (and the blend shapes, below) are authored at the Sdf level in one change
    # block, so the stage recomposes once rather than after every edit, which keeps the cost flat
    # in the number of shapes and frames.
    samples = [anim.CreateTranslationsAttr().GetPath(), anim.CreateRotationsAttr().GetPath(), anim.CreateScalesAttr().GetPath()]
    local = local_transforms(world, parents)
    with Sdf.ChangeBlock():
        for f in range(frames):
            for attr, value in zip(samples, UsdSkel.DecomposeTransforms(_gf_matrices(local[f]))):
                layer.SetTimeSample(attr, times[f], value)
    # float3 translations, quatf rotations, half3 scales per joint and frame.
    parts["skeleton_animation"] += frames * len(paths) * (12 + 16 + 6)
    UsdSkel.BindingAPI.Apply(skeleton.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])

    meshes = _bound_meshes(stage, rig, root_path, times[0])
    stage.GetPrimAtPath(root_path).CreateRelationship(MESHES_REL, custom=True).SetTargets([Sdf.Path(m.path) for m in meshes])
    rest = np.asarray(rig["rest_positions"], dtype=np.float64)
    indices = np.asarray(rig["joint_indices"], dtype=np.int32)
    weights = np.asarray(rig["joint_weights"], dtype=np.float32)
    bindings = []
    for m in meshes:
        mesh = UsdGeom.Mesh(stage.GetPrimAtPath(m.path)) if source else UsdGeom.Mesh.Define(stage, m.path)
        points = apply(rest[m.points], np.linalg.inv(m.geom_bind)).astype(np.float32)
        mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points))
        mesh.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(np.stack([points.min(axis=0), points.max(axis=0)])))
        if not source:
            counts, face_indices = _faces_of(rig, m)
            mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(counts))
            mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(face_indices))
            mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
            parts["mesh_weights"] += 4 * (len(counts) + len(face_indices))
        binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
        binding.CreateSkeletonRel().SetTargets([skeleton.GetPath()])
        influences = indices.shape[1]
        binding.CreateJointIndicesPrimvar(False, influences).Set(Vt.IntArray.FromNumpy(np.ascontiguousarray(indices[m.points]).reshape(-1)))
        binding.CreateJointWeightsPrimvar(False, influences).Set(Vt.FloatArray.FromNumpy(np.ascontiguousarray(weights[m.points]).reshape(-1)))
        binding.CreateGeomBindTransformAttr(_gf_matrix(m.geom_bind))
        if rig.get("skinning_method") == "dualQuaternion":
            binding.CreateSkinningMethodAttr(UsdSkel.Tokens.dualQuaternion)
        parts["mesh_weights"] += 12 * m.count + indices[m.points].nbytes + weights[m.points].nbytes
        bindings.append((m, mesh, binding))

    if rig.get("render") and not source:
        _author_render(stage, rig["render"], [(m, mesh) for m, mesh, _ in bindings], root_path, textures_dir)
    parts["blend_shapes"] = _author_blend_shapes(stage, rig, bindings, anim, times)
    if rig.get("detail_model") is not None:
        model_path = Sdf.Path(root_path).AppendChild(unique_child_name(stage, root_path, "DetailModel"))
        parts["model"] = _author_detail_model(stage, model_path, rig["detail_model"], skeleton, [mesh for _, mesh, _ in bindings], paths, times)
    return parts


def _copy_source_asset(stage, rig: dict) -> str:
    """Copies the rig's source asset into `stage` (asset.copy_asset) and makes its root the
    SkelRoot; returns the root's path. The deforming meshes lose their per-frame point data."""
    from .asset import SOURCE_TYPE_KEY, clear_point_data, copy_asset, open_source_stage

    source = rig["source"]
    from pxr import Sdf

    layer = stage.GetRootLayer()
    with Sdf.ChangeBlock():
        copy_asset(open_source_stage(source["file"]), source["root"], layer)
    root = layer.GetPrimAtPath(source["root"])
    if root is None:
        raise UsdInputError(f"{source['file']}: the asset's root {source['root']} is gone")
    root.customData = dict(root.customData, **{SOURCE_TYPE_KEY: root.typeName})
    root.typeName = "SkelRoot"
    for piece in rig.get("pieces") or []:
        spec = layer.GetPrimAtPath(piece["name"])
        if spec is None or spec.typeName != "Mesh":
            raise UsdInputError(f"{source['file']}: {piece['name']} is not a Mesh of the asset any more")
        clear_point_data(spec)
    return source["root"]


def _bound_meshes(stage, rig: dict, root_path: str, bind_time: float) -> list[_BoundMesh]:
    """The meshes to bind: the source asset's (each bound where it sat at `bind_time`), else one
    Mesh per piece under the SkelRoot (named after the piece), else one Body."""
    from pxr import Tf, Usd, UsdGeom

    point_count = len(rig["rest_positions"])
    pieces = rig.get("pieces") or []
    if rig.get("source"):
        cache = UsdGeom.XformCache(Usd.TimeCode(bind_time))
        root = stage.GetPrimAtPath(root_path)
        return [_BoundMesh(p["name"], int(p["first_vertex"]), int(p["vertex_count"]), relative_transform(cache, stage.GetPrimAtPath(p["name"]), root)) for p in pieces]
    if len(pieces) <= 1:
        return [_BoundMesh(BODY, 0, point_count, np.eye(4))]
    names, taken = [], set()
    for p in pieces:
        # A glTF piece is "node/mesh/primitive": the Mesh is named after its node.
        base = Tf.MakeValidIdentifier(str(p["name"]).strip("/").split("/")[0] or "Mesh")
        name, k = base, 1
        while name in taken or name in ("Skeleton", "DetailModel"):
            name, k = f"{base}_{k}", k + 1
        taken.add(name)
        names.append(name)
    return [_BoundMesh(f"{root_path}/{name}", int(p["first_vertex"]), int(p["vertex_count"]), np.eye(4)) for name, p in zip(names, pieces)]


def _faces_of(rig: dict, mesh: _BoundMesh) -> tuple[np.ndarray, np.ndarray]:
    """The faces of the rig's topology whose first vertex is `mesh`'s, indexed from its first point."""
    counts = np.asarray(rig["face_vertex_counts"], dtype=np.int32)
    indices = np.asarray(rig["face_vertex_indices"], dtype=np.int32)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    mine = (indices[starts] >= mesh.first) & (indices[starts] < mesh.first + mesh.count) if len(counts) else np.zeros(0, dtype=bool)
    corner_owner = np.repeat(mine, counts)
    corners = indices[corner_owner]
    if len(corners) and (corners.min() < mesh.first or corners.max() >= mesh.first + mesh.count):
        raise UsdInputError(f"rig: a face of {mesh.path} uses a point of another mesh")
    return np.ascontiguousarray(counts[mine]), np.ascontiguousarray(corners - mesh.first, dtype=np.int32)


def _author_render(stage, render: dict, meshes, root_path: str, textures_dir: Path | None) -> None:
    """The meshes' UVs (primvars:st, one per point) and materials (UsdPreviewSurface under
    <root>/Looks, a base colour texture through the st primvar, its image written into
    `textures_dir` beside the stage and named relative to it)."""
    from pxr import Gf, Sdf, Tf, UsdGeom, UsdShade

    looks = None
    materials = {}
    entries = render.get("meshes") or []
    for (m, mesh), entry in zip(meshes, entries):
        if entry.get("uv") is not None:
            uv = np.ascontiguousarray(np.asarray(entry["uv"], dtype=np.float32).reshape(-1, 2))
            if len(uv) == m.count:
                from pxr import Vt

                UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex).Set(Vt.Vec2fArray.FromNumpy(uv))
        index = entry.get("material")
        if index is None or index >= len(render.get("materials") or []):
            continue
        if index not in materials:
            if looks is None:
                looks = Sdf.Path(root_path).AppendChild(unique_child_name(stage, root_path, "Looks"))
                UsdGeom.Scope.Define(stage, looks)
            spec = render["materials"][index]
            name = unique_child_name(stage, looks, Tf.MakeValidIdentifier(spec["name"] or f"material_{index}"))
            material = UsdShade.Material.Define(stage, looks.AppendChild(name))
            surface = UsdShade.Shader.Define(stage, material.GetPath().AppendChild("PreviewSurface"))
            surface.CreateIdAttr("UsdPreviewSurface")
            r, g, b, a = (float(x) for x in spec["base_color"])
            surface.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(float(spec["metallic"]))
            surface.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(float(spec["roughness"]))
            surface.CreateInput("opacity", Sdf.ValueTypeNames.Float).Set(a)
            diffuse = surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f)
            texture = spec.get("texture")
            if texture is not None and textures_dir is not None:
                file = _write_texture(textures_dir, name, texture)
                reader = UsdShade.Shader.Define(stage, material.GetPath().AppendChild("st"))
                reader.CreateIdAttr("UsdPrimvarReader_float2")
                reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")
                image = UsdShade.Shader.Define(stage, material.GetPath().AppendChild("BaseColor"))
                image.CreateIdAttr("UsdUVTexture")
                image.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath(f"./{textures_dir.name}/{file}"))
                image.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(reader.ConnectableAPI(), "result")
                image.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set("sRGB")
                image.CreateInput("scale", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(r, g, b, a))
                diffuse.ConnectToSource(image.ConnectableAPI(), "rgb")
            else:
                diffuse.Set(Gf.Vec3f(r, g, b))
            material.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
            materials[index] = material
        UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(materials[index])


def _write_texture(folder: Path, name: str, texture: dict) -> str:
    """Writes a texture's image into `folder` (atomically); returns its file name."""
    ext = {"image/png": ".png", "image/jpeg": ".jpg"}.get(str(texture.get("mime_type")), ".png")
    folder.mkdir(exist_ok=True)
    file = folder / f"{name}{ext}"
    with replacing(file) as tmp:
        tmp.write_bytes(bytes(texture["bytes"]))
    return file.name


def _gf_matrix(m: np.ndarray):
    from pxr import Gf

    return Gf.Matrix4d(np.asarray(m, dtype=np.float64).tolist())


def _author_blend_shapes(stage, rig, bindings, anim, times) -> int:
    """The detail blend shapes on each bound mesh (the points of its own that a shape moves, in its
    own space; a shape that moves none of a mesh's points is not on it, one that moves no point at
    all is on the first) and their weights; returns the bytes authored."""
    from pxr import Sdf, Vt

    offsets = rig.get("blend_shape_offsets")
    if offsets is None or len(offsets) == 0:
        return 0
    shapes = sparse_blend_shapes(offsets, rig.get("blend_shape_point_indices"))
    weights = np.asarray(rig["blend_shape_weights"], dtype=np.float32)
    names = [f"Detail_{k}" for k in range(len(shapes))]
    authored = weights.nbytes
    layer = stage.GetRootLayer()
    weights_attr = anim.CreateBlendShapeWeightsAttr().GetPath()
    with Sdf.ChangeBlock():
        for i, (m, _, _) in enumerate(bindings):
            body = layer.GetPrimAtPath(m.path)
            to_local = np.linalg.inv(m.geom_bind[:3, :3])
            for name, (points, offset) in zip(names, shapes):
                mine = (points >= m.first) & (points < m.first + m.count)
                if not mine.any() and (len(points) or i > 0):
                    continue
                local_offsets = apply_linear(offset[mine], to_local)
                shape = Sdf.PrimSpec(body, name, Sdf.SpecifierDef, "BlendShape")
                authored += _author_offsets(shape, points[mine] - m.first, local_offsets, m.count)
                m.shape_names.append(name)
                m.shape_targets.append(shape.path)
        for f, w in enumerate(weights):
            layer.SetTimeSample(weights_attr, times[f], Vt.FloatArray.FromNumpy(w))
    for m, _, binding in bindings:
        binding.CreateBlendShapesAttr(Vt.TokenArray(m.shape_names))
        binding.CreateBlendShapeTargetsRel().SetTargets(m.shape_targets)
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


def _author_detail_model(stage, model_path, model: dict, skeleton, meshes, paths, times) -> int:
    """The detail-model prim at `model_path`, naming the Skeleton and every bound mesh (in the
    order of the rig's points); returns the payload's bytes."""
    from pxr import Gf, Sdf, Vt

    prim = stage.DefinePrim(model_path, DETAIL_MODEL_TYPE)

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
    first, last = model.get("training_range", (times[0], times[-1]))
    uniform("skelcache:trainingRange", Sdf.ValueTypeNames.Double2, Gf.Vec2d(float(first), float(last)))
    uniform("skelcache:trainingRmsePct", Sdf.ValueTypeNames.Double, float(model.get("training_rmse_pct", 0.0)))
    prim.CreateRelationship("skelcache:skeleton", custom=False).SetTargets([skeleton.GetPath()])
    prim.CreateRelationship("skelcache:mesh", custom=False).SetTargets([mesh.GetPath() for mesh in meshes])
    # Each mesh names its model too: a model prim deleted from under its blend shapes is then found
    # out, instead of a bake keeping their authored weights.
    for mesh in meshes:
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
