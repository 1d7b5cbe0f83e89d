#!/usr/bin/env python3
"""Rig extraction benchmark: skelcache's auto mode against Dem Bones, side by side in one run.

Same input, same bone count, 4 influences. skelcache runs as a process (`skelcache evaluate --json`),
timed by its own `seconds` (fit only) and by the wall clock (reading included); Dem Bones runs
through the py-dem-bones 0.13.1 wheel (`pip install py-dem-bones==0.13.1`) on the positions that
`skelcache.read` returns. Errors are docs/DESIGN.md "Protocols"'s: RMS and largest vertex error over all
frames, in percent of frame 0's bounding-box diagonal. One row per input, with the ratios; each
side runs --repeat times (default 3) and its fastest time counts.

    python bench/rig_vs_dembones.py                      # every built-in and shared character
    python bench/rig_vs_dembones.py --bones 20 a.pc2:a.obj b.glb

Inputs are paths, optionally `cache.pc2:topology.obj`. Without arguments the built-in characters are
written first (`skelcache synth`: the procedural one, the one driven by the shared motion capture, the
quadruped), then the elastic body with no skeleton in it (`bench/elastic_body.py`), and the shared
glTF characters follow (Fox, CesiumMan, RobotExpressive, BrainStem).
Ours runs twice per input: the default (joints translate where constant lengths cost accuracy) and
`--constant-bone-lengths`, whose error is shown beside it; the time ratio is the default's.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import elastic_body

ROOT = Path(__file__).resolve().parent.parent


def shared_data() -> Path:
    for candidate in (ROOT.parent / "shared" / "data", ROOT.parent.parent / "shared" / "data"):
        if candidate.exists():
            return candidate
    raise SystemExit("the shared test data (../shared/data) is not there")


def find_binary(explicit: str | None) -> str:
    if explicit:
        return explicit
    for candidate in (
        os.environ.get("CARGO_TARGET_DIR", "") and Path(os.environ["CARGO_TARGET_DIR"]) / "release" / "skelcache",
        ROOT / "target" / "release" / "skelcache",
    ):
        if candidate and Path(candidate).exists():
            return str(candidate)
    found = shutil.which("skelcache")
    if found:
        return found
    raise SystemExit("no skelcache binary: build it (cargo build --release) or pass --skelcache PATH")


def read_pc2(path: Path) -> np.ndarray:
    """PC2 positions (F, V, 3), for when the Python package is not built (docs/DESIGN.md, "Formats")."""
    data = path.read_bytes()
    if len(data) < 32 or data[:12] != b"POINTCACHE2\0":
        raise SystemExit(f"{path}: not a PC2 file")
    _version, points = struct.unpack_from("<ii", data, 12)
    samples = struct.unpack_from("<i", data, 28)[0]
    body = np.frombuffer(data, dtype="<f4", count=samples * points * 3, offset=32)
    return body.reshape(samples, points, 3).astype(np.float64)


def read_obj_faces(path: Path) -> list[list[int]]:
    faces = []
    for line in path.read_text().splitlines():
        if line.startswith("f "):
            faces.append([int(tok.split("/")[0]) - 1 for tok in line.split()[1:]])
    return faces


def read_input(path: Path, topology: Path | None, use_package: bool = True) -> tuple[np.ndarray, list[list[int]]]:
    """Positions (F, V, 3) and faces, through skelcache.read when the package is importable."""
    try:
        if not use_package:
            raise ImportError("asked not to")
        import skelcache  # the Python package over the native module

        anim = skelcache.read(path, topology=topology)
        positions = np.asarray(anim["positions"], dtype=np.float64)
        counts, indices = anim["face_vertex_counts"], anim["face_vertex_indices"]
        faces, start = [], 0
        for n in counts:
            faces.append([int(i) for i in indices[start : start + n]])
            start += n
        return positions, faces
    except ImportError:
        if path.suffix.lower() == ".pc2" and topology is not None:
            return read_pc2(path), read_obj_faces(topology)
        raise SystemExit(f"{path}: reading this needs the skelcache Python package (maturin develop)")


def errors(reference: np.ndarray, approx: np.ndarray, vertices: np.ndarray | None = None) -> tuple[float, float]:
    lo, hi = reference[0].min(axis=0), reference[0].max(axis=0)
    diagonal = float(np.linalg.norm(hi - lo))
    d = np.linalg.norm(reference - approx, axis=2)
    if vertices is not None:
        d = d[:, vertices]
    return 100.0 * float(np.sqrt(np.mean(d**2))) / diagonal, 100.0 * float(d.max()) / diagonal


def run_dem_bones(positions: np.ndarray, faces: list[list[int]], bones: int, iterations: int) -> tuple[np.ndarray, float]:
    import py_dem_bones

    rest = positions[0]
    # py-dem-bones refuses a face that repeats a vertex (RobotExpressive has such slivers); they
    # add no edge its smoothing could use.
    faces = [face for face in faces if len(set(face)) == len(face)]
    start = time.perf_counter()
    result = py_dem_bones.solve_skinning(rest, positions, bones, faces=faces, max_influences=4, iterations=iterations)
    seconds = time.perf_counter() - start
    weights = np.asarray(result.weights)  # (B, V)
    transforms = np.asarray(result.transforms)  # (F, B, 4, 4), column vectors
    rest_h = np.concatenate([rest, np.ones((rest.shape[0], 1))], axis=1)
    # Frame by frame: the (F, B, V, 3) array of every bone's motion of every vertex is 21.5 GB of
    # doubles on BrainStem (1310 x 20 x 34159 x 3); a run of this bench reached 22 GB there.
    approx = np.empty((transforms.shape[0], rest.shape[0], 3))
    for f, frame in enumerate(transforms):
        approx[f] = np.einsum("bv,bvi->vi", weights, np.einsum("bij,vj->bvi", frame[:, :3, :], rest_h))
    return approx, seconds


def run_skelcache(binary: str, path: Path, topology: Path | None, regions: Path | None, bones: int, *extra: str) -> tuple[dict, float]:
    # --model none: this bench compares the rig; the detail model is the other benches' business.
    cmd = [binary, "evaluate", str(path), "--bones", str(bones), "--influences", "4", "--model", "none", "--json", *extra]
    if topology:
        cmd += ["--topology", str(topology)]
    if regions:
        cmd += ["--regions", str(regions)]
    start = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if out.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {out.stderr.strip()}")
    return json.loads(out.stdout), wall


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("inputs", nargs="*", help="point caches (cache.pc2:mesh.obj for caches without faces)")
    parser.add_argument("--bones", type=int, default=20)
    parser.add_argument("--iterations", type=int, default=30, help="Dem Bones iterations")
    parser.add_argument("--skelcache", help="the skelcache binary (default: target/release/skelcache)")
    parser.add_argument("--frames", type=int, default=400, help="frames of the synthetic character")
    parser.add_argument("--no-package", action="store_true", help="read PC2 + OBJ inputs with numpy, not skelcache.read")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each side per input; the fastest counts")
    args = parser.parse_args()
    binary = find_binary(args.skelcache)

    inputs: list[tuple[str, Path, Path | None, Path | None]] = []
    temp = None
    if args.inputs:
        for spec in args.inputs:
            path, _, topo = spec.partition(":")
            inputs.append((Path(path).name, Path(path), Path(topo) if topo else None, None))
    else:
        temp = tempfile.TemporaryDirectory(prefix="skelcache-bench-")
        bvh = shared_data() / "bvh" / "test_mocapbank.bvh"
        for name, flags in (
            ("synth", ["--frames", str(args.frames)]),
            ("synth-mocap", ["--motion", str(bvh)]),
            ("quadruped", ["--quadruped", "--frames", str(args.frames)]),
        ):
            synth = Path(temp.name) / name
            subprocess.run([binary, "--quiet", "synth", "--out", str(synth), *flags], check=True)
            regions = synth / "regions.json"
            inputs.append((name, synth / "character.pc2", synth / "character.obj", regions if regions.exists() else None))
        # No skeleton in it: the held-out captures' elastic body is of this kind (bench/elastic_body.py).
        obj, pc2 = elastic_body.write(Path(temp.name) / "elastic", *elastic_body.elastic_body())
        inputs.append(("elastic", pc2, obj, None))
        data = shared_data() / "gltf"
        inputs.append(("Fox", data / "Fox.glb", None, None))
        inputs.append(("CesiumMan", data / "CesiumMan.gltf", None, None))
        inputs.append(("RobotExpressive", data / "RobotExpressive.glb", None, None))
        inputs.append(("BrainStem", data / "BrainStem" / "BrainStem.gltf", None, None))

    rows = []
    for name, path, topology, regions in inputs:
        positions, faces = read_input(path, topology, not args.no_package)
        # Both sides are deterministic: the repeats only take the machine's noise out of the times.
        runs = [run_skelcache(binary, path, topology, regions, args.bones) for _ in range(max(1, args.repeat))]
        ours, wall = min(runs, key=lambda r: r[0]["seconds"])
        constant, _ = run_skelcache(binary, path, topology, regions, args.bones, "--constant-bone-lengths")
        peer = [run_dem_bones(positions, faces, args.bones, args.iterations) for _ in range(max(1, args.repeat))]
        approx, db_seconds = min(peer, key=lambda r: r[1])
        db_rmse, db_max = errors(positions, approx)
        row = {
            "input": name,
            "vertices": positions.shape[1],
            "frames": positions.shape[0],
            "bones": args.bones,
            "ours_rmse": ours["coarse"]["rmse_pct"],
            "ours_max": ours["coarse"]["max_pct"],
            "ours_seconds": ours["seconds"],
            "ours_wall": wall,
            "ours_depth": ours["depth"],
            "ours_bones": ours["bones"],
            "ours_translating": len(ours.get("translating_joints", [])),
            "translation_rms_pct": max((t["rms_pct"] for t in ours.get("translating_joints", [])), default=0.0),
            "constant_rmse": constant["coarse"]["rmse_pct"],
            "constant_seconds": constant["seconds"],
            "db_rmse": db_rmse,
            "db_max": db_max,
            "db_seconds": db_seconds,
        }
        if regions:
            sets = json.loads(regions.read_text())
            # A region the character does not have (the quadruped's skirt) is an empty list.
            row["regions"] = {
                region: {"ours": ours.get("regions", {}).get(region, {}).get("rmse_pct"), "dem_bones": errors(positions, approx, np.asarray(v, dtype=np.int64))[0]}
                for region, v in sets.items()
                if v
            }
        rows.append(row)
        print(json.dumps(row), file=sys.stderr)

    header = (
        f"{'input':<15} {'V':>6} {'F':>4} {'B':>3} | {'ours rmse%':>10} {'max%':>7} {'depth':>5} {'transl':>6} {'s':>6} {'wall s':>6}"
        f" {'const rmse%':>11} | {'DemBones rmse%':>14} {'max%':>7} {'s':>6} | {'err ratio':>9} {'const ratio':>11} {'time ratio':>10}"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        db = max(r["db_rmse"], 1e-12)
        print(
            f"{r['input']:<15} {r['vertices']:>6} {r['frames']:>4} {r['bones']:>3} | {r['ours_rmse']:>10.4f} {r['ours_max']:>7.3f}"
            f" {r['ours_depth']:>5} {r['ours_translating']:>6} {r['ours_seconds']:>6.2f} {r['ours_wall']:>6.2f} {r['constant_rmse']:>11.4f} |"
            f" {r['db_rmse']:>14.4f} {r['db_max']:>7.3f} {r['db_seconds']:>6.2f} | {r['ours_rmse'] / db:>9.2f}"
            f" {r['constant_rmse'] / db:>11.2f} {r['ours_seconds'] / max(r['db_seconds'], 1e-12):>10.2f}"
        )
    for r in rows:
        for region, e in r.get("regions", {}).items():
            ours = "n/a" if e["ours"] is None else f"{e['ours']:.4f}%"
            print(f"{r['input']} {region:<8} rmse: ours {ours}, Dem Bones {e['dem_bones']:.4f}%")
    print("(ratios are ours / Dem Bones: error at most 1 and time at most 0.25 meet issue 13's targets; transl = joints"
          " translating per frame, const = --constant-bone-lengths)")
    if temp:
        temp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
