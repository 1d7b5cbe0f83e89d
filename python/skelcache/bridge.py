"""What the Rust core reaches through Python: rig stages, USD and Alembic point-cache writing,
override layers and validation, all through pxr (usd-core) and alembic3d.

`Bridge` is registered with the native module on import (skelcache/__init__.py); its methods take
and return the dicts described in skelcache/usd/__init__.py. pxr is imported only when a method
that needs it runs, so the package imports without usd-core."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np


class Bridge:
    def write_rig_stage(self, path: str, rig: dict) -> dict:
        from .usd.rig_stage import write_rig_stage_parts

        return write_rig_stage_parts(path, rig)

    def read_rig_stage(self, path: str, frames, blend_shapes: str = "always") -> dict:
        from .usd.rig_read import read_rig_stage

        return read_rig_stage(path, tuple(frames) if frames is not None else None, blend_shapes)

    def write_point_cache(self, path: str, animation: dict, confidence) -> None:
        suffix = Path(path).suffix.lower()
        conf = None if confidence is None else np.asarray(confidence, dtype=np.float64)
        if suffix == ".abc":
            from .alembic import write_alembic

            write_alembic(path, animation)
        else:
            from .usd.point_cache_write import write_point_cache_stage

            write_point_cache_stage(path, animation, confidence=conf)

    def write_shape_weights_layer(self, rig: str, out: str, times, weights) -> None:
        from .usd.layers import write_shape_weights_layer

        write_shape_weights_layer(rig, out, list(times), np.asarray(weights, dtype=np.float32))

    def write_animation_layer(self, rig: str, out: str, stage: dict) -> None:
        from .usd.layers import write_animation_layer

        write_animation_layer(rig, out, stage)

    def validate(self, path: str, as_json: bool) -> int:
        from .usd.validate import format_report, validate_stage

        report = validate_stage(path)
        if as_json:
            print(json.dumps(report.as_dict(), indent=2))
        else:
            print(format_report(report))
        sys.stdout.flush()
        return report.exit_code
