"""USD interchange through pxr: point-cache reading, rig-stage writing, validation.

`RigDict` is the rig as it crosses between the native core and pxr: built by
`src/python/bridge.rs::rig_stage_dict` for the writers, returned by `rig_read.read_rig_stage` and
read back by `rig_stage_from_dict`, which refuses a missing or mistyped key by name.
"""

from __future__ import annotations

from typing import Optional, TypedDict, Union

import numpy as np
import numpy.typing as npt


class DetailModelDict(TypedDict):
    """The detail-model prim's attributes (`skelcache:<camelCase>` on the prim)."""

    model_type: str  # "none" | "linear" | "gp" | "sgplvm"
    vertex_count: int
    basis_size: int  # detail blend shapes, shape 0 included
    weight_offset: list[float]  # per shape 1..k: coefficient = offset + scale * weight
    weight_scale: list[float]
    rotation_feature: str  # "expMap" | "quaternion" | "euler"
    history: int  # frames of rotations per feature vector
    residual_space: str  # "rest" | "world"
    training_range: tuple[float, float]
    training_rmse_pct: float
    payload: bytes  # the model file without its basis (the blend shapes are the basis)


class RigDict(TypedDict, total=False):
    """Matrices are 4x4 in the core's column-vector convention (translation in the last column)."""

    rest_positions: npt.NDArray[np.float64]  # (V, 3)
    face_vertex_counts: npt.NDArray[np.int32]
    face_vertex_indices: npt.NDArray[np.int32]
    joint_names: list[str]  # (J) unique across the skeleton
    joint_paths: list[str]  # (J) "root/spine/neck": the hierarchy as UsdSkel spells it
    parents: list[int]  # (J) -1 for roots, a parent before its children
    bind_transforms: npt.NDArray[np.float64]  # (J, 4, 4) world bind pose
    joint_world: npt.NDArray[np.float64]  # (F, J, 4, 4) world joint transforms per frame
    joint_indices: npt.NDArray[np.int32]  # (V, K)
    joint_weights: npt.NDArray[np.float32]  # (V, K)
    fps: float
    start_frame: float
    up_axis: str  # "Y" | "Z"
    meters_per_unit: Optional[float]
    skinning_method: str  # "linear" | "dualQuaternion"
    name: str
    # Shape 0 the mean detail. Sparse: B arrays (n_b, 3) of the offsets of the points in
    # blend_shape_point_indices (B int32 arrays (n_b,)); written also from one dense (B, V, 3)
    # array without point indices. Read back sparse.
    blend_shape_offsets: Optional[Union[list[npt.NDArray[np.float32]], npt.NDArray[np.float32]]]
    blend_shape_point_indices: Optional[list[npt.NDArray[np.int32]]]
    blend_shape_weights: Optional[npt.NDArray[np.float32]]  # (F, B); None when a model predicts them
    blend_shape_names: list[str]  # read back only
    detail_model: Optional[DetailModelDict]
    history_frames: int  # read back only: leading frames read as the model's look-back
    # (F) time code of every frame; None (written) for one per time code from start_frame.
    times: Optional[npt.NDArray[np.float64]]
    frames_per_second: Optional[float]  # playback rate, when the stage states one apart from fps
    # The meshes the points concatenate: [{"name": prim path, "first_vertex", "vertex_count"}];
    # empty for one mesh of no known path.
    pieces: list[dict]
    # The asset the meshes come from ({"file", "root"}: asset.py), or None.
    source: Optional[dict]
    mesh_path: str  # read back only: the first mesh
    skeleton_path: str  # read back only


from .errors import UsdInputError
from .plugin import register

register()

from .point_cache import read_point_cache  # noqa: E402
from .rig_stage import read_detail_model, write_rig_stage  # noqa: E402

__all__ = ["DetailModelDict", "RigDict", "UsdInputError", "read_point_cache", "write_rig_stage", "read_detail_model", "register"]
