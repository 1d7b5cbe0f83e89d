"""Registration of skelcache's two USD plugins, shipped inside the package (plugins/):

- plugins/schema: the codeless schema of the detail-model prim (a resource plugin: plugInfo.json,
  generatedSchema.usda). Safe in any pxr, with or without skelcache: this is the folder a DCC,
  usdview or a CI job puts on PXR_PLUGINPATH_NAME.
- plugins/validators: skelcache's checks as UsdValidation validators, a Python plugin pxr loads by
  importing skelcache.usd.validators. Apart from the schema so that a pxr that cannot import
  skelcache never sees it: with both in one plugInfo.json, such a pxr's
  `GetOrLoadAllValidators()` raised and aborted every stage's validation, not only ours.

pxr reads plugin registrations once, before the first stage is opened (the schema) or the
UsdValidation registry is first used (the validators): a later registration silently does
nothing, so `import skelcache` calls `register()`."""

from __future__ import annotations

import os
from pathlib import Path

DETAIL_MODEL_TYPE = "SkelcacheDetailModel"
# The relationship by which a converted Mesh names the model that predicts its detail weights.
DETAIL_MODEL_LINK = "skelcache:detailModel"
# The Python plugin of the validators: the module pxr imports to load them, and the prefix of their
# names ("skelcache.usd.validators:SkeletonChecker").
VALIDATOR_PLUGIN = "skelcache.usd.validators"
# The same folders in a checkout (python/ is the package source) and in an installed wheel.
PLUGINS = Path(__file__).resolve().parent / "plugins"
SCHEMA_DIR = PLUGINS / "schema"
VALIDATORS_DIR = PLUGINS / "validators"
_registered = False


def schemas_dir() -> Path | None:
    """The folder holding the schema's plugInfo.json: $SKELCACHE_SCHEMAS (a schema of one's own
    build), else the one shipped in the package."""
    env = os.environ.get("SKELCACHE_SCHEMAS")
    for candidate in ([Path(env)] if env else []) + [SCHEMA_DIR]:
        if (candidate / "plugInfo.json").is_file():
            return candidate
    return None


def register() -> bool:
    """Registers the schema and the validators with pxr; True when the detail-model type is known
    afterwards (False also when pxr is not installed)."""
    global _registered
    if _registered:
        return True
    try:
        from pxr import Plug, Tf
    except ImportError:  # an installation without usd-core: the USD commands say so when run
        return False
    folders = [str(folder) for folder in (schemas_dir(), VALIDATORS_DIR) if folder is not None and (folder / "plugInfo.json").is_file()]
    Plug.Registry().RegisterPlugins(folders)
    _registered = not Tf.Type.FindByName("SkelcacheSchemaDetailModel").isUnknown
    return _registered

