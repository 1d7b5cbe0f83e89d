"""The Alembic reader, checked against a direct read of the same file with alembic3d."""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest
from alembic3d import Abc, AbcGeom

import skelcache
from conftest import BONE_ANIM, run


def direct_read(path):
    """Every sample of /Bone/BoneShape, straight from PyAlembic, with no skelcache code involved."""
    archive = Abc.IArchive(str(path))
    bone = archive.getTop().getChild("Bone")
    mesh = AbcGeom.IPolyMesh(bone.getChild("BoneShape"), Abc.WrapExistingFlag.kWrapExisting)
    schema = mesh.getSchema()
    frames = []
    sampling = schema.getTimeSampling()
    for i in range(schema.getNumSamples()):
        # Boost.Python resolves ISampleSelector(int) to the *time* overload: select by sample time.
        selector = Abc.ISampleSelector(sampling.getSampleTime(i), Abc.ISampleSelector.TimeIndexType.kNearIndex)
        assert selector.getRequestedTime() == sampling.getSampleTime(i)
        sample = schema.getValue(selector)
        frames.append(np.array([[p.x, p.y, p.z] for p in sample.getPositions()], dtype=np.float32))
    first = schema.getValue(Abc.ISampleSelector(0))
    counts = [int(n) for n in first.getFaceCounts()]
    indices = [int(i) for i in first.getFaceIndices()]
    step = schema.getTimeSampling().getTimeSamplingType().getTimePerCycle()
    start = schema.getTimeSampling().getSampleTime(0)
    frames = np.stack(frames)
    # Bone_Anim moves on every frame: equal neighbours mean samples were selected wrongly.
    assert (np.abs(np.diff(frames, axis=0)).max(axis=(1, 2)) > 0).all()
    return frames, counts, indices, step, start


@pytest.fixture(scope="module")
def truth():
    return direct_read(BONE_ANIM)


@pytest.fixture(scope="module")
def anim():
    return skelcache.read(BONE_ANIM)


def test_bone_anim_has_every_sample_exactly(anim, truth):
    positions, _, _, _, _ = truth
    assert positions.shape == (400, 754, 3)
    assert anim["positions"].shape == (400, 754, 3)
    assert anim["positions"].dtype == np.float32
    np.testing.assert_array_equal(anim["positions"], positions)
    # The motion really is animated: a reader returning sample 0 four hundred times would fail above,
    # and this says the test data can catch it.
    assert np.abs(positions[200] - positions[0]).max() > 0.1


def test_faces_are_the_files_faces_reversed_to_counter_clockwise(anim, truth):
    _, counts, indices, _, _ = truth
    assert len(counts) == 752 and set(counts) == {4}
    expected = []
    start = 0
    for n in counts:
        expected.extend(reversed(indices[start : start + n]))
        start += n
    assert anim["face_vertex_counts"].dtype == np.int32
    assert anim["face_vertex_counts"].tolist() == counts
    assert anim["face_vertex_indices"].tolist() == expected


def test_frame_rate_and_start_come_from_the_time_sampling(anim, truth):
    _, _, _, step, start = truth
    assert step == pytest.approx(1 / 24)
    assert anim["fps"] == 24.0
    assert anim["start_frame"] == pytest.approx(start * 24)
    assert anim["start_frame"] == 1.0
    assert anim["name"] == "BoneShape"


def test_prim_chooses_the_mesh_by_full_or_short_name(truth):
    positions = truth[0]
    for prim in ("/Bone/BoneShape", "BoneShape"):
        np.testing.assert_array_equal(skelcache.read(BONE_ANIM, prim=prim)["positions"], positions)
    with pytest.raises(skelcache.SkelcacheError, match=r"Bone_Anim\.abc: no PolyMesh named 'Nose'.*/Bone/BoneShape"):
        skelcache.read(BONE_ANIM, prim="Nose")


def test_info_json_through_the_console_script(skelcache_cli, truth):
    positions = truth[0]
    result = run(skelcache_cli, "info", str(BONE_ANIM), "--json")
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    assert info["format"] == "alembic"
    assert (info["frames"], info["vertices"], info["faces"]) == (400, 754, 752)
    assert info["fps"] == 24.0
    flat = positions.reshape(-1, 3)
    np.testing.assert_array_equal(np.float32(info["bbox"]["min"]), flat.min(axis=0))
    np.testing.assert_array_equal(np.float32(info["bbox"]["max"]), flat.max(axis=0))
    lo, hi = positions[0].min(axis=0).astype(np.float64), positions[0].max(axis=0).astype(np.float64)
    assert info["bbox"]["diagonal"] == pytest.approx(np.linalg.norm(hi - lo), rel=1e-6)


def test_python_api_errors_are_skelcache_errors_naming_the_file(tmp_path):
    not_alembic = tmp_path / "notes.abc"
    not_alembic.write_text("hello, I am text\n")
    with pytest.raises(skelcache.SkelcacheError, match=r"notes\.abc: not an Alembic \(Ogawa\) file"):
        skelcache.read(not_alembic)
    assert issubclass(skelcache.SkelcacheError, ValueError)
    with pytest.raises(ValueError, match=r"missing\.abc: no such file"):
        skelcache.read(tmp_path / "missing.abc")


def bad_alembic_files(tmp_path):
    text = tmp_path / "text.abc"
    text.write_text("not an archive\n")
    truncated = tmp_path / "truncated.abc"
    truncated.write_bytes(BONE_ANIM.read_bytes()[:3000])
    hdf5 = tmp_path / "old.abc"
    hdf5.write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(64))
    return [
        (text, "not an Alembic (Ogawa) file"),
        (truncated, "corrupt or truncated Alembic archive"),
        (hdf5, "HDF5 Alembic archive"),
        (tmp_path / "absent.abc", "no such file"),
    ]


def test_bad_alembic_input_is_one_line_and_exit_1_from_the_console_script(skelcache_cli, tmp_path):
    for path, message in bad_alembic_files(tmp_path):
        result = run(skelcache_cli, "info", str(path))
        assert result.returncode == 1, (path, result.stderr)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1, result.stderr
        assert lines[0].startswith("skelcache: error: ")
        assert str(path) in lines[0] and message in lines[0], lines[0]
        # The file is named once, not once by the Python reader and again by the Rust bridge.
        assert lines[0].count(path.name) == 1, lines[0]
        assert result.stdout == ""


def test_a_static_mesh_is_refused_when_no_prim_is_animated(tmp_path):
    # An archive holding one PolyMesh with a single sample, written with alembic3d itself.
    from imath import IntArray, V3f, V3fArray

    path = tmp_path / "static.abc"
    archive = Abc.OArchive(str(path))
    mesh = AbcGeom.OPolyMesh(archive.getTop(), "Tri")
    points = V3fArray(3)
    for i, p in enumerate([(0, 0, 0), (1, 0, 0), (0, 1, 0)]):
        points[i] = V3f(*p)
    indices, counts = IntArray(3), IntArray(1)
    for i in range(3):
        indices[i] = i
    counts[0] = 3
    mesh.getSchema().set(AbcGeom.OPolyMeshSchemaSample(points, indices, counts))
    del mesh, archive  # closes the archive
    with pytest.raises(skelcache.SkelcacheError, match=r"static\.abc: no animated PolyMesh: /Tri"):
        skelcache.read(path)
    with pytest.raises(skelcache.SkelcacheError, match=r"static\.abc: /Tri has 1 sample"):
        skelcache.read(path, prim="Tri")


def test_a_copied_archive_reads_the_same(tmp_path, truth):
    # The reader depends on nothing but the file: a copy elsewhere gives the same animation.
    copy = tmp_path / "copy.abc"
    shutil.copyfile(BONE_ANIM, copy)
    np.testing.assert_array_equal(skelcache.read(copy)["positions"], truth[0])


def test_console_script_prim_and_corrupt_points(skelcache_cli, tmp_path):
    result = run(skelcache_cli, "info", str(BONE_ANIM), "--prim", "/Bone/Nose")
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [
        f"skelcache: error: {BONE_ANIM}: no PolyMesh named '/Bone/Nose' (the archive has /Bone/BoneShape)"
    ]
    # Eight 0xff bytes inside the point data decode as NaN: reported by frame and vertex.
    data = bytearray(BONE_ANIM.read_bytes())
    data[2_000_000:2_000_008] = b"\xff" * 8
    corrupt = tmp_path / "corrupt.abc"
    corrupt.write_bytes(bytes(data))
    result = run(skelcache_cli, "info", str(corrupt), "--json")
    assert result.returncode == 1 and result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1
    assert re.search(r"corrupt\.abc: /Bone/BoneShape: frame \d+ \(time [\d.]+\), vertex \d+ has a non-finite position", lines[0]), lines[0]
