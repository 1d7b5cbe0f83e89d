"""Rig stages opened in Blender: Blender 5.0 (the bpy wheel, in its own environment .venv-blender)
imports the stage with its own USD importer, and its evaluated mesh (shape keys, then the armature)
must be skelcache's bake, skinning and detail both, at frames across the motion. Blender clamps a
shape key's value to its slider range (0..1) and keys vertex groups by joint leaf name, so this is
what catches detail weights outside [0, 1] and repeated joint names."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import DATA, ROOT, console_script, run
from test_flow import diagonal, ok, read_pc2

EVALUATE = ROOT / "tests" / "blender" / "evaluate_usd.py"
TOLERANCE = 1e-4  # of the bounding-box diagonal, largest vertex error


@pytest.fixture(scope="module")
def blender_python() -> str:
    python = os.environ.get("SKELCACHE_BLENDER_PYTHON") or str(ROOT / ".venv-blender" / "bin" / "python")
    if not Path(python).exists():
        pytest.fail(f"{python}: Blender's Python environment is missing (run `make setup blender-venv`, or set SKELCACHE_BLENDER_PYTHON)")
    return python


def blender_points(python: str, stage: Path, frames: list[float], out: Path) -> dict:
    result = subprocess.run([python, str(EVALUATE), str(stage), str(out), *map(str, frames)], capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    return dict(np.load(out))


@pytest.fixture(scope="module")
def builtin(tmp_path_factory):
    """The built-in character at full size, converted as `make demo` converts it."""
    folder = tmp_path_factory.mktemp("blender_builtin")
    cli = console_script()
    ok(run(cli, "--quiet", "synth", "--out", str(folder)))
    stage = folder / "rig.usdc"
    ok(run(cli, "--quiet", "convert", str(folder / "character.pc2"), "--topology", str(folder / "character.obj"),
           "--skeleton", str(folder / "truth.json"), "-o", str(stage)))
    return stage


@pytest.fixture(scope="module")
def fox(tmp_path_factory):
    folder = tmp_path_factory.mktemp("blender_fox")
    stage = folder / "fox.usdc"
    ok(run(console_script(), "--quiet", "convert", str(DATA / "gltf" / "Fox.glb"), "--clip", "Walk", "--bones", "12", "-o", str(stage)))
    return stage


@pytest.mark.parametrize("case", ["builtin", "fox"])
def test_blender_shows_the_bake_skinning_and_detail(case, request, blender_python, tmp_path):
    stage = request.getfixturevalue(case)
    cli = console_script()
    baked, bare = tmp_path / "baked.pc2", tmp_path / "bare.pc2"
    ok(run(cli, "bake", str(stage), "-o", str(baked)))
    ok(run(cli, "bake", str(stage), "--no-detail", "-o", str(bare)))
    ours, skinning = read_pc2(baked), read_pc2(bare)
    frames = [int(f) for f in np.linspace(0, len(ours) - 1, 6).round()]
    from pxr import Usd

    start = Usd.Stage.Open(str(stage)).GetStartTimeCode()
    blender = blender_points(blender_python, stage, [start + f for f in frames], tmp_path / "blender.npz")
    diag = diagonal(ours)
    for i, f in enumerate(frames):
        error = np.abs(blender["points"][i] - ours[f]).max() / diag
        assert error < TOLERANCE, f"{case} frame {f}: Blender is {error:.2e} of the diagonal away from skelcache bake"
    # The comparison sees the detail: without it the mesh is far more than the tolerance away.
    detail = max(np.abs(ours[f] - skinning[f]).max() / diag for f in frames)
    assert detail > 20 * TOLERANCE, f"{case}: the detail moves the mesh by {detail:.2e} of the diagonal only"
    # Blender's shape keys are the stage's weights, inside the sliders' range.
    slider = blender["slider"]
    assert np.all(slider[:, 0] <= 0.0) and np.all(slider[:, 1] >= 1.0)
    assert blender["shape_keys"].min() >= 0.0 and blender["shape_keys"].max() <= 1.0
