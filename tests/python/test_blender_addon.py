"""The Blender add-on (dcc/blender), in Blender itself (the bpy wheel, .venv-blender): the built
extension zip is installed, the built-in character's rig imported with it, and the animation
edited as an artist would edit it (a bone rotated over a frame range; a bone made longer in edit
mode; the action retimed). The same edits are written independently with pxr, as override layers
over the rig, and

  (a) the live shape-key values equal the weights `skelcache resolve` writes for that layer (1e-5),
  (b) Blender's evaluated mesh equals `skelcache bake` of that layer (1e-4 of the diagonal),
  (c) the add-on's own bake-back (its layer, baked by the command line) equals (b).

One Blender process runs every case (tests/blender/addon_session.py)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, console_script, run
from test_blender import blender_python  # noqa: F401 (the fixture)
from test_flow import diagonal, ok, read_pc2

SESSION = ROOT / "tests" / "blender" / "addon_session.py"
WEIGHT_TOLERANCE = 1e-5
POINT_TOLERANCE = 1e-4  # of the bounding-box diagonal, largest vertex error

CASES = {
    # The left arm raised 35 degrees over frames 10-25 (of 40), about the shoulder.
    # Read out of order (scrubbing backwards, jumping): the look-back does not depend on the visits.
    "rotate": {"rotate": {"joint": "l_shoulder", "axis": "Z", "degrees": 35.0, "frames": [10, 25]},
               "check_frames": [26, 10, 0, 17, 11, 9, 30, 25]},
    # The right knee bent 25 degrees at frame 14 and not keyed: the pose edit handler follows it.
    "pose": {"pose": {"joint": "r_knee", "axis": "X", "degrees": 25.0, "frame": 14}, "check_frames": [14]},
    # The upper arm (shoulder to elbow) 1.3 times longer, the forearm turned 40 degrees over 5-20.
    "bone_length": {"move": {"joint": "l_elbow", "factor": 1.3},
                    "rotate": {"joint": "l_elbow", "axis": "Z", "degrees": 40.0, "frames": [5, 20]},
                    "check_frames": [0, 4, 33, 21, 5, 20, 12]},
    # Twice as fast, at 24 frames a second: 20 frames of the 40.
    "retime": {"retime": {"factor": 0.5, "fps": 24.0}, "check_frames": [0, 1, 7, 13, 19]},
}


UNDO_FRAME = 12


@pytest.fixture(scope="module")
def extension() -> Path:
    zip_path = Path(os.environ.get("SKELCACHE_BLENDER_EXTENSION") or ROOT / "target" / "blender" / "skelcache-blender.zip")
    if not zip_path.exists():
        pytest.fail(f"{zip_path}: the Blender extension is not built (run `make blender-extension`)")
    return zip_path


def skelanimation(stage):
    from pxr import UsdSkel

    skeleton = next(UsdSkel.Skeleton(p) for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
    anim = UsdSkel.Animation(stage.GetPrimAtPath(UsdSkel.BindingAPI(skeleton.GetPrim()).GetAnimationSourceRel().GetTargets()[0]))
    return skeleton, anim


def write_pxr_edit(rig: Path, out: Path, case: dict, delta=None) -> None:
    """The case's edit as an override layer over `rig`, by the definitions of the edits alone:
    skinning matrices S = W B^-1 of the rig (pxr's UsdSkel), a joint moved in the rest pose
    (S_x' = S_parent' T(d) S_parent^-1 S_x T(-d) over its subtree, Blender's way of keeping a
    moved bone's mesh where it was bound), a rotation about the joint's posed head (its subtree
    carried along), a retime as samples taken from the scaled times."""
    from pxr import Gf, Sdf, Usd, UsdSkel, Vt

    composed = Usd.Stage.Open(str(rig))
    skeleton, anim = skelanimation(composed)
    query = UsdSkel.Cache().GetSkelQuery(skeleton)
    joints = [str(j) for j in query.GetJointOrder()]
    names = [j.rsplit("/", 1)[-1] for j in joints]
    parents = list(query.GetTopology().GetParentIndices())
    bind = np.transpose(np.asarray(skeleton.GetBindTransformsAttr().Get(), dtype=np.float64), (0, 2, 1))
    start, end = composed.GetStartTimeCode(), composed.GetEndTimeCode()
    fps = composed.GetTimeCodesPerSecond()

    def subtree(root: int) -> list[int]:
        out = [root]
        for j, p in enumerate(parents):
            if p in out:
                out.append(j)
        return out

    def world(time) -> np.ndarray:
        return np.transpose(np.asarray(query.ComputeJointSkelTransforms(time), dtype=np.float64), (0, 2, 1))

    retime = case.get("retime")
    times = list(np.arange(start, end + 1))
    if retime:
        frames = int(np.floor((end - start) * retime["factor"] + 1e-9)) + 1
        new_times = [start + k for k in range(frames)]
        source_times = [start + k / retime["factor"] for k in range(frames)]
        fps = retime["fps"]
    else:
        new_times = source_times = times
    locals_per_frame = []
    for t, source in zip(new_times, source_times):
        w = world(source)
        skin = w @ np.linalg.inv(bind)
        if "move" in case:
            c = names.index(case["move"]["joint"])
            shift = np.eye(4)
            shift[:3, 3] = delta
            moved = skin.copy()
            for x in subtree(c):
                p = parents[x]
                moved[x] = moved[p] @ shift @ np.linalg.inv(skin[p]) @ skin[x] @ np.linalg.inv(shift)
            skin = moved
        rotate = case.get("rotate") or (case.get("pose") and dict(case["pose"], frames=[case["pose"]["frame"]] * 2))
        if rotate and rotate["frames"][0] <= t <= rotate["frames"][1]:
            c = names.index(rotate["joint"])
            head = skin[c] @ np.append(bind[c][:3, 3] + (delta if "move" in case else 0.0), 1.0)
            axis = {"X": (1, 0, 0), "Y": (0, 1, 0), "Z": (0, 0, 1)}[rotate["axis"]]
            turn = np.eye(4)
            turn[:3, :3] = np.asarray(Gf.Matrix3d(Gf.Rotation(Gf.Vec3d(*axis), rotate["degrees"]))).T
            about = np.eye(4)
            about[:3, :3] = turn[:3, :3]
            about[:3, 3] = head[:3] - turn[:3, :3] @ head[:3]
            for x in subtree(c):
                skin[x] = about @ skin[x]
        w = skin @ bind
        locals_per_frame.append(np.stack([np.linalg.inv(w[p]) @ w[j] if p >= 0 else w[j] for j, p in enumerate(parents)]))
    layer = Usd.Stage.CreateNew(str(out))
    root = layer.GetRootLayer()
    root.subLayerPaths.append(os.path.relpath(rig, out.parent))
    layer.SetStartTimeCode(new_times[0])
    layer.SetEndTimeCode(new_times[-1])
    layer.SetTimeCodesPerSecond(fps)
    layer.SetFramesPerSecond(fps)
    layer.SetDefaultPrim(layer.OverridePrim(composed.GetDefaultPrim().GetPath()))
    over = layer.OverridePrim(anim.GetPrim().GetPath())
    attributes = {name: over.CreateAttribute(name, kind) for name, kind in
                  (("translations", Sdf.ValueTypeNames.Float3Array), ("rotations", Sdf.ValueTypeNames.QuatfArray), ("scales", Sdf.ValueTypeNames.Half3Array))}
    for t, local in zip(new_times, locals_per_frame):
        translations, rotations, scales = UsdSkel.DecomposeTransforms(Vt.Matrix4dArray([Gf.Matrix4d(m.T.tolist()) for m in local]))
        attributes["translations"].Set(translations, t)
        attributes["rotations"].Set(rotations, t)
        attributes["scales"].Set(scales, t)
    root.Save()


def blender_session(blender_python: str, extension: Path, folder: Path, rig: Path, cases: dict, **job) -> dict:
    """Runs the cases in Blender (tests/blender/addon_session.py); returns them with their files."""
    cases = [dict(case, name=name, out=str(folder / f"{name}.npz"), layer=str(folder / f"{name}_blender.usda"),
                  baked=str(folder / f"{name}_blender.pc2")) for name, case in cases.items()]
    path = folder / "job.json"
    path.write_text(json.dumps({"extension": str(extension), "command": console_script()[0], "stage": str(rig), "cases": cases, **job}))
    # Blender's user resources (where the extension installs) in the test's own folder.
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(folder / "blender_user"))
    result = subprocess.run([blender_python, str(SESSION), str(path)], capture_output=True, text=True, timeout=600, env=env)
    assert result.returncode == 0, (result.stdout + result.stderr)[-4000:]
    return {c["name"]: c for c in cases}


@pytest.fixture(scope="module")
def session(small_rig, blender_python, extension, tmp_path_factory):
    """Blender's side of every case, run once: its npz (live weights, evaluated mesh), its layer and
    its bake, per case; then the refusals, undo and a saved blend file."""
    folder = tmp_path_factory.mktemp("blender_addon")
    rig = folder / "rig.usda"
    shutil.copy(small_rig, rig)
    moved = folder / "moved" / "rig.usda"
    moved.parent.mkdir()
    shutil.copy(small_rig, moved)
    cases = blender_session(blender_python, extension, folder, rig, CASES, moved_stage=str(moved),
                            refusals=str(folder / "refusals.json"), undo_frame=UNDO_FRAME)
    return folder, rig, cases


@pytest.mark.parametrize("name", list(CASES))
def test_live_detail_and_bake_back_equal_the_command_line_on_the_same_edit(name, session):
    folder, rig, cases = session
    case = cases[name]
    blender = dict(np.load(case["out"]))
    frames = [int(f) for f in blender["frames"]]
    edit = folder / f"{name}_pxr.usda"
    write_pxr_edit(rig, edit, case, blender.get("delta"))
    cli = console_script()
    weights_layer, baked = folder / f"{name}_weights.usda", folder / f"{name}_pxr.pc2"
    ok(run(cli, "--quiet", "resolve", str(edit), "-o", str(weights_layer)))
    report = json.loads(ok(run(cli, "--quiet", "bake", str(edit), "-o", str(baked), "--json")).stdout)
    from pxr import Usd

    resolved = Usd.Stage.Open(str(weights_layer))
    _, anim = skelanimation(resolved)
    start = resolved.GetStartTimeCode()
    expected = np.array([np.asarray(anim.GetBlendShapeWeightsAttr().Get(f), dtype=np.float64)[1:] for f in frames])
    # (a) the live shape keys are the resolved weights.
    apart = np.abs(blender["weights"] - expected).max(axis=1)
    assert apart.max() < WEIGHT_TOLERANCE, f"{name}: live weights {dict(zip(frames, apart))} away from skelcache resolve"
    # The comparison sees the edit: the unedited rig's weights are far from the edited ones.
    rig_stage = Usd.Stage.Open(str(rig))
    _, rig_anim = skelanimation(rig_stage)
    unedited = np.array([np.asarray(rig_anim.GetBlendShapeWeightsAttr().Get(f), dtype=np.float64)[1:] for f in frames])
    assert np.abs(unedited - expected).max() > 100 * WEIGHT_TOLERANCE, f"{name}: the edit leaves the weights as they were"
    # (b) Blender's evaluated mesh is the bake of the edit.
    ours, theirs = read_pc2(baked), read_pc2(Path(case["baked"]))
    diag = diagonal(ours)
    index = [int(f - start) for f in frames]
    error = np.abs(blender["points"] - ours[index]).max(axis=(1, 2)) / diag
    assert error.max() < POINT_TOLERANCE, f"{name}: Blender's mesh {dict(zip(frames, error))} of the diagonal away from skelcache bake"
    # (c) the add-on's bake-back (its own layer, baked by the command line) is that bake, on every
    # frame; it writes the action, which an unkeyed pose is not part of. The layer passes validate.
    ok(run(cli, "--quiet", "validate", case["layer"]))
    if "pose" in case:
        return
    assert theirs.shape == ours.shape, f"{name}: the bake-back has {theirs.shape[0]} frames, the edit {ours.shape[0]}"
    back = np.abs(theirs - ours).max() / diag
    assert back < POINT_TOLERANCE, f"{name}: the bake-back is {back:.2e} of the diagonal away from the edit's bake"
    # The panel's confidence warns on the frames the bake reports as beyond the training motion.
    low = {int(round(f["frame"])) for f in report["low_confidence"]}
    warned = {f for f, c in zip(frames, blender["confidence"]) if c < 0.5}
    assert warned == low & set(frames), f"{name}: the panel warns on frames {sorted(warned)}, the bake on {sorted(low & set(frames))}"
    # The panel as drawn at the last frame read: the toggle, that frame's confidence, the warning
    # when it is low, the two operators.
    panel = [str(line) for line in blender["panel"]]
    last, confidence = frames[-1], blender["confidence"][-1]
    assert "[Live Detail: True]" in panel and f"Confidence at frame {last}: {confidence:.2f}" in panel, panel
    assert any("leaves the training motion" in line for line in panel) == (confidence < 0.5), panel
    assert "<skelcache.write_layer>" in panel and "<skelcache.bake>" in panel, panel


def test_an_armature_in_rest_position_and_a_moved_stage_are_refused_with_the_way_out(session):
    folder, _, _ = session
    messages = json.loads((folder / "refusals.json").read_text())
    assert messages["rest"] and "Rest Position" in messages["rest"] and "Pose Position" in messages["rest"], messages
    moved = str(folder / "moved" / "rig.usda")
    assert messages["moved"] and moved in messages["moved"] and "not there" in messages["moved"], messages
    # Nothing was written by either, and live detail, whose model the blend file holds, goes on.
    assert messages["files"] == ["rig.usda.moved"], messages["files"]
    assert any("Not followed" in line and "l_elbow" in line for line in messages["constrained_panel"]), messages["constrained_panel"]
    # (the unedited motion: the training motion itself, confidence near 1)
    assert messages["live_after_move"] is not None and messages["live_after_move"] > 0.9, messages["live_error"]


def test_undoing_a_pose_edit_takes_its_live_detail_back_and_the_blend_file_keeps_the_model(session, small_rig):
    from pxr import Usd

    folder, _, _ = session
    seen = json.loads((folder / "refusals.json").read_text())
    stage = Usd.Stage.Open(str(small_rig))
    _, anim = skelanimation(stage)
    # The rig's own weights at that frame: the model's prediction for the unedited motion.
    authored = np.asarray(anim.GetBlendShapeWeightsAttr().Get(UNDO_FRAME), dtype=np.float64)[1:]
    edited, undone = np.asarray(seen["edited"]), np.asarray(seen["undone"])
    assert np.abs(edited - authored).max() > 100 * WEIGHT_TOLERANCE, "the pose edit left the detail as it was"
    assert np.abs(undone - authored).max() < WEIGHT_TOLERANCE, f"after undo the detail is {np.abs(undone - authored).max():.2e} from the unedited pose's"
    # Saved and opened again, the blend file predicts the same (the model is in it).
    reopened = np.asarray(seen["reopened"])
    assert np.abs(reopened - authored).max() < WEIGHT_TOLERANCE, f"after reopening the detail is {np.abs(reopened - authored).max():.2e} away"


def test_export_model_gives_the_stage_s_payload_and_rig_and_refuses_what_it_cannot_give(small_rig, tmp_path):
    from pxr import Usd, UsdSkel

    cli = console_script()
    out = tmp_path / "model.skdetail"
    report = json.loads(ok(run(cli, "--quiet", "export-model", str(small_rig), "-o", str(out), "--json")).stdout)
    stage = Usd.Stage.Open(str(small_rig))
    model = next(p for p in stage.Traverse() if p.GetTypeName() == "SkelcacheDetailModel")
    assert out.read_bytes() == bytes(model.GetAttribute("skelcache:payload").Get())
    skeleton, _ = skelanimation(stage)
    query = UsdSkel.Cache().GetSkelQuery(skeleton)
    assert report["joint_names"] == [str(j).rsplit("/", 1)[-1] for j in query.GetJointOrder()]
    assert report["parents"] == list(query.GetTopology().GetParentIndices())
    bind = np.transpose(np.asarray(skeleton.GetBindTransformsAttr().Get(), dtype=np.float64), (0, 2, 1))
    assert np.array_equal(np.asarray(report["bind_transforms"]), bind)
    mesh = next(p for p in stage.Traverse() if p.GetTypeName() == "Mesh")
    assert report["mesh_path"] == str(mesh.GetPath())
    assert report["blend_shape_names"] == [str(t).rsplit("/", 1)[-1] for t in UsdSkel.BindingAPI(mesh).GetBlendShapeTargetsRel().GetTargets()]
    assert (report["start_frame"], report["end_frame"], report["fps"]) == (stage.GetStartTimeCode(), stage.GetEndTimeCode(), stage.GetTimeCodesPerSecond())
    # The stage itself as the output, and a stage without a rig: refused, one line, nothing written.
    refused = run(cli, "export-model", str(small_rig), "-o", str(small_rig))
    assert refused.returncode == 1 and "input" in refused.stderr and "Traceback" not in refused.stderr
    cache = tmp_path / "cache.usda"
    ok(run(cli, "--quiet", "bake", str(small_rig), "-o", str(cache)))
    refused = run(cli, "export-model", str(cache), "-o", str(tmp_path / "none.skdetail"))
    assert refused.returncode == 1 and str(cache) in refused.stderr and "SkelRoot" in refused.stderr, refused.stderr
    assert not (tmp_path / "none.skdetail").exists()


# CesiumMan with its own skeleton: bind transforms with rotations, which the importer turns into
# bones of other frames. Blender holds the imported motion as float32 channels of those bones, a
# rounding of its own that this sharp model (0.0005 % hybrid error) feels: live and resolve agree
# to about 3e-5 here, against 6e-8 on the built-in character, whose binds are translations.
CESIUM_WEIGHT_TOLERANCE = 1e-4


def test_a_rig_with_rotated_bind_transforms_shows_its_bake_live(blender_python, extension, tmp_path):
    from conftest import DATA

    cli = console_script()
    rig = tmp_path / "cesium.usdc"
    gltf = DATA / "gltf" / "CesiumMan.gltf"
    ok(run(cli, "--quiet", "convert", str(gltf), "--skeleton", str(gltf), "-o", str(rig)))
    frames = [0, 1, 17, 30, 48]
    case = blender_session(blender_python, extension, tmp_path, rig, {"unedited": {"check_frames": frames}})["unedited"]
    blender = dict(np.load(case["out"]))
    weights_layer, baked = tmp_path / "weights.usda", tmp_path / "baked.pc2"
    ok(run(cli, "--quiet", "resolve", str(rig), "-o", str(weights_layer)))
    ok(run(cli, "--quiet", "bake", str(rig), "-o", str(baked)))
    from pxr import Usd

    resolved = Usd.Stage.Open(str(weights_layer))
    _, anim = skelanimation(resolved)
    expected = np.array([np.asarray(anim.GetBlendShapeWeightsAttr().Get(f), dtype=np.float64)[1:] for f in frames])
    apart = np.abs(blender["weights"] - expected).max()
    assert apart < CESIUM_WEIGHT_TOLERANCE, f"CesiumMan: live weights {apart:.2e} away from skelcache resolve"
    ours, theirs = read_pc2(baked), read_pc2(Path(case["baked"]))
    diag = diagonal(ours)
    error = np.abs(blender["points"] - ours[frames]).max() / diag
    assert error < POINT_TOLERANCE, f"CesiumMan: Blender's mesh is {error:.2e} of the diagonal away from skelcache bake"
    back = np.abs(theirs - ours).max() / diag
    assert back < POINT_TOLERANCE, f"CesiumMan: the bake-back is {back:.2e} of the diagonal away from the rig's bake"


def test_the_extension_takes_only_a_wheel_blender_can_load_and_names_it_in_its_manifest(extension):
    import importlib.util
    import tomllib
    import zipfile

    spec = importlib.util.spec_from_file_location("build_extension", ROOT / "dcc" / "blender" / "build_extension.py")
    build = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(build)
    build.check_wheel(Path("skelcache-0.1.0-cp311-abi3-manylinux_2_34_x86_64.whl"))
    for name, reason in (("skelcache-0.1.0-cp312-abi3-manylinux_2_34_x86_64.whl", "3.12"),
                         ("skelcache-0.1.0-cp311-cp311-manylinux_2_34_x86_64.whl", "abi3"),
                         ("skelcache-0.1.0-cp311-abi3-macosx_11_0_arm64.whl", "x86-64 Linux")):
        with pytest.raises(SystemExit, match=reason):
            build.check_wheel(Path(name))
    # The built zip: its manifest names the wheel it holds, for the Python Blender runs.
    with zipfile.ZipFile(extension) as archive:
        manifest = tomllib.loads(archive.read("blender_manifest.toml").decode())
        wheels = [n for n in archive.namelist() if n.startswith("wheels/")]
    assert manifest["wheels"] == [f"./{w}" for w in wheels] and len(wheels) == 1, (manifest, wheels)
    assert manifest["id"] == "skelcache" and manifest["blender_version_min"] == "4.2.0"
