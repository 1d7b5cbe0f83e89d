"""Reading a rig stage back through pxr's UsdSkel, with an artist's override layer composed."""

import numpy as np

from numpy_rigs import chain_rig, dense_blend_shapes, rotation
from skelcache.usd import read_point_cache, write_rig_stage
from skelcache.usd.point_cache_write import write_point_cache_stage
from skelcache.usd.rig_read import read_rig_stage
from skelcache.usd.rig_stage import local_transforms
from skelcache.usd.validate import validate_stage


def test_rig_reads_back_as_written(tmp_path):
    rig = chain_rig(frames=6, joints=4, influences=3, blend_shapes=2, seed=7)
    back = read_rig_stage(write_rig_stage(tmp_path / "rig.usdc", rig))
    np.testing.assert_allclose(back["joint_world"], rig["joint_world"], atol=1e-5)
    np.testing.assert_allclose(back["bind_transforms"], rig["bind_transforms"], atol=1e-9)
    np.testing.assert_array_equal(back["parents"], rig["parents"])
    np.testing.assert_array_equal(back["joint_indices"], rig["joint_indices"])
    np.testing.assert_allclose(back["joint_weights"], rig["joint_weights"], atol=1e-7)
    np.testing.assert_allclose(dense_blend_shapes(back), rig["blend_shape_offsets"], atol=1e-7)
    np.testing.assert_allclose(back["blend_shape_weights"], rig["blend_shape_weights"], atol=1e-7)
    np.testing.assert_allclose(back["rest_positions"], rig["rest_positions"], atol=1e-6)
    assert back["times"].tolist() == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    # Without a detail model, "unless-model" still reads the shapes (a bake blends them).
    plain = read_rig_stage(tmp_path / "rig.usdc", blend_shapes="unless-model")
    np.testing.assert_allclose(dense_blend_shapes(plain), rig["blend_shape_offsets"], atol=1e-7)


def test_blend_shape_weights_are_skipped_only_when_a_model_predicts_them(small_rig):
    from pxr import Usd

    full = read_rig_stage(small_rig)
    lean = read_rig_stage(small_rig, blend_shapes="unless-model")
    assert len(full["blend_shape_names"]) > 2 and lean["blend_shape_names"] == full["blend_shape_names"]
    assert full["blend_shape_weights"].shape == (len(full["times"]), len(full["blend_shape_names"]))
    # The offsets are the model's basis and always read; the weights are what the model predicts.
    np.testing.assert_array_equal(dense_blend_shapes(lean), dense_blend_shapes(full))
    assert lean["blend_shape_weights"] is None
    stage = Usd.Stage.Open(str(small_rig))
    assert lean["detail_model"]["payload"] == bytes(stage.GetPrimAtPath("/Character/DetailModel").GetAttribute("skelcache:payload").Get())
    np.testing.assert_allclose(lean["joint_world"], full["joint_world"])


def test_sparse_blend_shape_offsets_read_back_in_place(tmp_path):
    from pxr import Usd

    rig = chain_rig(frames=4, joints=3, influences=2, blend_shapes=3, seed=9)
    rig["blend_shape_offsets"][1, 2:] = 0.0  # shape 1 moves two points only
    path = write_rig_stage(tmp_path / "rig.usdc", rig)
    stage = Usd.Stage.Open(str(path))
    assert list(stage.GetPrimAtPath("/Character/Body/Detail_1").GetAttribute("pointIndices").Get()) == [0, 1]
    back = read_rig_stage(path)
    assert back["blend_shape_point_indices"][1].tolist() == [0, 1]
    np.testing.assert_allclose(dense_blend_shapes(back), rig["blend_shape_offsets"], atol=1e-7)


def test_override_layer_edit_is_composed(tmp_path):
    from pxr import Gf, Usd

    rig = chain_rig(frames=5, joints=3, seed=8)
    write_rig_stage(tmp_path / "rig.usda", rig)
    # A DCC's edit: a layer over the rig that rotates joint 1 by 0.5 rad more at every frame.
    edit = Usd.Stage.CreateNew(str(tmp_path / "edit.usda"))
    edit.GetRootLayer().subLayerPaths.append("rig.usda")
    anim = edit.GetPrimAtPath("/Character/Skeleton/Anim")
    attr = anim.GetAttribute("rotations")
    extra = rotation([0, 0, 1], 0.5)
    local = local_transforms(rig["joint_world"], rig["parents"])
    # read every sample before writing any: the stronger layer's samples hide all the weaker ones
    original = [list(attr.Get(1.0 + f)) for f in range(5)]
    for f, values in enumerate(original):
        local[f, 1, :3, :3] = local[f, 1, :3, :3] @ extra
        values[1] = Gf.Quatf(Gf.Matrix4d(local[f, 1].T.tolist()).ExtractRotationQuat())
        attr.Set(values, 1.0 + f)
    edit.GetRootLayer().Save()
    expected = local.copy()
    for f in range(5):
        for j in (1, 2):
            expected[f, j] = expected[f, rig["parents"][j]] @ local[f, j]
    back = read_rig_stage(tmp_path / "edit.usda")
    np.testing.assert_allclose(back["joint_world"], expected, atol=1e-5)
    assert np.abs(back["joint_world"][:, 2] - rig["joint_world"][:, 2]).max() > 0.1
    sub = read_rig_stage(tmp_path / "edit.usda", frames=(2.0, 4.0))
    np.testing.assert_allclose(sub["joint_world"], expected[1:4], atol=1e-5)


def test_point_cache_stage_round_trip_and_is_clean(tmp_path):
    rng = np.random.default_rng(4)
    animation = {
        "positions": rng.normal(size=(5, 4, 3)).astype(np.float32),
        "face_vertex_counts": np.array([3, 3], np.int32),
        "face_vertex_indices": np.array([0, 1, 2, 0, 2, 3], np.int32),
        "fps": 30.0,
        "start_frame": 10.0,
    }
    path = write_point_cache_stage(tmp_path / "baked.usdc", animation, confidence=np.linspace(1, 0, 5))
    back = read_point_cache(path)
    np.testing.assert_array_equal(back["positions"], animation["positions"])
    assert back["start_frame"] == 10.0 and back["fps"] == 30.0
    report = validate_stage(path)
    assert report.exit_code == 0, [p.as_dict() for p in report.problems]
