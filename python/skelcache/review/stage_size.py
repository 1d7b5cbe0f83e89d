"""A rig stage's size per part, measured from the stage as composed: the bytes of every numeric
array value (defaults and time samples) by the part of the rig it belongs to, the parts `convert`
reports (`stage_bytes`), and the files on disk."""

from __future__ import annotations

import os

PARTS = ("skeleton_animation", "mesh_weights", "blend_shapes", "model")
# Bytes of one element of the array types a rig stage holds (by the element's type name): the
# values' size is their count times this, without copying them out of pxr.
ELEMENT_BYTES = {
    "uchar": 1, "half": 2, "int": 4, "float": 4, "double": 8, "int2": 8, "float2": 8, "texCoord2f": 8, "half3": 6,
    "int3": 12, "float3": 12, "point3f": 12, "vector3f": 12, "normal3f": 12, "color3f": 12, "double2": 16, "double3": 24,
    "quath": 8, "quatf": 16, "quatd": 32, "matrix4d": 128,
}


def _part_of(prim, attribute_name: str) -> str | None:
    kind = prim.GetTypeName()
    if kind == "SkelAnimation":
        return "blend_shapes" if attribute_name == "blendShapeWeights" else "skeleton_animation"
    if kind == "Skeleton":
        return "skeleton_animation"
    if kind == "BlendShape":
        return "blend_shapes"
    if kind == "Mesh":
        return "mesh_weights"
    if attribute_name.startswith("skelcache:"):
        return "model"
    return None


def _value_bytes(value, element: int) -> int:
    return 0 if value is None else element * len(value)


def stage_part_bytes(path: str) -> dict[str, int]:
    """{part: bytes} for the parts above, and `stage`: the bytes of the files the stage composes."""
    from pxr import Usd, UsdUtils, Sdf

    stage = Usd.Stage.Open(str(path), Usd.Stage.LoadAll)
    parts = dict.fromkeys(PARTS, 0)
    for prim in stage.Traverse():
        for attribute in prim.GetAttributes():
            part = _part_of(prim, attribute.GetName())
            kind = attribute.GetTypeName()
            element = ELEMENT_BYTES.get(str(kind.scalarType), 0) if kind.isArray else 0
            if part is None or element == 0:
                continue
            samples = attribute.GetTimeSamples()
            if attribute.HasAuthoredValue() and not samples:
                parts[part] += _value_bytes(attribute.Get(), element)
            for time in samples:
                parts[part] += _value_bytes(attribute.Get(time), element)
    layers, assets, _unresolved = UsdUtils.ComputeAllDependencies(Sdf.AssetPath(str(path)))
    files = {layer.realPath for layer in layers if layer.realPath} | {a for a in assets if a}
    parts["stage"] = sum(os.path.getsize(f) for f in files if os.path.isfile(f))
    return parts
