"""What the Rust core reaches through Python: rig stages, USD and Alembic point-cache writing,
override layers and validation, all through pxr (usd-core) and alembic3d.

`Bridge` is registered with the native module on import (skelcache/__init__.py); its methods take
and return the dicts described in skelcache/usd/__init__.py. pxr is imported only when a method
that needs it runs, so the package imports without usd-core."""

from __future__ import annotations

import functools
import json
import sys
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ._extras import explained
from ._terminal import shown


@contextmanager
def pxr_diagnostics():
    """pxr's warnings as skelcache's: collected while a bridge call runs (pxr would print each as
    lines of its own), then one `skelcache: warning: pxr: ...` line per distinct message when the
    call succeeds. A failing call's error says what is wrong; its warnings are dropped."""
    try:
        from pxr import UsdUtils
    except ImportError:  # an Alembic-only installation
        yield
        return
    delegate = UsdUtils.CoalescingDiagnosticDelegate()
    yield
    messages = list(dict.fromkeys(m for m in map(_commentary, delegate.TakeUncoalescedDiagnostics()) if m))
    for message in messages[:5]:
        print(f"skelcache: warning: pxr: {shown(message)}", file=sys.stderr)
    if len(messages) > 5:
        print(f"skelcache: warning: pxr: and {len(messages) - 5} more", file=sys.stderr)
    sys.stderr.flush()


def _commentary(diagnostic) -> str:
    """A diagnostic's text; pxr can cut a multi-byte character in two when it quotes one (an
    ill-formed path's "at character 1"), and such text cannot be decoded."""
    try:
        return diagnostic.commentary.strip()
    except UnicodeDecodeError:
        return "a message that quotes bytes that are not UTF-8"


def _bridged(describe):
    """A Bridge method: pxr's warnings collected (pxr_diagnostics), and a missing optional package
    said as one line naming its extra (`describe(*args)` is what the call was doing: "writing
    rig.usdc")."""

    def decorate(method):
        @functools.wraps(method)
        def wrapped(self, *args, **kwargs):
            with explained(describe(*args)), pxr_diagnostics():
                return method(self, *args, **kwargs)

        return wrapped

    return decorate


def _reading(path, *_):
    return f"reading {path}"


def _writing(path, *_):
    return f"writing {path}"


def _writing_second(_first, path, *_):
    return f"writing {path}"


class Bridge:
    @_bridged(_writing)
    def write_rig_stage(self, path: str, rig: dict) -> dict:
        from .usd.rig_stage import write_rig_stage_parts

        return write_rig_stage_parts(path, rig)

    @_bridged(_reading)
    def read_rig_stage(self, path: str, frames, blend_shapes: str = "always") -> dict:
        from .usd.rig_read import read_rig_stage

        return read_rig_stage(path, tuple(frames) if frames is not None else None, blend_shapes)

    @_bridged(_reading)
    def composed_files(self, path: str) -> list:
        from .usd.layers import composed_files

        return composed_files(path)

    @_bridged(_writing)
    def write_point_cache(self, path: str, animation: dict, confidence, over: bool = False) -> None:
        suffix = Path(path).suffix.lower()
        conf = None if confidence is None else np.asarray(confidence, dtype=np.float64)
        if suffix == ".abc":
            from .alembic import write_alembic

            write_alembic(path, animation)
        else:
            from .usd.point_cache_write import write_point_cache_stage

            write_point_cache_stage(path, animation, confidence=conf, over=over)

    @_bridged(_writing_second)
    def write_shape_weights_layer(self, rig: str, out: str, times, weights) -> None:
        from .usd.layers import write_shape_weights_layer

        write_shape_weights_layer(rig, out, list(times), np.asarray(weights, dtype=np.float32))

    @_bridged(_writing_second)
    def write_animation_layer(self, rig: str, out: str, stage: dict) -> None:
        from .usd.layers import write_animation_layer

        write_animation_layer(rig, out, stage)

    @_bridged(lambda *_: "running a batch")
    def batch(self, request_json: str) -> int:
        from .batch import main

        sys.stdout.flush()
        code = main(json.loads(request_json))
        sys.stdout.flush()
        sys.stderr.flush()
        return code

    @_bridged(_writing_second)
    def export_model(self, path: str, out: str) -> str:
        from .usd.model_export import export_model

        return json.dumps(export_model(path, out))

    @_bridged(lambda output, *_: f"writing the report {output}")
    def write_report(self, output: str, png_dir, stage: str, document_json: str, blobs: dict) -> list:
        from .review import write_report

        return write_report(output, png_dir, stage, document_json, blobs)

    @_bridged(lambda path, *_: f"validating {path}")
    def validate(self, path: str, as_json: bool) -> int:
        from .usd.validate import format_report, validate_stage

        report = validate_stage(path)
        if as_json:
            print(json.dumps(report.as_dict(), indent=2))
        else:
            print("\n".join(shown(line) for line in format_report(report).splitlines()))
        sys.stdout.flush()
        return report.exit_code
