"""An independent evaluation of glTF skins in numpy (parsed with pygltflib), compared with the Rust
reader's output: accessors, node TRS, linear / slerp sampling, node hierarchy, linear blend skinning.

Nothing here is shared with the Rust code: a bug in either shows up as a difference.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

pygltflib = pytest.importorskip("pygltflib")

_ROOT = Path(__file__).resolve().parents[2]
# shared/ sits beside the checkout (and one level further up from a worktree under wt/).
DATA = next(
    (p for p in (Path(os.environ.get("SKELCACHE_SHARED", _ROOT.parent / "shared")), _ROOT.parents[1] / "shared") if p.exists()),
    _ROOT.parent / "shared",
) / "data" / "gltf"

COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
NORMALISE = {np.int8: 127.0, np.uint8: 255.0, np.int16: 32767.0, np.uint16: 65535.0}


class Gltf:
    """A glTF file with its buffers, read by pygltflib; accessors as numpy arrays."""

    def __init__(self, path: Path):
        self.doc = pygltflib.GLTF2().load(str(path))
        self.buffers = []
        for buffer in self.doc.buffers:
            if buffer.uri is None:
                self.buffers.append(self.doc.binary_blob())
            elif buffer.uri.startswith("data:"):
                self.buffers.append(self.doc.decode_data_uri(buffer.uri))
            else:
                self.buffers.append((path.parent / buffer.uri).read_bytes())

    def accessor(self, index: int) -> np.ndarray:
        acc = self.doc.accessors[index]
        assert acc.sparse is None, "the reference reads dense accessors only"
        view = self.doc.bufferViews[acc.bufferView]
        dtype = np.dtype(COMPONENT[acc.componentType]).newbyteorder("<")
        width = WIDTH[acc.type]
        elem = dtype.itemsize * width
        stride = view.byteStride or elem
        start = (view.byteOffset or 0) + (acc.byteOffset or 0)
        raw = np.frombuffer(self.buffers[view.buffer], dtype=np.uint8, count=stride * (acc.count - 1) + elem, offset=start)
        rows = np.lib.stride_tricks.as_strided(raw, shape=(acc.count, elem), strides=(stride, 1))
        out = np.ascontiguousarray(rows).view(dtype).reshape(acc.count, width)
        if acc.normalized and COMPONENT[acc.componentType] in NORMALISE:
            return np.maximum(out.astype(np.float64) / NORMALISE[COMPONENT[acc.componentType]], -1.0)
        return out


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def trs(t, r, s) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = quat_to_matrix(np.asarray(r, dtype=np.float64)) * np.asarray(s, dtype=np.float64)[None, :]
    m[:3, 3] = t
    return m


def slerp(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    d = float(np.dot(a, b))
    if d < 0:
        b, d = -b, -d
    if d > 1 - 1e-9:
        q = a + s * (b - a)
    else:
        th = np.arccos(min(d, 1.0))
        q = (np.sin((1 - s) * th) * a + np.sin(s * th) * b) / np.sin(th)
    return q / np.linalg.norm(q)


def sample(times: np.ndarray, values: np.ndarray, t: float, rotation: bool) -> np.ndarray:
    """LINEAR sampler (slerp for rotations), clamped at both ends."""
    if t <= times[0]:
        return values[0]
    if t >= times[-1]:
        return values[-1]
    k = int(np.searchsorted(times, t, side="right"))
    t0, t1 = times[k - 1], times[k]
    s = (t - t0) / (t1 - t0)
    if rotation:
        return slerp(values[k - 1], values[k], s)
    return values[k - 1] + s * (values[k] - values[k - 1])


def evaluate(path: Path, clip: str | None, times: np.ndarray) -> np.ndarray:
    """Positions (F, V, 3) of every skinned primitive of the scene, in scene depth-first order."""
    g = Gltf(path)
    doc = g.doc
    anim = doc.animations[0] if clip is None else next(a for a in doc.animations if a.name == clip)
    channels = {}
    for ch in anim.channels:
        sampler = anim.samplers[ch.sampler]
        assert sampler.interpolation == "LINEAR"
        channels[(ch.target.node, ch.target.path)] = (
            g.accessor(sampler.input)[:, 0].astype(np.float64),
            g.accessor(sampler.output).astype(np.float64),
        )

    parent = {c: i for i, n in enumerate(doc.nodes) for c in (n.children or [])}
    order = []
    stack = list(reversed(doc.scenes[doc.scene or 0].nodes))
    while stack:
        n = stack.pop()
        order.append(n)
        stack.extend(reversed(doc.nodes[n].children or []))

    def local(n: int, t: float) -> np.ndarray:
        node = doc.nodes[n]
        animated = any((n, p) in channels for p in ("translation", "rotation", "scale"))
        if node.matrix is not None and not animated:
            return np.asarray(node.matrix, dtype=np.float64).reshape(4, 4).T  # column-major
        tr = np.asarray(node.translation or [0, 0, 0], dtype=np.float64)
        ro = np.asarray(node.rotation or [0, 0, 0, 1], dtype=np.float64)
        sc = np.asarray(node.scale or [1, 1, 1], dtype=np.float64)
        if (n, "translation") in channels:
            tr = sample(*channels[(n, "translation")], t, False)
        if (n, "rotation") in channels:
            ro = sample(*channels[(n, "rotation")], t, True)
        if (n, "scale") in channels:
            sc = sample(*channels[(n, "scale")], t, False)
        return trs(tr, ro, sc)

    frames = []
    for t in times:
        world = {}
        for n in order:
            m = local(n, t)
            world[n] = world[parent[n]] @ m if n in parent and parent[n] in world else m
        parts = []
        for n in order:
            node = doc.nodes[n]
            if node.mesh is None:
                continue
            assert node.skin is not None, "the reference evaluates skinned meshes"
            skin = doc.skins[node.skin]
            ibm = g.accessor(skin.inverseBindMatrices).astype(np.float64).reshape(-1, 4, 4).transpose(0, 2, 1)
            joint_mats = np.stack([world[j] for j in skin.joints]) @ ibm
            for prim in doc.meshes[node.mesh].primitives:
                p = g.accessor(prim.attributes.POSITION).astype(np.float64)
                joints = g.accessor(prim.attributes.JOINTS_0).astype(np.int64)
                weights = g.accessor(prim.attributes.WEIGHTS_0).astype(np.float64)
                # The spec requires unit sums; viewers rescale files (CesiumMan) that miss it.
                weights = weights / weights.sum(axis=1, keepdims=True)
                ph = np.concatenate([p, np.ones((len(p), 1))], axis=1)
                blended = np.einsum("vk,vkij->vij", weights, joint_mats[joints])
                parts.append(np.einsum("vij,vj->vi", blended, ph)[:, :3])
        frames.append(np.concatenate(parts))
    return np.stack(frames)


def faces(path: Path) -> np.ndarray:
    """Triangle corners of every primitive (one mesh node in these files); implicit 0..n without indices."""
    g = Gltf(path)
    out = []
    for m in g.doc.meshes:
        for p in m.primitives:
            if p.indices is None:
                out.append(np.arange(g.doc.accessors[p.attributes.POSITION].count))
            else:
                out.append(g.accessor(p.indices)[:, 0].astype(np.int64))
    return np.concatenate(out)


def diagonal(frame: np.ndarray) -> float:
    return float(np.linalg.norm(frame.max(axis=0) - frame.min(axis=0)))


CASES = [
    ("Fox.glb", None, 24.0, 83),
    ("Fox.glb", "Walk", 24.0, 18),
    ("CesiumMan.gltf", None, 24.0, 49),
]


@pytest.mark.parametrize("name, clip, fps, frames", CASES)
def test_rust_reader_matches_numpy_skinning(name, clip, fps, frames):
    native = pytest.importorskip("skelcache._native")
    path = DATA / name
    d = native.read(str(path), topology=None, fps=None, clip=clip, prim=None)
    positions = np.asarray(d["positions"])
    # Both files are keyed every 1/24 s from t = 0.
    assert d["fps"] == pytest.approx(fps)
    assert positions.shape[0] == frames
    times = (d["start_frame"] + np.arange(positions.shape[0])) / d["fps"]
    reference = evaluate(path, clip, times)
    assert positions.shape == reference.shape
    scale = diagonal(reference[0])
    err = np.abs(positions.astype(np.float64) - reference).max() / scale
    assert err < 1e-4, f"{name} {clip}: largest difference {err:.2e} of the diagonal"
    assert np.array_equal(np.asarray(d["face_vertex_indices"], dtype=np.int64), faces(path))
    assert np.all(np.asarray(d["face_vertex_counts"]) == 3)


def test_reference_moves_and_is_not_trivially_equal():
    """The reference itself: the Fox really moves over its Survey clip, and skinning keeps its size."""
    ref = evaluate(DATA / "Fox.glb", None, np.array([0.0, 1.0, 2.0]))
    assert np.abs(ref[1] - ref[0]).max() > 0.05 * diagonal(ref[0])
    assert diagonal(ref[2]) == pytest.approx(diagonal(ref[0]), rel=0.3)
