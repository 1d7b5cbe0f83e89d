"""`skelcache export-model`: a rig stage's detail model as a file of its own, with what a DCC
needs to predict the stage's detail live from its own import of the stage. Blender's Python has
no pxr and its USD importer skips the model prim, so the Blender add-on (dcc/blender) runs this
once per import; everything per frame then happens in Blender through
`skelcache._native.DetailPredictor`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .._atomic import replacing
from .errors import UsdInputError
from .rig_read import read_rig_stage


def export_model(path: str | Path, out: str | Path) -> dict:
    """Writes the payload of the stage's detail model to `out` and returns the report: the model
    (type, history, vertex count), the joints in the model's order with their parents (-1 for a
    root) and bind transforms (row-major, column vectors, skeleton space), the detail blend shapes
    in the order the model predicts them (shape 0 first), the prims and the timing."""
    from pxr import UsdSkel

    path, out = Path(path), Path(out)
    # The reader's checks run on the prims it reads: a stage a bake refuses is refused here too.
    rig = read_rig_stage(path, None, "unless-model")
    model = rig["detail_model"]
    if not model or not model["payload"]:
        raise UsdInputError(f"{path}: {rig['mesh_path']} has no detail model (convert the point cache with skelcache convert)")
    from .point_cache import _open_stage

    stage = _open_stage(path)
    source = UsdSkel.BindingAPI(stage.GetPrimAtPath(rig["skeleton_path"])).GetAnimationSourceRel().GetTargets()
    times = rig["times"]
    report = {
        "stage": str(path),
        "output": str(out),
        "model_type": model["model_type"],
        "history": int(model["history"]),
        "vertex_count": int(model["vertex_count"]),
        "training_range": list(model["training_range"]),
        "joint_names": list(rig["joint_names"]),
        "joint_paths": list(rig["joint_paths"]),
        "parents": [int(p) for p in rig["parents"]],
        "bind_transforms": np.asarray(rig["bind_transforms"], dtype=np.float64).tolist(),
        "blend_shape_names": list(rig["blend_shape_names"]),
        "mesh_path": rig["mesh_path"],
        "skeleton_path": rig["skeleton_path"],
        "animation_path": str(source[0]) if source else None,
        "fps": rig["fps"],
        "start_frame": float(times[0]),
        "end_frame": float(times[-1]),
        "up_axis": rig["up_axis"],
        "meters_per_unit": rig["meters_per_unit"],
    }
    # Written last: nothing that can still fail comes after the file (the report goes to the
    # command line as JSON, which has no NaN).
    try:
        json.dumps(report, allow_nan=False)
    except ValueError:
        raise UsdInputError(f"{path}: the stage's timing or bind transforms hold NaN or infinity; skelcache validate names them") from None
    with replacing(out) as tmp:
        tmp.write_bytes(bytes(model["payload"]))
    return report
