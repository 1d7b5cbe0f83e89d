"""The whole flow through real processes and files: convert, edit in an override layer (as a DCC
would, with pxr), resolve, bake to every format, fit-pose; each result checked against an
independent computation: pxr's own UsdSkel.BakeSkinning, alembic3d, pygltflib, OpenEXR, numpy."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from conftest import DATA, ROOT, console_script, rust_binary, run
from numpy_rigs import pxr_skinned_points

SMALL = ROOT / "fixtures" / "synth_small"
CACHE, MESH, TRUTH = SMALL / "character.pc2", SMALL / "character.obj", SMALL / "truth.json"


def read_pc2(path):
    """PC2 by docs/DESIGN.md, "Formats", in numpy: no skelcache code involved."""
    data = path.read_bytes()
    assert data[:12] == b"POINTCACHE2\0"
    _, points, _, _, samples = struct.unpack("<iiffi", data[12:32])
    return np.frombuffer(data[32:], dtype="<f4").reshape(samples, points, 3)


def diagonal(frames):
    return float(np.linalg.norm(frames[0].max(axis=0) - frames[0].min(axis=0)))


def ok(result):
    assert result.returncode == 0, result.stderr
    return result


@pytest.fixture(scope="module")
def cli():
    return console_script()


@pytest.fixture(scope="module")
def rig(tmp_path_factory, cli):
    """The small synthetic character converted with its own skeleton (so joints have names)."""
    folder = tmp_path_factory.mktemp("flow")
    out = folder / "rig.usda"
    report = json.loads(ok(run(cli, "convert", str(CACHE), "--topology", str(MESH), "--skeleton", str(TRUTH), "-o", str(out), "--json")).stdout)
    return out, report


def test_convert_writes_a_clean_rig_that_pxr_skins_like_skelcache(rig, cli, tmp_path):
    path, report = rig
    assert report["bones"] == 17 and report["blend_shapes"] >= 2
    assert report["hybrid"]["rmse_pct"] < report["coarse"]["rmse_pct"]
    assert ok(run(cli, "validate", str(path))).stdout.strip().endswith("(0 errors, 0 warnings)")
    baked = tmp_path / "bake.pc2"
    ok(run(cli, "bake", str(path), "-o", str(baked)))
    ours = read_pc2(baked)
    pxr = pxr_skinned_points(path)  # UsdSkel.BakeSkinning, blend shapes included
    assert np.abs(pxr - ours).max() / diagonal(ours) < 1e-5
    # Unedited, the bake reproduces the input within the error convert reported.
    source = read_pc2(CACHE)
    rmse = 100 * np.sqrt(((ours - source) ** 2).sum(-1).mean()) / diagonal(source)
    assert rmse == pytest.approx(report["hybrid"]["rmse_pct"], rel=1e-3)


def test_dual_quaternion_rig_agrees_with_pxr(cli, tmp_path):
    path = tmp_path / "dq.usdc"
    ok(run(cli, "convert", str(CACHE), "--topology", str(MESH), "--bones", "10", "--dual-quaternion", "--model", "linear", "-o", str(path)))
    from pxr import Usd

    stage = Usd.Stage.Open(str(path))
    assert stage.GetPrimAtPath("/Character/Body").GetAttribute("primvars:skel:skinningMethod").Get() == "dualQuaternion"
    del stage
    baked = tmp_path / "dq.pc2"
    ok(run(cli, "bake", str(path), "-o", str(baked)))
    ours = read_pc2(baked)
    assert np.abs(pxr_skinned_points(path) - ours).max() / diagonal(ours) < 1e-5


@pytest.mark.parametrize("method", [[], ["--dual-quaternion"]], ids=["linear", "dual-quaternion"])
def test_gltf_character_converts_and_agrees_with_pxr(cli, tmp_path, method):
    path = tmp_path / "fox.usda"
    ok(run(cli, "convert", str(DATA / "gltf" / "Fox.glb"), "--clip", "Walk", "--bones", "12", "--model", "gp", *method, "-o", str(path)))
    baked = tmp_path / "fox.pc2"
    ok(run(cli, "bake", str(path), "-o", str(baked)))
    ours = read_pc2(baked)
    assert np.abs(pxr_skinned_points(path) - ours).max() / diagonal(ours) < 1e-5


def _edit_layer(rig_path, out, joint="l_shoulder", degrees=60.0):
    """An override layer as a DCC writes it: one joint rotated further at every frame."""
    from pxr import Gf, Sdf, Usd

    stage = Usd.Stage.CreateNew(str(out))
    stage.GetRootLayer().subLayerPaths.append(rig_path.name)
    rig = Usd.Stage.Open(str(rig_path))
    stage.SetStartTimeCode(rig.GetStartTimeCode())
    stage.SetEndTimeCode(rig.GetEndTimeCode())
    stage.SetTimeCodesPerSecond(rig.GetTimeCodesPerSecond())
    stage.SetFramesPerSecond(rig.GetFramesPerSecond())
    stage.GetRootLayer().defaultPrim = "Character"
    anim = rig.GetPrimAtPath("/Character/Skeleton/Anim")
    joints = [str(j).rsplit("/", 1)[-1] for j in anim.GetAttribute("joints").Get()]
    k = joints.index(joint)
    source = anim.GetAttribute("rotations")
    target = stage.OverridePrim("/Character/Skeleton/Anim").CreateAttribute("rotations", Sdf.ValueTypeNames.QuatfArray)
    extra = Gf.Quatf(Gf.Rotation(Gf.Vec3d(0, 0, 1), degrees).GetQuat())
    for t in source.GetTimeSamples():
        values = list(source.Get(t))
        values[k] = values[k] * extra
        target.Set(values, t)
    stage.GetRootLayer().Save()
    return out


def test_edit_moves_its_region_and_the_detail_follows(rig, cli, tmp_path):
    path, _ = rig
    edited = _edit_layer(path, path.parent / "edit_arm.usda")
    outs = {}
    for name, stage, extra in [("plain", path, []), ("edited", edited, []), ("bare", edited, ["--no-detail"])]:
        outs[name] = tmp_path / f"{name}.pc2"
        ok(run(cli, "bake", str(stage), "-o", str(outs[name]), *extra))
    plain, edited_frames, bare = (read_pc2(outs[n]) for n in ("plain", "edited", "bare"))
    diag = diagonal(plain)
    truth = json.loads(TRUTH.read_text())
    names = truth["joint_names"] if "joint_names" in truth else [j["name"] for j in truth["joints"]]
    moved = np.linalg.norm(edited_frames - plain, axis=-1).max(axis=0) / diag
    regions = json.loads((SMALL / "regions.json").read_text())
    legs_and_skirt = np.asarray(regions["skirt"])
    # The arm swings up by 60 degrees: some vertices move by a large fraction of the diagonal ...
    assert moved.max() > 0.1, names
    # ... the skirt (far from the shoulder, on the pelvis) barely moves beyond its detail change.
    assert moved[legs_and_skirt].max() < moved.max() / 5
    # The detail responds to the edit: edited bake differs from skinning only, and from the unedited detail.
    assert np.abs(edited_frames - bare).max() / diag > 1e-4
    detail_plain = plain - read_pc2(_bake_bare(cli, path, tmp_path))
    detail_edit = edited_frames - bare
    assert np.abs(detail_edit - detail_plain).max() / diag > 1e-4


def _bake_bare(cli, stage, tmp_path):
    out = tmp_path / "plain_bare.pc2"
    ok(run(cli, "bake", str(stage), "-o", str(out), "--no-detail"))
    return out


def test_resolved_stage_skinned_by_pxr_matches_the_bake(rig, cli, tmp_path):
    path, _ = rig
    edited = _edit_layer(path, path.parent / "edit_for_resolve.usda", degrees=40.0)
    resolved = path.parent / "resolved.usda"
    ok(run(cli, "resolve", str(edited), "-o", str(resolved)))
    baked = tmp_path / "edited.pc2"
    ok(run(cli, "bake", str(edited), "-o", str(baked)))
    ours = read_pc2(baked)
    assert np.abs(pxr_skinned_points(resolved) - ours).max() / diagonal(ours) < 1e-5


def test_weights_stay_inside_the_unit_range_and_frames_outside_it_are_reported(rig, cli, tmp_path):
    """Over its own motion a rig's detail weights stay inside [0, 1], where every DCC shows them as
    they are. Frames whose weights leave it are reported: by resolve and bake, the same frames pxr
    reads outside [0, 1] in the resolved layer of an extreme edit (none, for this rig and edit:
    that part only checks the two agree), and a weight keyed by hand to 1.4 on a stage without a
    model, which must be reported."""
    from pxr import Usd

    path, _ = rig

    def authored(layer):
        stage = Usd.Stage.Open(str(layer))
        attr = stage.GetPrimAtPath("/Character/Skeleton/Anim").GetAttribute("blendShapeWeights")
        return {t: np.asarray(attr.Get(t)) for t in attr.GetTimeSamples()}

    plain = json.loads(ok(run(cli, "bake", str(path), "-o", str(tmp_path / "plain.pc2"), "--json")).stdout)
    assert plain["weights_outside"] == []
    assert all(w.min() >= 0.0 and w.max() <= 1.0 for w in authored(path).values())
    edited = _edit_layer(path, path.parent / "edit_extreme.usda", joint="l_hip", degrees=150.0)
    resolved = tmp_path / "extreme_weights.usda"
    report = json.loads(ok(run(cli, "resolve", str(edited), "-o", str(resolved), "--json")).stdout)
    outside = {t for t, w in authored(resolved).items() if w.min() < 0.0 or w.max() > 1.0}
    assert {o["frame"] for o in report["weights_outside"]} == outside
    baked = json.loads(ok(run(cli, "bake", str(edited), "-o", str(tmp_path / "extreme.pc2"), "--json")).stdout)
    assert [o["frame"] for o in baked["weights_outside"]] == sorted(outside)
    # Without a model, a bake uses the stage's own weights: one keyed by hand to 1.4 is reported.
    from pxr import Sdf

    keyed = Usd.Stage.CreateNew(str(path.parent / "keyed_by_hand.usda"))
    keyed.GetRootLayer().subLayerPaths.append(path.name)
    keyed.OverridePrim("/Character/DetailModel").SetActive(False)
    # The mesh no longer names it either: a model removed from under its mesh alone is refused.
    keyed.OverridePrim("/Character/Body").CreateRelationship("skelcache:detailModel", custom=True).SetTargets([])
    weights = authored(path)
    attr = keyed.OverridePrim("/Character/Skeleton/Anim").CreateAttribute("blendShapeWeights", Sdf.ValueTypeNames.FloatArray)
    for t, w in weights.items():
        w = w.copy()
        if t == 3.0:
            w[1] = 1.4
        attr.Set(w.tolist(), t)
    keyed.GetRootLayer().Save()
    by_hand = run(cli, "bake", str(path.parent / "keyed_by_hand.usda"), "-o", str(tmp_path / "by_hand.pc2"))
    assert by_hand.returncode == 0 and "outside [0, 1]" in by_hand.stderr and "highest 1.40" in by_hand.stderr, by_hand.stderr


def test_a_range_bake_predicts_its_first_frame_from_the_frame_before(rig, cli, tmp_path):
    """The detail of frame t is predicted from frames t and t-1: a bake of frames 5:12 gives the
    points (and resolve the weights) that the whole-stage bake gives those frames, frame 5
    included, so shots can be baked in pieces."""
    path, _ = rig
    whole, piece = tmp_path / "whole.pc2", tmp_path / "piece.pc2"
    ok(run(cli, "bake", str(path), "-o", str(whole)))
    report = json.loads(ok(run(cli, "bake", str(path), "-o", str(piece), "--frames", "5:12", "--json")).stdout)
    assert report["frames"] == 8
    start = int(struct.unpack("<f", whole.read_bytes()[20:24])[0])  # the PC2 header's start frame
    expected = read_pc2(whole)[5 - start:13 - start]
    assert np.abs(read_pc2(piece) - expected).max() / diagonal(expected) < 1e-6
    from pxr import Usd, UsdSkel

    def weights(layer):
        stage = Usd.Stage.Open(str(layer))
        anim = next(UsdSkel.Animation(p) for p in stage.Traverse() if p.IsA(UsdSkel.Animation))
        return {t: np.asarray(anim.GetBlendShapeWeightsAttr().Get(t)) for t in range(5, 13)}

    whole_w = weights(ok(run(cli, "resolve", str(path), "-o", str(tmp_path / "w.usda"))) and tmp_path / "w.usda")
    piece_w = weights(ok(run(cli, "resolve", str(path), "-o", str(tmp_path / "p.usda"), "--frames", "5:12")) and tmp_path / "p.usda")
    for t in range(5, 13):
        assert np.abs(whole_w[t] - piece_w[t]).max() < 1e-5, t


def test_every_output_format_reads_back_independently(rig, cli, tmp_path):
    path, _ = rig
    reference = tmp_path / "ref.pc2"
    ok(run(cli, "bake", str(path), "-o", str(reference)))
    expected = read_pc2(reference)
    diag = diagonal(expected)

    ok(run(cli, "bake", str(path), "-o", str(tmp_path / "out.mdd")))
    data = (tmp_path / "out.mdd").read_bytes()
    frames, points = struct.unpack(">ii", data[:8])
    mdd = np.frombuffer(data[8 + 4 * frames:], dtype=">f4").reshape(frames, points, 3)
    np.testing.assert_array_equal(mdd, expected)

    ok(run(cli, "bake", str(path), "-o", str(tmp_path / "out.usdc"), "--confidence-primvar"))
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(tmp_path / "out.usdc"))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Character/Body"))
    usd = np.asarray([mesh.GetPointsAttr().Get(t) for t in mesh.GetPointsAttr().GetTimeSamples()])
    np.testing.assert_array_equal(usd, expected)
    from pxr import UsdSkel

    assert not mesh.GetPrim().HasAPI(UsdSkel.BindingAPI)
    assert UsdGeom.PrimvarsAPI(mesh).GetPrimvar("skelcache:confidence").Get(0.0) is not None

    ok(run(cli, "bake", str(path), "-o", str(tmp_path / "out.abc")))
    from alembic3d import Abc, AbcGeom

    archive = Abc.IArchive(str(tmp_path / "out.abc"))
    # The archive has the rig stage's hierarchy: the Xform /Character over the PolyMesh Body.
    character = archive.getTop().getChild(0)
    assert character.getName() == "Character" and AbcGeom.IXform.matches(character.getMetaData())
    schema = AbcGeom.IPolyMesh(character.getChild("Body"), Abc.WrapExistingFlag.kWrapExisting).getSchema()
    sampling = schema.getTimeSampling()
    abc = np.asarray([np.asarray(schema.getValue(Abc.ISampleSelector(sampling.getSampleTime(i), Abc.ISampleSelector.TimeIndexType.kNearIndex)).getPositions()) for i in range(schema.getNumSamples())])
    np.testing.assert_array_equal(abc, expected)

    ok(run(cli, "bake", str(path), "-o", str(tmp_path / "out.glb")))
    import pygltflib

    gltf = pygltflib.GLTF2().load(str(tmp_path / "out.glb"))
    blob = gltf.binary_blob()

    def accessor(index):
        a = gltf.accessors[index]
        view = gltf.bufferViews[a.bufferView]
        start = (view.byteOffset or 0) + (a.byteOffset or 0)
        width = {"VEC3": 3, "SCALAR": 1}[a.type]
        return np.frombuffer(blob, dtype="<f4", count=a.count * width, offset=start).reshape(a.count, width)

    primitive = gltf.meshes[0].primitives[0]
    base = accessor(primitive.attributes.POSITION)
    for f in (0, len(expected) // 2, len(expected) - 1):
        got = base + accessor(primitive.targets[f]["POSITION"])
        assert np.abs(got - expected[f]).max() / diag < 1e-6

    ok(run(cli, "bake", str(path), "-o", str(tmp_path / "out.exr")))
    import OpenEXR

    sidecar = json.loads((tmp_path / "out.json").read_text())
    with OpenEXR.File(str(tmp_path / "out.exr")) as exr:
        channels = exr.channels()
        rgb = channels["RGB"].pixels if "RGB" in channels else np.stack([channels[c].pixels for c in "RGB"], axis=-1)
    width, rows = sidecar["width"], sidecar["rows_per_frame"]
    v = np.arange(points)
    for f in (0, len(expected) - 1):
        texels = rgb[f * rows + v // width, v % width]
        np.testing.assert_array_equal(texels, expected[f])


def test_held_out_frames_through_files_with_fit_pose(cli, tmp_path):
    """Convert the first 80% of frames, fit-pose the rest onto the fixed rig, bake, compare."""
    import skelcache

    source = skelcache.read(CACHE, topology=MESH)
    positions = source["positions"]
    split = int(len(positions) * 0.8)
    train, test = tmp_path / "train.pc2", tmp_path / "test.pc2"
    skelcache.write(train, positions[:split], fps=source["fps"])
    skelcache.write(test, positions[split:], fps=source["fps"], start_frame=float(split))
    rig_path = tmp_path / "rig.usda"
    ok(run(cli, "convert", str(train), "--topology", str(MESH), "--skeleton", str(TRUTH), "-o", str(rig_path)))
    anim = tmp_path / "new.usda"
    report = json.loads(ok(run(cli, "fit-pose", str(rig_path), str(test), "--topology", str(MESH), "-o", str(anim), "--json")).stdout)
    assert report["frames"] == len(positions) - split
    baked = tmp_path / "new.pc2"
    ok(run(cli, "bake", str(anim), "-o", str(baked)))
    got = read_pc2(baked)
    expected = positions[split:]
    assert got.shape == expected.shape
    rmse = 100 * np.sqrt(((got - expected) ** 2).sum(-1).mean()) / diagonal(positions)
    # held-out frames: the skinning error of the pose solve plus an imperfect prediction
    assert rmse < 2 * report["coarse_rmse_pct"] + 0.05, (rmse, report)
    assert ok(run(cli, "validate", str(anim))).returncode == 0


def test_bad_requests_fail_cleanly_and_write_nothing(rig, cli, tmp_path):
    path, _ = rig
    result = run(cli, "convert", str(CACHE), "-o", str(tmp_path / "x.usda"))
    assert result.returncode == 1 and "--topology" in result.stderr and "Traceback" not in result.stderr
    result = run(cli, "bake", str(path), "-o", str(path))
    assert result.returncode == 1 and "refusing to write" in result.stderr
    result = run(cli, "bake", str(CACHE), "-o", str(tmp_path / "y.pc2"))
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert not (tmp_path / "y.pc2").exists() and not (tmp_path / "x.usda").exists()
    assert run(cli, "validate", str(tmp_path / "missing.usda")).returncode == 2
    result = run([str(rust_binary())], "convert", str(CACHE), "--topology", str(MESH), "-o", str(tmp_path / "z.usda"))
    assert result.returncode == 1 and "Python package" in result.stderr
    assert list(tmp_path.iterdir()) == []


def test_bone_length_edit_moves_the_limb_rigidly(cli, tmp_path):
    """Retargeting: the upper arm made 30% longer in an override layer. The forearm moves out along
    the arm, undistorted (its shape is the same up to a rigid motion), and the other side stays put.
    The rig keeps the character's true weights, so the forearm is known independently."""
    from pxr import Gf, Sdf, Usd

    path = tmp_path / "rig.usda"
    ok(run(cli, "convert", str(CACHE), "--topology", str(MESH), "--skeleton", str(TRUTH), "--keep-weights", "-o", str(path)))
    stage = Usd.Stage.CreateNew(str(path.parent / "longer_arm.usda"))
    stage.GetRootLayer().subLayerPaths.append(path.name)
    source_stage = Usd.Stage.Open(str(path))
    for key in ("startTimeCode", "endTimeCode", "timeCodesPerSecond", "framesPerSecond"):
        stage.GetRootLayer().pseudoRoot.SetInfo(key, source_stage.GetRootLayer().pseudoRoot.GetInfo(key))
    stage.GetRootLayer().defaultPrim = "Character"
    anim = source_stage.GetPrimAtPath("/Character/Skeleton/Anim")
    joints = [str(j).rsplit("/", 1)[-1] for j in anim.GetAttribute("joints").Get()]
    elbow = joints.index("l_elbow")
    source = anim.GetAttribute("translations")
    target = stage.OverridePrim("/Character/Skeleton/Anim").CreateAttribute("translations", Sdf.ValueTypeNames.Float3Array)
    for t in source.GetTimeSamples():
        values = list(source.Get(t))
        values[elbow] = Gf.Vec3f(values[elbow] * 1.3)
        target.Set(values, t)
    stage.GetRootLayer().Save()
    outs = {}
    for name, stage_path in [("plain", path), ("longer", path.parent / "longer_arm.usda")]:
        outs[name] = tmp_path / f"{name}.pc2"
        ok(run(cli, "bake", str(stage_path), "-o", str(outs[name]), "--no-detail"))
    plain, longer = read_pc2(outs["plain"]), read_pc2(outs["longer"])
    diag = diagonal(plain)
    truth = json.loads(TRUTH.read_text())
    k = truth["influences"]
    weights = np.zeros((len(plain[0]), len(joints)))
    for v in range(len(plain[0])):
        for j, x in zip(truth["joint_indices"][v * k:(v + 1) * k], truth["weights"][v * k:(v + 1) * k]):
            weights[v, j] += x
    forearm = np.flatnonzero(weights[:, joints.index("l_elbow")] + weights[:, joints.index("l_wrist")] > 0.999)
    other_side = np.flatnonzero(weights[:, joints.index("r_elbow")] + weights[:, joints.index("r_wrist")] > 0.999)
    assert len(forearm) > 5 and len(other_side) > 5
    moved = np.linalg.norm(longer - plain, axis=-1)
    assert moved[:, forearm].min() / diag > 0.01  # the forearm went out along the longer arm
    assert moved[:, other_side].max() / diag < 1e-6  # the right arm did not move at all
    # Undistorted: the forearm's pairwise distances are unchanged on every frame.
    a, b = forearm[:, None], forearm[None, :]
    for f in range(0, len(plain), 7):
        d_plain = np.linalg.norm(plain[f][a] - plain[f][b], axis=-1)
        d_longer = np.linalg.norm(longer[f][a] - longer[f][b], axis=-1)
        assert np.abs(d_plain - d_longer).max() / diag < 1e-5


def test_python_api_runs_the_same_flow(tmp_path):
    import skelcache

    rig_path = tmp_path / "rig.usdc"
    report = skelcache.convert(CACHE, rig_path, topology=MESH, bones=8, model="linear")
    assert report["bones"] == 8 and report["model"] == "linear"
    assert skelcache.validate(rig_path)["ok"]
    baked = skelcache.bake(rig_path, tmp_path / "out.pc2", frames=(3, 10))
    assert baked["frames"] == 8
    assert read_pc2(tmp_path / "out.pc2").shape == (8, 530, 3)
    with pytest.raises(skelcache.SkelcacheError, match="refusing to write"):
        skelcache.bake(rig_path, rig_path)
    with pytest.raises(skelcache.SkelcacheError, match="unknown option.*no_such_flag"):
        skelcache.evaluate(CACHE, no_such_flag=True)
    with pytest.raises(skelcache.SkelcacheError, match='model="gpx"; give one of auto, sgplvm, gp, linear, none'):
        skelcache.evaluate(CACHE, topology=MESH, model="gpx")
    with pytest.raises(skelcache.SkelcacheError, match="bones=.*not a"):
        skelcache.evaluate(CACHE, topology=MESH, bones="many")


def test_python_api_options_mean_what_the_flags_mean(cli, tmp_path):
    """The typed API and the command line are one surface: the same options give the same report
    (quiet=True, once refused as a repeated --quiet, is the API's default and accepted)."""
    import skelcache

    flags = ["--bones", "6", "--model", "linear", "--rotation", "quat", "--holdout", "every5", "--basis", "3", "--influences", "3"]
    by_cli = json.loads(ok(run(cli, "evaluate", str(CACHE), "--topology", str(MESH), *flags, "--json")).stdout)
    by_api = skelcache.evaluate(CACHE, topology=MESH, bones=6, model="linear", rotation="quat", holdout="every5", basis=3, influences=3, quiet=True)
    for key in ("bones", "influences", "model", "holdout", "train_frames", "test_frames"):
        assert by_api[key] == by_cli[key], key
    for key in ("coarse", "hybrid", "train"):
        assert by_api[key]["rmse_pct"] == pytest.approx(by_cli[key]["rmse_pct"], rel=1e-9), key


def test_glb_rig_option_replays_the_bake(rig, cli, tmp_path):
    """The rig itself as .glb (joints, skin, detail morph targets driven by the predicted weights):
    evaluated by a glTF player (our reader, checked against numpy and pygltflib in
    test_gltf_reference.py), it gives the baked points."""
    import pygltflib
    import skelcache

    path, report = rig
    ok(run(cli, "bake", str(path), "-o", str(tmp_path / "rig.glb"), "--glb-rig"))
    ok(run(cli, "bake", str(path), "-o", str(tmp_path / "bake.pc2")))
    gltf = pygltflib.GLTF2().load(str(tmp_path / "rig.glb"))
    assert len(gltf.skins) == 1 and len(gltf.skins[0].joints) == report["bones"]
    assert len(gltf.meshes[0].primitives[0].targets) == report["blend_shapes"]
    played = skelcache.read(tmp_path / "rig.glb")["positions"]
    expected = read_pc2(tmp_path / "bake.pc2")
    assert played.shape == expected.shape
    assert np.abs(played - expected).max() / diagonal(expected) < 1e-5
    result = run(cli, "bake", str(path), "-o", str(tmp_path / "x.pc2"), "--glb-rig")
    assert result.returncode == 1 and ".glb" in result.stderr
