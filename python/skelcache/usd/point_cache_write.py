"""Writing baked point caches as USD: a fresh layer with the Mesh, its topology, time-sampled points
and extent, and no skinning left behind (UsdSkel.BakeSkinning's output fails validation; this does not)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._atomic import replacing
from .errors import UsdInputError


def write_point_cache_stage(path: str | Path, animation: dict, confidence: np.ndarray | None = None) -> Path:
    """Writes `animation` (the dict `read_point_cache` returns) to a new usd/usda/usdc file, through a
    temporary renamed at the end. `confidence` (F,) becomes a constant primvar, time-sampled."""
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt

    path = Path(path)
    if path.suffix not in (".usd", ".usda", ".usdc"):
        raise UsdInputError(f"{path}: a USD point cache must be .usd, .usda or .usdc")
    positions = np.asarray(animation["positions"], dtype=np.float32)
    if positions.ndim != 3 or positions.shape[2] != 3 or len(positions) < 1:
        raise UsdInputError(f"{path}: positions must be (frames, points, 3)")
    fps = float(animation.get("fps", 30.0))
    start = float(animation.get("start_frame", 0.0))
    with replacing(path) as tmp:
        stage = Usd.Stage.CreateNew(str(tmp))
        stage.SetTimeCodesPerSecond(fps)
        stage.SetFramesPerSecond(fps)
        stage.SetStartTimeCode(start)
        stage.SetEndTimeCode(start + len(positions) - 1)
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if str(animation.get("up_axis", "Y")).upper() == "Z" else UsdGeom.Tokens.y)
        UsdGeom.SetStageMetersPerUnit(stage, float(animation.get("meters_per_unit") or 1.0))
        root = UsdGeom.Xform.Define(stage, "/Character")
        stage.SetDefaultPrim(root.GetPrim())
        mesh = UsdGeom.Mesh.Define(stage, "/Character/Body")
        counts = animation.get("face_vertex_counts")
        if counts is not None and len(counts):
            mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.asarray(counts, dtype=np.int32)))
            mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.asarray(animation["face_vertex_indices"], dtype=np.int32)))
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        points, extent = mesh.CreatePointsAttr(), mesh.CreateExtentAttr()
        conf_attr = None
        if confidence is not None:
            conf_attr = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("skelcache:confidence", Sdf.ValueTypeNames.Float, UsdGeom.Tokens.constant)
        for f, frame in enumerate(positions):
            t = start + f
            points.Set(Vt.Vec3fArray.FromNumpy(frame), t)
            extent.Set(Vt.Vec3fArray([Gf.Vec3f(*map(float, frame.min(axis=0))), Gf.Vec3f(*map(float, frame.max(axis=0)))]), t)
            if conf_attr is not None:
                conf_attr.Set(float(confidence[f]), t)
        stage.GetRootLayer().Save()
    return path
