"""Helpers the Python benches share: which skelcache they run, and which native build it loads."""

from __future__ import annotations

import os
import shutil
import sys
import time


def native_build():
    """(path, mtime) of the skelcache native module this Python would load, to notice a rebuild mid-run."""
    import importlib.util

    try:
        spec = importlib.util.find_spec("skelcache._native")
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin:
        return None
    st = os.stat(spec.origin)
    return spec.origin, time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(st.st_mtime)) + " UTC"


def find_skelcache(given):
    """The console script to run: `given`, else the one beside this Python, else the one on PATH."""
    if given:
        return given
    beside = os.path.join(os.path.dirname(os.path.abspath(sys.executable)), "skelcache")
    return beside if os.path.exists(beside) else (shutil.which("skelcache") or "skelcache")
