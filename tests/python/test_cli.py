"""One command surface: the console script and the Rust binary are the same clap command line."""

from __future__ import annotations

import json

import pytest

from conftest import BONE_ANIM, run, rust_binary


@pytest.mark.parametrize("args", [["--help"], ["info", "--help"], ["synth", "--help"], ["--version"]])
def test_console_script_and_binary_print_the_same_usage(skelcache_cli, args):
    binary = run([str(rust_binary())], *args)
    script = run(skelcache_cli, *args)
    assert binary.returncode == script.returncode == 0
    assert script.stdout == binary.stdout
    assert "skelcache" in script.stdout


def test_usage_errors_match_too(skelcache_cli):
    binary = run([str(rust_binary())], "info", "--no-such-flag", "x.pc2")
    script = run(skelcache_cli, "info", "--no-such-flag", "x.pc2")
    assert binary.returncode == script.returncode == 2
    assert script.stderr == binary.stderr
    assert "--no-such-flag" in script.stderr


def test_the_binary_alone_points_alembic_to_the_python_package():
    result = run([str(rust_binary())], "info", str(BONE_ANIM))
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Bone_Anim.abc" in lines[0] and "Python package" in lines[0]


def test_bad_cache_is_one_line_and_exit_1(skelcache_cli, tmp_path):
    path = tmp_path / "shot.xyz"
    path.write_text("?")
    result = run(skelcache_cli, "info", str(path))
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [
        f"skelcache: error: {path}: unknown point-cache format (expected .obj sequence folder or glob, "
        ".pc2, .mdd, .gltf, .glb, .abc, .usd, .usda, .usdc, .usdz)"
    ]
    assert "Traceback" not in result.stderr


def test_console_script_reads_usd_through_the_registered_reader(skelcache_cli, tmp_path):
    pytest.importorskip("skelcache.usd")  # the pxr reader lives in skelcache.usd
    from pxr import Gf, Usd, UsdGeom, Vt

    path = tmp_path / "tri.usda"
    stage = Usd.Stage.CreateNew(str(path))
    mesh = UsdGeom.Mesh.Define(stage, "/Tri")
    mesh.CreateFaceVertexCountsAttr([3])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2])
    for t in range(3):
        points = [Gf.Vec3f(0, 0, 0.5 * t), Gf.Vec3f(1, 0, 0), Gf.Vec3f(0, 1, 0)]
        mesh.CreatePointsAttr().Set(Vt.Vec3fArray(points), t)
    stage.SetTimeCodesPerSecond(24)
    stage.GetRootLayer().Save()
    result = run(skelcache_cli, "info", str(path), "--json")
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    assert (info["format"], info["frames"], info["vertices"], info["faces"], info["fps"]) == ("usd", 3, 3, 1, 24.0)
    assert info["bbox"]["max"] == [1.0, 1.0, 1.0]


def test_evaluate_with_a_given_skeleton_reaches_the_ground_truth(skelcache_cli):
    """CesiumMan given its own skeleton (weights and motion solved) through the command line: the
    cache is reproduced within 0.01% of the diagonal (issue 3), and a bad --smoothness is refused."""
    from conftest import DATA

    gltf = DATA / "gltf" / "CesiumMan.gltf"
    result = run(skelcache_cli, "--quiet", "evaluate", str(gltf), "--skeleton", str(gltf), "--model", "none",
                 "--iterations", "8", "--smoothness", "0", "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["mode"] == "skeleton" and report["bones"] == 19
    assert report["coarse"]["rmse_pct"] < 0.01, report["coarse"]
    bad = run(skelcache_cli, "evaluate", str(gltf), "--smoothness=-1")
    assert bad.returncode == 2 and "--smoothness" in bad.stderr


def test_evaluate_reports_the_detail_confidence_of_the_measured_frames(skelcache_cli):
    """Measured on its own training frames, the detail model is confident (a GP's variance at its
    training inputs is near its noise); the summary agrees with the per-frame list."""
    from conftest import DATA

    gltf = DATA / "gltf" / "CesiumMan.gltf"
    result = run(skelcache_cli, "--quiet", "evaluate", str(gltf), "--bones", "8", "--model", "gp", "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    confidence = report["confidence"]
    per_frame = confidence["per_frame"]
    assert len(per_frame) == report["frames"]
    assert min(per_frame) > 0.9, per_frame
    assert confidence["min"] == min(per_frame)
    assert abs(confidence["mean"] - sum(per_frame) / len(per_frame)) < 1e-12
    assert confidence["low_frames"] == 0


def test_latent_dimension_reaches_the_sgplvm(skelcache_cli):
    """--latent-dimension is the sgplvm's own: one latent dimension cannot hold the small
    character's detail on held-out frames, eight can (docs/ablation.md has the sweep); 0 is refused."""
    from conftest import ROOT

    small = ROOT / "fixtures" / "synth_small"
    base = ["--quiet", "evaluate", str(small / "character.pc2"), "--topology", str(small / "character.obj"),
            "--skeleton", str(small / "truth.json"), "--holdout", "every5", "--model", "sgplvm", "--json"]
    hybrid = {}
    for q in (1, 8):
        result = run(skelcache_cli, *base, "--latent-dimension", str(q))
        assert result.returncode == 0, result.stderr
        hybrid[q] = json.loads(result.stdout)["hybrid"]["rmse_pct"]
    assert hybrid[1] > 1.3 * hybrid[8], hybrid
    bad = run(skelcache_cli, *base, "--latent-dimension", "0")
    assert bad.returncode == 2 and "--latent-dimension" in bad.stderr
