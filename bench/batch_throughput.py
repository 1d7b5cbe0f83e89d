"""Shots per minute of `skelcache batch run`: the local engine with 1 and 2 workers and the Ray engine
on a local cluster of 2 CPUs (started and stopped by the bench), the same manifest in one run.

    python bench/batch_throughput.py [--skelcache PATH] [--data DIR] [--json OUT]

The manifest: the small built-in character at four seeds, Fox's three clips and CesiumMan, each
converted (8 bones, linear detail) and baked to PC2 and validated; every run is --force, so every
shot converts.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_common import find_skelcache, native_build  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def manifest(folder: Path, data: Path) -> Path:
    shots = [{"name": f"builtin_seed{s}", "input": f"synth{s}/character.pc2", "topology": f"synth{s}/character.obj", "skeleton": f"synth{s}/truth.json"} for s in range(1, 5)]
    shots += [{"name": f"fox_{clip.lower()}", "input": str(data / "gltf" / "Fox.glb"), "clip": clip} for clip in ("Survey", "Walk", "Run")]
    shots.append({"name": "cesium", "input": str(data / "gltf" / "CesiumMan.gltf")})
    path = folder / "shots.json"
    path.write_text(json.dumps({"defaults": {"convert": {"bones": 8, "model": "linear"}, "bake": {"outputs": ["{output_dir}/{shot}.pc2"]}}, "shot": shots}))
    return path


def timed(command: list[str], env: dict) -> tuple[float, dict]:
    start = time.monotonic()
    out = subprocess.run(command, capture_output=True, text=True, env=env)
    if out.returncode != 0:
        raise SystemExit(f"{' '.join(command)}\n{out.stderr}")
    return time.monotonic() - start, json.loads(out.stdout)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--skelcache")
    ap.add_argument("--data", default=str(DATA))
    ap.add_argument("--json")
    args = ap.parse_args()
    skelcache = find_skelcache(args.skelcache)
    print(f"skelcache: {skelcache}; native module: {native_build()}; {os.cpu_count()} cores")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for seed in range(1, 5):
            subprocess.run([skelcache, "--quiet", "synth", "--small", "--seed", str(seed), "--out", str(folder / f"synth{seed}")], check=True)
        path = manifest(folder, Path(args.data))
        env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", HOME=str(folder))
        runs = [("local", 1, []), ("local", 2, [])]
        ray = Path(sys.executable).with_name("ray")
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        subprocess.run([str(ray), "get-auth-token", "--generate"], check=True, capture_output=True, env=env)
        subprocess.run([str(ray), "start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(port), "--num-cpus", "2",
                        "--include-dashboard", "false", "--disable-usage-stats"], check=True, capture_output=True, env=env)
        runs.append(("ray", 2, ["--engine", "ray", "--address", f"127.0.0.1:{port}"]))
        try:
            print("| engine | workers | shots | wall s | shots / min | vs local 1 |")
            print("|---|---|---|---|---|---|")
            for engine, workers, flags in runs:
                jobs = ["--jobs", str(workers)] if engine == "local" else []
                seconds, summary = timed([skelcache, "--quiet", "batch", "run", str(path), "--force", "--json", *jobs, *flags], env)
                assert summary["ok"] == len(summary["shots"]), summary
                rate = 60 * len(summary["shots"]) / seconds
                rows.append({"engine": engine, "workers": workers, "shots": len(summary["shots"]), "seconds": round(seconds, 2), "shots_per_minute": round(rate, 1)})
                print(f"| {engine} | {workers} | {len(summary['shots'])} | {seconds:.1f} | {rate:.1f} | {rate / rows[0]['shots_per_minute']:.2f}x |", flush=True)
        finally:
            subprocess.run([str(ray), "stop", "--force"], capture_output=True, env=env)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
