"""The Alembic archive writer's process (skelcache.alembic.write_alembic starts it with this file's
path; it imports nothing of skelcache). Alembic's C++ writer ends the process that runs it when a
write fails (a full disk: std::ios_failure thrown where nothing catches it, so std::terminate and
SIGABRT): here that ends only this process, and the command that started it says why.

On stdin: a JSON line (path, fps, start, name, frames, vertices, counts, indices), then the face
vertex counts and indices (int32, `counts` and `indices` of them, the faces already clockwise),
then the frames' points (float32, frames x vertices x 3), one frame after another. Exit 0 when the
archive is written whole; otherwise one line on stderr and a non-zero exit."""

import json
import sys


def read_exactly(stream, n: int) -> bytes:
    data = stream.read(n)
    if len(data) != n:
        raise EOFError(f"the writer's input ended after {len(data)} of {n} bytes")
    return data


def main() -> int:
    import imath
    import numpy as np
    from alembic3d import Abc, AbcCoreAbstract, AbcGeom

    stream = sys.stdin.buffer
    header = json.loads(stream.readline())
    vertices = int(header["vertices"])

    def int_array(count: int):
        values = np.frombuffer(read_exactly(stream, 4 * count), dtype=np.int32)
        array = imath.IntArray(len(values))
        np.asarray(array)[:] = values
        return array

    face_counts = int_array(int(header["counts"]))
    face_indices = int_array(int(header["indices"]))
    fps = float(header["fps"])
    archive = Abc.OArchive(header["path"])
    sampling = archive.addTimeSampling(AbcCoreAbstract.TimeSampling(1.0 / fps, float(header["start"]) / fps))
    mesh = AbcGeom.OPolyMesh(archive.getTop(), header["name"], sampling)
    schema = mesh.getSchema()
    for _ in range(int(header["frames"])):
        points = imath.V3fArray(vertices)
        np.asarray(points)[:] = np.frombuffer(read_exactly(stream, 12 * vertices), dtype=np.float32).reshape(vertices, 3)
        schema.set(AbcGeom.OPolyMeshSchemaSample(points, face_indices, face_counts))
    del schema, mesh, archive  # the archive is finished when its last reference goes
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except Exception as e:  # one line for the command that started this process
        text = str(e).strip().splitlines()
        print(f"{type(e).__name__}: {text[0] if text else ''}", file=sys.stderr)
        sys.exit(1)
