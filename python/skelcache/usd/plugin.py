"""Registration of skelcache's codeless USD schema (the detail-model prim).

pxr reads plugin registrations once, before the first stage is opened: a later registration
silently does nothing, so the package calls `register()` at import time."""

from __future__ import annotations

import os
from pathlib import Path

DETAIL_MODEL_TYPE = "SkelcacheDetailModel"
# The relationship by which a converted Mesh names the model that predicts its detail weights.
DETAIL_MODEL_LINK = "skelcache:detailModel"
_registered = False


def schemas_dir() -> Path | None:
    """The folder holding plugInfo.json: $SKELCACHE_SCHEMAS, else the project's schemas/."""
    env = os.environ.get("SKELCACHE_SCHEMAS")
    candidates = [Path(env)] if env else []
    candidates.append(Path(__file__).resolve().parents[3] / "schemas")
    for candidate in candidates:
        if (candidate / "plugInfo.json").is_file():
            return candidate
    return None


def register() -> bool:
    """Registers the schema plugin with pxr; True when the detail-model type is known afterwards."""
    global _registered
    if _registered:
        return True
    from pxr import Plug, Tf

    folder = schemas_dir()
    if folder is not None:
        Plug.Registry().RegisterPlugins(str(folder))
    _registered = not Tf.Type.FindByName("SkelcacheSchemaDetailModel").isUnknown
    return _registered
