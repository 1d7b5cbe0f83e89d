"""Layers written over an existing rig stage: the predicted blend-shape weights of an edited motion
(`skelcache resolve`), and the joint motion of a new performance (`skelcache fit-pose`). Each layer
sublayers the stage it was computed from, so opening it shows the result composed over the rig."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .._atomic import replacing, save_layer
from .errors import UsdInputError
from .point_cache import _open_stage
from .rig_stage import local_transforms, _gf_matrices


def composed_files(path: str | Path) -> list[str]:
    """Every file the stage at `path` composes: its layer, sublayers, references, payloads and the
    assets they name, resolved. A command reading the stage must not write over any of them."""
    from pxr import UsdUtils

    try:
        layers, assets, _unresolved = UsdUtils.ComputeAllDependencies(str(path))
    except Exception:  # an unreadable stage: reading it reports the error with its line
        return [str(path)]
    files = [layer.realPath for layer in layers if layer.realPath]
    return [str(path), *files, *(a for a in assets if a)]


def _animation_path(stage, path: Path):
    from pxr import Usd, UsdSkel

    for prim in Usd.PrimRange(stage.GetPseudoRoot()):
        if prim.IsA(UsdSkel.Skeleton):
            rel = prim.GetRelationship("skel:animationSource")
            if rel and rel.GetTargets():
                return rel.GetTargets()[0]
    raise UsdInputError(f"{path}: no Skeleton with a skel:animationSource: this is not a rig stage")


def _new_layer_over(source: Path, out: Path, tmp: Path):
    """A new stage at `tmp` (a temporary for `out`), sublayering `source` by a path relative to `out`."""
    from pxr import Usd, UsdGeom

    if out.suffix not in (".usd", ".usda", ".usdc"):
        raise UsdInputError(f"{out}: a layer must be .usd, .usda or .usdc")
    layer_stage = Usd.Stage.CreateNew(str(tmp))
    relative = os.path.relpath(source.resolve(), out.resolve().parent)
    layer_stage.GetRootLayer().subLayerPaths.append(relative)
    composed = _open_stage(source)
    layer_stage.SetTimeCodesPerSecond(composed.GetTimeCodesPerSecond())
    layer_stage.SetFramesPerSecond(composed.GetFramesPerSecond())
    UsdGeom.SetStageUpAxis(layer_stage, UsdGeom.GetStageUpAxis(composed))
    UsdGeom.SetStageMetersPerUnit(layer_stage, UsdGeom.GetStageMetersPerUnit(composed))
    if composed.GetDefaultPrim():
        layer_stage.GetRootLayer().defaultPrim = composed.GetDefaultPrim().GetName()
    return layer_stage, composed


def write_shape_weights_layer(source: str | Path, out: str | Path, times: list[float], weights: np.ndarray) -> Path:
    """An override layer over `source` holding only blendShapeWeights at `times` (F,) (F, B)."""
    from pxr import Sdf, Vt

    source, out = Path(source), Path(out)
    weights = np.asarray(weights, dtype=np.float32)
    with replacing(out, expected_bytes=weights.nbytes) as tmp:
        layer_stage, composed = _new_layer_over(source, out, tmp)
        anim_path = _animation_path(composed, source)
        layer_stage.SetStartTimeCode(float(times[0]))
        layer_stage.SetEndTimeCode(float(times[-1]))
        attr = layer_stage.OverridePrim(anim_path).CreateAttribute("blendShapeWeights", Sdf.ValueTypeNames.FloatArray)
        for t, w in zip(times, weights):
            attr.Set(Vt.FloatArray.FromNumpy(w), float(t))
        save_layer(layer_stage.GetRootLayer(), out)
    return out


def write_animation_layer(source: str | Path, out: str | Path, rig: dict) -> Path:
    """A layer over `source` whose SkelAnimation holds `rig`'s joint motion (and blend-shape
    weights) over its frames, replacing the source's samples."""
    from pxr import Sdf, UsdSkel, Vt

    source, out = Path(source), Path(out)
    world = np.asarray(rig["joint_world"], dtype=np.float64)
    # Translations, rotations and scales: about 40 of the 128 bytes of a joint's world matrix.
    with replacing(out, expected_bytes=world.nbytes // 3) as tmp:
        layer_stage, composed = _new_layer_over(source, out, tmp)
        anim_path = _animation_path(composed, source)
        start = float(rig.get("start_frame", 0.0))
        layer_stage.SetStartTimeCode(start)
        layer_stage.SetEndTimeCode(start + len(world) - 1)
        over = layer_stage.OverridePrim(anim_path)
        translations = over.CreateAttribute("translations", Sdf.ValueTypeNames.Float3Array)
        rotations = over.CreateAttribute("rotations", Sdf.ValueTypeNames.QuatfArray)
        scales = over.CreateAttribute("scales", Sdf.ValueTypeNames.Half3Array)
        local = local_transforms(world, [int(p) for p in rig["parents"]])
        for f in range(len(world)):
            t, r, s = UsdSkel.DecomposeTransforms(_gf_matrices(local[f]))
            translations.Set(t, start + f)
            rotations.Set(r, start + f)
            scales.Set(s, start + f)
        if rig.get("blend_shape_weights") is not None:
            attr = over.CreateAttribute("blendShapeWeights", Sdf.ValueTypeNames.FloatArray)
            for f, w in enumerate(np.asarray(rig["blend_shape_weights"], dtype=np.float32)):
                attr.Set(Vt.FloatArray.FromNumpy(w), start + f)
        save_layer(layer_stage.GetRootLayer(), out)
    return out
