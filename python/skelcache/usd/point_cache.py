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


def read_point_cache(path: str | Path, prim: str | None = None) -> dict:
    """Reads the asset of a USD stage into the dict the native core takes (asset.py: its root, and
    every deforming Mesh under it at every sample time, in the root's space).

    The meshes are concatenated, each recorded as a piece (its prim path and vertices); a mesh with
    fewer samples is evaluated at every sample time of the others (pxr interpolates). "times" are
    the samples' time codes as authored, "fps" the stage's timeCodesPerSecond and
    "frames_per_second" its framesPerSecond; "source" names the stage and the root, "warnings" what
    the rig and the bake will not carry."""
    from pxr import Tf

    path = Path(path)
    try:
        return _read_point_cache(path, prim)
    except Tf.ErrorException as e:
        # pxr reads values when they are asked for: a corrupt one is found here, not on opening.
        raise UsdInputError(f"{path}: pxr cannot read the stage's data: {pxr_reason(e) or 'it is corrupt'}") from None


def _read_point_cache(path: Path, prim: str | None) -> dict:
    return read_stage(_open_stage(path), path, prim)


def read_stage(stage, path: Path, prim: str | None, warnings: list[str] | None = None) -> dict:
    """`read_point_cache` of an open `stage` whose source file is `path` (a USD file, or an
    Alembic archive translated by alembic_scene), with the translation's `warnings` first."""
    from pxr import Usd, UsdGeom

    from .asset import apply, dropped_attribute_warnings, find_root, instances_under, mesh_faces, relative_transform, transform_times

    root, meshes = find_root(stage, path, prim)
    warnings = list(warnings or []) + [f"{path}: {p.GetPath()} is instanced: its meshes are carried as authored, not fitted" for p in instances_under(root)]
    # A Mesh at the top of the stage has no prim above it to be the SkelRoot: the rig holds its
    # points and faces under a SkelRoot of its own, not the rest of the stage.
    in_asset = not root.IsPseudoRoot()
    if not in_asset:
        warnings.append(f"{path}: {meshes[0].GetPath()} is at the top of the stage: the rig and the bake put its points and faces under /Character (a SkelRoot must sit above a skinned Mesh); its other attributes are not carried")
    sampled: set[float] = set()
    for mesh in meshes:
        sampled.update(mesh.GetPointsAttr().GetTimeSamples())
        sampled.update(transform_times(mesh.GetPrim(), root))
    times = sorted(sampled)
    if len(times) < 2:
        raise UsdInputError(f"{path}: the points have {len(times)} time sample(s); at least 2 are needed")
    caches = [UsdGeom.XformCache(Usd.TimeCode(t)) for t in times]
    counts, indices, pieces, frames_per_mesh = [], [], [], []
    first = 0
    for mesh in meshes:
        mesh_path = str(mesh.GetPath())
        face_counts, face_indices = mesh_faces(mesh, times[0], path, warnings)
        warnings += dropped_attribute_warnings(mesh, path)
        frames = []
        for f, t in enumerate(times):
            points = mesh.GetPointsAttr().Get(t)
            if points is None:
                raise UsdInputError(f"{path}: {mesh_path} has no points at time {t}")
            p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
            if frames and len(p) != len(frames[0]):
                raise UsdInputError(f"{path}: {mesh_path} has {len(p)} points at time {t} (frame {f}) but {len(frames[0])} at time {times[0]}")
            frames.append(apply(p, relative_transform(caches[f], mesh.GetPrim(), root)))
        bad = np.argwhere(~np.isfinite(np.asarray(frames)).all(axis=2))
        if len(bad):
            f, v = bad[0]
            raise UsdInputError(f"{path}: {mesh_path}: frame {f} (time {times[f]:g}), vertex {v} has a non-finite position")
        vertex_count = len(frames[0])
        if len(face_indices) and face_indices.max(initial=0) >= vertex_count:
            raise UsdInputError(f"{path}: {mesh_path} faceVertexIndices refer to vertex {face_indices.max()} but the mesh has {vertex_count} points")
        counts.append(face_counts)
        indices.append(face_indices + first)
        pieces.append({"name": mesh_path, "first_vertex": first, "vertex_count": vertex_count})
        frames_per_mesh.append(np.asarray(frames, dtype=np.float32))
        first += vertex_count
    positions = np.concatenate(frames_per_mesh, axis=1)
    return {
        "positions": np.ascontiguousarray(positions, dtype=np.float32),
        "face_vertex_counts": np.concatenate(counts).astype(np.int32),
        "face_vertex_indices": np.concatenate(indices).astype(np.int32),
        "fps": float(stage.GetTimeCodesPerSecond()),
        "frames_per_second": float(stage.GetFramesPerSecond()) if stage.GetRootLayer().HasFramesPerSecond() else None,
        "start_frame": float(times[0]),
        "name": root.GetName() if in_asset and len(meshes) > 1 else meshes[0].GetPrim().GetName(),
        "pieces": pieces,
        "up_axis": str(UsdGeom.GetStageUpAxis(stage)),
        "meters_per_unit": float(UsdGeom.GetStageMetersPerUnit(stage)),
        "times": np.asarray(times, dtype=np.float64),
        "source": {"file": str(path.resolve()), "root": str(root.GetPath())} if in_asset else None,
        "warnings": warnings,
    }
