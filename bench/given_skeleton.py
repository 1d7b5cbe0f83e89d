#!/usr/bin/env python3
"""Given skeletons of many joints (issue 33, item 3): convert's time and peak memory against the joint count.

    python3 bench/given_skeleton.py [--skelcache PATH] [--joints 50,100,200,500,2000] [--small]
                                    [--frames N] [--keep DIR] [--write-only]

The built-in character (`skelcache synth`; `--small --frames 3` is the issue's 530 vertices x 3 frames)
is converted with a given skeleton of N joints, `convert --skeleton N.bvh --model none --json` (or, with
`--command evaluate`, fitted without writing a stage, which the bare Rust binary can do): the
truth skeleton's 17 joints (truth.json) with its 16 bones cut into chains, extra joints placed along
each bone in proportion to its length, so that every joint lies on the body (the smallest bones get
none until the long ones have several). Each conversion is a fresh process; its wall time and peak
resident memory come from wait4's rusage. The last row converts with truth.json itself (17 joints,
its bind mesh): its RMS error is the figure that must not get worse.

Only the standard library: it runs with any python3. `--skelcache` defaults to the console script beside
this Python for convert and to this checkout's target/release/skelcache for evaluate, else the one on
PATH. `--write-only` writes the BVH files into --keep and stops. Figures: docs/BENCHMARKS.md, section 15.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time


def chains(truth: dict, joints: int) -> list[tuple[str, int | None, tuple[float, float, float]]]:
    """(name, parent, world position) of `joints` joints (at least the truth's): the truth's bones cut
    into chains. Extra joints go to the bone whose pieces are longest, one at a time."""
    base = [(j["name"], j["parent"], (j["bind"][3], j["bind"][7], j["bind"][11])) for j in truth["joints"]]
    if joints < len(base):
        sys.exit(f"--joints: at least the truth's {len(base)}")
    length = {}
    for j, (_, p, c) in enumerate(base):
        if p is not None:
            length[j] = sum((a - b) ** 2 for a, b in zip(c, base[p][2])) ** 0.5
    cuts = {j: 0 for j in length}
    for _ in range(joints - len(base)):
        j = max(cuts, key=lambda k: (length[k] / (cuts[k] + 1), -k))
        cuts[j] += 1
    # Parents before children: each truth joint after the chain that leads to it.
    out: list[tuple[str, int | None, tuple[float, float, float]]] = []
    index = {}
    for j, (name, p, c) in enumerate(base):
        parent = None if p is None else index[p]
        for i in range(1, cuts.get(j, 0) + 1):
            t = i / (cuts[j] + 1)
            q = base[p][2]
            out.append((f"{name}_in{i}", parent, tuple(a + t * (b - a) for a, b in zip(q, c))))
            parent = len(out) - 1
        out.append((name, parent, c))
        index[j] = len(out) - 1
    return out


def bvh(joints: list[tuple[str, int | None, tuple[float, float, float]]]) -> str:
    """A BVH of these joints (rest pose: offsets only) with one frame of zeros."""
    children: dict[int | None, list[int]] = {}
    for j, (_, p, _) in enumerate(joints):
        children.setdefault(p, []).append(j)
    lines = ["HIERARCHY"]
    channels = 0
    # An explicit stack: the chains are deep.
    stack: list[tuple[int, int, bool]] = [(r, 0, True) for r in reversed(children.get(None, []))]
    while stack:
        j, depth, opening = stack.pop()
        pad = "  " * min(depth, 16)
        if not opening:
            lines.append(f"{pad}}}")
            continue
        name, p, c = joints[j]
        origin = joints[p][2] if p is not None else (0.0, 0.0, 0.0)
        offset = " ".join(f"{a - b:.6f}" for a, b in zip(c, origin))
        lines.append(f"{pad}{'ROOT' if p is None else 'JOINT'} {name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {offset}")
        if p is None:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
            channels += 6
        else:
            lines.append(f"{pad}  CHANNELS 3 Zrotation Xrotation Yrotation")
            channels += 3
        kids = children.get(j, [])
        if not kids:
            lines.append(f"{pad}  End Site")
            lines.append(f"{pad}  {{")
            lines.append(f"{pad}    OFFSET 0.000000 0.050000 0.000000")
            lines.append(f"{pad}  }}")
        stack.append((j, depth, False))
        stack.extend((k, depth + 1, True) for k in reversed(kids))
    lines += ["MOTION", "Frames: 1", "Frame Time: 0.033333", " ".join(["0"] * channels), ""]
    return "\n".join(lines)


def measured(cmd: list[str], timeout: float | None = None) -> tuple[float, float, int, str, str]:
    """(wall seconds, peak resident MB, exit code, stdout, stderr) of `cmd`, one process, killed
    after `timeout` seconds (its peak memory up to then is still its rusage's)."""
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, text=True)
        timer = threading.Timer(timeout, proc.kill) if timeout else None
        if timer:
            timer.start()
        _, status, usage = os.wait4(proc.pid, 0)
        if timer:
            timer.cancel()
        wall = time.perf_counter() - t0
        out.seek(0)
        err.seek(0)
        return wall, usage.ru_maxrss / 1024.0, os.waitstatus_to_exitcode(status), out.read(), err.read()


def main() -> None:
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--skelcache", default=None)
    ap.add_argument("--joints", default="50,100,200,500,2000")
    ap.add_argument("--small", action="store_true", help="synth --small (530 vertices)")
    ap.add_argument("--frames", type=int, default=None, help="synth --frames (default: synth's)")
    ap.add_argument("--keep", default=None, help="work folder to keep (default: a temporary one)")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds a conversion may take")
    ap.add_argument("--command", choices=["convert", "evaluate"], default="convert",
                    help="evaluate: the fit alone, no stage written (the bare Rust binary runs it)")
    ap.add_argument("--write-only", action="store_true")
    args = ap.parse_args()
    # convert writes USD through the Python package: the console script beside this Python (the
    # .venv's under `make bench`); evaluate runs in the bare binary of this checkout.
    beside = os.path.join(os.path.dirname(os.path.abspath(sys.executable)), "skelcache")
    built = os.path.join(os.path.dirname(here), "target", "release", "skelcache")
    default = beside if args.command == "convert" else built
    sk = args.skelcache or (default if os.path.exists(default) else shutil.which("skelcache") or "skelcache")
    work = args.keep or tempfile.mkdtemp(prefix="given_skeleton_")
    folder = os.path.join(work, "character")
    if not os.path.exists(os.path.join(folder, "truth.json")):
        cmd = [sk, "--quiet", "synth", "--out", folder] + (["--small"] if args.small else [])
        cmd += ["--frames", str(args.frames)] if args.frames else []
        wall, _, code, _, err = measured(cmd)
        if code != 0:
            sys.exit(f"synth failed: {err}")
    with open(os.path.join(folder, "truth.json")) as f:
        truth = json.load(f)
    counts = [int(x) for x in args.joints.split(",") if x]
    files = []
    for n in counts:
        path = os.path.join(work, f"skeleton_{n}.bvh")
        with open(path, "w") as f:
            f.write(bvh(chains(truth, n)))
        files.append((f"{n} (BVH)", path))
    if args.write_only:
        print("\n".join(p for _, p in files))
        return
    files.append((f"{len(truth['joints'])} (truth.json)", os.path.join(folder, "truth.json")))
    pc2, obj = os.path.join(folder, "character.pc2"), os.path.join(folder, "character.obj")
    print(f"{sk}; character {len(truth['rest_positions'])} vertices, {len(truth['joint_world'])} frames\n")
    print("| joints | convert s | pose s | weights s | peak MB | rmse % | exit |")
    print("|---|---|---|---|---|---|---|")
    for label, path in files:
        out_rig = os.path.join(work, "rig.usda")
        if os.path.exists(out_rig):
            os.remove(out_rig)
        cmd = [sk, "--quiet", args.command, "--json", pc2, "--topology", obj, "--skeleton", path,
               "--model", "none"]
        cmd += ["-o", out_rig] if args.command == "convert" else []
        wall, peak, code, out, err = measured(cmd, args.timeout)
        pose = weights = rmse = "-"
        if code == 0:
            report = json.loads(out)
            by = {}
            for p in report.get("phases", []):
                by[p["name"]] = by.get(p["name"], 0.0) + p["seconds"]
            pose, weights = f"{by.get('pose', 0.0):.2f}", f"{by.get('weights', 0.0):.2f}"
            rmse = f"{report['coarse']['rmse_pct']:.4f}"
        else:
            last = (err.strip().splitlines() or [""])[-1][:160]
            rmse = f"killed after {args.timeout:g} s" if code == -9 else f"failed: {last}"
        print(f"| {label} | {wall:.2f} | {pose} | {weights} | {peak:.0f} | {rmse} | {code} |", flush=True)


if __name__ == "__main__":
    main()
