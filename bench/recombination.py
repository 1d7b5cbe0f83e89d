#!/usr/bin/env python3
"""How new a capture's last fifth is to a model trained on the rest (issue 13, `--holdout last20`).

    python bench/recombination.py SYNTH/truth.json        # e.g. `skelcache synth --motion FILE.bvh --out SYNTH`

For each test frame (the last fifth) and each non-root joint, the smallest angle between the
joint's local rotation (parent^-1 * joint, from the rig JSON's per-frame world transforms) and
that joint's local rotation in any training frame. Printed: the worst joint per test frame at its
nearest whole training frame (how far a model of the whole pose extrapolates) and at each joint's
own nearest training rotation (how far a model of each joint's own rotation would), median and
90th percentile over the test frames, and the joints that are furthest.
"""
from __future__ import annotations

import argparse
import json

import numpy as np


def local_rotations(rig: dict) -> np.ndarray:
    """(F, J, 3, 3) local rotations; the rig JSON's matrices are row-major, translation in column 3."""
    joints = rig["joints"]
    world = np.asarray(rig["joint_world"], dtype=np.float64).reshape(len(rig["joint_world"]), len(joints), 4, 4)[:, :, :3, :3]
    local = world.copy()
    for j, joint in enumerate(joints):
        if joint["parent"] is not None:
            local[:, j] = np.einsum("fji,fjk->fik", world[:, joint["parent"]], world[:, j])
    return local


def angles(rotations: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Degrees between each of `rotations` (n, 3, 3) and `target` (3, 3)."""
    cosine = (np.einsum("nij,ij->n", rotations, target) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("rig", help="a rig JSON with per-frame joint transforms (synth's truth.json)")
    parser.add_argument("--test-fraction", type=float, default=0.2)
    args = parser.parse_args()
    rig = json.load(open(args.rig))
    local = local_rotations(rig)
    frames = local.shape[0]
    split = int(round(frames * (1.0 - args.test_fraction)))
    joints = [j for j, joint in enumerate(rig["joints"]) if joint["parent"] is not None]
    # distance[t, i, j]: test frame t against training frame i, joint j.
    distance = np.stack([np.stack([angles(local[:split, j], local[t, j]) for j in joints], axis=1) for t in range(split, frames)])
    whole = distance.max(axis=2).min(axis=1)
    own = distance.min(axis=1).max(axis=1)
    print(f"{frames} frames, {frames - split} test frames, {len(joints)} non-root joints")
    print(f"worst joint at the nearest training frame: median {np.median(whole):.1f}, p90 {np.percentile(whole, 90):.1f} degrees")
    print(f"worst joint at its own nearest rotation:   median {np.median(own):.1f}, p90 {np.percentile(own, 90):.1f}, max {own.max():.1f} degrees")
    per_joint = distance.min(axis=1)
    order = np.argsort(-np.median(per_joint, axis=0))
    for k in order[:6]:
        print(f"  {rig['joints'][joints[k]]['name']:<12} median {np.median(per_joint[:, k]):.1f}, max {per_joint[:, k].max():.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
