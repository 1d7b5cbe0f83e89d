#!/usr/bin/env python3
"""How much of a capture's last fifth any pose-driven detail model could predict (issue 13, last20).

    python bench/last20_oracle.py SYNTH        # SYNTH from `skelcache synth --motion FILE.bvh --out SYNTH`

An upper bound that no rig fit can spoil: the synthetic character's own skinning (truth.json,
skinning.pc2) and its cache (character.pc2) give the exact residual, taken to the rest pose
through each vertex's blended skinning matrix. Each region's residual on the first four fifths
is regressed on joint features of the same frames and predicted on the last fifth, then skinned
back and compared with the cache. Feature sets: every joint's local rotation (exp map), the same
plus the pelvis's up axis in its own frame (gravity, which hangs the skirt), and the skirt's
drivers alone (hips and knees, the up axis), with and without their velocities. Regressors: a GP
(squared-exponential kernel, length-scale the median distance, noise 1e-3) and ridge regression.

Printed per region: the error of skinning alone and of each prediction, as RMS % of frame 0's
bounding-box diagonal, and the best ratio. A ratio near 1 everywhere means the last fifth holds
detail that the pose does not determine.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

import skelcache  # the project's reader
from recombination import local_rotations


def gp(train_x: np.ndarray, train_y: np.ndarray, test_x: np.ndarray) -> np.ndarray:
    mean, scale = train_x.mean(0), train_x.std(0) + 1e-9
    a, b = (train_x - mean) / scale, (test_x - mean) / scale
    squared = ((a[:, None] - a[None]) ** 2).sum(-1)
    length = np.sqrt(np.median(squared[squared > 0]))
    kernel = lambda p, q: np.exp(-((p[:, None] - q[None]) ** 2).sum(-1) / (2 * length * length))
    offset = train_y.mean(0)
    return offset + kernel(b, a) @ np.linalg.solve(kernel(a, a) + 1e-3 * np.eye(len(a)), train_y - offset)


def ridge(train_x: np.ndarray, train_y: np.ndarray, test_x: np.ndarray) -> np.ndarray:
    mean, offset = train_x.mean(0), train_y.mean(0)
    a = train_x - mean
    gram = a.T @ a
    gram += 1e-2 * np.trace(gram) / len(gram) * np.eye(len(gram))
    return offset + (test_x - mean) @ np.linalg.solve(gram, a.T @ (train_y - offset))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("synth", type=Path, help="a `skelcache synth --motion` folder")
    args = parser.parse_args()
    cache, skinned = (np.asarray(skelcache.read(args.synth / name)["positions"], dtype=np.float64) for name in ("character.pc2", "skinning.pc2"))
    truth = json.loads((args.synth / "truth.json").read_text())
    regions = json.loads((args.synth / "regions.json").read_text())
    frames, vertices, _ = cache.shape
    joints = truth["joints"]
    names = [j["name"] for j in joints]
    k = truth["influences"]
    indices = np.asarray(truth["joint_indices"]).reshape(vertices, k)
    weights = np.asarray(truth["weights"]).reshape(vertices, k)
    bind = np.array([np.asarray(j["bind"]).reshape(4, 4) for j in joints])
    world = np.asarray(truth["joint_world"]).reshape(frames, len(joints), 4, 4)
    skinning = world @ np.linalg.inv(bind)[None]
    blended = np.einsum("vk,fvkab->fvab", weights, skinning[:, indices])[..., :3, :3]
    residual = np.linalg.solve(blended, (cache - skinned)[..., None])[..., 0]
    local = np.stack([Rotation.from_matrix(r).as_rotvec() for r in local_rotations(truth).transpose(1, 0, 2, 3)], 1)
    up = world[:, names.index("pelvis"), 1, :3]
    legs = [names.index(n) for n in ("l_hip", "l_knee", "r_hip", "r_knee")]
    velocity = np.gradient(local, axis=0)
    features = {
        "every joint": local.reshape(frames, -1),
        "every joint + up": np.hstack([local.reshape(frames, -1), up]),
        "hips, knees + up": np.hstack([local[:, legs].reshape(frames, -1), up]),
        "hips, knees + up + velocities": np.hstack([local[:, legs].reshape(frames, -1), up, 4 * velocity[:, legs].reshape(frames, -1)]),
    }
    train, test = np.arange(int(round(0.8 * frames))), np.arange(int(round(0.8 * frames)), frames)
    diagonal = np.linalg.norm(cache[0].max(0) - cache[0].min(0))
    rmse = lambda a, b: 100 * np.sqrt(((a - b) ** 2).sum(-1).mean()) / diagonal
    print(f"{args.synth}: {frames} frames, train {len(train)}, test {len(test)} (the last fifth); RMS % of the diagonal")
    print(f"| region | skinning | " + " | ".join(f"{name} ({model})" for name in features for model in ("gp", "ridge")) + " | best ratio |")
    print("|---|---|" + "---|" * (2 * len(features)) + "---|")
    for region in ("skirt", "jiggle", "bulge", "body"):
        if region not in regions:
            continue
        idx = np.asarray(regions[region])
        target = residual[:, idx].reshape(frames, -1)
        coarse = rmse(cache[test][:, idx], skinned[test][:, idx])
        errors = []
        for x in features.values():
            for regress in (gp, ridge):
                offsets = regress(x[train], target[train], x[test]).reshape(len(test), len(idx), 3)
                predicted = skinned[test][:, idx] + np.einsum("fvab,fvb->fva", blended[test][:, idx], offsets)
                errors.append(rmse(cache[test][:, idx], predicted))
        print(f"| {region} | {coarse:.3f} | " + " | ".join(f"{e:.3f}" for e in errors) + f" | {coarse / min(errors):.2f}x |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
