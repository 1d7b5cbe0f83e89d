"""Small rigs built and skinned in numpy: the independent side of the USD tests."""

from __future__ import annotations

import numpy as np


def rotation(axis, angle) -> np.ndarray:
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    x, y, z = axis
    c, s = np.cos(angle), np.sin(angle)
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def translation_matrix(t) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = t
    return m


def tube(rings=12, segments=8, length=3.0, radius=0.3):
    """A quad tube along +Y: (points (V,3), face counts, face indices)."""
    points = []
    for r in range(rings):
        y = length * r / (rings - 1)
        for s in range(segments):
            a = 2 * np.pi * s / segments
            points.append([radius * np.cos(a), y, radius * np.sin(a)])
    counts, indices = [], []
    for r in range(rings - 1):
        for s in range(segments):
            a, b = r * segments + s, r * segments + (s + 1) % segments
            counts.append(4)
            indices += [a, b, b + segments, a + segments]
    return np.asarray(points), np.asarray(counts, np.int32), np.asarray(indices, np.int32)


def chain_rig(frames=10, joints=3, influences=2, seed=0, blend_shapes=0) -> dict:
    """A tube skinned to a chain of joints, posed with random rotations per frame."""
    rng = np.random.default_rng(seed)
    points, counts, indices = tube()
    length = points[:, 1].max()
    pivots = [np.array([0.0, length * j / joints, 0.0]) for j in range(joints)]
    bind = np.stack([translation_matrix(p) for p in pivots])
    parents = [-1] + list(range(joints - 1))
    world = np.zeros((frames, joints, 4, 4))
    for f in range(frames):
        for j in range(joints):
            local = np.eye(4)
            local[:3, :3] = rotation(rng.normal(size=3), rng.normal(scale=0.4))
            local[:3, 3] = pivots[j] - (pivots[parents[j]] if j else 0) + (rng.normal(scale=0.2, size=3) if j == 0 else 0)
            world[f, j] = world[f, parents[j]] @ local if j else local
    centres = np.array([length * (j + 0.5) / joints for j in range(joints)])
    distance = np.abs(points[:, 1:2] - centres[None, :])
    nearest = np.argsort(distance, axis=1)[:, :influences]
    w = 1.0 / (np.take_along_axis(distance, nearest, axis=1) + 0.1)
    w /= w.sum(axis=1, keepdims=True)
    rig = {
        "rest_positions": points,
        "face_vertex_counts": counts,
        "face_vertex_indices": indices,
        "joint_names": [f"j{j}" for j in range(joints)],
        "joint_paths": ["/".join(f"j{k}" for k in range(j + 1)) for j in range(joints)],
        "parents": parents,
        "bind_transforms": bind,
        "joint_world": world,
        "joint_indices": nearest.astype(np.int32),
        "joint_weights": w.astype(np.float32),
        "fps": 24.0,
        "start_frame": 1.0,
        "up_axis": "Y",
        "meters_per_unit": 0.01,
    }
    if blend_shapes:
        rig["blend_shape_offsets"] = rng.normal(scale=0.05, size=(blend_shapes, len(points), 3)).astype(np.float32)
        rig["blend_shape_weights"] = rng.uniform(size=(frames, blend_shapes)).astype(np.float32)
    return rig


def dense_blend_shapes(rig: dict) -> np.ndarray:
    """The (B, V, 3) offsets of a rig dict read back (sparse: per shape its points' offsets)."""
    out = np.zeros((len(rig["blend_shape_offsets"]), len(rig["rest_positions"]), 3), dtype=np.float32)
    for k, (points, offsets) in enumerate(zip(rig["blend_shape_point_indices"], rig["blend_shape_offsets"])):
        out[k, points] = offsets
    return out


def skin_linear(rig: dict) -> np.ndarray:
    """Linear blend skinning (F,V,3), blend shapes applied in rest space first, as UsdSkel does."""
    rest = np.asarray(rig["rest_positions"], dtype=np.float64)
    world = np.asarray(rig["joint_world"])
    inv_bind = np.linalg.inv(np.asarray(rig["bind_transforms"]))
    out = []
    for f in range(world.shape[0]):
        p = rest.copy()
        if rig.get("blend_shape_offsets") is not None:
            p = p + np.einsum("b,bvc->vc", rig["blend_shape_weights"][f], rig["blend_shape_offsets"])
        skin = world[f] @ inv_bind
        ph = np.c_[p, np.ones(len(p))]
        moved = np.einsum("jab,vb->vja", skin, ph)[..., :3]
        idx, w = rig["joint_indices"], rig["joint_weights"]
        out.append(np.einsum("vk,vkc->vc", w, np.take_along_axis(moved, idx[..., None], axis=1)))
    return np.asarray(out)


def pxr_skinned_points(stage_path) -> np.ndarray:
    """Points of the rig's mesh at every time code, as pxr's UsdSkel.BakeSkinning computes them
    (blend shapes included); the bake goes to the session layer, the file is untouched."""
    from pxr import Gf, Usd, UsdGeom, UsdSkel

    stage = Usd.Stage.Open(str(stage_path))
    session = stage.GetSessionLayer()
    # A layer whose timeCodesPerSecond differs from the root's is time-scaled on composition:
    # give the session layer the root's rate or the baked samples land at scaled times.
    session.timeCodesPerSecond = stage.GetTimeCodesPerSecond()
    session.framesPerSecond = stage.GetFramesPerSecond()
    stage.SetEditTarget(session)
    root = UsdSkel.Root(stage.GetDefaultPrim())
    start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    if not UsdSkel.BakeSkinning(root, Gf.Interval(start, end)):
        raise RuntimeError(f"UsdSkel.BakeSkinning failed on {stage_path}")
    mesh = next(UsdGeom.Mesh(p) for p in Usd.PrimRange(stage.GetPseudoRoot()) if p.IsA(UsdGeom.Mesh))
    frames = int(round(end - start)) + 1
    return np.asarray([np.asarray(mesh.GetPointsAttr().Get(start + f), dtype=np.float64) for f in range(frames)])
