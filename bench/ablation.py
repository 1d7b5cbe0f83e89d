#!/usr/bin/env python3
"""Detail-model ablation (issue 4): model x rotation x residual space x held-out protocol.

Runs `skelcache evaluate --json` on the built-in synthetic character once per configuration and prints a
markdown table: coarse (skinning only) and hybrid (skinning + predicted detail) RMSE on the test frames,
as % of frame 0's bounding-box diagonal, their ratio, the skirt region before and after, and the wall time.

    python bench/ablation.py [--skelcache PATH] [--data DIR] [--models sgplvm,gp,linear,none]
                             [--rotations exp,quat,euler] [--spaces rest,world,dif]
                             [--protocols every5,last20] [--latent 4] [--json OUT.json]

--latent takes a comma-separated list of sgplvm latent dimensions (one sgplvm row per value; the
paper's 4 by default). The confidence column is the detail model's mean confidence on the test frames
(1 = inside the training motion, 0 = beyond it).

--data DIR holds character.pc2, character.obj and regions.json (written by `skelcache synth --out DIR`
when missing). One evaluate at a time (each fits the rig and the model from scratch, deterministic seed).
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from bench_common import find_skelcache, native_build


def ensure_data(skelcache, data):
    need = ["character.pc2", "character.obj", "regions.json"]
    if not all(os.path.exists(os.path.join(data, n)) for n in need):
        subprocess.run([skelcache, "--quiet", "synth", "--out", data], check=True)


def run_one(skelcache, data, protocol, model, rotation, space, latent=None):
    cmd = [skelcache, "--quiet", "evaluate", os.path.join(data, "character.pc2"),
           "--topology", os.path.join(data, "character.obj"), "--json",
           "--holdout", protocol, "--model", model, "--rotation", rotation, "--space", space,
           "--regions", os.path.join(data, "regions.json")]
    if latent is not None:
        cmd += ["--latent-dimension", str(latent)]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        return {"protocol": protocol, "model": model, "rotation": rotation, "space": space, "latent": latent,
                "error": (p.stderr or p.stdout).strip()[-400:], "wall": wall}
    d = json.loads(p.stdout)
    coarse = d["coarse"]["rmse_pct"]
    hybrid = d.get("hybrid", {}).get("rmse_pct", coarse)
    return {
        "protocol": protocol, "model": model, "rotation": rotation, "space": space, "latent": latent,
        "model_reported": d.get("model"), "confidence": d.get("confidence", {}).get("mean"),
        "coarse": coarse, "hybrid": hybrid, "ratio": coarse / hybrid if hybrid > 0 else float("inf"),
        "coarse_max": d["coarse"]["max_pct"], "hybrid_max": d.get("hybrid", d["coarse"])["max_pct"],
        "skirt_coarse": d.get("regions", {}).get("skirt", {}).get("rmse_pct"),
        "skirt_hybrid": d.get("hybrid_regions", {}).get("skirt", {}).get("rmse_pct"),
        "jiggle_coarse": d.get("regions", {}).get("jiggle", {}).get("rmse_pct"),
        "jiggle_hybrid": d.get("hybrid_regions", {}).get("jiggle", {}).get("rmse_pct"),
        "seconds": d.get("seconds"), "wall": wall, "warnings": d.get("warnings", []),
        "train_frames": d.get("train_frames"), "test_frames": d.get("test_frames"),
    }


def f(x, nd=4):
    return "-" if x is None else f"{x:.{nd}f}"


def table(rows):
    out = ["| protocol | model | rotation | space | coarse rmse % | hybrid rmse % | coarse/hybrid | "
           "skirt coarse % | skirt hybrid % | jiggle coarse % | jiggle hybrid % | hybrid max % | confidence | s (evaluate) |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            out.append(f"| {r['protocol']} | {r['model']} | {r['rotation']} | {r['space']} | "
                       f"FAILED: {r['error'].splitlines()[-1] if r['error'] else '?'} ||||||||||")
            continue
        name = r["model"] if r.get("latent") is None else f"{r['model']} (Q={r['latent']})"
        out.append(f"| {r['protocol']} | {name} | {r['rotation']} | {r['space']} | {f(r['coarse'])} | "
                   f"{f(r['hybrid'])} | {r['ratio']:.2f}x | {f(r['skirt_coarse'])} | {f(r['skirt_hybrid'])} | "
                   f"{f(r['jiggle_coarse'])} | {f(r['jiggle_hybrid'])} | {f(r['hybrid_max'], 3)} | "
                   f"{f(r['confidence'], 2)} | {r['seconds']:.2f} |")
    return "\n".join(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--skelcache")
    ap.add_argument("--data", default="/tmp/bench_synth")
    ap.add_argument("--models", default="sgplvm,gp,linear,none")
    ap.add_argument("--rotations", default="exp,quat,euler")
    ap.add_argument("--spaces", default="rest,world,dif")
    ap.add_argument("--protocols", default="every5,last20")
    ap.add_argument("--latent", default="4", help="sgplvm latent dimensions, comma-separated")
    ap.add_argument("--json", help="also write every row as JSON here")
    a = ap.parse_args()
    sk = find_skelcache(a.skelcache)
    ensure_data(sk, a.data)
    build0 = native_build()
    if build0:
        print(f"native module: {build0[0]} built {build0[1]}", file=sys.stderr)
    rows = []
    t0 = time.perf_counter()
    for protocol in a.protocols.split(","):
        for model in a.models.split(","):
            for rotation in a.rotations.split(","):
                for space in a.spaces.split(","):
                    latents = [int(q) for q in a.latent.split(",")] if model == "sgplvm" else [None]
                    for latent in latents:
                        r = run_one(sk, a.data, protocol, model, rotation, space, latent)
                        rows.append(r)
                        msg = r.get("error") or f"coarse {r['coarse']:.4f} hybrid {r['hybrid']:.4f} ({r['ratio']:.2f}x)"
                        print(f"[{time.perf_counter() - t0:6.0f}s] {protocol} {model} {rotation} {space} Q={latent}: {msg}",
                              file=sys.stderr, flush=True)
    print(table(rows))
    print()
    targets = {"every5": 3.0, "last20": 1.5}
    for protocol in a.protocols.split(","):
        ok = [r for r in rows if r["protocol"] == protocol and "error" not in r]
        if not ok:
            continue
        best = min(ok, key=lambda r: r["hybrid"])
        t = targets.get(protocol)
        met = "" if t is None else (f"; target coarse/hybrid >= {t}x: {'met' if best['ratio'] >= t else 'NOT met'}")
        print(f"- {protocol}: best {best['model']} / {best['rotation']} / {best['space']}: hybrid "
              f"{best['hybrid']:.4f}% vs coarse {best['coarse']:.4f}% = {best['ratio']:.2f}x{met}")
    print(f"\n{len(rows)} runs in {time.perf_counter() - t0:.0f} s")
    build1 = native_build()
    if build0:
        print(f"native module built {build0[1]}"
              + ("" if build1 == build0 else f"; REBUILT during the run ({build1[1] if build1 else 'gone'})"))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
