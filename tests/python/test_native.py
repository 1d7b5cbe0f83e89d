"""The native module seen from Python: round trips through the Rust writers and readers, the
checks on what Python hands in, the bridge for readers written in Python, and read_gltf's arrays."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

import skelcache
from skelcache import _native
from conftest import DATA, ROOT


def wavy_grid(frames=5, side=4, seed=3):
    """A small animated grid of quads with values that are not round in binary or decimal."""
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.arange(side, dtype=np.float64), np.arange(side, dtype=np.float64))
    rest = np.stack([u.ravel(), v.ravel(), np.zeros(side * side)], axis=1)
    positions = np.stack([rest + 0.1 * np.sin(f + rest) + 1e-3 * rng.standard_normal(rest.shape) for f in range(frames)])
    counts, indices = [], []
    for r in range(side - 1):
        for c in range(side - 1):
            a = r * side + c
            counts.append(4)
            indices.extend([a, a + 1, a + side + 1, a + side])
    return positions.astype(np.float32), np.array(counts), np.array(indices)


@pytest.mark.parametrize("ext", ["pc2", "mdd"])
def test_point_cache_round_trip(tmp_path, ext):
    positions, _, _ = wavy_grid()
    path = tmp_path / f"grid.{ext}"
    skelcache.write(path, positions, fps=25.0, start_frame=0.0)
    back = skelcache.read(path)
    np.testing.assert_array_equal(back["positions"], positions)
    if ext == "mdd":  # MDD stores each frame's time in seconds; PC2 stores no rate at all
        assert back["fps"] == pytest.approx(25.0)
    assert back["face_vertex_counts"] is None


def test_obj_sequence_round_trip_keeps_quads(tmp_path):
    positions, counts, indices = wavy_grid()
    folder = tmp_path / "grid"
    skelcache.write(folder, positions, counts, indices, fps=24.0)
    back = skelcache.read(folder)
    np.testing.assert_array_equal(back["positions"], positions)
    assert back["face_vertex_counts"].tolist() == counts.tolist()
    assert back["face_vertex_indices"].tolist() == indices.tolist()


def test_pc2_bytes_follow_the_documented_layout(tmp_path):
    # Independent of the reader: the header and the first point decoded by hand (docs/DESIGN.md, "Formats").
    positions, _, _ = wavy_grid(frames=3)
    path = tmp_path / "grid.pc2"
    skelcache.write(path, positions, fps=30.0, start_frame=2.0)
    data = path.read_bytes()
    assert data[:12] == b"POINTCACHE2\0"
    version, points = np.frombuffer(data[12:20], "<i4")
    start, rate = np.frombuffer(data[20:28], "<f4")
    (samples,) = np.frombuffer(data[28:32], "<i4")
    assert (version, points, samples) == (1, 16, 3)
    assert start == 2.0
    assert rate == 1.0  # PC2's "sample rate" is frames per sample, not frames per second
    np.testing.assert_array_equal(np.frombuffer(data[32:], "<f4").reshape(3, 16, 3), positions)


def test_write_refuses_bad_arrays_and_writes_nothing(tmp_path):
    positions, counts, indices = wavy_grid()
    cases = [
        (positions[:, :, :2], r"shape \(frames, vertices, 3\)"),
        (positions[:0], r"no (frames|vertices)"),
    ]
    with_nan = positions.copy()
    with_nan[3, 7, 1] = np.nan
    cases.append((with_nan, r"frame 3, vertex 7 has a non-finite position"))
    for k, (bad, message) in enumerate(cases):
        path = tmp_path / f"bad{k}.pc2"
        with pytest.raises(skelcache.SkelcacheError, match=message):
            skelcache.write(path, bad)
        assert not path.exists()
    with pytest.raises(skelcache.SkelcacheError, match="must be given together"):
        skelcache.write(tmp_path / "faces", positions, counts)
    out_of_range = indices.copy()
    out_of_range[5] = 99
    with pytest.raises(skelcache.SkelcacheError, match="face vertex index 5 refers to vertex 99"):
        skelcache.write(tmp_path / "faces", positions, counts, out_of_range)
    with pytest.raises(skelcache.SkelcacheError, match=r"face_vertex_indices\[2\] = -1 is out of range"):
        skelcache.write(tmp_path / "faces", positions, counts, np.r_[indices[:2], -1, indices[3:]])
    assert not (tmp_path / "faces").exists()


def run_python(code: str) -> subprocess.CompletedProcess[str]:
    """Runs code in a fresh interpreter: registering a reader changes the process for good."""
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, cwd=ROOT, timeout=120)


def test_python_reader_bridge(tmp_path):
    script = f"""
        import numpy as np, skelcache
        from skelcache import _native
        calls = []
        def good(path, options):
            calls.append((path, options))
            t = np.arange(3, dtype=np.float64)[:, None, None]
            positions = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=np.float64) + t
            return {{"positions": positions, "face_vertex_counts": [3], "face_vertex_indices": [0, 1, 2],
                    "fps": 12, "start_frame": 5, "name": "tri"}}
        _native.register_reader("usd", good)
        a = skelcache.read({str(tmp_path / 'a.usda')!r}, prim="/Tri")
        assert a["positions"].dtype == np.float32 and a["positions"].shape == (3, 3, 3)
        assert a["positions"][2, 1].tolist() == [3.0, 2.0, 2.0]
        assert a["face_vertex_indices"].tolist() == [0, 1, 2] and a["fps"] == 12 and a["start_frame"] == 5
        assert calls[0][1] == {{"topology": None, "fps": None, "clip": None, "prim": "/Tri"}}, calls

        def failing(path, options):
            raise RuntimeError("the stage has no layer\\nsecond line")
        _native.register_reader("usd", failing)
        try:
            skelcache.read("b.usda")
        except skelcache.SkelcacheError as e:
            assert str(e) == "b.usda: the stage has no layer", str(e)
        else:
            raise SystemExit("no error")

        def nan(path, options):
            p = np.zeros((2, 4, 3)); p[1, 2, 0] = np.inf
            return {{"positions": p}}
        _native.register_reader("usd", nan)
        try:
            skelcache.read("c.usda")
        except skelcache.SkelcacheError as e:
            assert "c.usda" in str(e) and "frame 1, vertex 2 has a non-finite position" in str(e), str(e)
        else:
            raise SystemExit("no error")

        _native.register_reader("usd", lambda path, options: [1, 2])
        try:
            skelcache.read("d.usda")
        except skelcache.SkelcacheError as e:
            assert str(e) == "d.usda: the reader did not return a dict", str(e)
        else:
            raise SystemExit("no error")

        try:
            _native.register_reader("pc2", good)
        except skelcache.SkelcacheError as e:
            assert "only \\"alembic\\" and \\"usd\\"" in str(e), str(e)
        else:
            raise SystemExit("no error")
        print("bridge ok")
    """
    result = run_python(script)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "bridge ok"


def test_read_gltf_skin_matches_the_file(tmp_path):
    # CesiumMan's skin as pygltflib decodes it, independently of the Rust reader.
    from pygltflib import GLTF2

    path = DATA / "gltf" / "CesiumMan.gltf"
    gltf = GLTF2().load(str(path))
    skin = gltf.skins[0]
    # The reader names an unnamed joint node after its index, as CesiumMan's all are.
    names = [gltf.nodes[j].name or f"node_{j}" for j in skin.joints]
    accessor = gltf.accessors[skin.inverseBindMatrices]
    view = gltf.bufferViews[accessor.bufferView]
    blob = gltf.get_data_from_buffer_uri(gltf.buffers[view.buffer].uri)
    start = (view.byteOffset or 0) + (accessor.byteOffset or 0)
    # glTF stores matrices column-major: reshape to (J, 4, 4) and transpose each.
    inverse_bind = np.frombuffer(blob[start : start + 64 * accessor.count], "<f4").reshape(-1, 4, 4).transpose(0, 2, 1)
    child_to_parent = {c: p for p, node in enumerate(gltf.nodes) for c in (node.children or [])}

    read = skelcache.read_gltf(path)
    truth = read["truth"]
    assert read["positions"].shape[1] == 3273
    assert [c["name"] for c in read["clips"]] and read["clip"] == read["clips"][0]["name"]
    order = [truth["joint_names"].index(n) for n in names]
    assert sorted(truth["joint_names"]) == sorted(names)
    bind = truth["bind_transforms"][order]
    np.testing.assert_allclose(bind @ inverse_bind, np.broadcast_to(np.eye(4), bind.shape), atol=1e-4)
    for k, joint in enumerate(skin.joints):
        parent_node = child_to_parent.get(joint)
        parent = truth["parents"][order[k]]
        if parent_node in skin.joints:
            assert parent >= 0 and truth["joint_names"][parent] == names[skin.joints.index(parent_node)]
        else:
            assert parent == -1
    # The weights as the file stores them, normalised per vertex (CesiumMan has one primitive; 210
    # of its vertices sum to as little as 0.57), their joints named through the file's skin.joints.
    primitive = gltf.meshes[0].primitives[0]

    def attribute(index, dtype, width):
        acc = gltf.accessors[index]
        view = gltf.bufferViews[acc.bufferView]
        start = (view.byteOffset or 0) + (acc.byteOffset or 0)
        item = np.dtype(dtype).itemsize * width
        stride = view.byteStride or item
        rows = [np.frombuffer(blob[start + i * stride : start + i * stride + item], dtype) for i in range(acc.count)]
        return np.stack(rows)

    file_weights = attribute(primitive.attributes.WEIGHTS_0, "<f4", 4)
    assert gltf.accessors[primitive.attributes.JOINTS_0].componentType == 5123  # unsigned short
    file_joints = attribute(primitive.attributes.JOINTS_0, "<u2", 4)
    assert truth["weights"].shape == truth["joint_indices"].shape == (3273, 4)
    np.testing.assert_allclose(truth["weights"], file_weights / file_weights.sum(axis=1, keepdims=True), rtol=1e-6, atol=1e-7)
    used = file_weights > 0
    got_names = np.array(truth["joint_names"])[truth["joint_indices"]]
    want_names = np.array(names)[file_joints]
    assert (got_names[used] == want_names[used]).all()
    assert truth["joint_world"].shape == (read["positions"].shape[0], len(names), 4, 4)


@pytest.mark.parametrize("name", ["CesiumMan.gltf", "Fox.glb"])
def test_read_gltf_truth_arrays_skin_into_the_point_cache(name):
    # Linear blend skinning written out in numpy with the documented conventions (row-major 4x4
    # acting on column vectors): a transposed or column-major matrix would miss by the mesh's size.
    read = skelcache.read_gltf(DATA / "gltf" / name)
    truth = read["truth"]
    frames = read["positions"].shape[0]
    assert truth["joint_world"].shape[0] == frames >= 2
    rest = np.c_[truth["rest_positions"].astype(np.float64), np.ones(len(truth["rest_positions"]))]
    diagonal = np.linalg.norm(np.ptp(read["positions"][0], axis=0))
    inverse_bind = np.linalg.inv(truth["bind_transforms"])
    for f in (0, frames // 2, frames - 1):
        skinning = truth["joint_world"][f] @ inverse_bind
        moved = np.einsum("jab,vb->vja", skinning, rest)
        chosen = moved[np.arange(len(rest))[:, None], truth["joint_indices"]]
        expected = (truth["weights"][..., None].astype(np.float64) * chosen).sum(axis=1)[:, :3]
        assert np.abs(expected - read["positions"][f]).max() < 1e-5 * diagonal
    assert np.abs(read["positions"][frames // 2] - read["positions"][0]).max() > 1e-3 * diagonal


def test_frame_bounds_match_numpy():
    positions = np.random.default_rng(3).normal(size=(7, 50, 3)).astype(np.float32)
    bounds = _native.frame_bounds(positions)
    assert bounds.shape == (7, 2, 3)
    np.testing.assert_array_equal(bounds[:, 0], positions.min(axis=1))
    np.testing.assert_array_equal(bounds[:, 1], positions.max(axis=1))
    with pytest.raises(_native.SkelcacheError, match="shape"):
        _native.frame_bounds(np.zeros((3, 4), dtype=np.float32))


def test_bridge_faults_are_told_apart_from_bad_input(tmp_path):
    """An exception of skelcache's own Python side that is not about the input (a TypeError, say)
    is reported as an internal error, not as a fault of the user's file; a UsdInputError names
    the file as it is."""
    script = f"""
        import skelcache
        from skelcache import _native
        from skelcache.bridge import Bridge
        from skelcache.usd.errors import UsdInputError

        class Broken(Bridge):
            def read_rig_stage(self, path, frames, blend_shapes="always"):
                raise TypeError("cannot unpack non-iterable NoneType object")

        class Refusing(Bridge):
            def read_rig_stage(self, path, frames, blend_shapes="always"):
                raise UsdInputError(path + ": no SkelRoot: this is not a rig stage")

        stage = {str(tmp_path / 'rig.usda')!r}
        for bridge, expected in [(Broken(), "internal error"), (Refusing(), "no SkelRoot")]:
            _native.register_bridge(bridge)
            try:
                skelcache.bake(stage, {str(tmp_path / 'out.pc2')!r})
            except skelcache.SkelcacheError as e:
                assert expected in str(e) and ("internal" in str(e)) == (expected == "internal error"), str(e)
                assert "rig.usda" in str(e), str(e)
            else:
                raise SystemExit("no error")
        print("faults ok")
    """
    result = run_python(script)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "faults ok"
