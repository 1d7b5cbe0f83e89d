#!/usr/bin/env python3
"""Bake throughput (issue 6): `skelcache bake` against pxr's UsdSkel.BakeSkinning on the same rig stage.

    python bench/bake_vs_pxr.py [--stage RIG.usdc] [--skelcache PATH] [--repeat N] [--keep DIR]

Without --stage the built-in character is written (`skelcache synth`, 9354 vertices, 400 frames) and
converted (`skelcache convert ... -o rig.usdc`). Then, in this one run, one after the other:

- ours: `skelcache bake rig.usdc -o out.usdc` (detail predicted and included) and with `--no-detail`,
  timed by the wall clock of the process (start-up, reading, predicting, skinning, writing);
- pxr: open the stage, set the session layer's timeCodesPerSecond/framesPerSecond to the root layer's,
  edit target = session layer, UsdSkel.BakeSkinning(UsdSkel.Root(defaultPrim), Gf.Interval(start, end)),
  then write the result: the session layer exported to a usdc (the baked points; the minimum a file needs),
  and, reported apart, the flattened stage exported to a usdc (a stand-alone file like ours).
  Timed in-process (pxr already imported; the import time is printed apart).

Prints frames/s for each and the ratios ours/pxr; the issue's target is ours >= 2x pxr with the detail.
Also prints the largest point difference between ours and pxr's bake, in % of frame 0's diagonal.
"""
import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np
from bench_common import find_skelcache, native_build


def wall(cmd):
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if p.returncode != 0:
        sys.exit(f"failed: {' '.join(cmd)}\n{p.stderr}")
    return dt


def pxr_bake(stage_path, out_session, out_flat, Usd, UsdSkel, Gf, Sdf):
    t0 = time.perf_counter()
    stage = Usd.Stage.Open(stage_path)
    root_layer = stage.GetRootLayer()
    session = stage.GetSessionLayer()
    session.timeCodesPerSecond = root_layer.timeCodesPerSecond
    session.framesPerSecond = root_layer.framesPerSecond
    stage.SetEditTarget(Usd.EditTarget(session))
    start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    t1 = time.perf_counter()
    ok = UsdSkel.BakeSkinning(UsdSkel.Root(stage.GetDefaultPrim()), Gf.Interval(start, end))
    t2 = time.perf_counter()
    if not ok:
        sys.exit("UsdSkel.BakeSkinning returned False")
    session.Export(out_session)
    t3 = time.perf_counter()
    stage.Export(out_flat)
    t4 = time.perf_counter()
    return {"open": t1 - t0, "bake": t2 - t1, "session_export": t3 - t2, "flat_export": t4 - t3,
            "start": start, "end": end, "stage": stage}


def mesh_points(stage, times):
    from pxr import UsdGeom
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.Mesh):
            attr = UsdGeom.Mesh(prim).GetPointsAttr()
            if attr.GetNumTimeSamples() > 1:
                return prim.GetPath(), [np.asarray(attr.Get(t), dtype=np.float64) for t in times]
    return None, None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--stage")
    ap.add_argument("--skelcache")
    ap.add_argument("--repeat", type=int, default=1, help="repeat each timing, report the fastest")
    ap.add_argument("--keep", help="folder for the synthetic data and outputs (default: a temporary one)")
    a = ap.parse_args()
    sk = find_skelcache(a.skelcache)
    work = a.keep or tempfile.mkdtemp(prefix="bake_vs_pxr_")
    os.makedirs(work, exist_ok=True)
    stage_path = a.stage
    if not stage_path:
        data = os.path.join(work, "synth")
        if not os.path.exists(os.path.join(data, "character.pc2")):
            subprocess.run([sk, "--quiet", "synth", "--out", data], check=True)
        stage_path = os.path.join(data, "rig.usdc")
        if not os.path.exists(stage_path):
            dt = wall([sk, "--quiet", "convert", os.path.join(data, "character.pc2"), "--topology",
                       os.path.join(data, "character.obj"), "-o", stage_path])
            print(f"convert: {dt:.2f} s -> {stage_path}")

    t0 = time.perf_counter()
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel
    import_s = time.perf_counter() - t0

    probe = Usd.Stage.Open(stage_path)
    start, end = probe.GetStartTimeCode(), probe.GetEndTimeCode()
    frames = int(round(end - start)) + 1
    verts = None
    for prim in probe.Traverse():
        if prim.IsA(UsdGeom.Mesh):
            pts = UsdGeom.Mesh(prim).GetPointsAttr().Get()
            verts = len(pts)
            lo, hi = np.min(np.asarray(pts), 0), np.max(np.asarray(pts), 0)
            break
    del probe
    print(f"stage: {stage_path}: {verts} vertices, {frames} frames ({start:g}..{end:g})")

    ours_detail = os.path.join(work, "ours_detail.usdc")
    ours_plain = os.path.join(work, "ours_nodetail.usdc")
    pxr_session = os.path.join(work, "pxr_session.usdc")
    pxr_flat = os.path.join(work, "pxr_flat.usdc")

    build0 = native_build()
    t_detail = min(wall([sk, "--quiet", "bake", stage_path, "-o", ours_detail]) for _ in range(a.repeat))
    t_plain = min(wall([sk, "--quiet", "bake", stage_path, "-o", ours_plain, "--no-detail"])
                  for _ in range(a.repeat))
    runs = [pxr_bake(stage_path, pxr_session, pxr_flat, Usd, UsdSkel, Gf, Sdf) for _ in range(a.repeat)]
    best = min(runs, key=lambda r: r["open"] + r["bake"] + r["session_export"])
    pxr_min = best["open"] + best["bake"] + best["session_export"]
    pxr_flat_total = pxr_min + best["flat_export"]

    build1 = native_build()
    if build0:
        print(f"native module: {build0[0]} built {build0[1]}"
              + ("" if build1 == build0 else f"; REBUILT during the run ({build1[1] if build1 else 'gone'})"))
    rows = [
        ("skelcache bake (detail), process wall", t_detail),
        ("skelcache bake --no-detail, process wall", t_plain),
        ("pxr BakeSkinning only (in-process)", best["bake"]),
        ("pxr open + BakeSkinning + session-layer export", pxr_min),
        ("pxr open + BakeSkinning + session export + flattened export", pxr_flat_total),
    ]
    print(f"\n| case | seconds | frames/s | ours (detail) speed-up |")
    print("|---|---|---|---|")
    for name, s in rows:
        print(f"| {name} | {s:.3f} | {frames / s:.1f} | {s / t_detail:.2f}x |")
    print(f"\npxr import: {import_s:.2f} s (not counted); pxr open {best['open']:.3f} s, "
          f"bake {best['bake']:.3f} s, session export {best['session_export']:.3f} s, "
          f"flattened export {best['flat_export']:.3f} s")
    ratio = pxr_min / t_detail
    print(f"ratio ours(detail)/pxr(open+bake+session export): {ratio:.2f}x "
          f"(target >= 2x: {'met' if ratio >= 2 else 'NOT met'}); "
          f"against pxr BakeSkinning alone: {best['bake'] / t_detail:.2f}x")
    for p in (ours_detail, ours_plain, pxr_session, pxr_flat):
        print(f"  wrote {p}: {os.path.getsize(p) / 1e6:.1f} MB")

    # Agreement: pxr's bake applies the stage's stored blend-shape weights; ours predicts them.
    diag = float(np.linalg.norm(hi - lo))
    times = [start, start + (end - start) // 2, end]
    _, ref = mesh_points(best["stage"], times)
    for label, path in (("detail", ours_detail), ("no-detail", ours_plain)):
        _, got = mesh_points(Usd.Stage.Open(path), times)
        if ref is None or got is None:
            print(f"  compare {label}: no time-sampled mesh found")
            continue
        d = max(float(np.max(np.linalg.norm(g - r, axis=1))) for g, r in zip(got, ref))
        print(f"  largest point difference ours ({label}) vs pxr at t={[float(t) for t in times]}: "
              f"{100 * d / diag:.2e} % of the rest diagonal")


if __name__ == "__main__":
    main()
