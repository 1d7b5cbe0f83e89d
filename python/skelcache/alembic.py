"""Alembic (.abc, Ogawa) point caches, read and written through the official PyAlembic (the
alembic3d wheel), by way of USD scene description (alembic_scene.py): an archive is read as a USD
asset is (every deforming PolyMesh and SubD under its root, through its animated xforms, at every
sample time, uniform, cyclic or acyclic), and a bake of a converted asset is written as the
asset's hierarchy again.

Winding: Alembic stores faces clockwise (Maya's convention seen from the front). The translation
keeps them as stored with orientation leftHanded, as USD's own Alembic plugin does; what the core
reads is reversed to counter-clockwise, the convention of OBJ, glTF and USD's default
``rightHanded`` orientation: face ``[a, b, c, d]`` becomes ``[d, c, b, a]`` (reverse_faces).

Alembic records no up axis or unit: the translation says Y-up (the convention of Maya and Houdini;
Blender converts its Z-up to Y-up on export) and leaves the unit unknown.
"""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np

from ._atomic import replacing
from ._extras import explaining
from ._native import SkelcacheError

__all__ = ["read_alembic", "reader", "reverse_faces", "list_polymeshes"]

# Ogawa archives start with these bytes; HDF5 Alembic (the pre-2013 backend) is not read by alembic3d.
_OGAWA_MAGIC = b"Ogawa"
_HDF5_MAGIC = b"\x89HDF"


def _modules():
    """alembic3d's modules. It is an extra: the entry points below (explaining) turn its absence
    into one line naming the extra and the file."""
    from alembic3d import Abc, AbcGeom

    return Abc, AbcGeom


def _reading(path, *_args, **_kwargs) -> str:
    return f"reading {os.fspath(path)}"


def _writing(path, *_args, **_kwargs) -> str:
    return f"writing {os.fspath(path)}"


def reverse_faces(face_vertex_counts: np.ndarray, face_vertex_indices: np.ndarray) -> np.ndarray:
    """The face vertex indices with the vertex order of every face reversed (faces stay in order)."""
    counts = np.asarray(face_vertex_counts, dtype=np.int64)
    indices = np.asarray(face_vertex_indices)
    if counts.size == 0:
        return indices.copy()
    starts = np.cumsum(counts) - counts
    # Slot k of a face starting at s with n vertices takes the old slot s + n - 1 - k.
    position_in_face = np.arange(indices.size) - np.repeat(starts, counts)
    source = np.repeat(starts + counts - 1, counts) - position_in_face
    return indices[source]


def _open(path: str):
    Abc, _ = _modules()
    if not os.path.isfile(path):
        raise SkelcacheError(f"{path}: no such file")
    try:
        with open(path, "rb") as f:
            magic = f.read(5)
    except OSError as e:
        raise SkelcacheError(f"{path}: {e.strerror or e}") from None
    if magic.startswith(_HDF5_MAGIC[:4]):
        raise SkelcacheError(f"{path}: an HDF5 Alembic archive; only Ogawa archives are read (re-export as Ogawa)")
    if magic != _OGAWA_MAGIC:
        raise SkelcacheError(f"{path}: not an Alembic (Ogawa) file: it does not start with 'Ogawa' (at byte 0)")
    try:
        archive = Abc.IArchive(path)
        if not archive.valid():
            raise RuntimeError("the archive is not valid")
    except RuntimeError as e:
        raise SkelcacheError(f"{path}: corrupt or truncated Alembic archive: {e}") from None
    return archive


def _polymeshes(archive) -> list[Any]:
    """Every PolyMesh object of the archive, depth-first in file order."""
    _, AbcGeom = _modules()
    found = []
    stack = [archive.getTop()]
    while stack:
        obj = stack.pop()
        if AbcGeom.IPolyMesh.matches(obj.getMetaData()):
            found.append(obj)
        stack.extend(reversed(list(obj.children)))
    return found


@explaining(_reading)
def list_polymeshes(path: str | os.PathLike[str]) -> list[tuple[str, int]]:
    """(full name, number of point samples) of every PolyMesh in the archive."""
    path = os.fspath(path)
    Abc, AbcGeom = _modules()
    try:
        out = []
        for obj in _polymeshes(_open(path)):
            schema = AbcGeom.IPolyMesh(obj, Abc.WrapExistingFlag.kWrapExisting).getSchema()
            out.append((obj.getFullName(), int(schema.getNumSamples())))
        return out
    except RuntimeError as e:
        raise SkelcacheError(f"{path}: corrupt Alembic archive: {e}") from None


@explaining(_reading)
def read_alembic(path: str | os.PathLike[str], prim: str | None = None) -> dict[str, Any]:
    """Reads an Ogawa .abc as the dict ``skelcache.read`` returns: the archive as USD scene
    description (alembic_scene), read as a USD asset is (usd.point_cache.read_stage): every
    deforming PolyMesh and SubD under the root (``prim``: a full name "/Bone/BoneShape", or an
    object's own name), in the root's space through the animated xforms, at every sample time."""
    from pathlib import Path

    from pxr import Usd

    from .alembic_scene import archive_layer
    from .usd.errors import UsdInputError
    from .usd.point_cache import read_stage

    from pxr import UsdGeom

    path = os.fspath(path)
    layer, warnings = archive_layer(path)
    stage = Usd.Stage.Open(layer)
    meshes = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    names = ", ".join(str(m.GetPath()) for m in meshes)
    if not meshes:
        raise SkelcacheError(f"{path}: the archive has no PolyMesh")
    if prim is not None:
        named = [p for p in stage.Traverse() if prim in (str(p.GetPath()), p.GetName())]
        if not named:
            raise SkelcacheError(f"{path}: no PolyMesh named {prim!r} (the archive has {names})")
        prim = str(named[0].GetPath())
    elif not any(UsdGeom.Mesh(m).GetPointsAttr().GetNumTimeSamples() > 1 for m in meshes):
        raise SkelcacheError(f"{path}: no animated PolyMesh: {names} each have a single sample")
    try:
        animation = read_stage(stage, Path(path), prim, warnings)
    except UsdInputError as e:
        raise SkelcacheError(str(e)) from None
    animation["meters_per_unit"] = None  # Alembic records no unit
    return animation


def reader(path: str, options: dict[str, Any]) -> dict[str, Any]:
    """The reader registered with the native module for format "alembic"."""
    return read_alembic(path, prim=options.get("prim"))


@explaining(_writing)
def write_alembic(path: str | os.PathLike[str], animation: dict[str, Any]) -> None:
    """Writes a point cache (the dict ``read`` returns) as an Ogawa .abc, through a temporary file
    renamed at the end: with a source asset (a bake of a converted asset), the asset's hierarchy
    (alembic_scene.write_archive: xforms, meshes with their uv and face sets); else one animated
    PolyMesh, /<name>. Samples at the animation's times; faces clockwise, Alembic's convention.

    The archive is written by a process of its own (skelcache/_alembic_writer.py, given the baked
    scene as a USD layer): Alembic's C++ writer aborts the process it runs in when a write fails
    (std::ios_failure thrown through a destructor: "terminate called", SIGABRT), which no Python
    code can catch. Checking free space first would not do (it changes while the archive is written,
    and a file size limit or a quota is not free space), nor would writing elsewhere and copying
    (the other place fills up the same way, and the archive would be held twice). Here the abort
    ends only the writer's process; its failure is named by the OS's reason for a Python write into
    the same temporary (skelcache._atomic.replacing), and the temporary is removed."""
    import tempfile

    from .usd.point_cache_write import baked_asset_layer, sample_times

    path = os.fspath(path)
    positions = np.asarray(animation["positions"], dtype=np.float32)
    if positions.ndim != 3 or positions.shape[2] != 3 or len(positions) == 0:
        raise SkelcacheError(f"{path}: positions must have shape (frames, vertices, 3)")
    _modules()  # alembic3d installed (else the extra's one line) before anything is written
    if animation.get("source") and animation.get("pieces"):
        layer = baked_asset_layer(animation, positions)
    else:
        layer = _single_mesh_layer(animation, positions)
    times = sample_times(animation, len(positions))
    from ._atomic import WriteFailed

    # The scene is handed over inside the output's temporary's block: a failure to write it (a full
    # disk, a file size limit) is named by the OS's reason as the archive's own would be.
    with replacing(path, expected_bytes=positions.nbytes + (1 << 16)) as tmp:
        with tempfile.TemporaryDirectory(prefix="skelcache-abc-") as folder:
            scene = os.path.join(folder, "scene.usdc")
            if not layer.Export(scene):
                raise WriteFailed(f"{path}: the baked scene could not be handed to the Alembic writer")
            _write_in_child(path, {"path": str(tmp), "scene": scene, "times": times}, [])


def _single_mesh_layer(animation: dict[str, Any], positions: np.ndarray):
    """An animation without a source asset as a USD layer of one Mesh, /<name>."""
    from pxr import Sdf, Tf, UsdGeom, Vt

    from .usd.point_cache_write import sample_times

    layer = Sdf.Layer.CreateAnonymous("mesh.usda")
    layer.timeCodesPerSecond = float(animation.get("fps") or 30.0)
    spec = Sdf.PrimSpec(layer, Tf.MakeValidIdentifier(str(animation.get("name") or "mesh") or "mesh"), Sdf.SpecifierDef, "Mesh")
    counts = animation.get("face_vertex_counts")
    counts = np.zeros(0, np.int32) if counts is None else np.asarray(counts, dtype=np.int32)
    indices = animation.get("face_vertex_indices")
    indices = np.zeros(0, np.int32) if indices is None else np.asarray(indices, dtype=np.int32)
    Sdf.AttributeSpec(spec, "faceVertexCounts", Sdf.ValueTypeNames.IntArray).default = Vt.IntArray.FromNumpy(counts)
    Sdf.AttributeSpec(spec, "faceVertexIndices", Sdf.ValueTypeNames.IntArray).default = Vt.IntArray.FromNumpy(indices)
    Sdf.AttributeSpec(spec, "orientation", Sdf.ValueTypeNames.Token, Sdf.VariabilityUniform).default = UsdGeom.Tokens.rightHanded
    points = Sdf.AttributeSpec(spec, "points", Sdf.ValueTypeNames.Point3fArray).path
    for t, frame in zip(sample_times(animation, len(positions)), positions):
        layer.SetTimeSample(points, t, Vt.Vec3fArray.FromNumpy(frame))
    return layer


def _write_in_child(target: str, header: dict[str, Any], arrays: list[np.ndarray]) -> None:
    """Runs the archive writer's process, sending it `header` (and any `arrays` after it); raises
    WriteFailed when it does not end well."""
    import signal
    import socket
    import subprocess
    import sys
    import threading
    from pathlib import Path

    from . import _native
    from ._atomic import WriteFailed

    script = Path(__file__).with_name("_alembic_writer.py")
    # A socket, not a pipe: a writer that ends early is an EPIPE (MSG_NOSIGNAL), not a SIGPIPE,
    # whose default action the command line restores (src/cli/signals.rs).
    ours, theirs = socket.socketpair()
    errors: list[bytes] = []
    try:
        # -P: the script's folder (this package's modules, alembic.py among them) is not on its path.
        process = subprocess.Popen([sys.executable, "-P", str(script)], stdin=theirs, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    finally:
        theirs.close()
    drain = threading.Thread(target=lambda: errors.append(process.stderr.read()), daemon=True)
    drain.start()
    _native.track_child(process.pid)  # a stop by a signal is passed on to it and waited for
    try:
        flags = getattr(socket, "MSG_NOSIGNAL", 0)
        try:
            ours.sendall(json.dumps(header).encode() + b"\n", flags)
            for array in arrays:
                ours.sendall(memoryview(np.ascontiguousarray(array)).cast("B"), flags)
            ours.shutdown(socket.SHUT_WR)
        except OSError:
            pass  # the writer ended early: its exit says why
        code = process.wait()
    finally:
        _native.untrack_child(process.pid)
        ours.close()
    drain.join()
    if code != 0:
        lines = [line.strip() for line in b"".join(errors).decode(errors="replace").splitlines() if line.strip()]
        how = f"killed by {signal.Signals(-code).name}" if code < 0 else f"exit {code}"
        raise WriteFailed(f"{target}: the Alembic writer failed ({how}{': ' + lines[-1] if lines else ''})")
