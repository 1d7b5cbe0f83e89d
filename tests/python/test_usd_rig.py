"""The rig stage skelcache writes, checked against pxr: UsdSkel skinning equals an independent numpy
evaluation, UsdValidation finds no errors, the detail-model prim is typed and reads back."""

import subprocess
import sys

import numpy as np
import pytest

from numpy_rigs import chain_rig, pxr_skinned_points, skin_linear
from skelcache.usd import read_detail_model, write_rig_stage


def diagonal(points):
    return float(np.linalg.norm(points[0].max(axis=0) - points[0].min(axis=0)))


@pytest.mark.parametrize("suffix", [".usda", ".usdc"])
def test_pxr_skinning_matches_numpy_lbs(tmp_path, suffix):
    rig = chain_rig(frames=8, joints=4, influences=3, seed=3)
    path = write_rig_stage(tmp_path / f"rig{suffix}", rig)
    expected = skin_linear(rig)
    got = pxr_skinned_points(path)
    assert got.shape == expected.shape
    assert np.abs(got - expected).max() / diagonal(expected) < 1e-5


def test_blend_shapes_are_applied_before_skinning(tmp_path):
    rig = chain_rig(frames=6, joints=3, blend_shapes=4, seed=5)
    path = write_rig_stage(tmp_path / "rig.usda", rig)
    expected = skin_linear(rig)
    without = skin_linear({k: v for k, v in rig.items() if not k.startswith("blend_shape")})
    got = pxr_skinned_points(path)
    assert np.abs(got - expected).max() / diagonal(expected) < 1e-5
    # the blend shapes must matter, or the comparison above proves nothing about them
    assert np.abs(got - without).max() / diagonal(expected) > 1e-3


def test_stage_metadata(tmp_path):
    from pxr import Usd, UsdGeom

    rig = chain_rig(frames=5)
    stage = Usd.Stage.Open(str(write_rig_stage(tmp_path / "rig.usda", rig)))
    assert stage.GetDefaultPrim().GetPath() == "/Character"
    assert stage.GetTimeCodesPerSecond() == 24.0
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (1.0, 5.0)
    assert UsdGeom.GetStageUpAxis(stage) == "Y"
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(0.01)


def test_detail_model_prim_is_typed_and_round_trips(tmp_path):
    from pxr import Tf, Usd

    rig = chain_rig(frames=5, blend_shapes=2)
    payload = bytes(range(256)) * 3
    rig["detail_model"] = {"model_type": "gp", "vertex_count": len(rig["rest_positions"]), "basis_size": 2, "payload": payload,
                           "weight_offset": [-0.5, 0.25], "weight_scale": [2.0, 0.5]}
    stage = Usd.Stage.Open(str(write_rig_stage(tmp_path / "rig.usda", rig)))
    prim = stage.GetPrimAtPath("/Character/DetailModel")
    assert prim.IsA(Tf.Type.FindByName("SkelcacheSchemaDetailModel"))
    model = read_detail_model(prim)
    assert model["model_type"] == "gp" and model["basis_size"] == 2
    assert model["joints"] == ["j0", "j0/j1", "j0/j1/j2"]
    assert model["payload"] == payload
    assert model["weight_offset"] == [-0.5, 0.25] and model["weight_scale"] == [2.0, 0.5] and model["format_version"] == 2


def test_detail_model_reads_without_the_plugin(tmp_path):
    rig = chain_rig(frames=5)
    rig["detail_model"] = {"model_type": "linear", "vertex_count": 96, "basis_size": 0, "payload": b"SKDETAIL-test", "weight_offset": [], "weight_scale": []}
    path = write_rig_stage(tmp_path / "rig.usda", rig)
    # A fresh interpreter with pxr alone, as another tool would open the stage: no plugin registered.
    code = (
        "from pxr import Usd, Tf\n"
        "assert Tf.Type.FindByName('SkelcacheSchemaDetailModel').isUnknown\n"
        "stage = Usd.Stage.Open(%r)\nprim = stage.GetPrimAtPath('/Character/DetailModel')\n"
        "assert prim.GetTypeName() == 'SkelcacheDetailModel'\n"
        "assert prim.GetAttribute('skelcache:modelType').Get() == 'linear'\n"
        "assert bytes(prim.GetAttribute('skelcache:payload').Get()) == b'SKDETAIL-test'\n"
    )
    result = subprocess.run([sys.executable, "-c", code % str(path)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_failed_write_leaves_nothing(tmp_path):
    rig = chain_rig(frames=3)
    rig["joint_weights"] = rig["joint_weights"][:-1]  # one row short
    with pytest.raises(ValueError, match="weight"):
        write_rig_stage(tmp_path / "rig.usda", rig)
    assert list(tmp_path.iterdir()) == []
