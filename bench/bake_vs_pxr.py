#!/usr/bin/env python3
"""Bake throughput (issue 6): `skelcache bake` against pxr's UsdSkel.BakeSkinning on the same rig stage.

    python bench/bake_vs_pxr.py [--stage RIG.usdc] [--skelcache PATH] [--repeat N] [--keep DIR]

Without --stage the built-in character is written (`skelcache synth`, 9354 vertices, 400 frames) and
converted (`skelcache convert ... -o rig.usdc`). Then, in this one run, one after the other, each timing
repeated --repeat times and the fastest kept:

- ours in-process: `skelcache.bake(rig.usdc, out.usdc)` from this Python process (pxr imported, the
  same footing as pxr's in-process timing): read the composed stage, predict the detail, skin, write;
- pxr in-process: open the stage, set the session layer's timeCodesPerSecond/framesPerSecond to the
  root layer's, edit target = session layer, UsdSkel.BakeSkinning(UsdSkel.Root(defaultPrim),
  Gf.Interval(start, end)), then the session layer exported to a usdc (the baked points; the minimum a
  file needs) and, reported apart, the flattened stage exported to a usdc (a stand-alone file like ours);
- both again as fresh processes, timed by the wall clock: `skelcache bake rig.usdc -o out.usdc` (and
  `--no-detail`) against `python bench/pxr_bake.py` (the same pxr bake as a process: open + BakeSkinning + session export) (start-up and
  pxr's import included on both sides).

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
    from pxr import Usd, UsdGeom
    from pxr_bake import pxr_bake  # imports pxr: timed as the import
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

    import skelcache

    build0 = native_build()
    ours_inproc = os.path.join(work, "ours_inprocess.usdc")

    def in_process():
        t0 = time.perf_counter()
        skelcache.bake(stage_path, ours_inproc)
        return time.perf_counter() - t0

    t_inproc = min(in_process() for _ in range(a.repeat))
    runs = [pxr_bake(stage_path, pxr_session, pxr_flat) for _ in range(a.repeat)]
    best = min(runs, key=lambda r: r["open"] + r["bake"] + r["session_export"])
    pxr_min = best["open"] + best["bake"] + best["session_export"]
    pxr_flat_total = pxr_min + best["flat_export"]
    t_detail = min(wall([sk, "--quiet", "bake", stage_path, "-o", ours_detail]) for _ in range(a.repeat))
    t_plain = min(wall([sk, "--quiet", "bake", stage_path, "-o", ours_plain, "--no-detail"])
                  for _ in range(a.repeat))
    pxr_script = os.path.join(os.path.dirname(os.path.abspath(__file__)), "pxr_bake.py")
    t_pxr_process = min(wall([sys.executable, pxr_script, stage_path, pxr_session]) for _ in range(a.repeat))

    build1 = native_build()
    if build0:
        print(f"native module: {build0[0]} built {build0[1]}"
              + ("" if build1 == build0 else f"; REBUILT during the run ({build1[1] if build1 else 'gone'})"))
    print(f"\n| case | seconds | frames/s |")
    print("|---|---|---|")
    for name, sec in [
        ("ours in-process: skelcache.bake (detail)", t_inproc),
        ("pxr in-process: open + BakeSkinning + session-layer export", pxr_min),
        ("pxr in-process: ... + flattened export", pxr_flat_total),
        ("pxr in-process: BakeSkinning only", best["bake"]),
        ("ours process: skelcache bake (detail)", t_detail),
        ("ours process: skelcache bake --no-detail", t_plain),
        ("pxr process: bench/pxr_bake.py, open + BakeSkinning + session export", t_pxr_process),
    ]:
        print(f"| {name} | {sec:.3f} | {frames / sec:.1f} |")
    print(f"\npxr import: {import_s:.2f} s (not in the in-process rows); pxr open {best['open']:.3f} s, "
          f"bake {best['bake']:.3f} s, session export {best['session_export']:.3f} s, "
          f"flattened export {best['flat_export']:.3f} s")
    for label, ours, theirs in (("in-process", t_inproc, pxr_min), ("process", t_detail, t_pxr_process)):
        ratio = theirs / ours
        print(f"ratio ours(detail)/pxr, {label}: {ratio:.2f}x (target >= 2x: {'met' if ratio >= 2 else 'NOT met'})")
    print(f"ratio ours(detail, in-process)/pxr BakeSkinning alone: {best['bake'] / t_inproc:.2f}x")
    for p in (ours_inproc, ours_detail, ours_plain, pxr_session, pxr_flat):
        print(f"  wrote {p}: {os.path.getsize(p) / 1e6:.1f} MB")

    # Agreement: pxr's bake applies the stage's stored blend-shape weights; ours predicts them.
    diag = float(np.linalg.norm(hi - lo))
    times = [start, start + (end - start) // 2, end]
    _, ref = mesh_points(best["stage"], times)
    for label, path in (("detail, in-process", ours_inproc), ("detail", ours_detail), ("no-detail", ours_plain)):
        _, got = mesh_points(Usd.Stage.Open(path), times)
        if ref is None or got is None:
            print(f"  compare {label}: no time-sampled mesh found")
            continue
        d = max(float(np.max(np.linalg.norm(g - r, axis=1))) for g, r in zip(got, ref))
        print(f"  largest point difference ours ({label}) vs pxr at t={[float(t) for t in times]}: "
              f"{100 * d / diag:.2e} % of the rest diagonal")


if __name__ == "__main__":
    main()
