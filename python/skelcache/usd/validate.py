"""Stage validation: pxr's UsdValidation plus the checks it lets pass (docs/DESIGN.md, "The rig stage").

Each problem names its prim and says how to fix it. `validate_stage` never raises for a bad stage;
an unreadable one gives a single problem of kind "unreadable" (exit code 2)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .plugin import DETAIL_MODEL_TYPE

WEIGHT_SUM_TOLERANCE = 1e-3
SINGULAR_DETERMINANT = 1e-12


@dataclass
class Problem:
    prim: str
    check: str
    message: str
    fix: str
    severity: str = "error"  # "error" or "warning"
    source: str = "skelcache"

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class Report:
    path: str
    problems: list
    readable: bool = True

    @property
    def errors(self) -> list:
        return [p for p in self.problems if p.severity == "error"]

    @property
    def exit_code(self) -> int:
        if not self.readable:
            return 2
        return 1 if self.errors else 0

    def as_dict(self) -> dict:
        return {
            "path": self.path,
            "ok": self.exit_code == 0,
            "errors": len(self.errors),
            "warnings": len(self.problems) - len(self.errors),
            "problems": [p.as_dict() for p in self.problems],
        }


def validate_stage(path: str | Path) -> Report:
    from pxr import Tf, Usd

    path = Path(path)
    if not path.exists():
        return Report(str(path), [Problem("/", "unreadable", f"{path}: no such file", "check the path")], readable=False)
    try:
        stage = Usd.Stage.Open(str(path))
    except Tf.ErrorException as e:
        message = str(e).strip().splitlines()[-1] if str(e).strip() else "pxr cannot open it"
        return Report(str(path), [Problem("/", "unreadable", f"{path}: {message}", "check that the file is a USD layer")], readable=False)
    if stage is None:
        return Report(str(path), [Problem("/", "unreadable", f"{path}: pxr cannot open it", "check that the file is a USD layer")], readable=False)
    problems = _usd_validation(stage)
    problems += _skel_problems(stage)
    problems += _nan_problems(stage)
    return Report(str(path), problems)


def _usd_validation(stage) -> list:
    from pxr import UsdValidation

    registry = UsdValidation.ValidationRegistry()
    context = UsdValidation.ValidationContext(registry.GetOrLoadAllValidators())
    problems = []
    for error in context.Validate(stage):
        if error.HasNoError():
            continue
        severity = "error" if error.GetType() == UsdValidation.ValidationErrorType.Error else "warning"
        sites = [str(site.GetPrim().GetPath()) for site in error.GetSites() if site.IsPrim()] or ["/"]
        problems.append(Problem(sites[0], str(error.GetName()), error.GetMessage(), "see the UsdValidation message", severity, "UsdValidation"))
    return problems


def _skeleton_of(prim):
    """The Skeleton bound to `prim` by skel:skeleton on it or an ancestor (UsdSkel inherits it)."""
    from pxr import UsdSkel

    while prim and not prim.IsPseudoRoot():
        rel = prim.GetRelationship("skel:skeleton")
        if rel and rel.GetTargets():
            target = prim.GetStage().GetPrimAtPath(rel.GetTargets()[0])
            return UsdSkel.Skeleton(target) if target and target.IsA(UsdSkel.Skeleton) else None
        prim = prim.GetParent()
    return None


def _sample_coverage(stage, attr, prim_path, problems) -> None:
    samples = attr.GetTimeSamples()
    if not samples:
        return
    start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    if stage.HasAuthoredTimeCodeRange() and (samples[0] > start + 1e-6 or samples[-1] < end - 1e-6):
        problems.append(Problem(prim_path, "time-range", f"{attr.GetName()} is sampled from {samples[0]} to {samples[-1]} but the stage runs from {start} to {end}",
                                "author samples over the whole range or set the stage's start and end time codes to the sampled range"))


def _skel_problems(stage) -> list:
    from pxr import Usd, UsdGeom, UsdSkel

    problems: list = []
    for prim in Usd.PrimRange(stage.GetPseudoRoot()):
        path = str(prim.GetPath())
        if prim.IsA(UsdSkel.Skeleton):
            problems += _skeleton_problems(stage, UsdSkel.Skeleton(prim))
        elif prim.IsA(UsdGeom.Mesh) and prim.HasAPI(UsdSkel.BindingAPI):
            problems += _bound_mesh_problems(stage, UsdGeom.Mesh(prim))
        elif prim.GetTypeName() == DETAIL_MODEL_TYPE:
            problems += _detail_model_problems(stage, prim)
        if prim.IsA(UsdGeom.Mesh) and not prim.GetAttribute("extent").HasAuthoredValue():
            problems.append(Problem(path, "missing-extent", "the Mesh has no extent", "author extent (UsdGeom.Boundable.ComputeExtent)", "warning"))
    return problems


def _skeleton_problems(stage, skeleton) -> list:
    from pxr import UsdSkel

    path = str(skeleton.GetPath())
    problems = []
    joints = list(skeleton.GetJointsAttr().Get() or [])
    bind = skeleton.GetBindTransformsAttr().Get()
    if not bind:
        problems.append(Problem(path, "missing-bind-transforms", "the Skeleton has no bindTransforms: meshes deform from the wrong pose",
                                "author bindTransforms (one world-space matrix per joint)"))
    elif len(bind) != len(joints):
        problems.append(Problem(path, "bind-transforms-count", f"{len(bind)} bindTransforms for {len(joints)} joints", "author one bind transform per joint"))
    else:
        for j, m in enumerate(bind):
            if abs(np.linalg.det(np.asarray(m))) < SINGULAR_DETERMINANT:
                problems.append(Problem(path, "singular-bind-transform", f"bindTransforms[{j}] ({joints[j]}) is singular", "author an invertible bind transform"))
                break
    rest = skeleton.GetRestTransformsAttr().Get()
    if rest is not None and len(rest) != len(joints):
        problems.append(Problem(path, "rest-transforms-count", f"{len(rest)} restTransforms for {len(joints)} joints", "author one rest transform per joint"))
    rel = skeleton.GetPrim().GetRelationship("skel:animationSource")
    if rel and rel.GetTargets():
        anim_prim = stage.GetPrimAtPath(rel.GetTargets()[0])
        if anim_prim and anim_prim.IsA(UsdSkel.Animation):
            problems += _animation_problems(stage, UsdSkel.Animation(anim_prim), joints)
    return problems


def _animation_problems(stage, anim, skeleton_joints) -> list:
    path = str(anim.GetPath())
    problems = []
    joints = list(anim.GetJointsAttr().Get() or [])
    unknown = [j for j in joints if j not in set(skeleton_joints)]
    if unknown:
        problems.append(Problem(path, "animation-joints", f"{len(unknown)} animated joints are not in the Skeleton (first: {unknown[0]})",
                                "make the SkelAnimation's joints name the Skeleton's joint paths"))
    elif joints != list(skeleton_joints):
        missing = [j for j in skeleton_joints if j not in set(joints)]
        if missing:
            problems.append(Problem(path, "animation-joints", f"{len(missing)} Skeleton joints are not animated (first: {missing[0]}); they keep their rest transforms",
                                    "animate every joint, or accept the rest pose for these", "warning"))
    for attr in (anim.GetTranslationsAttr(), anim.GetRotationsAttr(), anim.GetScalesAttr()):
        for t in attr.GetTimeSamples() or []:
            value = attr.Get(t)
            if value is not None and len(value) != len(joints):
                problems.append(Problem(path, "animation-array-size", f"{attr.GetName()} at time {t} has {len(value)} entries for {len(joints)} joints",
                                        "author one entry per joint"))
                break
        _sample_coverage(stage, attr, path, problems)
    shapes = anim.GetBlendShapesAttr().Get()
    weights_attr = anim.GetBlendShapeWeightsAttr()
    for t in weights_attr.GetTimeSamples() or []:
        value = weights_attr.Get(t)
        if shapes is not None and value is not None and len(value) != len(shapes):
            problems.append(Problem(path, "blend-shape-weights-size", f"blendShapeWeights at time {t} has {len(value)} entries for {len(shapes)} blend shapes",
                                    "author one weight per blend shape"))
            break
    _sample_coverage(stage, weights_attr, path, problems)
    problems += _weight_range_problems(weights_attr, path)
    return problems


def _weight_range_problems(weights_attr, path) -> list:
    """Blend-shape weights outside [0, 1]: a DCC clamps a shape weight to its slider range (Blender:
    0..1), so it would show other detail than UsdSkel computes."""
    outside, first = 0, None
    for t in weights_attr.GetTimeSamples() or []:
        w = np.asarray(weights_attr.Get(t) or [], dtype=np.float64)
        bad = np.flatnonzero((w < 0.0) | (w > 1.0))
        if len(bad):
            outside += 1
            if first is None:
                first = (t, int(bad[0]), float(w[bad[0]]))
    if not outside:
        return []
    t, k, value = first
    return [Problem(path, "blend-shape-weight-range",
                    f"blendShapeWeights leave [0, 1] at {outside} time sample(s) (first: time {t}, shape {k} = {value:.3f}); DCCs clamp shape weights to their slider range (Blender: 0..1) and would show other detail",
                    "convert the cache again with this skelcache (its weights stay inside [0, 1] over the training motion), or widen the sliders in the DCC", "warning")]


def _bound_mesh_problems(stage, mesh) -> list:
    from pxr import UsdSkel

    path = str(mesh.GetPath())
    problems = []
    points = mesh.GetPointsAttr().Get()
    point_count = len(points) if points is not None else 0
    skeleton = _skeleton_of(mesh.GetPrim())
    if skeleton is None:
        problems.append(Problem(path, "missing-skeleton", "the Mesh has SkelBindingAPI but no skel:skeleton relationship (on it or an ancestor) to a Skeleton",
                                "add rel skel:skeleton = </path/to/Skeleton>"))
        joint_count = None
    else:
        joint_count = len(skeleton.GetJointsAttr().Get() or [])
    binding = UsdSkel.BindingAPI(mesh.GetPrim())
    indices_pv, weights_pv = binding.GetJointIndicesPrimvar(), binding.GetJointWeightsPrimvar()
    if indices_pv and weights_pv and indices_pv.HasAuthoredValue() and weights_pv.HasAuthoredValue():
        indices = np.asarray(indices_pv.Get(), dtype=np.int64)
        weights = np.asarray(weights_pv.Get(), dtype=np.float64)
        size_i, size_w = indices_pv.GetElementSize(), weights_pv.GetElementSize()
        if size_i != size_w or len(indices) != len(weights):
            problems.append(Problem(path, "element-size", f"jointIndices ({len(indices)} values, elementSize {size_i}) and jointWeights ({len(weights)}, elementSize {size_w}) disagree",
                                    "author both primvars with the same length and elementSize"))
        elif indices_pv.GetInterpolation() == "vertex" and len(weights) != point_count * size_w:
            problems.append(Problem(path, "element-size", f"{len(weights)} joint weights with elementSize {size_w} for {point_count} points (expected {point_count * size_w})",
                                    "set elementSize to the influences per point and author them for every point"))
        else:
            w = weights.reshape(-1, size_w)
            negative = np.flatnonzero((w < 0).any(axis=1))
            if len(negative):
                problems.append(Problem(path, "negative-weights", f"{len(negative)} points have negative joint weights (first: point {negative[0]})", "clamp weights to [0, 1] and renormalise"))
            sums = w.sum(axis=1)
            off = np.flatnonzero(np.abs(sums - 1.0) > WEIGHT_SUM_TOLERANCE)
            if len(off):
                problems.append(Problem(path, "weights-not-normalised", f"{len(off)} points have joint weights that do not sum to one (first: point {off[0]} sums to {sums[off[0]]:.4f})",
                                        "normalise the weights of each point (UsdSkel.NormalizeWeights)"))
            if joint_count is not None:
                bad = np.flatnonzero((indices < 0) | (indices >= joint_count))
                if len(bad):
                    problems.append(Problem(path, "joint-index-range", f"{len(bad)} joint indices are outside 0..{joint_count - 1} (first: value {indices[bad[0]]} of point {bad[0] // size_i})",
                                            "index the Skeleton's joints only"))
    method = binding.GetSkinningMethodAttr().Get() if binding.GetSkinningMethodAttr() else None
    if str(method) == "dualQuaternion":
        problems.append(Problem(path, "dcc-skinning-method",
                                "the Mesh is skinned by dual quaternions; Blender's USD importer does not read skel:skinningMethod and deforms it by linear blend skinning",
                                "convert without --dual-quaternion for a rig that opens the same in Blender", "warning"))
    problems += _blend_shape_problems(stage, mesh, binding, point_count)
    return problems


def _blend_shape_problems(stage, mesh, binding, point_count) -> list:
    from pxr import UsdSkel

    path = str(mesh.GetPath())
    problems = []
    names = binding.GetBlendShapesAttr().Get()
    targets = binding.GetBlendShapeTargetsRel().GetTargets() if binding.GetBlendShapeTargetsRel() else []
    if names is None and not targets:
        return problems
    if len(names or []) != len(targets):
        problems.append(Problem(path, "blend-shape-targets", f"{len(names or [])} skel:blendShapes but {len(targets)} skel:blendShapeTargets", "author one target per blend shape name"))
    for target in targets:
        prim = stage.GetPrimAtPath(target)
        if not prim or not prim.IsA(UsdSkel.BlendShape):
            problems.append(Problem(path, "blend-shape-targets", f"blend-shape target {target} is not a BlendShape prim", "point skel:blendShapeTargets at BlendShape prims"))
            continue
        shape = UsdSkel.BlendShape(prim)
        offsets = shape.GetOffsetsAttr().Get()
        point_indices = shape.GetPointIndicesAttr().Get()
        count = len(offsets) if offsets is not None else 0
        if point_indices is not None and len(point_indices):
            if len(point_indices) != count:
                problems.append(Problem(str(target), "blend-shape-offsets", f"{count} offsets for {len(point_indices)} pointIndices", "author one offset per point index"))
            elif max(point_indices) >= point_count:
                problems.append(Problem(str(target), "blend-shape-offsets", f"pointIndices refer to point {max(point_indices)} but the mesh has {point_count} points", "index the mesh's points only"))
        elif count != point_count:
            problems.append(Problem(str(target), "blend-shape-offsets", f"{count} offsets for a mesh of {point_count} points", "author one offset per point, or pointIndices"))
    return problems


def _detail_model_problems(stage, prim) -> list:
    from pxr import UsdGeom, UsdSkel

    from .rig_stage import read_detail_model

    path = str(prim.GetPath())
    problems = []
    model = read_detail_model(prim)
    mesh_rel, skel_rel = prim.GetRelationship("skelcache:mesh"), prim.GetRelationship("skelcache:skeleton")
    mesh_prim = stage.GetPrimAtPath(mesh_rel.GetTargets()[0]) if mesh_rel and mesh_rel.GetTargets() else None
    skel_prim = stage.GetPrimAtPath(skel_rel.GetTargets()[0]) if skel_rel and skel_rel.GetTargets() else None
    if not mesh_prim or not mesh_prim.IsA(UsdGeom.Mesh):
        problems.append(Problem(path, "detail-model-mesh", "skelcache:mesh does not target a Mesh", "target the Mesh whose blend shapes the model drives"))
    else:
        points = UsdGeom.Mesh(mesh_prim).GetPointsAttr().Get()
        if points is not None and len(points) != model["vertex_count"]:
            problems.append(Problem(path, "detail-model-vertex-count", f"the model was trained on {model['vertex_count']} points but {mesh_prim.GetPath()} has {len(points)}",
                                    "re-run skelcache convert on this mesh"))
        shapes = UsdSkel.BindingAPI(mesh_prim).GetBlendShapesAttr().Get() or []
        if len(shapes) != model["basis_size"]:
            problems.append(Problem(path, "detail-model-basis", f"the model predicts {model['basis_size']} blend-shape weights but {mesh_prim.GetPath()} has {len(shapes)} blend shapes",
                                    "keep the detail blend shapes that skelcache wrote"))
    if not skel_prim or not skel_prim.IsA(UsdSkel.Skeleton):
        problems.append(Problem(path, "detail-model-skeleton", "skelcache:skeleton does not target a Skeleton", "target the Skeleton whose motion drives the model"))
    else:
        joints = [str(j) for j in UsdSkel.Skeleton(skel_prim).GetJointsAttr().Get() or []]
        if joints != model["joints"]:
            problems.append(Problem(path, "detail-model-joints", f"the model's {len(model['joints'])} joints differ from {skel_prim.GetPath()}'s {len(joints)} joints",
                                    "re-run skelcache convert, or restore the Skeleton's joint list"))
    if not model["payload"]:
        problems.append(Problem(path, "detail-model-payload", "skelcache:payload is empty: there is no trained model", "re-run skelcache convert"))
    if model["format_version"] < 2:
        problems.append(Problem(path, "detail-model-version",
                                f"format version {model['format_version']}: the model of an older skelcache (its basis stored beside the blend shapes, weights unbounded), which this one does not read",
                                "re-run skelcache convert"))
    return problems


def _nan_problems(stage) -> list:
    """NaN or infinity in any floating-point attribute value, default or time-sampled."""
    from pxr import Usd

    problems = []
    for prim in Usd.PrimRange(stage.GetPseudoRoot()):
        for attr in prim.GetAttributes():
            type_name = str(attr.GetTypeName())
            if not any(k in type_name for k in ("float", "double", "half", "quat", "matrix", "point", "vector", "normal", "color", "texCoord")):
                continue
            times = attr.GetTimeSamples() or []
            for t in [Usd.TimeCode.Default()] + list(times):
                value = attr.Get(t)
                if value is None:
                    continue
                try:
                    array = np.asarray(value, dtype=np.float64)
                except (TypeError, ValueError):
                    array = np.asarray([list(v) if hasattr(v, "__len__") else [v.GetReal(), *v.GetImaginary()] for v in value], dtype=np.float64) if hasattr(value, "__len__") else np.asarray([])
                if array.size and not np.isfinite(array).all():
                    when = "default" if t == Usd.TimeCode.Default() else f"time {t}"
                    problems.append(Problem(str(prim.GetPath()), "nan", f"{attr.GetName()} ({when}) holds NaN or infinity", "re-author the value"))
                    break
    return problems


def format_report(report: Report) -> str:
    lines = []
    for p in report.problems:
        lines.append(f"{p.severity}: {p.prim}: {p.message} [{p.check}] (fix: {p.fix})")
    errors, warnings = len(report.errors), len(report.problems) - len(report.errors)
    lines.append(f"{report.path}: {'ok' if report.exit_code == 0 else 'problems found' if report.readable else 'unreadable'} ({errors} errors, {warnings} warnings)")
    return "\n".join(lines)
