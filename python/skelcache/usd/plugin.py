"""Registration of skelcache's USD plugins (schemas/plugInfo.json): the codeless schema of the
detail-model prim, and skelcache's checks as UsdValidation validators (skelcache.usd.validators).

pxr reads plugin registrations once, before the first stage is opened (the schema) or the
UsdValidation registry is first used (the validators): a later registration silently does
nothing, so the package calls `register()` at import time."""

from __future__ import annotations

import os
from pathlib import Path

DETAIL_MODEL_TYPE = "SkelcacheDetailModel"
# The relationship by which a converted Mesh names the model that predicts its detail weights.
DETAIL_MODEL_LINK = "skelcache:detailModel"
# The Python plugin of the validators: the module pxr imports to load them, and the prefix of their
# names ("skelcache.usd.validators:SkeletonChecker").
VALIDATOR_PLUGIN = "skelcache.usd.validators"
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
    """Registers the plugins with pxr; True when the detail-model type is known afterwards."""
    global _registered
    if _registered:
        return True
    from pxr import Plug, Tf

    folder = schemas_dir()
    if folder is not None:
        Plug.Registry().RegisterPlugins(str(folder))
    _registered = not Tf.Type.FindByName("SkelcacheSchemaDetailModel").isUnknown
    return _registered
