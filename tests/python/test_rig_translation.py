"""Joints that translate per frame (issue 13): what `convert --json` and `evaluate --json` report
about them and about each joint's region, checked against the stage through pxr and against numpy."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, run

FIXTURE = ROOT / "fixtures" / "synth_small"


def read_pc2(path: Path) -> np.ndarray:
    data = path.read_bytes()
    points, samples = np.frombuffer(data, "<i4", 1, 16)[0], np.frombuffer(data, "<i4", 1, 28)[0]
    return np.frombuffer(data, "<f4", samples * points * 3, 32).reshape(samples, points, 3).astype(np.float64)


@pytest.fixture(scope="module")
def converted(tmp_path_factory, skelcache_cli) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("translation") / "rig.usda"
    done = run(skelcache_cli, "convert", str(FIXTURE / "character.pc2"), "--topology", str(FIXTURE / "character.obj"),
               "--model", "none", "-o", str(out), "--json", "--quiet")
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout), out


def test_reported_translation_is_the_stage_joints_local_translation(converted):
    from pxr import Usd, UsdSkel

    report, stage_path = converted
    translating = report["translating_joints"]
    assert translating, "the small character's flesh and skirt make some joints translate by default"
    assert len(translating) < report["bones"], "most joints keep their length"
    stage = Usd.Stage.Open(str(stage_path))
    skeleton = next(UsdSkel.Skeleton(p) for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
    anim = next(UsdSkel.Animation(p) for p in stage.Traverse() if p.IsA(UsdSkel.Animation))
    joints = [str(j) for j in skeleton.GetJointsAttr().Get()]
    times = anim.GetTranslationsAttr().GetTimeSamples()
    # The stage's local translations per frame (joint paths name their ancestors).
    local = np.array([np.asarray(anim.GetTranslationsAttr().Get(t), dtype=np.float64) for t in times])
    animated = [str(j) for j in anim.GetJointsAttr().Get()]
    rest = read_pc2(FIXTURE / "character.pc2")[0]
    diagonal = float(np.linalg.norm(rest.max(axis=0) - rest.min(axis=0)))
    for entry in translating:
        column = next(i for i, j in enumerate(animated) if j.split("/")[-1] == entry["joint"])
        deviation = np.linalg.norm(local[:, column] - local[:, column].mean(axis=0), axis=1)
        assert 100 * np.sqrt(np.mean(deviation**2)) / diagonal == pytest.approx(entry["rms_pct"], rel=1e-3, abs=1e-5)
        assert 100 * deviation.max() / diagonal == pytest.approx(entry["max_pct"], rel=1e-3, abs=1e-5)
    # Every other joint keeps a constant offset from its parent.
    names = {e["joint"] for e in translating}
    for column, joint in enumerate(animated):
        if joint.split("/")[-1] not in names and "/" in joint:
            spread = np.linalg.norm(local[:, column] - local[:, column].mean(axis=0), axis=1).max()
            assert spread < 1e-4 * diagonal, f"{joint} moves {spread} against its parent but is not reported"
    assert len(joints) == report["bones"]


def test_constant_bone_lengths_leave_no_joint_translating(tmp_path, skelcache_cli, converted):
    done = run(skelcache_cli, "convert", str(FIXTURE / "character.pc2"), "--topology", str(FIXTURE / "character.obj"),
               "--model", "none", "--constant-bone-lengths", "-o", str(tmp_path / "rig.usda"), "--json", "--quiet")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["translating_joints"] == []
    # Translating joints are there because they pay: the default's error is lower.
    assert converted[0]["coarse"]["rmse_pct"] < report["coarse"]["rmse_pct"]


def test_joint_regions_partition_the_mesh_and_their_errors_add_up(skelcache_cli):
    done = run(skelcache_cli, "evaluate", str(FIXTURE / "character.pc2"), "--topology", str(FIXTURE / "character.obj"),
               "--model", "gp", "--holdout", "every5", "--json", "--quiet")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    joints = report["joints"]
    vertices = sum(j["vertices"] for j in joints)
    assert vertices == report["vertices"]
    # Mean squared errors weighted by region size are the whole mesh's, on the same (test) frames.
    for kind in ("coarse", "hybrid"):
        total = sum(j["vertices"] * j[f"{kind}_rmse_pct"] ** 2 for j in joints) / vertices
        assert np.sqrt(total) == pytest.approx(report[kind]["rmse_pct"], rel=1e-6)
        assert max(j[f"{kind}_max_pct"] for j in joints) == pytest.approx(report[kind]["max_pct"], rel=1e-6)
