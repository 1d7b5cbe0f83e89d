"""Live detail in Blender: milliseconds per frame of the add-on's live update (the pose read, the
prediction, the shape keys set) on the built-in character at about 10,000 vertices (`synth
--vertices 10000`: 17 joints, 400 frames), against the 5 ms budget a frame (interactive scrubbing),
beside the native predictor alone and Blender's whole frame change with live detail off and on.

    python bench/blender_live.py [--blender-python .venv-blender/bin/python] [--extension ZIP] [--skelcache SCRIPT]

Needs the extension built (make blender-extension) and Blender's environment (make blender-venv).
One row per case, medians over every third frame of the motion."""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench_common import find_skelcache, native_build

ROOT = Path(__file__).resolve().parent.parent
BUDGET_MS = 5.0
# The size: the built-in character tessellated to about 10,000 vertices (synth --vertices).
VERTICES = 10000


def predictor_alone_ms(stage: Path) -> tuple[float, int]:
    """The native predictor on the rig's own motion, in this Python: median ms per frame."""
    from skelcache import _native
    from skelcache.usd.rig_read import read_rig_stage

    rig = read_rig_stage(stage, None, "unless-model")
    parents = [int(p) for p in rig["parents"]]
    model = _native.DetailPredictor(rig["detail_model"]["payload"], parents, str(stage))
    world = rig["joint_world"]
    local = np.stack([np.stack([np.linalg.inv(w[p]) @ w[j] if p >= 0 else w[j] for j, p in enumerate(parents)]) for w in world])
    times = []
    for f in range(1, len(local), 3):
        start = time.perf_counter()
        model.predict(local[[f, f - 1]])
        times.append(1e3 * (time.perf_counter() - start))
    return statistics.median(times), len(times)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    parser.add_argument("--blender-python", default=str(ROOT / ".venv-blender" / "bin" / "python"))
    parser.add_argument("--extension", default=str(target / "blender" / "skelcache-blender.zip"))
    parser.add_argument("--skelcache", default=None)
    args = parser.parse_args()
    skelcache = find_skelcache(args.skelcache)
    print(f"skelcache: {skelcache}; native module: {native_build()}")
    with tempfile.TemporaryDirectory(prefix="blender-live-") as folder:
        folder = Path(folder)
        run = lambda *a: subprocess.run([skelcache, "--quiet", *a], check=True, capture_output=True)  # noqa: E731
        character = folder / "character"
        run("synth", "--out", str(character), "--vertices", str(VERTICES))
        stage = folder / "rig.usdc"
        run("convert", str(character / "character.pc2"), "--topology", str(character / "character.obj"), "--skeleton", str(character / "truth.json"), "-o", str(stage))
        alone, frames = predictor_alone_ms(stage)
        out = folder / "blender.json"
        env = dict(os.environ, BLENDER_USER_RESOURCES=str(folder / "blender_user"))
        result = subprocess.run([args.blender_python, str(ROOT / "bench" / "blender_live_session.py"), args.extension, skelcache, str(stage), str(out)],
                                capture_output=True, text=True, env=env)
        if result.returncode != 0:
            sys.exit(f"Blender failed:\n{result.stderr[-3000:]}")
        b = json.loads(out.read_text())
    print(f"built-in character (synth --vertices {VERTICES}): {b['vertices']} vertices, {b['shape_keys']} detail shape keys, {b['model']} model, {b['frames']} frames timed")
    print("| case | ms per frame (median) | budget ms | ratio to budget |")
    print("|---|---|---|---|")
    print(f"| native predictor alone (DetailPredictor.predict, .venv Python) | {alone:.3f} | {BUDGET_MS:g} | {alone / BUDGET_MS:.3f} |")
    print(f"| add-on live update in Blender (pose + look-back + predict + shape keys; max {b['update_ms_max']:.2f}) | {b['update_ms']:.3f} | {BUDGET_MS:g} | {b['update_ms'] / BUDGET_MS:.3f} |")
    print(f"| Blender frame change, live detail off (shape-key action) | {b['frame_off_ms']:.2f} | | |")
    print(f"| Blender frame change, live detail on | {b['frame_on_ms']:.2f} | | {b['frame_on_ms'] / b['frame_off_ms']:.2f} x off |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
