#!/usr/bin/env python3
"""Conversion speed and scale (issue 14): the whole conversion's phases, and how time and memory grow.

    python bench/convert_speed.py [--skelcache PATH] [--keep DIR] [--sizes 10000x400,30000x400,...]
                                  [--no-bake-vs-pxr]

1. Phases: the bench's own capture, `skelcache synth --vertices 10000 --frames 175` (the size of the
   held-out dress capture), converted with `convert --bones 20 --json`: each phase's seconds as the
   command reports them (read, segmentation, weights, pose, detail candidates, ..., write), the
   command's wall time with the Python start-up, and the total against the 5 s target.
2. Scale: for each size VxF of --sizes (default 10k, 30k and 100k vertices at 400 and 2,000 frames):
   synth, then `convert --bones 20`, `bake` (to .pc2) and `info`, each a fresh process whose peak
   resident memory is read from wait4's rusage; memory is given against the cache's float32 size
   (12 bytes a point and frame; the target is at most 2x), time per million vertex-frames against
   the smallest size's (linear growth keeps it flat).
3. Bake against pxr: bench/bake_vs_pxr.py on the rig of part 1, in this run.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

from bench_common import find_skelcache, native_build

TARGET_SECONDS = 5.0
DEFAULT_SIZES = "10000x400,30000x400,100000x400,10000x2000,30000x2000,100000x2000"


def measured(cmd: list[str]) -> tuple[float, float, str]:
    """(wall seconds, peak resident MB, stdout) of `cmd`, from wait4's rusage of that one process."""
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, text=True)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        if proc.returncode != 0:
            sys.exit(f"failed ({proc.returncode}): {' '.join(cmd)}\n{err.read()[-3000:]}")
        return wall, usage.ru_maxrss / 1024.0, out.read()


def synth(sk: str, folder: str, vertices: int, frames: int) -> None:
    if not os.path.exists(os.path.join(folder, "character.pc2")):
        measured([sk, "--quiet", "synth", "--out", folder, "--vertices", str(vertices), "--frames", str(frames)])


def phases(sk: str, work: str) -> str:
    folder = os.path.join(work, "v10000_f175")
    synth(sk, folder, 10000, 175)
    rig = os.path.join(folder, "rig.usdc")
    wall, peak, out = measured([sk, "convert", "--json", os.path.join(folder, "character.pc2"), "--topology",
                                os.path.join(folder, "character.obj"), "--bones", "20", "-o", rig])
    report = json.loads(out)
    print(f"\n## Phases: convert --bones 20 of synth --vertices 10000 --frames 175 "
          f"({report['vertices']} vertices, {report['frames']} frames)\n")
    print("| phase | seconds | share |")
    print("|---|---|---|")
    total = report["seconds"]
    for phase in report["phases"]:
        print(f"| {phase['name']} | {phase['seconds']:.2f} | {100 * phase['seconds'] / total:.0f} % |")
    print(f"| **the command's phases, total** | **{total:.2f}** | |")
    print(f"| the process (Python start-up and imports included) | {wall:.2f} | |")
    print(f"\ntotal {total:.2f} s against the {TARGET_SECONDS:g} s target: "
          f"{'met' if total <= TARGET_SECONDS else 'NOT met'} ({total / TARGET_SECONDS:.2f}x the target); "
          f"process {wall:.2f} s, peak {peak:.0f} MB; coarse {report['coarse']['rmse_pct']:.4f} %, "
          f"hybrid {report['hybrid']['rmse_pct']:.4f} % ({report['model']}, {report['bones']} bones)")
    return rig


def scale(sk: str, work: str, sizes: list[tuple[int, int]]) -> None:
    print("\n## Scale: convert --bones 20, bake to .pc2, info; one process each\n")
    print("| vertices x frames | cache (float32) | convert s | convert peak | x cache | s per M vertex-frames | "
          "bake s | bake peak | x cache | info s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    first_rate = None
    for vertices, frames in sizes:
        folder = os.path.join(work, f"v{vertices}_f{frames}")
        synth(sk, folder, vertices, frames)
        cache = os.path.join(folder, "character.pc2")
        rig = os.path.join(folder, "rig.usdc")
        convert_s, convert_mb, _ = measured([sk, "--quiet", "convert", cache, "--topology",
                                             os.path.join(folder, "character.obj"), "--bones", "20", "-o", rig])
        bake_s, bake_mb, _ = measured([sk, "--quiet", "bake", rig, "-o", os.path.join(folder, "baked.pc2")])
        info_s, _, info = measured([sk, "info", cache, "--json"])
        real_vertices = json.loads(info)["vertices"]
        cache_mb = 12 * real_vertices * frames / 1e6
        rate = convert_s / (real_vertices * frames / 1e6)
        first_rate = first_rate or rate
        print(f"| {real_vertices} x {frames} | {cache_mb:.0f} MB | {convert_s:.1f} | {convert_mb:.0f} MB | "
              f"{convert_mb / cache_mb:.2f} | {rate:.2f} ({rate / first_rate:.2f}x) | {bake_s:.1f} | {bake_mb:.0f} MB | "
              f"{bake_mb / cache_mb:.2f} | {info_s:.2f} |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--skelcache")
    ap.add_argument("--keep", help="folder for the synthetic captures and outputs (default: a temporary one)")
    ap.add_argument("--sizes", default=DEFAULT_SIZES, help=f"VxF sizes of the scale table (default {DEFAULT_SIZES})")
    ap.add_argument("--no-bake-vs-pxr", action="store_true")
    a = ap.parse_args()
    sk = find_skelcache(a.skelcache)
    work = a.keep or tempfile.mkdtemp(prefix="convert_speed_")
    os.makedirs(work, exist_ok=True)
    build = native_build()
    if build:
        print(f"native module: {build[0]} built {build[1]}")
    rig = phases(sk, work)
    sizes = [tuple(int(x) for x in size.split("x")) for size in a.sizes.split(",") if size]
    scale(sk, work, sizes)
    if not a.no_bake_vs_pxr:
        print("\n## Bake against pxr (bench/bake_vs_pxr.py on the rig of the phases)\n", flush=True)
        here = os.path.dirname(os.path.abspath(__file__))
        subprocess.run([sys.executable, os.path.join(here, "bake_vs_pxr.py"), "--stage", rig, "--skelcache", sk], check=True)


if __name__ == "__main__":
    main()
