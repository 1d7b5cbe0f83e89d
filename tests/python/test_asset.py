"""A studio's asset through convert and bake (tests/python/assets.py builds it with pxr): every mesh
at its path in the hierarchy, its transforms, its timing and its render data, compared prim by
prim through pxr, never through skelcache's own readers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from assets import TCPS, FPS, build_asset, sample_times, world_points
from conftest import ROOT, run

pxr = pytest.importorskip("pxr")

SMALL = ROOT / "fixtures" / "synth_small"
# What the rig and the bake do not carry as authored: the points and what follows them per frame.
POINT_DATA = {"points", "extent", "normals", "velocities", "accelerations"}
DEFORMING = ["/Asset/Geo/Body", "/Asset/Geo/Shirt"]
CARRIED = ["/Asset/Geo/Eyes", "/Asset/Geo/Prop"]


@pytest.fixture(scope="module")
def converted(tmp_path_factory, skelcache_cli):
    """The asset, its rig stage, its bake and its override layer, with convert's JSON report."""
    folder = tmp_path_factory.mktemp("asset")
    asset = folder / "asset.usda"
    built = build_asset(asset, SMALL)
    rig, baked, over = folder / "rig.usdc", folder / "baked.usda", folder / "over.usda"
    done = run(skelcache_cli, "convert", str(asset), "-o", str(rig), "--json")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    for output, extra in ((baked, []), (over, ["--over"])):
        done = run(skelcache_cli, "bake", str(rig), "-o", str(output), *extra)
        assert done.returncode == 0, done.stderr
    return {"asset": asset, "rig": rig, "baked": baked, "over": over, "report": report, **built}


def _open(path):
    from pxr import Usd

    return Usd.Stage.Open(str(path))


def _diagonal(stage, time) -> float:
    points = np.concatenate([world_points(stage, m, time) for m in DEFORMING])
    return float(np.linalg.norm(np.ptp(points, axis=0)))


def _authored(prim) -> dict:
    """Every authored attribute of `prim` that is not point data: its default and time samples."""
    values = {}
    for attr in prim.GetAuthoredAttributes():
        name = attr.GetName()
        if name in POINT_DATA or name.startswith("primvars:normals"):
            continue
        samples = attr.GetTimeSamples()
        values[name] = (attr.Get(), [(t, attr.Get(t)) for t in samples])
    return values


def _metadata(prim) -> dict:
    keep = ("kind", "customData", "apiSchemas", "active", "instanceable")
    return {k: v for k, v in prim.GetAllAuthoredMetadata().items() if k in keep}


def test_every_prim_and_its_non_point_data_arrive_value_for_value(converted):
    from pxr import Usd

    original = _open(converted["asset"])
    for name in ("rig", "baked"):
        stage = _open(converted[name])
        assert stage.GetDefaultPrim().GetPath() == original.GetDefaultPrim().GetPath(), name
        assert stage.GetTimeCodesPerSecond() == TCPS and stage.GetFramesPerSecond() == FPS, name
        for prim in Usd.PrimRange(original.GetPseudoRoot()):
            if prim.IsPseudoRoot():
                continue
            other = stage.GetPrimAtPath(prim.GetPath())
            assert other and other.IsValid(), f"{name}: {prim.GetPath()} is missing"
            if name == "baked" or prim.GetPath() != original.GetDefaultPrim().GetPath():
                assert other.GetTypeName() == prim.GetTypeName(), f"{name}: {prim.GetPath()}"
            ours = _authored(other)
            for attr, value in _authored(prim).items():
                assert attr in ours, f"{name}: {prim.GetPath()}.{attr} is missing"
                assert ours[attr] == value, f"{name}: {prim.GetPath()}.{attr} differs"
            for key, value in _metadata(prim).items():
                got = _metadata(other).get(key)
                if key == "customData":
                    got = {k: v for k, v in (got or {}).items() if not k.startswith("skelcache")}
                if key == "apiSchemas":
                    got = [s for s in got.GetAddedOrExplicitItems() if s != "SkelBindingAPI"]
                    value = list(value.GetAddedOrExplicitItems())
                assert got == value, f"{name}: {prim.GetPath()} metadata {key}"
    rig = _open(converted["rig"])
    assert rig.GetDefaultPrim().GetTypeName() == "SkelRoot"
    # The baked cache has no trace of the rig left.
    baked = _open(converted["baked"])
    assert not [p.GetPath() for p in Usd.PrimRange(baked.GetPseudoRoot()) if p.GetTypeName() in ("Skeleton", "SkelAnimation", "BlendShape", "SkelcacheDetailModel")]


def test_baked_points_in_world_space_within_the_fit_error_at_the_input_times(converted):
    from pxr import UsdGeom

    original, baked = _open(converted["asset"]), _open(converted["baked"])
    times = converted["times"]
    diagonal = _diagonal(original, times[0])
    # The fit's own worst error over every point and frame, with float32 rounding on top.
    bound = converted["report"]["hybrid"]["max_pct"] / 100 * diagonal * 1.01 + 1e-6 * diagonal
    for mesh in DEFORMING:
        assert list(UsdGeom.Mesh(baked.GetPrimAtPath(mesh)).GetPointsAttr().GetTimeSamples()) == times
        for t in times:
            error = np.linalg.norm(world_points(baked, mesh, t) - world_points(original, mesh, t), axis=1).max()
            assert error <= bound, f"{mesh} at {t}: {error / diagonal:.4%} of the diagonal"
    for mesh in CARRIED:
        for t in times:
            np.testing.assert_array_equal(world_points(baked, mesh, t), world_points(original, mesh, t))
    assert baked.GetStartTimeCode() == times[0] and baked.GetEndTimeCode() == times[-1]


def test_pxr_skins_the_rig_stage_to_the_input(converted):
    """UsdSkel's own bake of the rig stage (its blend shapes at their authored weights) lands on
    the input's world points: the stage means what skelcache means by it."""
    from pxr import Sdf, Usd, UsdSkel

    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.TransferContent(Sdf.Layer.FindOrOpen(str(converted["rig"])))
    stage = Usd.Stage.Open(layer)
    assert UsdSkel.BakeSkinning(stage.Traverse())
    original = _open(converted["asset"])
    diagonal = _diagonal(original, converted["times"][0])
    bound = converted["report"]["hybrid"]["max_pct"] / 100 * diagonal * 1.01 + 1e-6 * diagonal
    for mesh in DEFORMING:
        for t in converted["times"]:
            assert np.linalg.norm(world_points(stage, mesh, t) - world_points(original, mesh, t), axis=1).max() <= bound


def test_override_layer_over_the_original_is_the_bake(converted):
    from pxr import Sdf, Usd

    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.timeCodesPerSecond = TCPS
    layer.subLayerPaths = [str(converted["over"]), str(converted["asset"])]
    composed, baked = Usd.Stage.Open(layer), _open(converted["baked"])
    for mesh in DEFORMING + CARRIED:
        for t in converted["times"]:
            np.testing.assert_allclose(world_points(composed, mesh, t), world_points(baked, mesh, t), atol=1e-6)
    over = Sdf.Layer.FindOrOpen(str(converted["over"]))
    specs = []
    over.Traverse(over.pseudoRoot.path, lambda p: specs.append(p) if p.IsPrimPath() else None)
    assert all(over.GetPrimAtPath(p).specifier == Sdf.SpecifierOver for p in specs)


def test_a_look_layer_binds_the_baked_cache_as_the_original(converted, tmp_path):
    """A shot references the asset under /World/Hero and rebinds a mesh by path: the same
    materials bind on the baked cache, mesh by mesh and subset by subset."""
    from pxr import Usd, UsdShade

    def shot(asset):
        path = tmp_path / f"shot_{asset.stem}.usda"
        path.write_text(f'''#usda 1.0
(
    timeCodesPerSecond = {TCPS}
)
def Xform "World"
{{
    def "Hero" (prepend references = @{asset}@)
    {{
        over "Geo"
        {{
            over "Eyes" (prepend apiSchemas = ["MaterialBindingAPI"])
            {{
                rel material:binding = </World/Hero/Looks/Skin>
            }}
        }}
    }}
}}
''')
        return Usd.Stage.Open(str(path))

    def bindings(stage):
        out = {}
        for prim in Usd.PrimRange(stage.GetPrimAtPath("/World/Hero")):
            if prim.GetTypeName() in ("Mesh", "GeomSubset"):
                material, _ = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()
                out[str(prim.GetPath())] = str(material.GetPath()) if material else None
        return out

    before, after = bindings(shot(converted["asset"])), bindings(shot(converted["baked"]))
    # The Shirt, the Eyes (rebound by the shot) and the Body's two subsets; the Body and the Prop unbound.
    assert sum(v is not None for v in before.values()) == 4
    assert after == before


def test_convert_names_what_it_does_not_carry(converted):
    warnings = converted["report"]["warnings"]
    for mesh in DEFORMING:
        assert any(f"{mesh}.normals is not carried" in w for w in warnings), warnings
    assert any("unevenly spaced" in w for w in warnings)


def test_sample_times_are_kept_from_the_input(converted):
    from pxr import UsdSkel

    rig = _open(converted["rig"])
    anim = next(p for p in rig.Traverse() if p.IsA(UsdSkel.Animation))
    assert list(UsdSkel.Animation(anim).GetRotationsAttr().GetTimeSamples()) == converted["times"] == sample_times(39)


def test_stages_validate(converted, skelcache_cli):
    for name in ("rig", "baked"):
        done = run(skelcache_cli, "validate", str(converted[name]))
        assert done.returncode == 0, done.stdout + done.stderr


@pytest.fixture(scope="module")
def alembic_converted(tmp_path_factory, skelcache_cli):
    """The asset as an Alembic archive (written with alembic3d), converted, baked back to .abc."""
    from assets import build_alembic_asset

    pytest.importorskip("alembic3d")
    folder = tmp_path_factory.mktemp("alembic_asset")
    asset, rig, baked = folder / "asset.abc", folder / "rig.usdc", folder / "baked.abc"
    built = build_alembic_asset(asset, SMALL)
    done = run(skelcache_cli, "convert", str(asset), "-o", str(rig), "--json")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    done = run(skelcache_cli, "bake", str(rig), "-o", str(baked), "--json")
    assert done.returncode == 0, done.stderr
    return {"asset": asset, "rig": rig, "baked": baked, "report": report, "bake": json.loads(done.stdout), **built}


def test_alembic_asset_comes_back_as_the_same_archive(alembic_converted):
    """Read with alembic3d alone: the same objects, uv values and indices, face sets, faces and
    cyclic sub-frame sample times, and world points (through the xforms) within the fit error."""
    from assets import alembic_objects

    original, baked = alembic_objects(alembic_converted["asset"]), alembic_objects(alembic_converted["baked"])
    assert sorted(baked) == sorted(original)
    assert alembic_converted["bake"]["warnings"] == []
    points = np.concatenate([original[m]["world"][0] for m in ("/Asset/Geo/Body", "/Asset/Geo/Shirt")])
    diagonal = float(np.linalg.norm(np.ptp(points, axis=0)))
    bound = alembic_converted["report"]["hybrid"]["max_pct"] / 100 * diagonal * 1.01 + 1e-6 * diagonal
    for name, entry in original.items():
        assert baked[name]["schema"] == entry["schema"], name
        if "world" not in entry:
            continue
        np.testing.assert_allclose(baked[name]["times"], entry["times"], rtol=0, atol=1e-9)
        np.testing.assert_array_equal(baked[name]["faces"], entry["faces"])
        assert baked[name]["face_sets"].keys() == entry["face_sets"].keys()
        for face_set, faces in entry["face_sets"].items():
            np.testing.assert_array_equal(baked[name]["face_sets"][face_set], faces)
        if "uv" in entry:
            assert len(np.unique(entry["uv"][1])) > 100, "the fixture's uv indices should vary"
            np.testing.assert_array_equal(baked[name]["uv"][0], entry["uv"][0])
            np.testing.assert_array_equal(baked[name]["uv"][1], entry["uv"][1])
        for ours, theirs in zip(baked[name]["world"], entry["world"]):
            assert np.linalg.norm(ours - theirs, axis=1).max() <= bound, name
    # The static Eyes keep their N, corner for corner; the deforming meshes' are dropped (warned).
    np.testing.assert_allclose(baked["/Asset/Geo/EyesXform/Eyes"]["normals"], original["/Asset/Geo/EyesXform/Eyes"]["normals"], atol=1e-6)
    assert "normals" not in baked["/Asset/Geo/Body"] and "normals" in original["/Asset/Geo/Body"]


def test_alembic_rig_stage_has_every_mesh_with_its_uvs_and_face_sets(alembic_converted):
    from pxr import UsdGeom

    rig = _open(alembic_converted["rig"])
    assert rig.GetDefaultPrim().GetPath() == "/Asset" and rig.GetDefaultPrim().GetTypeName() == "SkelRoot"
    for name, (values, indices) in alembic_converted["uvs"].items():
        st = UsdGeom.PrimvarsAPI(rig.GetPrimAtPath(f"/Asset/Geo/{name}")).GetPrimvar("st")
        assert st.GetInterpolation() == "faceVarying"
        np.testing.assert_array_equal(np.asarray(st.Get()), values)
        np.testing.assert_array_equal(np.asarray(st.GetIndices()), indices)
    assert [s.GetPrim().GetName() for s in UsdGeom.Subset.GetAllGeomSubsets(UsdGeom.Mesh(rig.GetPrimAtPath("/Asset/Geo/Body")))] == ["skin"]
    assert rig.GetTimeCodesPerSecond() == FPS
    assert any("/Asset/Geo/Body.normals is not carried" in w for w in alembic_converted["report"]["warnings"])


def _blender(stage, out, time) -> dict:
    import os
    import subprocess

    python = os.environ.get("SKELCACHE_BLENDER_PYTHON") or str(ROOT / ".venv-blender" / "bin" / "python")
    if not os.path.exists(python):
        pytest.fail(f"{python}: Blender's Python environment is missing (run `make setup blender-venv`, or set SKELCACHE_BLENDER_PYTHON)")
    done = subprocess.run([python, str(ROOT / "tests" / "blender" / "asset_import.py"), str(stage), str(out), str(time)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(out.read_text())


def test_blender_opens_the_rig_and_the_bake_with_their_uv_maps_and_material_slots(converted, tmp_path):
    """Blender's own USD importer: every mesh of the rig stage and of the bake with the UV map and
    the material slots it has from the original, the UVs loop for loop; the bake's points, imported
    alike, the original's within the fit's error."""
    time = converted["times"][3]
    original = _blender(converted["asset"], tmp_path / "original.json", time)
    for name in ("rig", "baked"):
        opened = _blender(converted[name], tmp_path / f"{name}.json", time)
        for mesh, entry in original.items():
            assert mesh in opened, f"{name}: Blender made no {mesh}"
            assert opened[mesh]["materials"] == entry["materials"], f"{name}: {mesh}"
            assert opened[mesh]["uv_maps"].keys() == entry["uv_maps"].keys(), f"{name}: {mesh}"
            for uv, values in entry["uv_maps"].items():
                np.testing.assert_allclose(opened[mesh]["uv_maps"][uv], values, atol=1e-6)
    assert original["Body"]["materials"] == ["Skin", "Cloth"] and list(original["Body"]["uv_maps"]) == ["st"]
    baked = _blender(converted["baked"], tmp_path / "baked.json", time)
    points = np.concatenate([np.asarray(original[m]["points"]) for m in ("Body", "Shirt")])
    diagonal = float(np.linalg.norm(np.ptp(points, axis=0)))
    bound = converted["report"]["hybrid"]["max_pct"] / 100 * diagonal * 1.01 + 1e-6 * diagonal
    for mesh in original:
        assert np.linalg.norm(np.asarray(baked[mesh]["points"]) - np.asarray(original[mesh]["points"]), axis=1).max() <= bound, mesh
