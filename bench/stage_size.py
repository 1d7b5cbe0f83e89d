"""The rig stage's size against the cache it replaces, beside the detail's error, per basis rule.

For each character and each way of sizing the detail basis, `skelcache convert` writes the stage
(its bytes per part, and its hybrid error on the training frames) and `skelcache evaluate` measures
the hybrid error on held-out frames (every5 and last20). One row per (character, rule):

    python bench/stage_size.py [--skelcache PATH] [--data DIR] [--cases builtin,fox,cesium] [--json OUT]

Rules: `predicted` (the default: a basis per joint region, each sized by what the regressor
predicts on held-out training frames), `energy` (`--basis 0.999`, one basis over the whole mesh
sized by residual energy: the rule of wave 1), and `predicted-dq` (the default under
`--dual-quaternion`, whose hybrid error should stay near the linear-blend rig's), and
`multiresolution` (`--multiresolution 0.05`: the paper's scheme, the basis learned on 5 % of the
vertices and interpolated to the rest by RBF per joint region). The size ratio is
the stage's file size over the same frames as a float32 PC2 (12 bytes per point and frame).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_common import find_skelcache, native_build  # noqa: E402

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared", "data")

RULES = {
    "predicted": [],
    "energy": ["--basis", "0.999"],
    "predicted-dq": ["--dual-quaternion"],
    "multiresolution": ["--multiresolution", "0.05"],
}


def cases(data: str, synth: str) -> dict:
    return {
        "builtin": [os.path.join(synth, "character.pc2"), "--topology", os.path.join(synth, "character.obj"), "--skeleton", os.path.join(synth, "truth.json")],
        "fox": [os.path.join(data, "gltf", "Fox.glb"), "--clip", "Walk", "--bones", "12"],
        "cesium": [os.path.join(data, "gltf", "CesiumMan.gltf"), "--bones", "8"],
    }


def run_json(cmd: list[str]) -> dict:
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}\n{out.stderr}")
    return json.loads(out.stdout)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--skelcache")
    ap.add_argument("--data", default=DATA)
    ap.add_argument("--synth", default="/tmp/bench_synth", help="folder of the built-in character (written when missing)")
    ap.add_argument("--cases", default="builtin,fox,cesium")
    ap.add_argument("--rules", default=",".join(RULES))
    ap.add_argument("--json")
    args = ap.parse_args()
    skelcache = find_skelcache(args.skelcache)
    if not os.path.exists(os.path.join(args.synth, "character.pc2")):
        subprocess.run([skelcache, "--quiet", "synth", "--out", args.synth], check=True)
    print(f"skelcache: {skelcache}; native module: {native_build()}")
    print("| case | rule | blend shapes | stage MB | cache MB | size | stage: anim / mesh / shapes / model MB | train hybrid % | every5 coarse % | every5 hybrid % | last20 coarse % | last20 hybrid % |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    rows = []
    all_cases = cases(args.data, args.synth)
    with tempfile.TemporaryDirectory() as tmp:
        for case in args.cases.split(","):
            for rule in args.rules.split(","):
                flags = all_cases[case] + RULES[rule]
                stage = os.path.join(tmp, f"{case}-{rule}.usdc")
                converted = run_json([skelcache, "--quiet", "convert", *flags, "-o", stage, "--json"])
                held = {p: run_json([skelcache, "--quiet", "evaluate", *flags, "--holdout", p, "--json"]) for p in ("every5", "last20")}
                b = converted["stage_bytes"]
                row = {
                    "case": case, "rule": rule, "blend_shapes": converted["blend_shapes"], "stage_bytes": b["stage"],
                    "point_cache_bytes": converted["point_cache_bytes"], "size_ratio": converted["size_ratio"], "parts": b,
                    "train_hybrid_pct": converted["hybrid"]["rmse_pct"],
                    **{f"{p}_{k}_pct": held[p][k]["rmse_pct"] for p in held for k in ("coarse", "hybrid")},
                }
                rows.append(row)
                mb = lambda n: f"{n / 1e6:.2f}"  # noqa: E731
                print(f"| {case} | {rule} | {row['blend_shapes']} | {mb(b['stage'])} | {mb(row['point_cache_bytes'])} | {100 * row['size_ratio']:.1f} % | "
                      f"{mb(b['skeleton_animation'])} / {mb(b['mesh_weights'])} / {mb(b['blend_shapes'])} / {mb(b['model'])} | {row['train_hybrid_pct']:.4f} | "
                      f"{row['every5_coarse_pct']:.4f} | {row['every5_hybrid_pct']:.4f} | {row['last20_coarse_pct']:.4f} | {row['last20_hybrid_pct']:.4f} |", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
