"""Reading point caches from USD: any stage pxr opens, composed (sublayers, references, payloads,
variants), the animated Mesh found automatically or named, sampled at the stage's time codes."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .errors import UsdInputError, pxr_reason


# The head of a USD crate (.usdc) file: "PXR-USDC", an 8-byte version and the byte offset of its
# table of contents; the table is a u64 count, then that many sections of a 16-byte name, a start
# and a size (int64 each).
_CRATE_MAGIC = b"PXR-USDC"
_CRATE_HEAD_BYTES = 24
_CRATE_SECTION_BYTES = 32


def _check_crate_table(path: Path) -> None:
    """Refuses a crate file whose table of contents does not fit in it, before pxr reads it:
    pxr allocates and zeroes the section count a corrupt table claims before it checks that the
    file holds them (5.9 GB and 20 s for a 27 KB file with a few bytes inserted). The stage's own
    file only: the layers it composes in are opened by pxr."""
    with open(path, "rb") as f:
        head = f.read(_CRATE_HEAD_BYTES)
        if not head.startswith(_CRATE_MAGIC):
            return
        size = os.fstat(f.fileno()).st_size
        toc = int.from_bytes(head[16:24], "little", signed=True) if len(head) == _CRATE_HEAD_BYTES else -1
        if not _CRATE_HEAD_BYTES <= toc <= size - 8:
            raise UsdInputError(f"{path}: corrupt USD crate file: its table of contents at byte {toc} is outside the file's {size} bytes (at byte 16)")
        f.seek(toc)
        count = int.from_bytes(f.read(8), "little")
        room = (size - toc - 8) // _CRATE_SECTION_BYTES
        if count > room:
            raise UsdInputError(f"{path}: corrupt USD crate file: its table of contents claims {count} sections, the file has room for {room} (at byte {toc})")
        for i in range(count):
            at = toc + 8 + i * _CRATE_SECTION_BYTES
            entry = f.read(_CRATE_SECTION_BYTES)
            start, length = int.from_bytes(entry[16:24], "little", signed=True), int.from_bytes(entry[24:32], "little", signed=True)
            if start < 0 or length < 0 or start + length > size:
                name = entry[:16].split(b"\0")[0].decode("ascii", "replace")
                raise UsdInputError(f"{path}: corrupt USD crate file: section {name!r} runs from byte {start} for {length} bytes, outside the file's {size} (at byte {at})")


def _open_stage(path: Path):
    from pxr import Tf, Usd

    if not path.exists():
        raise UsdInputError(f"{path}: no such file")
    _check_crate_table(path)
    try:
        stage = Usd.Stage.Open(str(path))
    except Tf.ErrorException as e:
        raise UsdInputError(f"{path}: pxr cannot open this stage: {pxr_reason(e)}") from None
    if stage is None:
        raise UsdInputError(f"{path}: pxr cannot open this stage")
    return stage


def _is_animated(mesh) -> bool:
    return mesh.GetPointsAttr().GetNumTimeSamples() > 1


def _meshes_under(prim):
    from pxr import Usd, UsdGeom

    return [UsdGeom.Mesh(p) for p in Usd.PrimRange(prim) if p.IsA(UsdGeom.Mesh)]


def find_meshes(stage, path: Path, prim_path: str | None):
    """The meshes that make the animation: the named prim (a Mesh, or every Mesh under it), else the
    animated meshes when they belong to one top-level prim; an error lists the candidates otherwise."""
    from pxr import Sdf, UsdGeom

    if prim_path:
        prim = stage.GetPrimAtPath(Sdf.Path(prim_path)) if Sdf.Path.IsValidPathString(prim_path) else None
        if prim is None or not prim.IsValid():
            raise UsdInputError(f"{path}: no prim at {prim_path}")
        meshes = _meshes_under(prim)
        if not meshes:
            raise UsdInputError(f"{path}: {prim_path} is a {prim.GetTypeName() or 'typeless prim'} with no Mesh under it")
        return meshes
    animated = [m for m in _meshes_under(stage.GetPseudoRoot()) if _is_animated(m)]
    if not animated:
        raise UsdInputError(f"{path}: no Mesh has time-sampled points (at least 2 samples are needed)")
    tops = {m.GetPath().GetPrefixes()[0] for m in animated}
    if len(animated) > 1 and len(tops) > 1:
        names = ", ".join(sorted(str(m.GetPath()) for m in animated))
        raise UsdInputError(f"{path}: several animated meshes belong to different characters ({names}); choose one with --prim")
    return animated


def _sample_times(meshes) -> list[float]:
    times: set[float] = set()
    for mesh in meshes:
        times.update(mesh.GetPointsAttr().GetTimeSamples())
    return sorted(times)


def read_point_cache(path: str | Path, prim: str | None = None, world: bool = False) -> dict:
    """Reads the animated mesh(es) of a USD stage into the dict the native core takes.

    Several meshes are concatenated (their prims recorded as pieces); a mesh with fewer samples is
    evaluated at every sample time of the others (pxr interpolates). With `world`, points are
    transformed by each mesh's local-to-world transform at each time."""
    from pxr import Tf

    path = Path(path)
    try:
        return _read_point_cache(path, prim, world)
    except Tf.ErrorException as e:
        # pxr reads values when they are asked for: a corrupt one is found here, not on opening.
        raise UsdInputError(f"{path}: pxr cannot read the stage's data: {pxr_reason(e) or 'it is corrupt'}") from None


def _read_point_cache(path: Path, prim: str | None, world: bool) -> dict:
    from pxr import Usd, UsdGeom

    stage = _open_stage(path)
    meshes = find_meshes(stage, path, prim)
    times = _sample_times(meshes)
    if len(times) < 2:
        raise UsdInputError(f"{path}: the points have {len(times)} time sample(s); at least 2 are needed")
    counts, indices, pieces, frames_per_mesh = [], [], [], []
    first = 0
    for mesh in meshes:
        mesh_path = str(mesh.GetPath())
        face_counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get(times[0]) or [], dtype=np.int32)
        face_indices = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(times[0]) or [], dtype=np.int32)
        xform_cache = UsdGeom.XformCache()
        frames = []
        for f, t in enumerate(times):
            points = mesh.GetPointsAttr().Get(t)
            if points is None:
                raise UsdInputError(f"{path}: {mesh_path} has no points at time {t}")
            p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
            if frames and len(p) != len(frames[0]):
                raise UsdInputError(f"{path}: {mesh_path} has {len(p)} points at time {t} (frame {f}) but {len(frames[0])} at time {times[0]}")
            if world:
                xform_cache.SetTime(Usd.TimeCode(t))
                m = np.asarray(xform_cache.GetLocalToWorldTransform(mesh.GetPrim()), dtype=np.float64)
                p = p @ m[:3, :3] + m[3, :3]
            frames.append(p)
        bad = np.flatnonzero(~np.isfinite(np.asarray(frames)).all(axis=(0, 2)))
        if len(bad):
            raise UsdInputError(f"{path}: {mesh_path} vertex {bad[0]} has a non-finite position")
        vertex_count = len(frames[0])
        if len(face_indices) and face_indices.max(initial=0) >= vertex_count:
            raise UsdInputError(f"{path}: {mesh_path} faceVertexIndices refer to vertex {face_indices.max()} but the mesh has {vertex_count} points")
        counts.append(face_counts)
        indices.append(face_indices + first)
        pieces.append({"name": mesh_path, "first_vertex": first, "vertex_count": vertex_count})
        frames_per_mesh.append(np.asarray(frames, dtype=np.float32))
        first += vertex_count
    positions = np.concatenate(frames_per_mesh, axis=1)
    fps = stage.GetTimeCodesPerSecond()
    return {
        "positions": np.ascontiguousarray(positions, dtype=np.float32),
        "face_vertex_counts": np.concatenate(counts).astype(np.int32),
        "face_vertex_indices": np.concatenate(indices).astype(np.int32),
        "fps": float(fps),
        "start_frame": float(times[0]),
        "name": path.stem if len(meshes) > 1 else meshes[0].GetPrim().GetName(),
        "pieces": pieces if len(meshes) > 1 else [],
        "up_axis": str(UsdGeom.GetStageUpAxis(stage)),
        "meters_per_unit": float(UsdGeom.GetStageMetersPerUnit(stage)),
        "times": np.asarray(times, dtype=np.float64),
    }
