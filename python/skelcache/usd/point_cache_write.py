"""Writing baked point caches as USD: a fresh layer with the Mesh, its topology, time-sampled points
and extent, and no skinning left behind (UsdSkel.BakeSkinning's output fails validation; this does not)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._atomic import replacing, save_layer
from .._native import frame_bounds
from .errors import UsdInputError


def write_point_cache_stage(path: str | Path, animation: dict, confidence: np.ndarray | None = None) -> Path:
    """Writes `animation` (the dict `read_point_cache` returns) to a new usd/usda/usdc file, through a
    temporary renamed at the end. `confidence` (F,) becomes a constant primvar, time-sampled."""
    from pxr import Sdf, UsdGeom, Vt

    path = Path(path)
    if path.suffix not in (".usd", ".usda", ".usdc"):
        raise UsdInputError(f"{path}: a USD point cache must be .usd, .usda or .usdc")
    positions = np.asarray(animation["positions"], dtype=np.float32)
    if positions.ndim != 3 or positions.shape[2] != 3 or len(positions) < 1:
        raise UsdInputError(f"{path}: positions must be (frames, points, 3)")
    fps = float(animation.get("fps", 30.0))
    start = float(animation.get("start_frame", 0.0))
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
            layer.framesPerSecond = fps
            layer.startTimeCode = start
            layer.endTimeCode = start + len(positions) - 1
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
                t = start + f
                layer.SetTimeSample(points, t, Vt.Vec3fArray.FromNumpy(frame))
                layer.SetTimeSample(extent, t, Vt.Vec3fArray.FromNumpy(bounds[f]))
                if conf is not None:
                    layer.SetTimeSample(conf, t, float(confidence[f]))
        save_layer(layer, path)
    return path
