"""One shot's work, in the process that runs it (`skelcache batch run MANIFEST --task I`): convert,
bake, validate through the flows, and the stamp that makes a finished shot skippable.

The stamp (`.<rig name>.skelcache-shot.json` beside the rig) records the shot's fingerprint: a
hash of skelcache's version, the shot's resolved options and the bytes of its input files. A shot
whose stamp matches and whose outputs all exist is done; anything else runs again. The stamp is
written last and atomically, so an interrupted shot never looks finished."""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path
from typing import Any

from .. import _native
from .._atomic import replacing
from .manifest import Shot


def fingerprint(shot: Shot) -> str:
    digest = hashlib.sha256()
    digest.update(_native.__version__.encode())
    digest.update(json.dumps(shot.options(), sort_keys=True).encode())
    for file in shot.inputs():
        digest.update(str(file).encode())
        paths = sorted(file.rglob("*")) if file.is_dir() else [file]
        for part in paths:
            if part.is_file():
                with open(part, "rb") as f:
                    for block in iter(lambda: f.read(1 << 20), b""):
                        digest.update(block)
    return digest.hexdigest()


def stamp_path(shot: Shot) -> Path:
    return shot.rig.with_name(f".{shot.rig.name}.skelcache-shot.json")


def finished(shot: Shot, print_: str | None = None) -> dict[str, Any] | None:
    """The recorded result of a shot that is done with these inputs and options, else None."""
    stamp = stamp_path(shot)
    try:
        record = json.loads(stamp.read_text())
    except (OSError, ValueError):
        return None
    if record.get("fingerprint") != (print_ or fingerprint(shot)) or not all(o.exists() for o in [*shot.outputs(), shot.report]):
        return None
    return record.get("result")


def run_shot(shot: Shot, print_: str) -> dict[str, Any]:
    """Runs the shot's steps (their inputs fingerprinted as `print_`); returns its result (status ok) or raises."""
    start = time.monotonic()
    for output in shot.outputs():
        output.parent.mkdir(parents=True, exist_ok=True)
    converted = _native.convert(shot.input, shot.rig, **shot.read, **shot.convert, report=shot.report)
    if shot.validate:
        from ..usd.validate import validate_stage

        report = validate_stage(shot.rig)
        if report.errors:
            first = report.errors[0]
            raise _native.SkelcacheError(f"{shot.rig}: validate: {first.prim}: {first.message} ({len(report.errors)} error(s))")
    baked = [_native.bake(shot.bake_stage or shot.rig, output, **shot.bake_options) for output in shot.bake_outputs]
    result = {
        "status": "ok",
        "seconds": round(time.monotonic() - start, 3),
        "outputs": [str(o) for o in shot.outputs()],
        "report": str(shot.report),
        "coarse_rmse_pct": converted["coarse"]["rmse_pct"],
        "hybrid_rmse_pct": converted["hybrid"]["rmse_pct"],
        "bones": converted["bones"],
        "low_confidence_frames": sum(len(b["low_confidence"]) for b in baked),
        # What convert and the bakes did not carry (a dropped attribute, meshes merged into one cache).
        "warnings": list(converted["warnings"]) + [w for b in baked for w in b.get("warnings", [])],
    }
    with replacing(stamp_path(shot)) as tmp:
        tmp.write_text(json.dumps({"fingerprint": print_, "shot": shot.name, "result": result}, indent=2))
    return result


def report_path(log_dir: Path, shot: Shot) -> Path:
    return log_dir / f"{shot.name}.result.json"


def write_result(log_dir: Path, shot: Shot, result: dict[str, Any]) -> None:
    log_dir.mkdir(parents=True, exist_ok=True)
    with replacing(report_path(log_dir, shot)) as tmp:
        tmp.write_text(json.dumps(result, indent=2))


