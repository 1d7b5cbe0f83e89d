"""Writing baked point caches as USD. With a source asset (the rig stage a bake read, asset.py):
the asset again, every prim at its path with everything it had, the skinning taken away, each
mesh's baked points in its own space at every sample time; or (`over`) only those points, as an
override layer for the original asset. Without one: a fresh layer with the Mesh, its topology,
time-sampled points and extent. No skinning is left behind (UsdSkel.BakeSkinning's output fails
validation; this does not)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._atomic import WriteFailed, replacing, save_layer
from .._native import frame_bounds
from .errors import UsdInputError


def sample_times(animation: dict, frames: int) -> list[float]:
    """The time code of each frame of an animation dict: its "times", else one per time code from
    its start_frame."""
    times = animation.get("times")
    if times is None:
        start = float(animation.get("start_frame", 0.0))
        return [start + f for f in range(frames)]
    return [float(t) for t in times]


def write_point_cache_stage(path: str | Path, animation: dict, confidence: np.ndarray | None = None, over: bool = False) -> Path:
    """Writes `animation` (the dict `read_point_cache` returns) to a new usd/usda/usdc file, through a
    temporary renamed at the end. `confidence` (F,) becomes a constant primvar, time-sampled. With
    a source asset, the asset (or with `over` an override layer of it, `write_asset_points`)."""
    from pxr import Sdf, UsdGeom, Vt

    path = Path(path)
    if path.suffix not in (".usd", ".usda", ".usdc"):
        raise UsdInputError(f"{path}: a USD point cache must be .usd, .usda or .usdc")
    positions = np.asarray(animation["positions"], dtype=np.float32)
    if positions.ndim != 3 or positions.shape[2] != 3 or len(positions) < 1:
        raise UsdInputError(f"{path}: positions must be (frames, points, 3)")
    if animation.get("source") and animation.get("pieces"):
        return write_asset_points(path, animation, positions, confidence, over)
    if over:
        raise UsdInputError(f"{path}: an override layer needs the asset the points came from; this animation names none (convert a USD asset, then bake its rig)")
    fps = float(animation.get("fps", 30.0))
    times = sample_times(animation, len(positions))
    # Written at the Sdf level in one change block: a Usd.Stage would send a change notice per
    # time sample, which costs more than the samples themselves.
    bounds = frame_bounds(positions)  # (F, 2, 3), in parallel in the native core
    counts = animation.get("face_vertex_counts")
    # What a failed save is retried with (skelcache._atomic): the points, their extents, the faces.
    expected = positions.nbytes + bounds.nbytes + 8 * len(counts if counts is not None else ())
    with replacing(path, expected_bytes=int(expected)) as tmp:
        layer = Sdf.Layer.CreateNew(str(tmp))
        with Sdf.ChangeBlock():
            layer.timeCodesPerSecond = fps
            layer.framesPerSecond = float(animation.get("frames_per_second") or fps)
            layer.startTimeCode = times[0]
            layer.endTimeCode = times[-1]
            up = UsdGeom.Tokens.z if str(animation.get("up_axis", "Y")).upper() == "Z" else UsdGeom.Tokens.y
            layer.pseudoRoot.SetInfo(UsdGeom.Tokens.upAxis, up)
            layer.pseudoRoot.SetInfo(UsdGeom.Tokens.metersPerUnit, float(animation.get("meters_per_unit") or 1.0))
            Sdf.PrimSpec(layer, "Character", Sdf.SpecifierDef, "Xform")
            layer.defaultPrim = "Character"
            mesh = Sdf.PrimSpec(layer.GetPrimAtPath("/Character"), "Body", Sdf.SpecifierDef, "Mesh")

            def attribute(name, type_name, value=None, variability=Sdf.VariabilityVarying):
                spec = Sdf.AttributeSpec(mesh, name, type_name, variability)
                if value is not None:
                    spec.default = value
                return spec.path

            if counts is not None and len(counts):
                attribute("faceVertexCounts", Sdf.ValueTypeNames.IntArray, Vt.IntArray.FromNumpy(np.asarray(counts, dtype=np.int32)))
                attribute("faceVertexIndices", Sdf.ValueTypeNames.IntArray,
                          Vt.IntArray.FromNumpy(np.asarray(animation["face_vertex_indices"], dtype=np.int32)))
            attribute("subdivisionScheme", Sdf.ValueTypeNames.Token, UsdGeom.Tokens.none, Sdf.VariabilityUniform)
            points = attribute("points", Sdf.ValueTypeNames.Point3fArray)
            extent = attribute("extent", Sdf.ValueTypeNames.Float3Array)
            conf = None
            if confidence is not None:
                conf = attribute("primvars:skelcache:confidence", Sdf.ValueTypeNames.Float)
                layer.GetAttributeAtPath(conf).SetInfo(UsdGeom.Tokens.interpolation, UsdGeom.Tokens.constant)
            for f, frame in enumerate(positions):
                t = times[f]
                layer.SetTimeSample(points, t, Vt.Vec3fArray.FromNumpy(frame))
                layer.SetTimeSample(extent, t, Vt.Vec3fArray.FromNumpy(bounds[f]))
                if conf is not None:
                    layer.SetTimeSample(conf, t, float(confidence[f]))
        save_layer(layer, path)
    return path


def write_asset_points(path: Path, animation: dict, positions: np.ndarray, confidence: np.ndarray | None, over: bool) -> Path:
    """`baked_asset_layer` saved at `path`, through a temporary renamed at the end."""
    layer = baked_asset_layer(animation, positions, confidence, over)
    with replacing(path, expected_bytes=positions.nbytes + (1 << 16)) as tmp:
        if not layer.Export(str(tmp)):
            raise WriteFailed(f"{path}: the USD writer did not save it")
    return path


def baked_asset_layer(animation: dict, positions: np.ndarray, confidence: np.ndarray | None = None, over: bool = False):
    """The baked `positions` (F, V, 3, in the asset root's space) as the asset of
    animation["source"], in an anonymous layer: a copy of it without its skinning
    (asset.strip_rig), or with `over` an override layer holding only each mesh's points and extent,
    at the paths of the original asset (compose it over the asset as a stronger sublayer). Each
    piece's points are in its own space at every sample time, through the source's composed
    transforms at that time."""
    from pxr import Sdf, Usd, UsdGeom, Vt

    from .asset import RIG_TYPES, apply, clear_point_data, copy_asset, open_source_stage, relative_transform, strip_rig, transform_varies

    source = animation["source"]
    times = sample_times(animation, len(positions))
    stage = open_source_stage(source["file"])
    root = stage.GetPrimAtPath(source["root"])
    if not root:
        raise UsdInputError(f"{source['file']}: the asset's root {source['root']} is gone")
    pieces = animation["pieces"]
    meshes = []
    for piece in pieces:
        prim = stage.GetPrimAtPath(piece["name"])
        if not prim or not prim.IsA(UsdGeom.Mesh):
            raise UsdInputError(f"{source['file']}: {piece['name']} is not a Mesh of the asset")
        meshes.append(prim)
    local = {}
    caches = None
    for piece, prim in zip(pieces, meshes):
        run = positions[:, piece["first_vertex"]:piece["first_vertex"] + piece["vertex_count"]]
        if not transform_varies(prim, root):
            # One transform for every sample; none at all (the points as baked) when it is the identity.
            to_local = np.linalg.inv(relative_transform(UsdGeom.XformCache(), prim, root))
            identity = np.array_equal(to_local, np.eye(4))
            local[piece["name"]] = run if identity else np.stack([apply(frame.astype(np.float64), to_local) for frame in run]).astype(np.float32)
            continue
        caches = caches or [UsdGeom.XformCache(Usd.TimeCode(t)) for t in times]
        local[piece["name"]] = np.stack([apply(run[f].astype(np.float64), np.linalg.inv(relative_transform(caches[f], prim, root))) for f in range(len(times))]).astype(np.float32)
    layer = Sdf.Layer.CreateAnonymous("baked.usda")
    with Sdf.ChangeBlock():
        if over:
            for piece in pieces:
                Sdf.CreatePrimInLayer(layer, piece["name"])
            layer.defaultPrim = Sdf.Path(source["root"]).GetPrefixes()[0].name
            for key in ("upAxis", "metersPerUnit", "framesPerSecond"):
                if stage.GetRootLayer().pseudoRoot.HasInfo(key):
                    layer.pseudoRoot.SetInfo(key, stage.GetRootLayer().pseudoRoot.GetInfo(key))
        else:
            copy_asset(stage, source["root"], layer, exclude_types=RIG_TYPES)
            strip_rig(layer, source["root"])
        layer.timeCodesPerSecond = float(animation.get("fps") or stage.GetTimeCodesPerSecond())
        if animation.get("frames_per_second"):
            layer.framesPerSecond = float(animation["frames_per_second"])
        layer.startTimeCode, layer.endTimeCode = times[0], times[-1]
        for piece in pieces:
            spec = layer.GetPrimAtPath(piece["name"])
            clear_point_data(spec)
            points = Sdf.AttributeSpec(spec, "points", Sdf.ValueTypeNames.Point3fArray).path
            extent = Sdf.AttributeSpec(spec, "extent", Sdf.ValueTypeNames.Float3Array).path
            conf = None
            if confidence is not None:
                conf = Sdf.AttributeSpec(spec, "primvars:skelcache:confidence", Sdf.ValueTypeNames.Float).path
                layer.GetAttributeAtPath(conf).SetInfo(UsdGeom.Tokens.interpolation, UsdGeom.Tokens.constant)
            frames = local[piece["name"]]
            bounds = frame_bounds(frames)
            for f, t in enumerate(times):
                layer.SetTimeSample(points, t, Vt.Vec3fArray.FromNumpy(frames[f]))
                layer.SetTimeSample(extent, t, Vt.Vec3fArray.FromNumpy(bounds[f]))
                if conf is not None:
                    layer.SetTimeSample(conf, t, float(confidence[f]))
    return layer
