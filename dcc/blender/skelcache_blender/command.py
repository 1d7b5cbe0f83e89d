"""The skelcache command line, as the add-on runs it: `export-model` on import (Blender's Python
has no pxr to read the model prim) and `bake` on an edit layer. The command is the console script
of a Python environment with skelcache and usd-core (the add-on's preferences, else `skelcache` on
PATH)."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import bpy


class CommandError(Exception):
    pass


def executable() -> str:
    package = __package__
    addon = bpy.context.preferences.addons.get(package)
    configured = addon.preferences.command if addon else ""
    command = configured or "skelcache"
    found = shutil.which(bpy.path.abspath(command))
    if not found:
        raise CommandError(f"the skelcache command {command!r} was not found: install skelcache with usd-core "
                           "(pip install skelcache[usd]) and set its path in the add-on's preferences")
    return found


def start(*args: str) -> subprocess.Popen:
    """Starts `skelcache --quiet ARGS... --json`; its report is its stdout."""
    return subprocess.Popen([executable(), "--quiet", *args, "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(process: subprocess.Popen) -> dict:
    """The report of a finished command, or its error line."""
    out, err = process.communicate()
    if process.returncode != 0:
        lines = [line for line in err.splitlines() if line.strip()]
        raise CommandError(lines[-1].removeprefix("skelcache: error: ") if lines else f"skelcache exited with {process.returncode}")
    try:
        return json.loads(out)
    except json.JSONDecodeError:
        raise CommandError(f"skelcache printed no report: {out[:200]!r}") from None


def run(*args: str) -> dict:
    return finish(start(*args))


def export_model(stage: Path, out: Path) -> dict:
    return run("export-model", str(stage), "-o", str(out))
