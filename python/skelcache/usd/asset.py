"""The user's asset as a whole: which prim is its root, which of its meshes deform, where each sits
(its transform relative to the root, at any time), and the copy of the asset that the rig stage and
a baked cache are written into, so that every prim path, transform and non-point attribute arrives
as it was authored.

The flow around it:
  1. the reader (point_cache.py) takes the asset's root (--prim, else the defaultPrim, else the one
     top-level prim holding animated meshes) and every Mesh under it. A Mesh whose points are
     time-sampled deforms: its points at every sample time, in the root's space (through every
     composed, animated transform between them), join the fit. Every other Mesh (static, or moved
     rigidly by its transforms) is carried as authored.
  2. the rig writer (rig_stage.py) copies the asset (`copy_asset`), turns its root into the SkelRoot
     and binds each deforming Mesh, its points at the bind time in its own space, with a
     geomBindTransform that takes them to the root's space, as UsdSkel skins them.
  3. the bake (point_cache_write.py) copies the rig stage's asset, takes the skinning away again
     (`strip_rig`) and writes each Mesh's baked points in its own space at every sample time.
"""

from __future__ import annotations

import numpy as np

from .errors import UsdInputError
from .plugin import DETAIL_MODEL_TYPE

# Attributes of a deforming mesh that are not carried: they describe the input's points, frame by
# frame, and would contradict the baked ones. Consumers compute normals from the points.
POINT_ATTRIBUTES_DROPPED = ("normals", "primvars:normals", "primvars:normals:indices", "velocities", "accelerations")
# customData key on the SkelRoot naming the type its prim had in the input (an Xform, a Scope).
SOURCE_TYPE_KEY = "skelcacheSourceTypeName"
# The prims a rig stage adds to the asset, which a bake takes away (strip_rig).
RIG_TYPES = {"Skeleton", "SkelAnimation", "BlendShape", DETAIL_MODEL_TYPE}
# Relationship on the SkelRoot listing the bound meshes in the order the rig's points concatenate.
MESHES_REL = "skelcache:meshes"


def open_source_stage(file: str):
    """The composed stage of a source asset: a USD file, or an Alembic archive as the USD scene
    description alembic_scene translates it to."""
    from pathlib import Path

    if Path(file).suffix.lower() == ".abc":
        from pxr import Usd

        from ..alembic_scene import archive_layer

        return Usd.Stage.Open(archive_layer(file)[0])
    from .point_cache import _open_stage

    return _open_stage(Path(file))


def row_matrix(m) -> np.ndarray:
    """A Gf matrix (row-vector convention: p' = p @ m) as a float64 numpy array."""
    return np.asarray(m, dtype=np.float64).reshape(4, 4)


def apply(points: np.ndarray, m: np.ndarray) -> np.ndarray:
    """(N, 3) points through the row-vector 4x4 `m`."""
    # einsum rather than @: a float64 matmul wakes OpenBLAS's threads, which then spin for a while.
    return np.einsum("ij,jk->ik", points, m[:3, :3]) + m[3, :3]


def apply_linear(vectors: np.ndarray, m: np.ndarray) -> np.ndarray:
    """(N, 3) offsets through the 3x3 linear part `m` (row-vector), float32; as they are when `m` is
    the identity (a mesh that sits at the SkelRoot's origin, the common case)."""
    if np.array_equal(m, np.eye(3)):
        return vectors
    return np.einsum("ij,jk->ik", vectors.astype(np.float64), m).astype(np.float32)


def relative_transform(cache, prim, root) -> np.ndarray:
    """`prim`'s transform into `root`'s space at the cache's time (row-vector 4x4)."""
    matrix, _ = cache.ComputeRelativeTransform(prim, root)
    return row_matrix(matrix)


def is_deforming(mesh) -> bool:
    return mesh.GetPointsAttr().GetNumTimeSamples() > 1


def meshes_under(prim) -> list:
    from pxr import Usd, UsdGeom

    return [UsdGeom.Mesh(p) for p in Usd.PrimRange(prim) if p.IsA(UsdGeom.Mesh)]


def instances_under(prim) -> list:
    """Instanced prims under `prim`: their meshes are prototypes' and are carried, never fitted."""
    from pxr import Usd

    return [p for p in Usd.PrimRange(prim) if p.IsInstance()]


def transform_times(prim, root) -> set[float]:
    """Time samples of every xformOp between `root` (exclusive) and `prim` (inclusive)."""
    from pxr import UsdGeom

    times: set[float] = set()
    p = prim
    while p and p != root and not p.IsPseudoRoot():
        xformable = UsdGeom.Xformable(p)
        if xformable:
            for op in xformable.GetOrderedXformOps():
                times.update(op.GetTimeSamples())
        p = p.GetParent()
    return times


def transform_varies(prim, root) -> bool:
    """True when a transform between `root` (exclusive) and `prim` (inclusive) is animated."""
    from pxr import UsdGeom

    p = prim
    while p and p != root and not p.IsPseudoRoot():
        xformable = UsdGeom.Xformable(p)
        if xformable and xformable.TransformMightBeTimeVarying():
            return True
        p = p.GetParent()
    return False


def find_root(stage, path, prim_path: str | None):
    """The asset's root prim and the meshes to fit under it (deforming ones, or the named Mesh).
    The root is the pseudo-root for a Mesh at the top of the stage: no prim above it can be the
    SkelRoot, so its rig is not written into the asset (the reader says so)."""
    from pxr import Sdf, UsdGeom

    if prim_path:
        prim = stage.GetPrimAtPath(Sdf.Path(prim_path)) if Sdf.Path.IsValidPathString(prim_path) and Sdf.Path(prim_path).IsAbsolutePath() else None
        if prim is None or not prim.IsValid():
            raise UsdInputError(f"{path}: no prim at {prim_path}")
        if prim.IsA(UsdGeom.Mesh):
            points = UsdGeom.Mesh(prim).GetPointsAttr()
            samples = points.GetNumTimeSamples() or int(points.HasAuthoredValue())
            if samples < 2:
                raise UsdInputError(f"{path}: {prim_path} has {samples} sample(s) of its points; at least 2 are needed")
            return prim.GetParent(), [UsdGeom.Mesh(prim)]
        meshes = meshes_under(prim)
        if not meshes:
            raise UsdInputError(f"{path}: {prim_path} is a {prim.GetTypeName() or 'typeless prim'} with no Mesh under it")
        deforming = [m for m in meshes if is_deforming(m)]
        if not deforming:
            raise UsdInputError(f"{path}: no Mesh under {prim_path} has time-sampled points (at least 2 samples are needed)")
        return prim, deforming
    default = stage.GetDefaultPrim()
    if default and default.IsValid():
        deforming = [m for m in meshes_under(default) if is_deforming(m)]
        if deforming:
            return default, deforming
    animated = [m for m in meshes_under(stage.GetPseudoRoot()) if is_deforming(m)]
    if not animated:
        raise UsdInputError(f"{path}: no Mesh has time-sampled points (at least 2 samples are needed)")
    tops = {m.GetPath().GetPrefixes()[0] for m in animated}
    if len(tops) > 1:
        names = ", ".join(sorted(str(m.GetPath()) for m in animated))
        raise UsdInputError(f"{path}: several animated meshes belong to different characters ({names}); choose one with --prim")
    top = stage.GetPrimAtPath(tops.pop())
    return (stage.GetPseudoRoot() if top.IsA(UsdGeom.Mesh) else top), animated


def mesh_faces(mesh, time, path, warnings: list) -> tuple[np.ndarray, np.ndarray]:
    """(faceVertexCounts, faceVertexIndices) of `mesh` at `time` (a time code or a Usd.TimeCode),
    wound right-handed (a leftHanded mesh's faces reversed, so the core's normals face out); a
    warning when they change over time."""
    from pxr import Usd, UsdGeom

    shown = time.GetValue() if isinstance(time, Usd.TimeCode) and not time.IsDefault() else time

    counts_attr, indices_attr = mesh.GetFaceVertexCountsAttr(), mesh.GetFaceVertexIndicesAttr()
    counts = np.asarray(counts_attr.Get(time) or [], dtype=np.int32)
    indices = np.asarray(indices_attr.Get(time) or [], dtype=np.int32)
    for attr in (counts_attr, indices_attr):
        samples = attr.GetTimeSamples()
        if len(samples) > 1 and any(not np.array_equal(np.asarray(attr.Get(t)), np.asarray(attr.Get(samples[0]))) for t in samples[1:]):
            warnings.append(f"{path}: {mesh.GetPath()}.{attr.GetName()} changes over time: the faces at time {shown} are kept for every frame")
            break
    if counts.sum() != len(indices):
        raise UsdInputError(f"{path}: {mesh.GetPath()} faceVertexCounts add up to {counts.sum()} but faceVertexIndices has {len(indices)}")
    if mesh.GetOrientationAttr().Get() == UsdGeom.Tokens.leftHanded:
        from ..alembic import reverse_faces

        indices = reverse_faces(counts, indices).astype(np.int32)
    return counts, indices


def dropped_attribute_warnings(mesh, path) -> list[str]:
    """One warning per authored attribute of a deforming mesh that the rig and the bake do not carry."""
    prim = mesh.GetPrim()
    dropped = [name for name in POINT_ATTRIBUTES_DROPPED if prim.HasAttribute(name) and prim.GetAttribute(name).HasAuthoredValue()]
    return [f"{path}: {prim.GetPath()}.{name} is not carried (it follows the input's points; consumers compute normals from the baked points)" for name in dropped]


def _targets_outside(layer, root) -> set:
    """Paths of prims outside `root` that relationships and connections under it point at (material
    bindings to a shared /Looks, a NodeGraph a shader reads), transitively."""
    from pxr import Sdf

    wanted, seen = {root}, set()
    outside = set()
    while wanted:
        top = wanted.pop()
        seen.add(top)
        spec = layer.GetPrimAtPath(top)
        if spec is None:
            continue
        stack = [spec]
        while stack:
            s = stack.pop()
            # A rig's own prims bind nothing outside it (and a stage has hundreds of BlendShapes).
            stack.extend(c for c in s.nameChildren if c.typeName not in RIG_TYPES)
            targets = []
            for rel in s.relationships:
                targets.extend(rel.targetPathList.GetAddedOrExplicitItems())
            for attr in s.attributes:
                targets.extend(attr.connectionPathList.GetAddedOrExplicitItems())
            for t in targets:
                prim_path = t.GetPrimPath()
                if prim_path.HasPrefix(root) or not prim_path.IsAbsolutePath():
                    continue
                holder = next((p for p in outside | {root} if prim_path.HasPrefix(p)), None)
                if holder is None and layer.GetPrimAtPath(prim_path) is not None:
                    outside.add(prim_path)
                    if prim_path not in seen:
                        wanted.add(prim_path)
    # A target inside another kept target is carried with it.
    return {p for p in outside if not any(p != q and p.HasPrefix(q) for q in outside)} - {Sdf.Path.emptyPath}


def copy_asset(source_stage, root_path: str, layer, exclude_types=frozenset()) -> None:
    """Copies the composed asset under `root_path` of `source_stage` into the empty `layer`, at the
    same paths: the root's subtree as it composes (Flatten: references, payloads, variants and
    sublayers resolved), the prims outside it that it binds or connects to (materials), their
    ancestors (with their own transforms but not their other children), the layer's metadata and
    the defaultPrim. Prims of `exclude_types` are left out with everything under them."""
    from pxr import Sdf

    flat = _composed_layer(source_stage)
    root = Sdf.Path(root_path)
    keep = {root} | _targets_outside(flat, root)

    def copy_value(*_):
        return True

    def copy_children(field, src_layer, src_path, in_src, dst_layer, dst_path, in_dst):
        if field != "primChildren" or not in_src or not exclude_types:
            return True
        spec = src_layer.GetPrimAtPath(src_path)
        names = [name for name, child in spec.nameChildren.items() if child.typeName not in exclude_types]
        return (True, names, names)

    for top in sorted({p.GetPrefixes()[0] for p in keep}):
        Sdf.CopySpec(flat, top, layer, top, copy_value, copy_children)
    _prune(layer.pseudoRoot, keep)
    for key in ("upAxis", "metersPerUnit", "timeCodesPerSecond", "framesPerSecond", "startTimeCode", "endTimeCode", "customLayerData", "documentation", "kilogramsPerUnit"):
        if flat.pseudoRoot.HasInfo(key):
            layer.pseudoRoot.SetInfo(key, flat.pseudoRoot.GetInfo(key))
    layer.defaultPrim = root.GetPrefixes()[0].name


def _composed_layer(stage):
    """The stage's composition as one layer: its root layer itself when nothing composes into it
    (no other layer, no composition arc: what convert writes), which saves copying its blend shapes
    and model twice; else Flatten."""
    from pxr import Usd

    layer = stage.GetRootLayer()
    if [used for used in stage.GetUsedLayers() if used not in (layer, stage.GetSessionLayer())] or stage.GetSessionLayer().rootPrims:
        return stage.Flatten()
    prims = iter(Usd.PrimRange.AllPrims(stage.GetPseudoRoot()))
    for prim in prims:
        if prim.GetTypeName() in RIG_TYPES:
            prims.PruneChildren()
        elif prim.HasAuthoredReferences() or prim.HasAuthoredPayloads() or prim.HasAuthoredInherits() or prim.HasAuthoredSpecializes() or prim.HasVariantSets():
            return stage.Flatten()
    return layer


def _prune(spec, keep: set) -> None:
    """Removes the prim specs under `spec` that are neither kept, inside a kept one, nor above one."""
    for child in list(spec.nameChildren):
        path = child.path
        if any(path.HasPrefix(k) for k in keep):
            continue
        if any(k.HasPrefix(path) for k in keep):
            _prune(child, keep)
        else:
            del spec.nameChildren[child.name]


def clear_point_data(prim_spec) -> None:
    """Removes a deforming mesh's per-frame point data (points, extent, the dropped attributes)
    from its spec: the rig stage holds its rest points, the bake its baked ones."""
    for name in ("points", "extent") + POINT_ATTRIBUTES_DROPPED:
        attr = prim_spec.attributes.get(name)
        if attr is not None:
            prim_spec.RemoveProperty(attr)


def unique_child_name(stage, parent_path, name: str) -> str:
    """`name`, or name_1, name_2, ... when the parent already has a child of that name."""
    from pxr import Sdf

    candidate, k = name, 1
    while stage.GetPrimAtPath(Sdf.Path(parent_path).AppendChild(candidate)):
        candidate, k = f"{name}_{k}", k + 1
    return candidate


def strip_rig(layer, root_path: str) -> None:
    """A copied rig stage back to the asset it came from: the Skeleton, SkelAnimation, BlendShape
    and detail-model prims removed, the bound meshes' skinning properties and SkelBindingAPI
    removed, the root given back the type it had in the input."""
    from pxr import Sdf

    root = layer.GetPrimAtPath(root_path)
    if root is None:
        return
    source_type = root.customData.get(SOURCE_TYPE_KEY)
    if source_type is not None:
        root.typeName = source_type
        rest = {k: v for k, v in root.customData.items() if k != SOURCE_TYPE_KEY}
        if rest:
            root.customData = rest
        else:
            root.ClearInfo("customData")
    stack = [root]
    while stack:
        spec = stack.pop()
        for child in list(spec.nameChildren):
            if child.typeName in RIG_TYPES:
                del spec.nameChildren[child.name]
            else:
                stack.append(child)
        for prop in list(spec.properties):
            name = prop.name
            if name.startswith("skel:") or name.startswith("primvars:skel:") or name.startswith("skelcache:"):
                spec.RemoveProperty(prop)
        if spec.HasInfo("apiSchemas"):
            schemas = spec.GetInfo("apiSchemas")
            items = [s for s in schemas.GetAddedOrExplicitItems() if s != "SkelBindingAPI"]
            spec.SetInfo("apiSchemas", Sdf.TokenListOp.CreateExplicit(items)) if items else spec.ClearInfo("apiSchemas")
    if source_type is None and root.typeName == "SkelRoot":
        root.typeName = "Xform"
