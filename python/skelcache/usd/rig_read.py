"""Reading a composed rig stage back (the rig layer plus any override layers an artist or a DCC
wrote): joint motion as pxr's UsdSkel computes it, weights, the detail basis and the detail model.
The prims read are checked first by `skelcache validate`'s own checks, and a stage they find an
error in is refused: baked, it would be wrong."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .asset import MESHES_REL, apply, apply_linear, mesh_faces, row_matrix
from .errors import UsdInputError
from .plugin import DETAIL_MODEL_LINK, DETAIL_MODEL_TYPE
from .point_cache import _open_stage
from .rig_stage import read_detail_model
from .validate import blend_shape_targets, detail_model_problems, joint_path_problems, mesh_problems, skel_root_problems, skeleton_problems

if TYPE_CHECKING:
    from . import RigDict


def _column_vector(matrices) -> np.ndarray:
    """Gf row-vector matrices to the core's column-vector (J,4,4) float64."""
    return np.ascontiguousarray(np.transpose(np.asarray(matrices, dtype=np.float64).reshape(-1, 4, 4), (0, 2, 1)))


def _parents_of(joint_paths) -> list[int]:
    index = {p: j for j, p in enumerate(joint_paths)}
    parents = []
    for j, p in enumerate(joint_paths):
        parent = p.rsplit("/", 1)[0] if "/" in p else None
        if parent is not None and parent not in index:
            raise UsdInputError(f"joint {p}: its parent {parent} is not a joint of the Skeleton")
        parents.append(index[parent] if parent is not None else -1)
    return parents


def frame_times(stage, frames: tuple[float, float] | None, sampled: list[float], history: int = 0) -> list[float]:
    """Time codes to evaluate: every frame (a whole frame at the stage's framesPerSecond: every
    time code when it equals timeCodesPerSecond) and every authored animation sample (sub-frame
    samples, samples between frames) of --frames A:B (inside the stage's range), else of the root
    layer's range, else (an override layer that authors no range) of the `sampled` animation's
    range; `history` more before a --frames range (the detail model's look-back)."""
    name = stage.GetRootLayer().identifier
    if stage.HasAuthoredTimeCodeRange():
        available = (stage.GetStartTimeCode(), stage.GetEndTimeCode())
    elif sampled:
        available = (min(sampled), max(sampled))
    elif frames is not None:
        available = frames  # a rest pose only: any range holds it
    else:
        raise UsdInputError(f"{name}: neither a time code range nor animation samples; give --frames A:B")
    start, end = frames if frames is not None else available
    if not (np.isfinite(start) and np.isfinite(end)) or end < start:
        raise UsdInputError(f"--frames {start:g}:{end:g} is not a range of frames (give A:B with A <= B)")
    # Past the stage's range UsdSkel holds the last sample: a bake there would be frames of nothing new.
    if start < available[0] - 1e-9 or end > available[1] + 1e-9:
        raise UsdInputError(f"--frames {start:g}:{end:g} is outside {name}'s frames {available[0]:g}:{available[1]:g}")
    layer = stage.GetRootLayer()
    step = stage.GetTimeCodesPerSecond() / stage.GetFramesPerSecond() if layer.HasFramesPerSecond() and stage.GetFramesPerSecond() > 0 else 1.0
    if frames is None and not (sampled and _on_grid(sampled, step)):
        # A range whose samples are not all on the frame grid: the grid from its first sample.
        origin = start
    else:
        origin = 0.0
    grid = [origin + k * step for k in range(int(np.ceil((start - origin) / step - 1e-9)), int(np.floor((end - origin) / step + 1e-9)) + 1)]
    times = _merged(grid + [t for t in sampled if start - 1e-9 <= t <= end + 1e-9])
    if frames is not None and history:
        before = [t for t in _merged(sampled + [start - k * step for k in range(1, history + 1)]) if t < start - 1e-9]
        times = before[-history:] + times
    return times


def _on_grid(times: list[float], step: float) -> bool:
    return all(abs(t / step - round(t / step)) < 1e-6 for t in times)


def _merged(times: list[float]) -> list[float]:
    """Sorted times with those closer than 1e-6 codes merged."""
    out: list[float] = []
    for t in sorted(times):
        if not out or t - out[-1] > 1e-6:
            out.append(t)
    return out


def read_rig_stage(path: str | Path, frames: tuple[float, float] | None = None, blend_shapes: str = "always") -> RigDict:
    """The rig dict (keys as write_rig_stage takes them) of the first skinned Mesh of the stage,
    joint motion evaluated per time code by UsdSkel, plus "times", "mesh_path", "skeleton_path" and
    "blend_shape_names". With blend_shapes="unless-model", a stage holding a detail model gives the
    blend shapes' offsets (the model's basis) without their per-frame weights (None): the model
    predicts those, and reading them would cost a bake more than the bake itself. With
    blend_shapes="names", the names only (a bake without detail)."""
    if blend_shapes not in ("always", "unless-model", "names"):
        raise ValueError(f"blend_shapes={blend_shapes!r}: give 'always', 'unless-model' or 'names'")
    from pxr import Usd, UsdGeom, UsdSkel

    path = Path(path)
    stage = _open_stage(path)
    cache = UsdSkel.Cache()
    roots = [UsdSkel.Root(p) for p in Usd.PrimRange(stage.GetPseudoRoot()) if p.IsA(UsdSkel.Root)]
    if not roots:
        raise UsdInputError(f"{path}: no SkelRoot: this is not a rig stage (run skelcache convert first)")
    _refuse_errors(path, skel_root_problems(roots[1].GetPrim()) if len(roots) > 1 else [])
    root = roots[0]
    cache.Populate(root, Usd.PrimDefaultPredicate)
    bindings = [b for b in cache.ComputeSkelBindings(root, Usd.PrimDefaultPredicate) if b.GetSkinningTargets()]
    if not bindings:
        raise UsdInputError(f"{path}: {root.GetPath()} binds no skinned Mesh to a Skeleton")
    binding = bindings[0]
    skeleton = binding.GetSkeleton()
    _refuse_errors(path, joint_path_problems(skeleton.GetPrim()))
    skel_query = cache.GetSkelQuery(skeleton)
    if not skel_query:
        raise UsdInputError(f"{path}: {skeleton.GetPath()} is not a valid Skeleton")
    targets = {str(t.GetPrim().GetPath()): t for t in binding.GetSkinningTargets()}
    skinned = _bound_meshes(path, root, binding, targets)
    # A bake without detail reads nothing of it: neither are its checks run.
    with_detail = blend_shapes != "names"
    shape_targets = [blend_shape_targets(t.GetPrim()) if with_detail else [] for t in skinned]
    problems = skeleton_problems(skeleton.GetPrim(), with_detail)
    for t, shapes in zip(skinned, shape_targets):
        problems += mesh_problems(t.GetPrim(), with_detail, shapes)
    model_prim = _detail_model_prim(root, skinned[0].GetPrim()) if with_detail else None
    detail_model = read_detail_model(model_prim) if model_prim else None
    if model_prim:
        problems += detail_model_problems(model_prim, detail_model)
    _refuse_errors(path, problems)
    joints = [str(j) for j in skel_query.GetJointOrder()]
    parents = _parents_of(joints)
    bind = skeleton.GetBindTransformsAttr().Get()
    anim_query = skel_query.GetAnimQuery()
    modelled = detail_model is not None and len(detail_model["payload"]) > 0
    # A range's first frame is predicted from the frames before it (the model's feature history):
    # those are read too, and counted in "history_frames".
    history_frames = max(int(detail_model["history"]) - 1, 0) if frames is not None and modelled else 0
    times = frame_times(stage, frames, list(anim_query.GetJointTransformTimeSamples()) if anim_query else [], history_frames)
    world = np.stack([_column_vector(skel_query.ComputeJointSkelTransforms(t)) for t in times])
    meshes = [_read_bound_mesh(t) for t in skinned]
    influences = {m["influences"] for m in meshes}
    if len(influences) > 1:
        raise UsdInputError(f"{path}: the bound meshes have different numbers of joint influences per point ({sorted(influences)}); skelcache reads one for all")
    first, pieces = 0, []
    for t, m in zip(skinned, meshes):
        m["first"] = first
        pieces.append({"name": str(t.GetPrim().GetPath()), "first_vertex": first, "vertex_count": len(m["rest"])})
        first += len(m["rest"])
    rig = {
        "rest_positions": np.concatenate([m["rest"] for m in meshes]),
        "face_vertex_counts": np.concatenate([m["counts"] for m in meshes]),
        "face_vertex_indices": np.concatenate([m["indices"] + m["first"] for m in meshes]).astype(np.int32),
        "joint_names": [j.rsplit("/", 1)[-1] for j in joints],
        "joint_paths": joints,
        "parents": parents,
        "bind_transforms": _column_vector(bind),
        "joint_world": world,
        "joint_indices": np.concatenate([m["joint_indices"] for m in meshes]),
        "joint_weights": np.concatenate([m["joint_weights"] for m in meshes]),
        "fps": float(stage.GetTimeCodesPerSecond()),
        "frames_per_second": float(stage.GetFramesPerSecond()),
        "start_frame": float(times[0]),
        "times": np.asarray(times),
        "up_axis": str(UsdGeom.GetStageUpAxis(stage)),
        "meters_per_unit": float(UsdGeom.GetStageMetersPerUnit(stage)),
        "skinning_method": "dualQuaternion" if str(skinned[0].GetSkinningMethod()) == "dualQuaternion" else "linear",
        "mesh_path": pieces[0]["name"],
        "skeleton_path": str(skeleton.GetPath()),
        "pieces": pieces,
        "source": {"file": str(path.resolve()), "root": str(root.GetPath())},
    }
    rig["render"] = _render_of([t.GetPrim() for t in skinned])
    rig["detail_model"] = detail_model
    rig["history_frames"] = history_frames
    _read_blend_shapes(rig, skinned, meshes, skel_query, times, shape_targets, with_offsets=with_detail,
                       with_weights=blend_shapes == "always" or (blend_shapes == "unless-model" and not modelled))
    return rig


def _render_of(meshes) -> dict | None:
    """The meshes' UVs (a vertex-interpolated st primvar, one per point) and UsdPreviewSurface
    materials (factors, and the base colour texture's image bytes) in the form the .glb writers take
    (bridge.rs render_from_dict); None when no mesh has either."""
    from pxr import UsdGeom, UsdShade

    entries, materials, index = [], [], {}
    for prim in meshes:
        st = UsdGeom.PrimvarsAPI(prim).GetPrimvar("st")
        uv = None
        if st and st.HasAuthoredValue() and st.GetInterpolation() in ("vertex", "varying"):
            values = st.ComputeFlattened()
            points = UsdGeom.Mesh(prim).GetPointsAttr().Get()
            if values is not None and points is not None and len(values) == len(points):
                uv = np.asarray(values, dtype=np.float32).reshape(-1, 2)
        material, _ = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()
        slot = None
        if material:
            key = str(material.GetPath())
            if key not in index:
                found = _preview_surface(material)
                if found is not None:
                    index[key] = len(materials)
                    materials.append(found)
            slot = index.get(key)
        entries.append({"uv": uv, "material": slot})
    if not materials and all(e["uv"] is None for e in entries):
        return None
    return {"meshes": entries, "materials": materials}


def _preview_surface(material) -> dict | None:
    """A Material's UsdPreviewSurface as PBR factors, its diffuseColor's UsdUVTexture read as bytes."""
    from pxr import UsdShade

    shader = material.ComputeSurfaceSource()[0]
    if not shader or shader.GetIdAttr().Get() != "UsdPreviewSurface":
        return None

    def value(name, default):
        i = shader.GetInput(name)
        v = i.Get() if i else None
        return default if v is None else v

    colour = [float(c) for c in value("diffuseColor", (0.18, 0.18, 0.18))]
    texture = None
    diffuse = shader.GetInput("diffuseColor")
    sources = diffuse.GetConnectedSources()[0] if diffuse else []
    if sources:
        image = UsdShade.Shader(sources[0].source.GetPrim())
        file = image.GetInput("file").Get() if image.GetInput("file") else None
        scale = image.GetInput("scale").Get() if image.GetInput("scale") else None
        if file is not None and file.resolvedPath and Path(file.resolvedPath).is_file():
            data = Path(file.resolvedPath).read_bytes()
            texture = {"name": Path(file.path).stem, "mime_type": "image/jpeg" if file.resolvedPath.lower().endswith((".jpg", ".jpeg")) else "image/png", "bytes": data}
            colour = [float(c) for c in scale][:3] if scale is not None else [1.0, 1.0, 1.0]
    return {
        "name": material.GetPrim().GetName(),
        "base_color": colour + [float(value("opacity", 1.0))],
        "metallic": float(value("metallic", 0.0)),
        "roughness": float(value("roughness", 0.5)),
        "texture": texture,
    }


def _bound_meshes(path: Path, root, binding, targets: dict) -> list:
    """The skinning queries of the meshes the rig binds, in the order of its points: the SkelRoot's
    skelcache:meshes, else (a stage that does not list them) the first skinned mesh."""
    rel = root.GetPrim().GetRelationship(MESHES_REL)
    listed = [str(t) for t in rel.GetTargets()] if rel else []
    if not listed:
        return [binding.GetSkinningTargets()[0]]
    missing = [p for p in listed if p not in targets]
    if missing:
        raise UsdInputError(f"{path}: {missing[0]} is listed in {root.GetPath()}.{MESHES_REL} but is not a Mesh skinned by {binding.GetSkeleton().GetPath()}")
    return [targets[p] for p in listed]


def _read_bound_mesh(skinning) -> dict:
    """One skinned mesh's rest points (in the SkelRoot's space: through its geomBindTransform),
    faces (wound right-handed) and joint influences."""
    from pxr import Usd, UsdGeom

    mesh = UsdGeom.Mesh(skinning.GetPrim())
    local = np.asarray(mesh.GetPointsAttr().Get(), dtype=np.float64).reshape(-1, 3)
    indices, weights = skinning.ComputeVaryingJointInfluences(len(local), Usd.TimeCode.Default())
    influences = skinning.GetNumInfluencesPerComponent()
    geom_bind = row_matrix(skinning.GetGeomBindTransform())
    counts, face_indices = mesh_faces(mesh, Usd.TimeCode.EarliestTime(), mesh.GetPath(), [])
    return {
        "rest": apply(local, geom_bind),
        "geom_bind": geom_bind,
        "counts": counts,
        "indices": face_indices,
        "influences": influences,
        "joint_indices": np.asarray(indices, dtype=np.int32).reshape(-1, influences),
        "joint_weights": np.asarray(weights, dtype=np.float32).reshape(-1, influences),
    }


def _detail_model_prim(root, mesh_prim):
    """The model the mesh names (skelcache:detailModel; None when that prim is gone, which the
    mesh's check reports), else, in a stage written before meshes named it, the first detail-model
    prim under the SkelRoot."""
    rel = mesh_prim.GetRelationship(DETAIL_MODEL_LINK)
    if rel and rel.GetTargets():
        prim = mesh_prim.GetStage().GetPrimAtPath(rel.GetTargets()[0])
        return prim if prim and prim.IsActive() else None
    from pxr import Usd

    return next((p for p in Usd.PrimRange(root.GetPrim()) if p.GetTypeName() == DETAIL_MODEL_TYPE), None)


def _refuse_errors(path: Path, problems: list) -> None:
    """The first error skelcache's checks found, raised as one line naming its prim."""
    errors = [p for p in problems if p.severity == "error"]
    if errors:
        first = errors[0]
        more = f"; {len(errors) - 1} more: skelcache validate lists them" if len(errors) > 1 else ""
        raise UsdInputError(f"{path}: {first.prim}: {first.message} (fix: {first.fix}{more})")


def _read_blend_shapes(rig, skinned, meshes, skel_query, times, shape_targets, with_offsets: bool, with_weights: bool) -> None:
    """The blend shapes from each mesh's `shape_targets` (blend_shape_targets, checked), joined by
    name across the meshes into shapes over the rig's points, in the SkelRoot's space."""
    from pxr import UsdSkel

    per_mesh = [[str(n) for n in UsdSkel.BindingAPI(t.GetPrim()).GetBlendShapesAttr().Get() or []] for t in skinned]
    # In the SkelAnimation's order (the model's basis order), then any the animation does not name.
    anim_query = skel_query.GetAnimQuery()
    anim_names = [str(n) for n in anim_query.GetBlendShapeOrder()] if anim_query else []
    on_meshes = set(n for mesh_names in per_mesh for n in mesh_names)
    names = [n for n in anim_names if n in on_meshes] + list(dict.fromkeys(n for mesh_names in per_mesh for n in mesh_names if n not in anim_names))
    rig["blend_shape_names"] = names
    rig["blend_shape_offsets"], rig["blend_shape_point_indices"], rig["blend_shape_weights"] = None, None, None
    if not names or not with_offsets:
        return
    # Sparse, as the stage stores them: never a (shapes, points, 3) array.
    parts = {n: ([], []) for n in names}
    for mesh_names, targets, m in zip(per_mesh, shape_targets, meshes):
        to_root = m["geom_bind"][:3, :3]
        for name, (_, _, values, point_indices) in zip(mesh_names, targets):
            values = np.asarray(values, dtype=np.float32).reshape(-1, 3)
            indices = np.asarray(point_indices, dtype=np.int32) if point_indices else np.arange(len(values), dtype=np.int32)
            moved = np.any(values != 0.0, axis=1)
            offsets, points = parts[name]
            offsets.append(apply_linear(values[moved], to_root))
            points.append(indices[moved] + m["first"])
    rig["blend_shape_offsets"] = [np.ascontiguousarray(np.concatenate(parts[n][0])) for n in names]
    rig["blend_shape_point_indices"] = [np.ascontiguousarray(np.concatenate(parts[n][1]).astype(np.int32)) for n in names]
    if not with_weights:
        return
    weights = np.zeros((len(times), len(names)), dtype=np.float32)
    for f, t in enumerate(times):
        values = anim_query.ComputeBlendShapeWeights(t) if anim_query else []
        by_name = dict(zip(anim_names, values))
        weights[f] = [by_name.get(n, 0.0) for n in names]
    rig["blend_shape_weights"] = weights
