"""Reading point caches from USD stages written here with pxr, composition included."""

import numpy as np
import pytest

from skelcache.usd import UsdInputError, read_point_cache


def _write_cache(path, meshes, frames=4, fps=24.0, start=1.0, root="/Char"):
    """A stage whose meshes {name: (V,3) base points} move by a known per-frame offset."""
    from pxr import Usd, UsdGeom, Vt

    stage = Usd.Stage.CreateNew(str(path))
    stage.SetTimeCodesPerSecond(fps)
    stage.SetStartTimeCode(start)
    stage.SetEndTimeCode(start + frames - 1)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    UsdGeom.Xform.Define(stage, root)
    expected = {}
    for name, base in meshes.items():
        mesh = UsdGeom.Mesh.Define(stage, f"{root}/{name}")
        mesh.CreateFaceVertexCountsAttr([3] * (len(base) - 2))
        mesh.CreateFaceVertexIndicesAttr([i for k in range(len(base) - 2) for i in (0, k + 1, k + 2)])
        attr = mesh.CreatePointsAttr()
        expected[name] = []
        for f in range(frames):
            p = base + np.array([0.1 * f, 0.02 * f * f, 0.0])
            attr.Set(Vt.Vec3fArray.FromNumpy(p.astype(np.float32)), start + f)
            expected[name].append(p)
    stage.GetRootLayer().Save()
    return {k: np.asarray(v) for k, v in expected.items()}


def test_usdc_with_sublayer_override_gives_composed_values(tmp_path):
    from pxr import Sdf, Usd, UsdGeom, Vt

    base = np.random.default_rng(0).normal(size=(6, 3))
    expected = _write_cache(tmp_path / "cache.usdc", {"Body": base})["Body"]
    # An artist's layer over the cache: stronger time samples replace the cache's (USD value
    # resolution), here equal but for frame 3, which moved; and a new 5th sample.
    top = Usd.Stage.CreateNew(str(tmp_path / "shot.usda"))
    top.GetRootLayer().subLayerPaths.append("cache.usdc")
    # stage metadata is the root layer's own
    UsdGeom.SetStageUpAxis(top, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(top, 0.01)
    expected[2] += 5.0
    expected = np.concatenate([expected, expected[-1:] + 1.0])
    attr = top.OverridePrim("/Char/Body").CreateAttribute("points", Sdf.ValueTypeNames.Point3fArray)
    for f, p in enumerate(expected):
        attr.Set(Vt.Vec3fArray.FromNumpy(p.astype(np.float32)), 1.0 + f)
    top.GetRootLayer().Save()
    got = read_point_cache(tmp_path / "shot.usda")
    np.testing.assert_allclose(got["positions"], expected, atol=1e-6)
    assert got["fps"] == 24.0 and got["start_frame"] == 1.0
    assert got["up_axis"] == "Z" and got["meters_per_unit"] == pytest.approx(0.01)


def test_several_meshes_under_one_character_are_one_animation(tmp_path):
    rng = np.random.default_rng(1)
    expected = _write_cache(tmp_path / "c.usda", {"Body": rng.normal(size=(5, 3)), "Shirt": rng.normal(size=(4, 3))})
    got = read_point_cache(tmp_path / "c.usda")
    np.testing.assert_allclose(got["positions"], np.concatenate([expected["Body"], expected["Shirt"]], axis=1), atol=1e-6)
    assert [p["name"] for p in got["pieces"]] == ["/Char/Body", "/Char/Shirt"]
    # faces of the second mesh are shifted past the first's points
    assert got["face_vertex_indices"].max() == 8


def test_prim_option_chooses_one_mesh_and_ambiguity_lists_candidates(tmp_path):
    from pxr import Usd

    rng = np.random.default_rng(2)
    expected = _write_cache(tmp_path / "a.usda", {"Body": rng.normal(size=(5, 3))}, root="/A")
    stage = Usd.Stage.Open(str(tmp_path / "a.usda"))
    stage.GetRootLayer().subLayerPaths.append(str(tmp_path / "b.usda"))
    _write_cache(tmp_path / "b.usda", {"Body": rng.normal(size=(5, 3))}, root="/B")
    stage.GetRootLayer().Save()
    with pytest.raises(UsdInputError, match=r"/A/Body.*/B/Body.*--prim"):
        read_point_cache(tmp_path / "a.usda")
    got = read_point_cache(tmp_path / "a.usda", prim="/A/Body")
    np.testing.assert_allclose(got["positions"], expected["Body"], atol=1e-6)
    with pytest.raises(UsdInputError, match="no prim at /Nope"):
        read_point_cache(tmp_path / "a.usda", prim="/Nope")


def test_points_are_in_the_asset_roots_space(tmp_path):
    from pxr import Gf, Usd, UsdGeom

    base = np.random.default_rng(3).normal(size=(5, 3))
    expected = _write_cache(tmp_path / "w.usda", {"Body": base})["Body"]
    stage = Usd.Stage.Open(str(tmp_path / "w.usda"))
    UsdGeom.Xformable(stage.GetPrimAtPath("/Char")).AddTranslateOp().Set(Gf.Vec3d(10, 0, 0))
    stage.GetRootLayer().Save()
    # The root's own transform stays on the root (the rig is written under it): not in the points.
    np.testing.assert_allclose(read_point_cache(tmp_path / "w.usda")["positions"], expected, atol=1e-6)
    # A transform between the root and the mesh is: the points are in the root's space.
    UsdGeom.Xformable(stage.GetPrimAtPath("/Char/Body")).AddTranslateOp().Set(Gf.Vec3d(10, 0, 0))
    stage.GetRootLayer().Save()
    np.testing.assert_allclose(read_point_cache(tmp_path / "w.usda")["positions"], expected + [10, 0, 0], atol=1e-5)


def test_static_or_broken_stages_are_refused_clearly(tmp_path):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(tmp_path / "static.usda"))
    UsdGeom.Mesh.Define(stage, "/M").CreatePointsAttr([(0, 0, 0), (1, 0, 0), (0, 1, 0)])
    stage.GetRootLayer().Save()
    with pytest.raises(UsdInputError, match="static.usda: no Mesh has time-sampled points"):
        read_point_cache(tmp_path / "static.usda")
    (tmp_path / "broken.usda").write_text("#usda 1.0\ndef Mesh \"M\" {\n")
    with pytest.raises(UsdInputError, match="broken.usda: pxr cannot open"):
        read_point_cache(tmp_path / "broken.usda")
    with pytest.raises(UsdInputError, match="missing.usda: no such file"):
        read_point_cache(tmp_path / "missing.usda")
