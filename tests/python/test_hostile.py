"""Hostile input, second pass (issue 33): what an input file or a manifest's path can carry into a
shell line, a farm's command file, a terminal or a page is refused or escaped for that context."""

from __future__ import annotations

import json
import shlex
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import DATA, ROOT, run, rust_binary

SMALL = ROOT / "fixtures" / "synth_small"


def small_manifest(folder: Path, name: str = "m.toml") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "x.pc2").write_bytes(b"")
    manifest = folder / name
    manifest.write_text('shot = [{ name = "a", input = "x.pc2" }]\n')
    return manifest


def test_a_cuecmd_export_refuses_a_path_with_a_line_break(skelcache_cli, tmp_path):
    # cuecmd runs its file line by line: a newline in the manifest's path would be a command of its own.
    manifest = small_manifest(tmp_path / "shots\ntouch injected #")
    out = tmp_path / "shots.cuecmd"
    result = run(skelcache_cli, "batch", "export", str(manifest), "--cuecmd", str(out))
    assert result.returncode == 1 and "control character" in result.stderr, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert not out.exists()


def test_a_cuecmd_line_runs_as_one_command_with_shell_characters_in_the_path(skelcache_cli, tmp_path):
    manifest = small_manifest(tmp_path / "a;b $(touch x) `touch y` 'q\"")
    out = tmp_path / "shots.cuecmd"
    assert run(skelcache_cli, "batch", "export", str(manifest), "--cuecmd", str(out)).returncode == 0
    (line,) = out.read_text().splitlines()
    assert shlex.split(line)[-4:] == ["run", str(manifest), "--task", "0"]


def test_an_openjd_export_refuses_a_path_openjd_reads_as_a_format_string(skelcache_cli, tmp_path):
    manifest = small_manifest(tmp_path, "x{{Foo}}.toml")
    out = tmp_path / "job.yaml"
    result = run(skelcache_cli, "batch", "export", str(manifest), "--openjd", str(out))
    assert result.returncode == 1 and "'{{'" in result.stderr, result.stderr
    assert not out.exists()


def test_names_from_a_file_reach_the_terminal_escaped(tmp_path):
    gltf = json.loads((DATA / "gltf" / "CesiumMan.gltf").read_text())
    for i, node in enumerate(gltf["nodes"]):
        node["name"] = f"joint\x1b[2J{i}\r\x07"
    path = tmp_path / "evil\x1b[31m.gltf"
    path.write_text(json.dumps(gltf))
    for args in (["info", str(path)], ["info", str(tmp_path / "missing\x1b[31m.pc2")]):
        result = subprocess.run([str(rust_binary()), *args], capture_output=True, text=True)
        text = result.stdout + result.stderr
        assert not any(c in text for c in "\x1b\r\x07"), text
        assert "\\u{1b}" in text
    assert "joint\\u{1b}[2J3\\u{d}\\u{7}" in subprocess.run([str(rust_binary()), "info", str(path)], capture_output=True, text=True).stdout


def test_the_python_console_script_escapes_its_own_errors(skelcache_cli, tmp_path):
    result = run(skelcache_cli, "batch", "run", str(tmp_path / "no\x1b]0;title\x07such.toml"))
    assert result.returncode != 0 and "\x1b" not in result.stderr and "\\u{1b}" in result.stderr, result.stderr


def edited_rig(small_rig: Path, out: Path, edit) -> Path:
    """A copy of the small rig with `edit(stage)` applied, as a hand edit would leave it."""
    from pxr import Usd

    stage = Usd.Stage.Open(str(small_rig))
    edit(stage)
    stage.GetRootLayer().Export(str(out))
    return out


def rename_root_joint(stage, name: str, *, keep_model: bool) -> None:
    from pxr import Vt

    for prim in stage.Traverse():
        for attr_name in ("joints", "skelcache:joints"):
            attr = prim.GetAttribute(attr_name)
            if attr and attr.Get() is not None:
                joints = [str(j) for j in attr.Get()]
                attr.Set(Vt.TokenArray([name + j[len(joints[0]):] if j.startswith(joints[0]) else j for j in joints]))
    if not keep_model:  # a plain UsdSkel rig, as another tool writes one
        stage.RemovePrim("/Character/DetailModel")
        for prim in stage.Traverse():
            for rel in prim.GetRelationships():
                if rel.GetName().startswith("skelcache:detailModel"):
                    prim.RemoveProperty(rel.GetName())


def refused(command: list[str], stage: Path, output: Path, *words: str) -> None:
    result = run(command, "bake", str(stage), "-o", str(output))
    assert result.returncode == 1, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith("skelcache: error: ") and all(w in line for w in words), line
    assert not output.exists()


def test_a_joint_token_that_is_not_a_prim_path_is_named_by_validate_and_bake(skelcache_cli, small_rig, tmp_path):
    for name in ("🦴", "<!--<script>", "hip bone"):
        stage = edited_rig(small_rig, tmp_path / "plain.usda", lambda s: rename_root_joint(s, name, keep_model=False))
        checked = run(skelcache_cli, "validate", str(stage))
        assert checked.returncode == 1 and "[joint-path]" in checked.stdout and repr(name) in checked.stdout, checked.stdout
        refused(skelcache_cli, stage, tmp_path / "baked.pc2", "/Character/Skeleton", repr(name))
        for command in ("resolve", "report"):
            result = run(skelcache_cli, command, str(stage), "-o", str(tmp_path / ("out.usda" if command == "resolve" else "out.html")))
            assert result.returncode == 1 and "internal error" not in result.stderr and repr(name) in result.stderr, result.stderr


def test_a_renamed_joint_is_named_against_the_model(skelcache_cli, small_rig, tmp_path):
    stage = edited_rig(small_rig, tmp_path / "renamed.usda", lambda s: rename_root_joint(s, "hips", keep_model=True))
    refused(skelcache_cli, stage, tmp_path / "baked.pc2", "joint 0 is 'pelvis' in the model and 'hips' in the Skeleton")


def test_a_second_skel_root_is_refused_and_a_layer_that_deactivates_it_bakes_the_first(skelcache_cli, small_rig, tmp_path):
    from pxr import Gf, Sdf, Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(tmp_path / "two.usda"))
    for name, x in (("HeroA", 0.0), ("HeroB", 5.0)):
        prim = stage.DefinePrim(f"/{name}")
        prim.GetReferences().AddReference(str(small_rig))
        UsdGeom.Xformable(prim).AddTranslateOp().Set(Gf.Vec3d(x, 0, 0))
    stage.GetRootLayer().Save()
    checked = run(skelcache_cli, "validate", str(tmp_path / "two.usda"))
    assert checked.returncode == 1 and "[skel-roots]" in checked.stdout, checked.stdout
    refused(skelcache_cli, tmp_path / "two.usda", tmp_path / "baked.pc2", "/HeroA", "/HeroB", "one rig per stage")
    only_a = Sdf.Layer.CreateNew(str(tmp_path / "only_a.usda"))
    only_a.subLayerPaths.append("two.usda")
    Sdf.CreatePrimInLayer(only_a, "/HeroB").active = False
    only_a.Save()
    done = run(skelcache_cli, "bake", str(tmp_path / "only_a.usda"), "-o", str(tmp_path / "a.pc2"), "--json")
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["vertices"] == 530


def test_validate_refuses_a_token_the_schema_does_not_allow(skelcache_cli, small_rig, tmp_path):
    from pxr import Usd, UsdValidation

    import skelcache.usd

    skelcache.usd.register()
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    for name in ("skelcache:rotationFeature", "skelcache:residualSpace"):
        stage = edited_rig(small_rig, tmp_path / "token.usda", lambda s: s.GetPrimAtPath("/Character/DetailModel").GetAttribute(name).Set("sideways"))
        checked = run(skelcache_cli, "validate", str(stage))
        assert checked.returncode == 1 and "[allowed-tokens]" in checked.stdout and name in checked.stdout, checked.stdout
        # pxr's registry runs skelcache's validators too: they say the same.
        errors = UsdValidation.ValidationContext(validators).Validate(Usd.Stage.Open(str(stage)))
        assert any("sideways" in e.GetMessage() for e in errors), [e.GetMessage() for e in errors]
        refused(skelcache_cli, stage, tmp_path / "baked.pc2", name)


def test_an_edit_layer_past_the_rigs_range_bakes_with_predicted_detail(skelcache_cli, small_rig, tmp_path):
    # What the Blender add-on writes: translations, rotations and scales over a longer range; the
    # rig's stored blendShapeWeights end where the conversion did, and the model predicts the rest.
    from pxr import Sdf, Usd, UsdSkel

    rig = Usd.Stage.Open(str(small_rig))
    anim = UsdSkel.Animation(rig.GetPrimAtPath("/Character/Skeleton/Anim"))
    assert anim.GetBlendShapeWeightsAttr().GetTimeSamples()
    times = anim.GetRotationsAttr().GetTimeSamples()
    last = int(times[-1]) + 20
    layer = Sdf.Layer.CreateNew(str(tmp_path / "extend.usda"))
    layer.subLayerPaths.append(str(small_rig))
    layer.timeCodesPerSecond = rig.GetTimeCodesPerSecond()
    layer.startTimeCode, layer.endTimeCode = 0, last
    stage = Usd.Stage.Open(layer)
    edit = stage.OverridePrim(anim.GetPath())
    for name in ("translations", "rotations", "scales"):
        source = anim.GetPrim().GetAttribute(name)
        target = edit.CreateAttribute(name, source.GetTypeName())
        for t in range(last + 1):
            target.Set(source.Get(times[t % len(times)]), t)
    layer.Save()
    checked = run(skelcache_cli, "validate", str(tmp_path / "extend.usda"))
    assert "error: /Character/Skeleton/Anim" not in checked.stdout and "blendShapeWeights is sampled" in checked.stdout, checked.stdout
    done = run(skelcache_cli, "bake", str(tmp_path / "extend.usda"), "-o", str(tmp_path / "extend.pc2"), "--json")
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["frames"] == last + 1


def test_a_rotation_that_is_not_a_unit_quaternion_is_refused(skelcache_cli, small_rig, tmp_path):
    from pxr import Gf, UsdSkel

    for length in (0.0, 1.37):
        def scale_one(stage, length=length):
            rotations = UsdSkel.Animation(stage.GetPrimAtPath("/Character/Skeleton/Anim")).GetRotationsAttr()
            t = rotations.GetTimeSamples()[5]
            value = list(rotations.Get(t))
            value[3] = Gf.Quatf(value[3].GetReal() * length, value[3].GetImaginary() * length)
            rotations.Set(value, t)

        stage = edited_rig(small_rig, tmp_path / "quat.usda", scale_one)
        checked = run(skelcache_cli, "validate", str(stage))
        assert checked.returncode == 1 and "[rotation-not-unit]" in checked.stdout and f"length {length:.4g}" in checked.stdout, checked.stdout
        refused(skelcache_cli, stage, tmp_path / "baked.pc2", "rotations at time 5", "not unit quaternions")


def write_pc2(path: Path, frames: np.ndarray, start: float = 0.0) -> None:
    header = b"POINTCACHE2\0" + struct.pack("<iiffi", 1, frames.shape[1], start, 1.0, frames.shape[0])
    path.write_bytes(header + np.ascontiguousarray(frames, dtype="<f4").tobytes())


def read_pc2(path: Path) -> np.ndarray:
    data = path.read_bytes()
    points, samples = struct.unpack("<i", data[16:20])[0], struct.unpack("<i", data[28:32])[0]
    return np.frombuffer(data, "<f4", offset=32).reshape(samples, points, 3)


def small_frames() -> np.ndarray:
    import skelcache

    return skelcache.read(SMALL / "character.pc2")["positions"]


@pytest.mark.parametrize("motion", ["static", "rigid"])
def test_a_static_or_rigid_cache_converts_to_one_bone_and_bakes_back(skelcache_cli, tmp_path, motion):
    rest = small_frames()[0].astype(np.float64)
    frames = []
    for f in range(24):
        angle = 0.0 if motion == "static" else 0.05 * f
        c, s = np.cos(angle), np.sin(angle)
        rotation = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        frames.append(rest @ rotation.T + (0.0 if motion == "static" else np.array([0.02 * f, 0.0, 0.01 * f])))
    frames = np.asarray(frames, dtype=np.float32)
    write_pc2(tmp_path / "cache.pc2", frames)
    for model in ("none", "auto"):
        rig = tmp_path / f"{model}.usda"
        done = run(skelcache_cli, "convert", str(tmp_path / "cache.pc2"), "--topology", str(SMALL / "character.obj"), "--model", model, "-o", str(rig), "--json")
        assert done.returncode == 0, done.stderr
        report = json.loads(done.stdout)
        assert report["bones"] == 1 and report["coarse"]["rmse_pct"] < 1e-3, report
        # A model learned from the root's motion says so (what it learns here is float noise).
        assert any("root's motion" in w for w in report["warnings"]) == (report["model"] != "none"), report
        baked = tmp_path / f"{model}.pc2"
        assert run(skelcache_cli, "bake", str(rig), "-o", str(baked)).returncode == 0
        diagonal = np.linalg.norm(frames[0].max(0) - frames[0].min(0))
        assert np.abs(read_pc2(baked) - frames).max() < 1e-4 * diagonal


def test_a_cache_without_faces_is_told_to_give_them_first(skelcache_cli, tmp_path):
    write_pc2(tmp_path / "still.pc2", np.repeat(small_frames()[:1], 5, axis=0))
    result = run(skelcache_cli, "convert", str(tmp_path / "still.pc2"), "-o", str(tmp_path / "rig.usda"))
    assert result.returncode == 1 and "--topology" in result.stderr and "still" in result.stderr, result.stderr


def test_time_codes_that_cannot_tell_frames_apart_are_refused(skelcache_cli, tmp_path):
    write_pc2(tmp_path / "far.pc2", small_frames(), start=1e30)
    result = run(skelcache_cli, "info", str(tmp_path / "far.pc2"))
    assert result.returncode == 1 and "far.pc2" in result.stderr and "cannot tell its 40 frames apart" in result.stderr, result.stderr


def test_a_performance_of_one_point_is_refused_by_fit_pose(skelcache_cli, small_rig, tmp_path):
    write_pc2(tmp_path / "zero.pc2", np.zeros_like(small_frames()))
    result = run(skelcache_cli, "fit-pose", str(small_rig), str(tmp_path / "zero.pc2"), "-o", str(tmp_path / "anim.usda"))
    assert result.returncode == 1 and "zero" in result.stderr and "one place" in result.stderr, result.stderr
    assert not (tmp_path / "anim.usda").exists()


def test_a_bake_of_one_frame_is_a_pose(skelcache_cli, small_rig, tmp_path):
    done = run(skelcache_cli, "bake", str(small_rig), "-o", str(tmp_path / "pose.pc2"), "--frames", "7:7", "--json")
    assert done.returncode == 0, done.stderr
    whole = tmp_path / "all.pc2"
    assert run(skelcache_cli, "bake", str(small_rig), "-o", str(whole)).returncode == 0
    np.testing.assert_allclose(read_pc2(tmp_path / "pose.pc2")[0], read_pc2(whole)[7], atol=1e-6)


def test_python_options_of_the_wrong_type_are_named_in_pythons_words(tmp_path):
    import skelcache

    with pytest.raises(skelcache.SkelcacheError, match=r"bones='6' is not an int"):
        skelcache.evaluate(SMALL / "character.pc2", topology=SMALL / "character.obj", bones="6")
    with pytest.raises(skelcache.SkelcacheError, match="smoothness"):
        skelcache.evaluate(SMALL / "character.pc2", topology=SMALL / "character.obj", model="none", smoothness=float("nan"))


def test_export_model_writes_its_file_only_when_the_whole_export_succeeds(small_rig, tmp_path, monkeypatch):
    from skelcache.usd import model_export, point_cache

    def broken(path):
        raise point_cache.UsdInputError(f"{path}: the stage changed under the export")

    monkeypatch.setattr(point_cache, "_open_stage", broken)
    with pytest.raises(point_cache.UsdInputError, match="changed under"):
        model_export.export_model(small_rig, tmp_path / "model.bin")
    assert not (tmp_path / "model.bin").exists()
    monkeypatch.undo()
    report = model_export.export_model(small_rig, tmp_path / "model.bin")
    assert (tmp_path / "model.bin").stat().st_size > 0 and report["output"] == str(tmp_path / "model.bin")


def test_the_blender_edit_layer_names_a_stage_whose_path_holds_at_signs(tmp_path):
    # The add-on's modules outside Blender: its package's __init__ imports bpy, layer.py does not.
    import importlib
    import sys
    import types

    from pxr import Sdf

    package = types.ModuleType("skelcache_blender")
    package.__path__ = [str(ROOT / "dcc" / "blender" / "skelcache_blender")]
    sys.modules.setdefault("skelcache_blender", package)
    layer = importlib.import_module("skelcache_blender.layer")
    for path in ("./rig.usda", "./shots/a@b/rig.usda", "./x@@@y@/r@.usda", "./rig@"):
        (tmp_path / "edit.usda").write_text(f"#usda 1.0\n(\n    subLayers = [{layer.usda_asset_path(path)}]\n)\n")
        assert list(Sdf.Layer.OpenAsAnonymous(str(tmp_path / "edit.usda")).subLayerPaths) == [path]
