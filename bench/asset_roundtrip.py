"""A studio-shaped asset through convert and bake, USD and Alembic, with pxr's own bake beside ours.

The asset is tests/python/assets.py's (a Body and a Shirt deforming under an animated parent, a
static and a rigid mesh, UVs, normals, subsets bound to materials, timeCodesPerSecond 240 with
framesPerSecond 24 and sub-frame samples), built from the built-in character at full size (or
--small). One row per input format: the conversion's time and error, the stage against the cache,
the bake's time and its world-space error against the input measured through pxr (USD) or
alembic3d alone (Alembic), and for USD pxr's UsdSkel.BakeSkinning of the same rig stage in the
same process (copy, bake, export; ours through skelcache.bake, each the fastest of 3), its error and
the ratio of the two bake times.

    python bench/asset_roundtrip.py [--small] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests" / "python"))
sys.path.insert(0, str(HERE))
from bench_common import find_skelcache  # noqa: E402


def _run(cli, *args) -> tuple[dict, float]:
    started = time.perf_counter()
    done = subprocess.run([*cli, *args, "--json"], capture_output=True, text=True)
    seconds = time.perf_counter() - started
    if done.returncode != 0:
        raise SystemExit(done.stderr)
    return json.loads(done.stdout), seconds


def _usd_errors(original, other, meshes, times) -> tuple[float, float]:
    """(RMS, max) world-space distance over every mesh and time, % of frame 0's diagonal."""
    from assets import world_points

    diagonal = float(np.linalg.norm(np.ptp(np.concatenate([world_points(original, m, times[0]) for m in meshes]), axis=0)))
    d = np.concatenate([np.linalg.norm(world_points(original, m, t) - world_points(other, m, t), axis=1) for m in meshes for t in times])
    return 100 * float(np.sqrt(np.mean(d ** 2))) / diagonal, 100 * float(d.max()) / diagonal


def _timed(work) -> float:
    started = time.perf_counter()
    work()
    return time.perf_counter() - started


def _pxr_bake(rig: Path, out: Path):
    """pxr's UsdSkel.BakeSkinning of the rig stage into a copy of it, exported: the stage baked."""
    from pxr import Sdf, Usd, UsdSkel

    layer = Sdf.Layer.CreateAnonymous(".usdc")
    layer.TransferContent(Sdf.Layer.FindOrOpen(str(rig)))
    stage = Usd.Stage.Open(layer)
    UsdSkel.BakeSkinning(stage.Traverse())
    stage.GetRootLayer().Export(str(out))
    return stage


def usd_row(cli, folder: Path, synth: Path) -> dict:
    from pxr import Usd

    from assets import build_asset

    asset, rig, baked = folder / "asset.usdc", folder / "rig.usdc", folder / "baked.usdc"
    built = build_asset(asset, synth)
    import skelcache

    convert, convert_s = _run(cli, "convert", str(asset), "-o", str(rig))
    # Both bakes in this process (pxr imported on both sides), fastest of 3.
    bake_s = min(_timed(lambda: skelcache.bake(rig, baked)) for _ in range(3))
    pxr_s = min(_timed(lambda: _pxr_bake(rig, folder / "pxr_baked.usdc")) for _ in range(3))
    stage = _pxr_bake(rig, folder / "pxr_baked.usdc")
    original = Usd.Stage.Open(str(asset))
    deforming = ["/Asset/Geo/Body", "/Asset/Geo/Shirt"]
    ours = _usd_errors(original, Usd.Stage.Open(str(baked)), deforming, built["times"])
    theirs = _usd_errors(original, stage, deforming, built["times"])
    return {
        "format": "usd", "vertices": convert["vertices"], "samples": convert["frames"],
        "convert_s": round(convert_s, 2), "coarse_rmse_pct": convert["coarse"]["rmse_pct"], "hybrid_rmse_pct": convert["hybrid"]["rmse_pct"],
        "stage_mb": round(convert["stage_bytes"]["stage"] / 1e6, 3), "input_mb": round(asset.stat().st_size / 1e6, 3),
        "bake_s": round(bake_s, 2), "bake_rmse_pct": round(ours[0], 5), "bake_max_pct": round(ours[1], 5),
        "pxr_bake_s": round(pxr_s, 2), "pxr_rmse_pct": round(theirs[0], 5), "pxr_over_ours": round(pxr_s / bake_s, 2),
        "warnings": len(convert["warnings"]),
    }


def alembic_row(cli, folder: Path, synth: Path) -> dict:
    from assets import alembic_objects, build_alembic_asset

    asset, rig, baked = folder / "asset.abc", folder / "rig_abc.usdc", folder / "baked.abc"
    build_alembic_asset(asset, synth)
    convert, convert_s = _run(cli, "convert", str(asset), "-o", str(rig))
    _, bake_s = _run(cli, "bake", str(rig), "-o", str(baked))
    original, ours = alembic_objects(asset), alembic_objects(baked)
    meshes = ["/Asset/Geo/Body", "/Asset/Geo/Shirt"]
    diagonal = float(np.linalg.norm(np.ptp(np.concatenate([original[m]["world"][0] for m in meshes]), axis=0)))
    d = np.concatenate([np.linalg.norm(a - b, axis=1) for m in meshes for a, b in zip(original[m]["world"], ours[m]["world"])])
    return {
        "format": "alembic", "vertices": convert["vertices"], "samples": convert["frames"],
        "convert_s": round(convert_s, 2), "coarse_rmse_pct": convert["coarse"]["rmse_pct"], "hybrid_rmse_pct": convert["hybrid"]["rmse_pct"],
        "stage_mb": round(convert["stage_bytes"]["stage"] / 1e6, 3), "input_mb": round(asset.stat().st_size / 1e6, 3),
        "bake_s": round(bake_s, 2), "bake_rmse_pct": round(100 * float(np.sqrt(np.mean(d ** 2))) / diagonal, 5), "bake_max_pct": round(100 * float(d.max()) / diagonal, 5),
        "objects_kept": sorted(ours) == sorted(original), "warnings": len(convert["warnings"]),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--small", action="store_true", help="the small built-in character (530 vertices)")
    parser.add_argument("--json", help="also write the rows here")
    args = parser.parse_args()
    cli = [find_skelcache(None)]
    with tempfile.TemporaryDirectory(prefix="skelcache-asset-") as tmp:
        folder = Path(tmp)
        synth = folder / "synth"
        subprocess.run([*cli, "--quiet", "synth", "--out", str(synth), "--frames", "120", *(["--small"] if args.small else [])], check=True)
        rows = [usd_row(cli, folder, synth), alembic_row(cli, folder, synth)]
    for row in rows:
        print("  ".join(f"{k}={v}" for k, v in row.items()))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    os.environ.setdefault("RUST_BACKTRACE", "0")
    main()
