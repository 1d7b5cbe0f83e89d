"""USD interchange through pxr: point-cache reading, rig-stage writing, validation.

A rig dict (what the native core hands over) has the keys
  rest_positions (V,3), face_vertex_counts, face_vertex_indices,
  joint_names (J), parents (J, -1 for roots), bind_transforms (J,4,4) and joint_world (F,J,4,4) as
  world-space matrices in column-vector convention, joint_indices / joint_weights (V,K),
  fps, start_frame, up_axis ("Y"/"Z"), meters_per_unit, skinning_method ("linear"/"dualQuaternion"),
  optionally blend_shape_offsets (B,V,3) and blend_shape_weights (F,B) for the detail basis (read
  back with blend_shape_names; by name only when read with blend_shapes="unless-model" from a stage
  whose model predicts them), and
  detail_model (a dict: model_type, vertex_count, basis_size, rotation_feature, history,
  residual_space, training_range, training_rmse_pct, payload: the model file's bytes).
"""

from .errors import UsdInputError
from .plugin import register

register()

from .point_cache import read_point_cache  # noqa: E402
from .rig_stage import read_detail_model, write_rig_stage  # noqa: E402

__all__ = ["UsdInputError", "read_point_cache", "write_rig_stage", "read_detail_model", "register"]
