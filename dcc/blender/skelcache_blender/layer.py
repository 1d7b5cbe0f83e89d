"""The edited action as a USD override layer over the rig stage, the layer a DCC writes: it
sublayers the stage and overrides the SkelAnimation's translations, rotations and scales on every
frame of the action, at the scene's frame rate; a bone moved or lengthened in edit mode shows in the
translations (pose.py). Written as usda text: Blender's Python has no pxr. `skelcache bake` and
`resolve` read it as they read any edit layer."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .pose import action_frames, action_of


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def stage_of(armature) -> Path:
    """The rig stage the armature was imported from, refused with the way out when it moved."""
    stage = Path(bpy_abspath(armature.skelcache_stage))
    if not stage.is_file():
        raise ValueError(f"{armature.name}: its rig stage {stage} is not there any more (moved or deleted): "
                         "set the stage's new place in the armature's skelcache panel")
    return stage


def bpy_abspath(path: str) -> str:
    import bpy

    return bpy.path.abspath(path)


def decompose(local: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(J, 4, 4) transforms as UsdSkel's translations, rotations (w, x, y, z) and scales."""
    translation = local[:, :3, 3]
    linear = local[:, :3, :3]
    scale = np.linalg.norm(linear, axis=1)
    rotation = linear / scale[:, None, :]
    # A mirrored frame keeps a rotation: the flip goes into the scale.
    flip = np.linalg.det(rotation) < 0
    scale[flip, 0] *= -1
    rotation[flip, :, 0] *= -1
    return translation, np.array([_quaternion(r) for r in rotation]), scale


def _quaternion(r: np.ndarray) -> np.ndarray:
    """(w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method: the largest term first)."""
    trace = np.trace(r)
    terms = [trace, r[0, 0], r[1, 1], r[2, 2]]
    k = int(np.argmax(terms))
    if k == 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif k == 1:
        s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif k == 2:
        s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def _vectors(values: np.ndarray) -> str:
    # 9 significant digits give a float32 back exactly.
    return "[" + ", ".join("(" + ", ".join(f"{float(x):.9g}" for x in row) + ")" for row in values) + "]"


def _samples(name: str, kind: str, frames: list[int], per_frame: list[np.ndarray], indent: str) -> str:
    lines = [f"{indent}{kind}[] {name}.timeSamples = {{"]
    lines += [f"{indent}    {f}: {_vectors(v)}," for f, v in zip(frames, per_frame)]
    lines.append(f"{indent}}}")
    return "\n".join(lines)


def edit_frames(armature, scene) -> tuple[list[int], float]:
    """The frames of the armature's action and the scene's rate."""
    action, _ = action_of(armature)
    if action is None:
        raise ValueError(f"{armature.name}: no action to write (key the pose first)")
    start, end = action_frames(action)
    if end < start:
        raise ValueError(f"{armature.name}: the action {action.name} holds no whole frame")
    return list(range(start, end + 1)), scene.render.fps / scene.render.fps_base



def usda_asset_path(path: str) -> str:
    """`path` as a usda asset path: @path@, or @@@path@@@ when it holds an '@' (inside which only
    "@@@" needs escaping, as \\@@@)."""
    if "@" not in path:
        return f"@{path}@"
    return "@@@" + path.replace("@@@", "\\@@@") + "@@@"


def layer_text(armature, scene, layer_path: Path, progress=None) -> str:
    from .live import rig_link

    if armature.data.pose_position == "REST":
        raise ValueError(f"{armature.name} is in Rest Position: switch the armature to Pose Position to write its animation")
    info = armature["skelcache"]
    stage = stage_of(armature)
    if _same_file(stage, layer_path):
        raise ValueError(f"{layer_path}: that is the rig stage itself; write the edit layer beside it")
    frames, fps = edit_frames(armature, scene)
    link = rig_link(armature)
    _, channels = action_of(armature)
    translations, rotations, scales = [], [], []
    for i, frame in enumerate(frames):
        t, r, s = decompose(link.local_transforms(armature, link.basis(armature.pose.bones, channels, frame)))
        translations.append(t)
        rotations.append(r)
        scales.append(s)
        if progress is not None:
            progress(i + 1, len(frames))
    sublayer = os.path.relpath(stage, layer_path.parent).replace(os.sep, "/")
    sublayer = sublayer if sublayer.startswith(".") else f"./{sublayer}"
    prims = [p for p in str(info["animation_path"]).split("/") if p]
    header = [
        "#usda 1.0",
        "(",
        f'    defaultPrim = "{prims[0]}"',
        f"    startTimeCode = {frames[0]}",
        f"    endTimeCode = {frames[-1]}",
        f"    timeCodesPerSecond = {fps:.17g}",
        f"    framesPerSecond = {fps:.17g}",
        f'    upAxis = "{info["up_axis"]}"',
        f"    metersPerUnit = {float(info['meters_per_unit']):.17g}",
        f"    subLayers = [{usda_asset_path(sublayer)}]",
        ")",
        "",
    ]
    body, indent = [], ""
    for prim in prims:
        body.append(f'{indent}over "{prim}"')
        body.append(f"{indent}{{")
        indent += "    "
    body.append(_samples("translations", "float3", frames, translations, indent))
    body.append(_samples("rotations", "quatf", frames, rotations, indent))
    body.append(_samples("scales", "half3", frames, scales, indent))
    for _ in prims:
        indent = indent[:-4]
        body.append(f"{indent}}}")
    return "\n".join(header + body) + "\n"


def write_edit_layer(armature, scene, layer_path: str | os.PathLike, progress=None) -> Path:
    """Writes the layer atomically (whole or not at all, never over the stage); returns its path."""
    from skelcache._atomic import replacing

    layer_path = Path(layer_path).absolute()
    if layer_path.suffix != ".usda":
        raise ValueError(f"{layer_path}: the edit layer is written as text, give a .usda path")
    text = layer_text(armature, scene, layer_path, progress)
    with replacing(layer_path) as tmp:
        tmp.write_text(text)
    return layer_path
