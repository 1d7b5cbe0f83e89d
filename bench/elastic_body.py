#!/usr/bin/env python3
"""An elastic body with no skeleton in it, as a point cache (OBJ + PC2) for the rig benchmarks.

    python bench/elastic_body.py OUT          # writes OUT.obj and OUT.pc2

The held-out captures of issue 13 include "an elastic non-skeletal body" (2.9k vertices, 204
frames) on which the rig left twice Dem Bones' error; the project's own characters all have
skeletons. This one is an ellipsoid (44 rings of 66 vertices and two poles: 2,906 vertices) over
204 frames at 30 fps that squashes and stretches at constant volume, bends, twists and swells in
five moving bumps (seeded), while it hops forward and turns. Constant-length bones cannot follow
it and no rigid cluster fits it closely. tests/integration/rig_common.rs's `elastic_blob` is a
smaller one of the same kind for the tests.
"""
from __future__ import annotations

import argparse
import struct
from pathlib import Path

import numpy as np

RINGS, AROUND, FRAMES, FPS = 44, 66, 204, 30.0


def elastic_body(seed: int = 1) -> tuple[np.ndarray, list[list[int]]]:
    """Positions (FRAMES, V, 3) and faces (quads, and triangles at the poles)."""
    rng = np.random.default_rng(seed)
    theta = np.linspace(0, np.pi, RINGS + 2)[1:-1]
    phi = np.linspace(0, 2 * np.pi, AROUND, endpoint=False)
    t_grid, p_grid = np.meshgrid(theta, phi, indexing="ij")
    rest = np.stack([0.6 * np.sin(t_grid) * np.cos(p_grid), np.cos(t_grid), 0.5 * np.sin(t_grid) * np.sin(p_grid)], -1).reshape(-1, 3)
    rest = np.vstack([rest, [[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]]])
    top, bottom = len(rest) - 2, len(rest) - 1
    at = lambda r, a: r * AROUND + a % AROUND
    faces = [[at(r, a), at(r, a + 1), at(r + 1, a + 1), at(r + 1, a)] for r in range(RINGS - 1) for a in range(AROUND)]
    faces += [f for a in range(AROUND) for f in ([top, at(0, a + 1), at(0, a)], [bottom, at(RINGS - 1, a), at(RINGS - 1, a + 1)])]
    centres = rng.normal(size=(5, 3)) * [0.4, 0.7, 0.35]
    directions = rng.normal(size=(5, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    frequencies, phases = rng.uniform(0.5, 2.0, 5), rng.uniform(0.0, 2 * np.pi, 5)
    falloff = np.exp(-((rest[:, None] - centres[None]) ** 2).sum(-1) / 0.15)  # (V, 5)
    frames = []
    for t in np.arange(FRAMES) / FPS:
        x = rest.copy()
        stretch = 1 + 0.35 * np.sin(2 * np.pi * 0.7 * t)
        x[:, 1] *= stretch
        x[:, [0, 2]] /= np.sqrt(stretch)
        x[:, 0] += 0.4 * np.sin(2 * np.pi * 0.4 * t) * x[:, 1] ** 2
        angle = 0.8 * np.sin(2 * np.pi * 0.3 * t) * x[:, 1]
        x[:, 0], x[:, 2] = np.cos(angle) * x[:, 0] - np.sin(angle) * x[:, 2], np.sin(angle) * x[:, 0] + np.cos(angle) * x[:, 2]
        x += (falloff * 0.15 * np.sin(2 * np.pi * frequencies * t + phases)) @ directions
        yaw = 0.5 * t
        turn = np.array([[np.cos(yaw), 0, np.sin(yaw)], [0, 1, 0], [-np.sin(yaw), 0, np.cos(yaw)]])
        frames.append(x @ turn.T + [0.3 * t, 0.3 * abs(np.sin(2 * np.pi * 0.7 * t)), 0.0])
    return np.asarray(frames), faces


def write(out: Path, positions: np.ndarray, faces: list[list[int]]) -> tuple[Path, Path]:
    """OUT.obj (frame 0 and the faces) and OUT.pc2 (every frame), as skelcache reads them."""
    obj, pc2 = out.with_suffix(".obj"), out.with_suffix(".pc2")
    lines = [f"v {p[0]:.7g} {p[1]:.7g} {p[2]:.7g}" for p in positions[0]] + ["f " + " ".join(str(i + 1) for i in f) for f in faces]
    obj.write_text("\n".join(lines) + "\n")
    frames, vertices, _ = positions.shape
    pc2.write_bytes(b"POINTCACHE2\0" + struct.pack("<iiffi", 1, vertices, 0.0, 1.0, frames) + positions.astype("<f4").tobytes())
    return obj, pc2


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="output path without extension")
    parser.add_argument("--seed", type=int, default=1, help="seed of the bumps")
    args = parser.parse_args()
    obj, pc2 = write(args.out, *elastic_body(args.seed))
    print(f"{obj}, {pc2}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
