"""skelcache's stage checks as UsdValidation validators, for pipelines that run UsdValidation on
every stage: the Python plugin `skelcache.usd.validators` that plugins/validators/plugInfo.json
declares (apart from the schema's plugin: plugin.py says why).

pxr imports this module when a validator of the plugin is first asked for
(`UsdValidation.ValidationRegistry().GetOrLoadAllValidators()`, `GetOrLoadValidatorByName`), once
that folder is a plugin path (`import skelcache` registers it; a pipeline whose Python can import
skelcache may also put it on PXR_PLUGINPATH_NAME) before the registry is first used. Each
validator runs one of `validate.PRIM_CHECKS`, the checks of `skelcache validate` and of the
rig-stage reader, and reports each problem as a ValidationError named by its check, on its prim,
with its fix in the message.
"""

from __future__ import annotations

from pxr import Sdf, UsdValidation

from .plugin import VALIDATOR_PLUGIN
from .validate import PRIM_CHECKS, Problem


def _validation_error(stage, problem: Problem):
    kind = UsdValidation.ValidationErrorType.Error if problem.severity == "error" else UsdValidation.ValidationErrorType.Warn
    site = UsdValidation.ValidationErrorSite(stage, Sdf.Path(problem.prim))
    return UsdValidation.ValidationError(problem.check, kind, [site], f"{problem.message} (fix: {problem.fix})")


def _prim_task(check):
    def task(prim, time_range):
        # UsdValidation turns an exception into a Tf error and no ValidationError, which a pipeline
        # would read as a pass: a check that fails says so on the prim instead.
        try:
            problems = check(prim)
        except Exception as e:  # noqa: BLE001 - reported, never swallowed
            problems = [Problem(str(prim.GetPath()), "check-failed", f"{check.__name__} failed: {type(e).__name__}: {e}", "report this to skelcache")]
        return [_validation_error(prim.GetStage(), p) for p in problems]

    return task


_registry = UsdValidation.ValidationRegistry()
for _name, _check in PRIM_CHECKS.items():
    _registry.RegisterPluginPrimValidator(f"{VALIDATOR_PLUGIN}:{_name}", _prim_task(_check))
