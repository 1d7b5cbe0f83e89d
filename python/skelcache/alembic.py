"""Alembic (.abc, Ogawa) point caches, read through the official PyAlembic (the alembic3d wheel).

What is read: one animated PolyMesh (the first one found depth-first whose points have more than
one sample, or the one named by ``prim``), every sample of its points, its faces, and the frame
rate and start frame from the points' time sampling.

Winding: Alembic stores faces clockwise (Maya's convention seen from the front). skelcache
reverses every face to counter-clockwise, the convention of OBJ, glTF and USD's default
``rightHanded`` orientation, so the faces keep their outward normals in everything skelcache
writes. Face ``[a, b, c, d]`` in the file becomes ``[d, c, b, a]``; the face order is unchanged.

Alembic records no up axis or unit; both are left unknown (Alembic from Maya and Houdini is
conventionally Y-up; Blender converts its Z-up to Y-up on export).
"""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np

from ._atomic import replacing
from ._native import SkelcacheError

__all__ = ["read_alembic", "reader", "reverse_faces", "list_polymeshes"]

# Ogawa archives start with these bytes; HDF5 Alembic (the pre-2013 backend) is not read by alembic3d.
_OGAWA_MAGIC = b"Ogawa"
_HDF5_MAGIC = b"\x89HDF"


def _modules():
    try:
        from alembic3d import Abc, AbcGeom
    except ImportError as e:  # an optional dependency: say how to get it
        raise SkelcacheError(
            f"reading Alembic needs the alembic3d package (pip install alembic3d): {e}"
        ) from None
    return Abc, AbcGeom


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


def _frame_timing(path: str, time_sampling, samples: int) -> tuple[float, float]:
    """(fps, start frame) of a time sampling whose samples are evenly spaced."""
    kind = time_sampling.getTimeSamplingType()
    if kind.isUniform():
        step = float(kind.getTimePerCycle())
    else:
        times = np.array([time_sampling.getSampleTime(i) for i in range(samples)], dtype=np.float64)
        steps = np.diff(times)
        step = float(np.median(steps))
        if step <= 0 or np.max(np.abs(steps - step)) > 1e-6 * max(step, 1e-12):
            worst = int(np.argmax(np.abs(steps - step)))
            raise SkelcacheError(
                f"{path}: the point samples are not evenly spaced in time (sample {worst + 1} is "
                f"{steps[worst]:.6g} s after sample {worst}, most are {step:.6g} s apart); a point cache needs a fixed rate"
            )
    if not (np.isfinite(step) and step > 0):
        raise SkelcacheError(f"{path}: the time sampling has a step of {step} s; it must be positive")
    fps = 1.0 / step
    start = float(time_sampling.getSampleTime(0)) * fps
    # Rates and frames are stored as seconds in doubles: 1/24 s reads back as 24.000000000000004 fps.
    fps = float(round(fps)) if abs(fps - round(fps)) < 1e-6 else fps
    start = float(round(start)) if abs(start - round(start)) < 1e-6 else start
    return fps, start


def read_alembic(path: str | os.PathLike[str], prim: str | None = None) -> dict[str, Any]:
    """Reads the animated PolyMesh of an Ogawa .abc as the dict ``skelcache.read`` returns.

    ``prim`` names the mesh by its full name ("/Bone/BoneShape") or by its own name ("BoneShape").
    Faces come back counter-clockwise (see the module's notes).
    """
    path = os.fspath(path)
    Abc, AbcGeom = _modules()
    archive = _open(path)
    try:
        meshes = _polymeshes(archive)
        if not meshes:
            raise SkelcacheError(f"{path}: the archive has no PolyMesh")
        schemas = [AbcGeom.IPolyMesh(m, Abc.WrapExistingFlag.kWrapExisting).getSchema() for m in meshes]
        names = [m.getFullName() for m in meshes]
        if prim is not None:
            chosen = [i for i, m in enumerate(meshes) if prim in (m.getFullName(), m.getName())]
            if not chosen:
                raise SkelcacheError(f"{path}: no PolyMesh named {prim!r} (the archive has {', '.join(names)})")
            index = chosen[0]
        else:
            animated = [i for i, s in enumerate(schemas) if s.getNumSamples() > 1]
            if not animated:
                raise SkelcacheError(
                    f"{path}: no animated PolyMesh: {', '.join(names)} each have a single sample"
                )
            index = animated[0]
        obj, schema = meshes[index], schemas[index]
        samples = int(schema.getNumSamples())
        if samples < 2:
            raise SkelcacheError(f"{path}: {names[index]} has {samples} sample(s); at least 2 are needed")

        sampling = schema.getTimeSampling()

        def sample_at(s: int):
            # Boost.Python resolves ISampleSelector(int) to the time overload (seconds), not the
            # index one: select each sample by its own time instead.
            return schema.getValue(Abc.ISampleSelector(sampling.getSampleTime(s), Abc.ISampleSelector.TimeIndexType.kNearIndex))

        first = sample_at(0)
        vertices = len(first.getPositions())
        counts = np.array(first.getFaceCounts(), dtype=np.int32)
        indices_cw = np.array(first.getFaceIndices(), dtype=np.int32)
        changing_faces = schema.getTopologyVariance() == AbcGeom.MeshTopologyVariance.kHeterogenousTopology

        positions = np.empty((samples, vertices, 3), dtype=np.float32)
        for s in range(samples):
            sample = first if s == 0 else sample_at(s)
            points = np.asarray(sample.getPositions(), dtype=np.float32)
            if points.shape != (vertices, 3):
                raise SkelcacheError(
                    f"{path}: {names[index]} sample {s} has {len(points)} points but sample 0 has {vertices}"
                )
            if changing_faces and s > 0:
                if not (
                    np.array_equal(np.asarray(sample.getFaceCounts()), counts)
                    and np.array_equal(np.asarray(sample.getFaceIndices()), indices_cw)
                ):
                    raise SkelcacheError(
                        f"{path}: {names[index]} changes its faces at sample {s}; a point cache needs one topology"
                    )
            positions[s] = points

        fps, start_frame = _frame_timing(path, schema.getTimeSampling(), samples)
    except RuntimeError as e:
        raise SkelcacheError(f"{path}: corrupt or truncated Alembic archive: {e}") from None

    if counts.size and (counts.min() < 3 or int(counts.sum()) != indices_cw.size):
        raise SkelcacheError(
            f"{path}: {names[index]} has inconsistent faces ({counts.size} faces, counts summing to "
            f"{int(counts.sum())}, {indices_cw.size} indices)"
        )
    return {
        "positions": positions,
        "face_vertex_counts": counts,
        "face_vertex_indices": reverse_faces(counts, indices_cw).astype(np.int32),
        "fps": fps,
        "start_frame": start_frame,
        "name": obj.getName(),
        "up_axis": None,
        "meters_per_unit": None,
        "pieces": [],
    }


def reader(path: str, options: dict[str, Any]) -> dict[str, Any]:
    """The reader registered with the native module for format "alembic"."""
    return read_alembic(path, prim=options.get("prim"))


def write_alembic(path: str | os.PathLike[str], animation: dict[str, Any]) -> None:
    """Writes a point cache (the dict ``read`` returns) as an Ogawa .abc holding one animated
    PolyMesh, /<name>, sampled uniformly at the animation's rate from its start frame. Faces are
    written clockwise, Alembic's convention (the reverse of what ``read_alembic`` returns), through a
    temporary file renamed at the end.

    The archive is written by a process of its own (skelcache/_alembic_writer.py), the points
    streamed to it frame by frame: Alembic's C++ writer aborts the process it runs in when a write
    fails (std::ios_failure thrown through a destructor: "terminate called", SIGABRT), which no
    Python code can catch. Checking free space first would not do (it changes while the archive is
    written, and a file size limit or a quota is not free space), nor would writing elsewhere and
    copying (the other place fills up the same way, and the archive would be held twice). Here the
    abort ends only the writer's process; its failure is named by the OS's reason for a Python
    write into the same temporary (skelcache._atomic.replacing), and the temporary is removed."""
    _modules()  # alembic3d installed, or a clear error
    path = os.fspath(path)
    positions = np.asarray(animation["positions"], dtype=np.float32)
    if positions.ndim != 3 or positions.shape[2] != 3 or len(positions) == 0:
        raise SkelcacheError(f"{path}: positions must have shape (frames, vertices, 3)")
    fps = float(animation.get("fps") or 30.0)
    start = float(animation.get("start_frame") or 0.0)
    counts = animation.get("face_vertex_counts")
    counts = np.zeros(0, np.int32) if counts is None else np.asarray(counts, dtype=np.int32)
    indices = animation.get("face_vertex_indices")
    indices = np.zeros(0, np.int32) if indices is None else reverse_faces(counts, np.asarray(indices, dtype=np.int32)).astype(np.int32)
    name = str(animation.get("name") or "mesh") or "mesh"
    expected = positions.nbytes + counts.nbytes + indices.nbytes + (1 << 16)
    with replacing(path, expected_bytes=expected) as tmp:
        header = {"path": str(tmp), "fps": fps, "start": start, "name": name, "frames": len(positions),
                  "vertices": positions.shape[1], "counts": len(counts), "indices": len(indices)}
        _write_in_child(path, header, [counts, indices, *positions])


def _write_in_child(target: str, header: dict[str, Any], arrays: list[np.ndarray]) -> None:
    """Runs the archive writer's process, sending it `header` and `arrays`; raises WriteFailed when
    it does not end well."""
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
