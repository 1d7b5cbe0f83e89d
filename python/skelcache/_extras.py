"""The optional parts of skelcache (pyproject.toml's extras) and the one line a missing one gives.

A plain ``pip install skelcache`` reads and writes USD (usd-core is a dependency). Alembic, batch
manifests, the Ray engine and the review report's plots need packages of their own, installed by
naming the extra; without one, the command that needs it stops with one line saying which
(``skelcache: error: reading shot.abc needs the 'alembic' extra: pip install 'skelcache[alembic]'``),
never an internal error or a traceback."""

from __future__ import annotations

import functools
import importlib
from contextlib import contextmanager
from types import ModuleType
from typing import Callable, Iterator, TypeVar

from ._native import SkelcacheError

# The top-level module each extra brings, keyed by import name: alembic3d ships imath beside it,
# matplotlib brings Pillow (PIL). pxr is not an extra (usd-core is a dependency), but a pipeline
# environment installed with --no-deps may lack it.
EXTRA_OF_MODULE = {
    "alembic3d": "alembic",
    "imath": "alembic",
    "jsonschema": "batch",
    "ray": "ray",
    "matplotlib": "report",
    "PIL": "report",
}
USD_MODULE = "pxr"

T = TypeVar("T")


class MissingExtra(SkelcacheError):
    """A package of an extra (or usd-core) is not installed; the message says how to install it."""


def install_hint(module: str) -> str | None:
    """`the 'alembic' extra: pip install 'skelcache[alembic]'` for a module of an extra, None for
    a module skelcache does not know as optional."""
    root = module.split(".")[0]
    if root == USD_MODULE:
        return "usd-core (a dependency of skelcache, missing here): pip install usd-core"
    extra = EXTRA_OF_MODULE.get(root)
    return None if extra is None else f"the '{extra}' extra: pip install 'skelcache[{extra}]'"


def missing(doing: str, error: ImportError) -> MissingExtra | None:
    """The error to raise for `error` met while `doing` ("reading shot.abc"), or None when the
    module that failed is not an optional one (then the ImportError is a fault to report)."""
    hint = install_hint(error.name or "")
    return None if hint is None else MissingExtra(f"{doing} needs {hint}")


@contextmanager
def explained(doing: str) -> Iterator[None]:
    """Turns a missing optional module met inside the block into the one-line MissingExtra."""
    try:
        yield
    except ImportError as e:
        error = missing(doing, e)
        if error is None:
            raise
        raise error from None


def require(module: str, doing: str) -> ModuleType:
    """Imports `module` (one of an extra's), or raises the one-line MissingExtra for `doing`."""
    with explained(doing):
        return importlib.import_module(module)


def explaining(describe: Callable[..., str]) -> Callable[[Callable[..., T]], Callable[..., T]]:
    """Decorates a function so that a missing optional module is said as `describe(*args)` needing
    its extra (`describe` gets the function's arguments)."""

    def decorate(function: Callable[..., T]) -> Callable[..., T]:
        @functools.wraps(function)
        def wrapped(*args, **kwargs) -> T:
            with explained(describe(*args, **kwargs)):
                return function(*args, **kwargs)

        return wrapped

    return decorate
