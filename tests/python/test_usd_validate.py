"""Each way a rig stage can be broken that UsdValidation lets pass is reported by skelcache's
validator, on the right prim; the clean rig is clean."""

import shutil

import numpy as np
import pytest

from skelcache.usd.validate import validate_stage


@pytest.fixture
def clean_rig(small_rig, tmp_path):
    """A converted rig with its trained model (the payload is checked as a bake parses it)."""
    return shutil.copy(small_rig, tmp_path / "rig.usda")


def _edit(path, edit):
    from pxr import Usd

    stage = Usd.Stage.Open(str(path))
    edit(stage)
    stage.GetRootLayer().Save()
    return path


def _set(prim_path, attr, value, time=None):
    def edit(stage):
        a = stage.GetPrimAtPath(prim_path).GetAttribute(attr)
        a.Set(value) if time is None else a.Set(value, time)
    return edit


def _weights(edit_array):
    def edit(stage):
        attr = stage.GetPrimAtPath("/Character/Body").GetAttribute("primvars:skel:jointWeights")
        w = np.asarray(attr.Get(), dtype=np.float32)
        attr.Set(edit_array(w.copy()).tolist())
    return edit


def _indices(edit_array):
    def edit(stage):
        attr = stage.GetPrimAtPath("/Character/Body").GetAttribute("primvars:skel:jointIndices")
        attr.Set(edit_array(np.asarray(attr.Get(), dtype=np.int32).copy()).tolist())
    return edit


def _negative(w):
    w[0], w[1] = -0.25, 1.25
    return w


def _scaled(w):
    w *= 0.5
    return w


def _out_of_range(i):
    i[7] = 99
    return i


def _element_size(stage):
    stage.GetPrimAtPath("/Character/Body").GetAttribute("primvars:skel:jointWeights").SetMetadata("elementSize", 3)


def _missing_bind(stage):
    stage.GetPrimAtPath("/Character/Skeleton").GetAttribute("bindTransforms").Clear()


def _singular_bind(stage):
    from pxr import Gf

    attr = stage.GetPrimAtPath("/Character/Skeleton").GetAttribute("bindTransforms")
    value = list(attr.Get())
    value[1] = Gf.Matrix4d(0.0)
    attr.Set(value)


def _anim_joints(stage):
    stage.GetPrimAtPath("/Character/Skeleton/Anim").GetAttribute("joints").Set(["j0", "j0/j1", "j0/j1/elbow"])


def _blend_offsets(stage):
    from pxr import Gf

    stage.GetPrimAtPath("/Character/Body/Detail_1").GetAttribute("offsets").Set([Gf.Vec3f(0.1, 0, 0)] * 10)


def _model_vertices(stage):
    stage.GetPrimAtPath("/Character/DetailModel").GetAttribute("skelcache:vertexCount").Set(1000)


def _model_joints(stage):
    stage.GetPrimAtPath("/Character/DetailModel").GetAttribute("skelcache:joints").Set(["a", "b", "c"])


def _model_basis(stage):
    stage.GetPrimAtPath("/Character/DetailModel").GetAttribute("skelcache:basisSize").Set(7)


def _short_samples(stage):
    stage.SetEndTimeCode(stage.GetEndTimeCode() + 10)


def _nan_translation(stage):
    from pxr import Gf

    attr = stage.GetPrimAtPath("/Character/Skeleton/Anim").GetAttribute("translations")
    value = list(attr.Get(3.0))
    value[1] = Gf.Vec3f(float("nan"), 0, 0)
    attr.Set(value, 3.0)


def _old_model(stage):
    stage.GetPrimAtPath("/Character/DetailModel").GetAttribute("skelcache:formatVersion").Set(1)


def _shape_weight_beyond_one(stage):
    attr = stage.GetPrimAtPath("/Character/Skeleton/Anim").GetAttribute("blendShapeWeights")
    value = list(attr.Get(3.0))
    value[1] = -0.4
    attr.Set(value, 3.0)


def _dual_quaternion(stage):
    from pxr import UsdSkel

    UsdSkel.BindingAPI(stage.GetPrimAtPath("/Character/Body")).CreateSkinningMethodAttr().Set("dualQuaternion")


def _no_skeleton_rel(stage):
    stage.GetPrimAtPath("/Character/Body").GetRelationship("skel:skeleton").ClearTargets(True)


BROKEN = {
    "anim-joints": (_anim_joints, "/Character/Skeleton/Anim", "animation-joints"),
    "negative-weights": (_weights(_negative), "/Character/Body", "negative-weights"),
    "unnormalised": (_weights(_scaled), "/Character/Body", "weights-not-normalised"),
    "index-range": (_indices(_out_of_range), "/Character/Body", "joint-index-range"),
    "element-size": (_element_size, "/Character/Body", "element-size"),
    "missing-bind": (_missing_bind, "/Character/Skeleton", "missing-bind-transforms"),
    "singular-bind": (_singular_bind, "/Character/Skeleton", "singular-bind-transform"),
    "blend-offsets": (_blend_offsets, "/Character/Body/Detail_1", "blend-shape-offsets"),
    "model-vertices": (_model_vertices, "/Character/DetailModel", "detail-model-vertex-count"),
    "model-joints": (_model_joints, "/Character/DetailModel", "detail-model-joints"),
    "model-basis": (_model_basis, "/Character/DetailModel", "detail-model-basis"),
    "time-range": (_short_samples, "/Character/Skeleton/Anim", "time-range"),
    "nan": (_nan_translation, "/Character/Skeleton/Anim", "nan"),
    "no-skeleton": (_no_skeleton_rel, "/Character/Body", "missing-skeleton"),
    "old-model": (_old_model, "/Character/DetailModel", "detail-model-version"),
}

# Stages that open, but not the same everywhere: a warning on the prim, exit code 0.
WARNED = {
    "shape-weight": (_shape_weight_beyond_one, "/Character/Skeleton/Anim", "blend-shape-weight-range"),
    "dual-quaternion": (_dual_quaternion, "/Character/Body", "dcc-skinning-method"),
}


@pytest.mark.parametrize("name", sorted(WARNED))
def test_dcc_pitfall_is_a_warning_on_its_prim(clean_rig, name):
    edit, prim, check = WARNED[name]
    report = validate_stage(_edit(clean_rig, edit))
    assert report.exit_code == 0 and not report.errors, [p.as_dict() for p in report.problems]
    assert [(p.prim, p.check, p.severity) for p in report.problems] == [(prim, check, "warning")]


def test_clean_rig_is_clean(clean_rig):
    report = validate_stage(clean_rig)
    assert report.problems == []
    assert report.exit_code == 0


@pytest.mark.parametrize("name", sorted(BROKEN))
def test_broken_variant_is_reported_on_its_prim(clean_rig, name):
    edit, prim, check = BROKEN[name]
    report = validate_stage(_edit(clean_rig, edit))
    assert report.exit_code == 1, [p.as_dict() for p in report.problems]
    found = [(p.prim, p.check) for p in report.errors]
    assert (prim, check) in found, found


def test_unreadable_stage_exit_code_2(tmp_path):
    bad = tmp_path / "bad.usda"
    bad.write_text("#usda 1.0\n def Xform \"A\" {\n")
    report = validate_stage(bad)
    assert report.exit_code == 2
    assert "bad.usda" in report.problems[0].message
