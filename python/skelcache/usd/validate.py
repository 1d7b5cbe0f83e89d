"""Stage validation: pxr's UsdValidation plus the checks it lets pass (docs/DESIGN.md, "The rig stage").

skelcache's checks are per prim (`PRIM_CHECKS`), one implementation with three callers:
`validate_stage` (`skelcache validate`) runs them on every prim; the rig-stage reader (rig_read.py)
runs them on the prims a bake or a resolve reads and refuses their errors; skelcache.usd.validators
registers them with UsdValidation for pipelines that validate every stage.

Each problem names its prim and says how to fix it. `validate_stage` never raises for a bad stage;
an unreadable one gives a single problem of kind "unreadable" (exit code 2)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .._native import SkelcacheError, model_layout
from .errors import pxr_reason
from .plugin import DETAIL_MODEL_LINK, DETAIL_MODEL_TYPE, VALIDATOR_PLUGIN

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
        message = pxr_reason(e) or "pxr cannot open it"
        return Report(str(path), [Problem("/", "unreadable", f"{path}: {message}", "check that the file is a USD layer")], readable=False)
    if stage is None:
        return Report(str(path), [Problem("/", "unreadable", f"{path}: pxr cannot open it", "check that the file is a USD layer")], readable=False)
    problems = _usd_validation(stage)
    for prim in Usd.PrimRange(stage.GetPseudoRoot()):
        for check in PRIM_CHECKS.values():
            problems += check(prim)
    return Report(str(path), problems)


def _usd_validation(stage) -> list:
    """pxr's own validators and any other plugin's; skelcache's run above, with their fixes."""
    from pxr import UsdValidation

    registry = UsdValidation.ValidationRegistry()
    names = [m.name for m in registry.GetAllValidatorMetadata() if not m.isSuite and not str(m.name).startswith(VALIDATOR_PLUGIN + ":")]
    context = UsdValidation.ValidationContext(registry.GetOrLoadValidatorsByName(names))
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


def _sample_coverage(stage, attr, prim_path, problems, predicted: bool = False) -> None:
    """`attr`'s samples against the stage's range. `predicted`: the bake predicts the values (the
    detail model's blend-shape weights), so a range the samples do not cover only changes what a
    DCC shows there."""
    samples = attr.GetTimeSamples()
    if not samples:
        return
    start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    if stage.HasAuthoredTimeCodeRange() and (samples[0] > start + 1e-6 or samples[-1] < end - 1e-6):
        if predicted:
            problems.append(Problem(prim_path, "time-range", f"{attr.GetName()} is sampled from {samples[0]} to {samples[-1]} but the stage runs from {start} to {end}: "
                                    "a DCC holds the last weights outside them, a bake predicts them", "skelcache resolve writes them over the whole range", "warning"))
            return
        problems.append(Problem(prim_path, "time-range", f"{attr.GetName()} is sampled from {samples[0]} to {samples[-1]} but the stage runs from {start} to {end}",
                                "author samples over the whole range or set the stage's start and end time codes to the sampled range"))


def _predicted_by_model(skeleton_prim) -> bool:
    """Whether a detail model of the stage predicts the blend-shape weights of this Skeleton."""
    from pxr import Usd

    stage, path = skeleton_prim.GetStage(), skeleton_prim.GetPath()
    for prim in Usd.PrimRange(stage.GetPseudoRoot()):
        rel = prim.GetRelationship("skelcache:skeleton") if prim.GetTypeName() == DETAIL_MODEL_TYPE else None
        if rel and path in rel.GetTargets():
            return True
    return False


def joint_path_problems(skeleton_prim) -> list:
    """UsdSkel reads a joint's place in the hierarchy from its token as a relative prim path
    ("hips/spine"): a token that is not one (a space, '<', an emoji: pxr's path grammar is ASCII
    and XID identifiers) loses its parent, and pxr's warning is all that would say so."""
    from pxr import Sdf, UsdSkel

    joints = [str(j) for j in UsdSkel.Skeleton(skeleton_prim).GetJointsAttr().Get() or []]
    bad = [j for j in joints if not (Sdf.Path.IsValidPathString(j) and Sdf.Path(j).IsPrimPath() and not Sdf.Path(j).IsAbsolutePath())]
    if not bad:
        return []
    return [Problem(str(skeleton_prim.GetPath()), "joint-path",
                    f"{len(bad)} joint token(s) are not relative prim paths, which UsdSkel reads the hierarchy from (first: {bad[0]!r})",
                    "rename the joint to a USD identifier in the Skeleton, its SkelAnimation and the detail model")]


def skel_root_problems(prim) -> list:
    """skelcache bakes one rig per stage: a SkelRoot after the first (the rig referenced twice)
    would be left out of every bake."""
    from pxr import Usd, UsdSkel

    if not prim.IsA(UsdSkel.Root):
        return []
    roots = [str(p.GetPath()) for p in Usd.PrimRange(prim.GetStage().GetPseudoRoot()) if p.IsA(UsdSkel.Root)]
    if roots.index(str(prim.GetPath())) == 0:
        return []
    return [Problem(str(prim.GetPath()), "skel-roots", f"the stage has {len(roots)} SkelRoots ({', '.join(roots)}); skelcache bakes one rig per stage",
                    f"bake each from a layer that deactivates the others (over \"{prim.GetName()}\" (active = false))")]


def skeleton_problems(prim, with_detail: bool = True) -> list:
    """A Skeleton's bind and rest transforms, and its SkelAnimation (skel:animationSource), its
    blend-shape weights unless not `with_detail`."""
    from pxr import UsdSkel

    if not prim.IsA(UsdSkel.Skeleton):
        return []
    stage, skeleton = prim.GetStage(), UsdSkel.Skeleton(prim)
    path = str(skeleton.GetPath())
    problems = joint_path_problems(prim)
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
            predicted = with_detail and _predicted_by_model(prim)
            problems += _animation_problems(stage, UsdSkel.Animation(anim_prim), joints, with_detail, predicted)
    return problems


def _animation_problems(stage, anim, skeleton_joints, with_detail: bool, predicted: bool) -> list:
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
    rotations = anim.GetRotationsAttr()
    for attr in (anim.GetTranslationsAttr(), rotations, anim.GetScalesAttr()):
        for t in attr.GetTimeSamples() or []:
            value = attr.Get(t)
            if value is not None and len(value) != len(joints):
                problems.append(Problem(path, "animation-array-size", f"{attr.GetName()} at time {t} has {len(value)} entries for {len(joints)} joints",
                                        "author one entry per joint"))
                break
            if attr is rotations and value is not None and (problem := _rotation_problem(value, joints, t, path)):
                problems.append(problem)
                break
        _sample_coverage(stage, attr, path, problems)
    if with_detail:
        weights_attr = anim.GetBlendShapeWeightsAttr()
        problems += _blend_shape_weight_problems(weights_attr, anim.GetBlendShapesAttr().Get(), path)
        _sample_coverage(stage, weights_attr, path, problems, predicted)
    return problems


# A float quaternion's length is 1 to about 1e-7; a DCC's rounding stays far inside this.
UNIT_QUATERNION_TOLERANCE = 1e-3


def _rotation_problem(value, joints, t, path):
    """A rotation that is not a unit quaternion: UsdSkel turns it into a matrix as it is, which
    scales the joint by its squared length (a zero one collapses it)."""
    lengths = np.linalg.norm(np.asarray(value, dtype=np.float64).reshape(-1, 4), axis=1)
    # NaN and infinity are the finite-value check's to name.
    off = np.flatnonzero(np.isfinite(lengths) & (np.abs(lengths - 1.0) > UNIT_QUATERNION_TOLERANCE))
    if not len(off):
        return None
    j = int(off[0])
    name = joints[j] if j < len(joints) else f"joint {j}"
    return Problem(path, "rotation-not-unit", f"rotations at time {t}: {len(off)} are not unit quaternions (first: {name}, length {lengths[j]:.4g}), "
                   "which UsdSkel applies as a scale of the squared length", "normalise the quaternions")


def _blend_shape_weight_problems(weights_attr, shapes, path) -> list:
    """One pass over the weights' time samples: one weight per blend shape (an error), and weights
    outside [0, 1] (a warning: a DCC clamps a shape weight to its slider range, Blender 0..1, so it
    would show other detail than UsdSkel computes)."""
    problems = []
    outside, first = 0, None
    for t in weights_attr.GetTimeSamples() or []:
        value = weights_attr.Get(t)
        if value is None:
            continue
        if shapes is not None and len(value) != len(shapes) and not problems:
            problems.append(Problem(path, "blend-shape-weights-size", f"blendShapeWeights at time {t} has {len(value)} entries for {len(shapes)} blend shapes",
                                    "author one weight per blend shape"))
        w = np.asarray(value, dtype=np.float64)
        bad = np.flatnonzero((w < 0.0) | (w > 1.0))
        if len(bad):
            outside += 1
            if first is None:
                first = (t, int(bad[0]), float(w[bad[0]]))
    if not outside:
        return problems
    t, k, value = first
    return problems + [Problem(path, "blend-shape-weight-range",
                    f"blendShapeWeights leave [0, 1] at {outside} time sample(s) (first: time {t}, shape {k} = {value:.3f}); DCCs clamp shape weights to their slider range (Blender: 0..1) and would show other detail",
                    "convert the cache again with this skelcache (its weights stay inside [0, 1] over the training motion), or widen the sliders in the DCC", "warning")]


def mesh_problems(prim, with_detail: bool = True, shape_targets: list | None = None) -> list:
    """A Mesh's extent; a skinned one's binding and weights, and its blend shapes and detail-model
    link unless not `with_detail`. `shape_targets`: its blend_shape_targets, when the caller has
    read them already."""
    from pxr import UsdGeom, UsdSkel

    if not prim.IsA(UsdGeom.Mesh):
        return []
    problems = []
    if not prim.GetAttribute("extent").HasAuthoredValue():
        problems.append(Problem(str(prim.GetPath()), "missing-extent", "the Mesh has no extent", "author extent (UsdGeom.Boundable.ComputeExtent)", "warning"))
    if prim.HasAPI(UsdSkel.BindingAPI):
        problems += _bound_mesh_problems(prim.GetStage(), UsdGeom.Mesh(prim), with_detail, shape_targets)
    return problems


def _bound_mesh_problems(stage, mesh, with_detail: bool, shape_targets: list | None) -> list:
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
    animated = _animated_transform_above(mesh.GetPrim())
    if animated is not None:
        problems.append(Problem(path, "dcc-animated-transform",
                                f"{animated.GetPath()} above the skinned Mesh has an animated transform: UsdSkel (and skelcache's bake) ignore it, Blender's USD importer applies it on top of the skinning, so the mesh moves away from its bake in Blender",
                                "keep transforms between the SkelRoot and a skinned mesh unanimated for a rig that opens the same in Blender", "warning"))
    if with_detail:
        problems += _blend_shape_problems(mesh, binding, point_count, blend_shape_targets(mesh.GetPrim()) if shape_targets is None else shape_targets)
        problems += _detail_model_link_problems(stage, mesh)
    return problems


def _animated_transform_above(prim):
    """The nearest prim from `prim` up to (not including) its SkelRoot whose transform is animated."""
    from pxr import UsdGeom, UsdSkel

    p = prim
    while p and not p.IsPseudoRoot() and not p.IsA(UsdSkel.Root):
        xformable = UsdGeom.Xformable(p)
        if xformable and xformable.TransformMightBeTimeVarying():
            return p
        p = p.GetParent()
    return None


def _detail_model_link_problems(stage, mesh) -> list:
    """The model prim a converted mesh names (skelcache:detailModel): without it, its detail blend
    shapes would be baked at their authored weights, which do not follow an edit of the motion."""
    rel = mesh.GetPrim().GetRelationship(DETAIL_MODEL_LINK)
    targets = rel.GetTargets() if rel else []
    if not targets:
        return []
    model = stage.GetPrimAtPath(targets[0])
    if model and model.IsActive() and model.GetTypeName() == DETAIL_MODEL_TYPE:
        return []
    return [Problem(str(mesh.GetPath()), "detail-model-missing",
                    f"{DETAIL_MODEL_LINK} targets {targets[0]}, which is not a {DETAIL_MODEL_TYPE} prim of the stage (deleted or deactivated): nothing predicts the weights of its detail blend shapes",
                    f"restore the model prim, or remove {DETAIL_MODEL_LINK} to keep the authored weights as they are")]


def blend_shape_targets(mesh_prim) -> list:
    """(path, is a BlendShape, offsets, pointIndices) of each skel:blendShapeTargets target of a
    Mesh, read once for the checks and the reader."""
    from pxr import UsdSkel

    rel = UsdSkel.BindingAPI(mesh_prim).GetBlendShapeTargetsRel()
    stage = mesh_prim.GetStage()
    shapes = []
    for target in rel.GetTargets() if rel else []:
        prim = stage.GetPrimAtPath(target)
        if not prim or not prim.IsA(UsdSkel.BlendShape):
            shapes.append((target, False, None, None))
        else:
            shape = UsdSkel.BlendShape(prim)
            shapes.append((target, True, shape.GetOffsetsAttr().Get(), shape.GetPointIndicesAttr().Get()))
    return shapes


def _blend_shape_problems(mesh, binding, point_count, targets) -> list:
    path = str(mesh.GetPath())
    problems = []
    names = binding.GetBlendShapesAttr().Get()
    if names is None and not targets:
        return problems
    if len(names or []) != len(targets):
        problems.append(Problem(path, "blend-shape-targets", f"{len(names or [])} skel:blendShapes but {len(targets)} skel:blendShapeTargets", "author one target per blend shape name"))
    for target, is_blend_shape, offsets, point_indices in targets:
        if not is_blend_shape:
            problems.append(Problem(path, "blend-shape-targets", f"blend-shape target {target} is not a BlendShape prim", "point skel:blendShapeTargets at BlendShape prims"))
            continue
        count = len(offsets) if offsets is not None else 0
        if point_indices is not None and len(point_indices):
            if len(point_indices) != count:
                problems.append(Problem(str(target), "blend-shape-offsets", f"{count} offsets for {len(point_indices)} pointIndices", "author one offset per point index"))
            elif (highest := int(np.max(np.asarray(point_indices)))) >= point_count:
                problems.append(Problem(str(target), "blend-shape-offsets", f"pointIndices refer to point {highest} but the mesh has {point_count} points", "index the mesh's points only"))
        elif count != point_count:
            problems.append(Problem(str(target), "blend-shape-offsets", f"{count} offsets for a mesh of {point_count} points", "author one offset per point, or pointIndices"))
    return problems


def detail_model_problems(prim, model: dict | None = None) -> list:
    """A detail-model prim against the Mesh and Skeleton it names, and its payload parsed as a bake
    parses it. `model`: the prim's read_detail_model, when the caller has read it already."""
    from pxr import UsdGeom, UsdSkel

    from .rig_stage import read_detail_model

    if prim.GetTypeName() != DETAIL_MODEL_TYPE:
        return []
    stage = prim.GetStage()
    path = str(prim.GetPath())
    problems = []
    model = read_detail_model(prim) if model is None else model
    mesh_rel, skel_rel = prim.GetRelationship("skelcache:mesh"), prim.GetRelationship("skelcache:skeleton")
    # The model is trained on the points of every mesh it names, in order (one mesh, or each mesh
    # of a converted asset), and predicts the weights of their blend shapes, joined by name.
    mesh_prims = [stage.GetPrimAtPath(t) for t in (mesh_rel.GetTargets() if mesh_rel else [])]
    skel_prim = stage.GetPrimAtPath(skel_rel.GetTargets()[0]) if skel_rel and skel_rel.GetTargets() else None
    points, shapes, joints = None, None, None
    if not mesh_prims or not all(m and m.IsA(UsdGeom.Mesh) for m in mesh_prims):
        problems.append(Problem(path, "detail-model-mesh", "skelcache:mesh does not target a Mesh", "target the Mesh whose blend shapes the model drives"))
    else:
        counts = [len(UsdGeom.Mesh(m).GetPointsAttr().Get() or []) for m in mesh_prims]
        points = range(sum(counts))
        meshes = ", ".join(str(m.GetPath()) for m in mesh_prims)
        if len(points) != model["vertex_count"]:
            problems.append(Problem(path, "detail-model-vertex-count", f"the model was trained on {model['vertex_count']} points but {meshes} {'has' if len(counts) == 1 else 'have'} {len(points)}",
                                    "re-run skelcache convert on this mesh"))
        shapes = list(dict.fromkeys(str(n) for m in mesh_prims for n in UsdSkel.BindingAPI(m).GetBlendShapesAttr().Get() or []))
        if len(shapes) != model["basis_size"]:
            problems.append(Problem(path, "detail-model-basis", f"the model predicts {model['basis_size']} blend-shape weights but {meshes} {'has' if len(counts) == 1 else 'have'} {len(shapes)} blend shapes",
                                    "keep the detail blend shapes that skelcache wrote"))
    if not skel_prim or not skel_prim.IsA(UsdSkel.Skeleton):
        problems.append(Problem(path, "detail-model-skeleton", "skelcache:skeleton does not target a Skeleton", "target the Skeleton whose motion drives the model"))
    else:
        joints = [str(j) for j in UsdSkel.Skeleton(skel_prim).GetJointsAttr().Get() or []]
        if joints != model["joints"]:
            problems.append(Problem(path, "detail-model-joints", f"the model's {len(model['joints'])} joints differ from {skel_prim.GetPath()}'s {len(joints)} joints",
                                    "re-run skelcache convert, or restore the Skeleton's joint list"))
    if model["format_version"] < 2:
        problems.append(Problem(path, "detail-model-version",
                                f"format version {model['format_version']}: the model of an older skelcache (its basis stored beside the blend shapes, weights unbounded), which this one does not read",
                                "re-run skelcache convert"))
    problems += _payload_problems(path, model, points, shapes, joints)
    return problems + _token_problems(prim)


def _token_problems(prim) -> list:
    """Each token attribute against the allowedTokens its schema declares (usd/plugins/schema/schema.usda):
    the vocabulary a bake accepts, read where it is defined."""
    definition = prim.GetPrimDefinition()
    problems = []
    for name in definition.GetPropertyNames():
        allowed = [str(t) for t in definition.GetPropertyMetadata(name, "allowedTokens") or []]
        attr = prim.GetAttribute(name)
        value = attr.Get() if allowed and attr and attr.HasAuthoredValue() else None
        if value is not None and str(value) not in allowed:
            problems.append(Problem(str(prim.GetPath()), "allowed-tokens", f"{name} is {str(value)!r}, which is none of {', '.join(allowed)}",
                                    "author one of the schema's tokens (re-run skelcache convert for the model's own)"))
    return problems


def _payload_problems(path: str, model: dict, points, shapes, joints) -> list:
    """The payload through the parser a bake uses (detail::io), and what it was trained for against
    the stage: the points, blend shapes and joints it would be evaluated on, the typed attributes
    that describe it (the reader takes `history` from the attribute)."""
    if not model["payload"]:
        return [Problem(path, "detail-model-payload", "skelcache:payload is empty: there is no trained model", "re-run skelcache convert")]
    try:
        layout = model_layout(model["payload"], "skelcache:payload")
    except SkelcacheError as e:
        return [Problem(path, "detail-model-payload", str(e), "re-run skelcache convert: the payload is not the model it wrote")]
    differences = []
    if points is not None and layout["vertex_count"] != len(points):
        differences.append(f"trained on {layout['vertex_count']} points, the mesh has {len(points)}")
    if shapes is not None and layout["basis_in_blend_shapes"] and layout["shape_count"] != len(shapes):
        differences.append(f"its basis is {layout['shape_count']} blend shapes, the mesh has {len(shapes)}")
    leaves = None if joints is None else [j.rsplit("/", 1)[-1] for j in joints]
    if leaves is not None and layout["joint_names"] != leaves:
        if len(layout["joint_names"]) != len(leaves):
            differences.append(f"trained on {len(layout['joint_names'])} joints, the Skeleton has {len(leaves)}")
        else:
            j = next(j for j, (a, b) in enumerate(zip(layout["joint_names"], leaves)) if a != b)
            differences.append(f"joint {j} is {layout['joint_names'][j]!r} in the model and {leaves[j]!r} in the Skeleton")
    for attribute, key, value in (("history", "history", model["history"]), ("modelType", "model_type", model["model_type"])):
        if layout[key] != value:
            differences.append(f"skelcache:{attribute} is {value!r}, the payload's model has {layout[key]!r}")
    if not differences:
        return []
    return [Problem(path, "detail-model-payload", f"the payload's model does not fit the stage: {'; '.join(differences)}",
                    "re-run skelcache convert, or restore what the edit changed")]


def finite_value_problems(prim) -> list:
    """NaN or infinity in any floating-point attribute value of `prim`, default or time-sampled."""
    from pxr import Usd

    problems = []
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


# skelcache's checks, each under the name skelcache.usd.validators registers it with UsdValidation
# (usd/plugins/validators/plugInfo.json declares them, with the prim types each applies to). Each returns no
# problem for a prim it does not apply to, so `validate_stage` runs all of them on every prim.
PRIM_CHECKS = {
    "SkelRootChecker": skel_root_problems,
    "SkeletonChecker": skeleton_problems,
    "MeshChecker": mesh_problems,
    "DetailModelChecker": detail_model_problems,
    "FiniteValuesChecker": finite_value_problems,
}


def format_report(report: Report) -> str:
    lines = []
    for p in report.problems:
        lines.append(f"{p.severity}: {p.prim}: {p.message} [{p.check}] (fix: {p.fix})")
    errors, warnings = len(report.errors), len(report.problems) - len(report.errors)
    lines.append(f"{report.path}: {'ok' if report.exit_code == 0 else 'problems found' if report.readable else 'unreadable'} ({errors} errors, {warnings} warnings)")
    return "\n".join(lines)
