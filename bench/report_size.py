"""The review report's write time and size (issue 17: under 2 s and 15 MB for a 10,000-vertex,
400-frame conversion), on the built-in character (9,354 vertices, 400 frames), without and with
an edit (the demo's: left arm raised 60 degrees, slowed 1.5x, 600 frames). One row per case:

    python bench/report_size.py [--skelcache PATH] [--synth DIR] [--json OUT]

`write s` is the report's own time (its figures, heat maps, player data and page, after the
stage is baked: `seconds` of the report's JSON), for `skelcache report` and for `convert
--report`; `command s` the whole `skelcache report` (Python start, reading the input and the
stage through pxr, baking, writing).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_common import find_skelcache, native_build  # noqa: E402


def run_json(cmd: list[str]) -> tuple[dict, float]:
    start = time.monotonic()
    out = subprocess.run(cmd, capture_output=True, text=True)
    seconds = time.monotonic() - start
    if out.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}\n{out.stderr}")
    return json.loads(out.stdout), seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--skelcache")
    ap.add_argument("--synth", default="/tmp/bench_synth", help="folder of the built-in character (written when missing)")
    ap.add_argument("--json")
    args = ap.parse_args()
    skelcache = find_skelcache(args.skelcache)
    if not os.path.exists(os.path.join(args.synth, "character.pc2")):
        subprocess.run([skelcache, "--quiet", "synth", "--out", args.synth], check=True)
    print(f"skelcache: {skelcache}; native module: {native_build()}")
    cache = [os.path.join(args.synth, "character.pc2"), "--topology", os.path.join(args.synth, "character.obj")]
    flags = [*cache, "--skeleton", os.path.join(args.synth, "truth.json")]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        rig = os.path.join(tmp, "rig.usdc")
        converted, _ = run_json([skelcache, "--quiet", "convert", *flags, "-o", rig, "--report", os.path.join(tmp, "convert.html"), "--json"])
        edit = os.path.join(tmp, "edit.usda")
        subprocess.run([sys.executable, "-m", "skelcache.examples", "edit", rig, edit, "--joint", "l_shoulder", "--degrees", "60", "--slowdown", "1.5"], check=True)
        print("| case | vertices | frames shown (input + bake + edit) | player vertices | write s | command s | MB |")
        print("|---|---|---|---|---|---|---|")
        r = converted["report"]
        rows.append({"case": "convert --report", "vertices": converted["vertices"], "frames": "400 + 400", "player_vertices": r["player_vertices"],
                     "write_seconds": r["seconds"], "command_seconds": None, "bytes": r["bytes"]})
        print(f"| convert --report | {converted['vertices']} | 400 + 400 | {r['player_vertices']} | {r['seconds']:.2f} | | {r['bytes'] / 1e6:.2f} |", flush=True)
        for case, extra in (("plain", []), ("edit", ["--edit", edit])):
            out = os.path.join(tmp, f"{case.replace(' ', '_')}.html")
            summary, command_s = run_json([skelcache, "--quiet", "report", rig, "--input", *cache, *extra, "-o", out, "--json"])
            frames = "400 + 400" + (" + 600" if extra else "")
            row = {"case": f"report{' --edit' if extra else ''}", "vertices": converted["vertices"], "frames": frames, "player_vertices": summary["player_vertices"],
                   "write_seconds": summary["seconds"], "command_seconds": command_s, "bytes": summary["bytes"]}
            rows.append(row)
            print(f"| {row['case']} | {row['vertices']} | {frames} | {row['player_vertices']} | {row['write_seconds']:.2f} | {command_s:.2f} | {row['bytes'] / 1e6:.2f} |", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
