"""Outputs appear whole or not at all (the Python side of src/formats/atomic.rs): the temporary is
tracked by the native module, so that a command stopped by a signal removes it, and renamed into
place under the same lock."""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from . import _native


@contextmanager
def replacing(target: str | os.PathLike) -> Iterator[Path]:
    """A temporary path beside `target` (same extension, which pxr and Alembic go by), renamed over
    `target` when the block succeeds and removed when it fails."""
    target = Path(target)
    tmp = target.with_name(f".{target.stem}.tmp-{os.getpid()}{target.suffix}")
    if not target.parent.is_dir():
        raise OSError(f"cannot write {target}: the folder {target.parent} does not exist")
    _native.track_temporary(str(tmp))
    try:
        # Made here, so that a folder we cannot write to is named as such (pxr's save says nothing).
        try:
            open(tmp, "wb").close()
        except OSError as e:
            raise OSError(f"cannot write {target}: {e.strerror}") from None
        yield tmp
        _native.finish_temporary(str(tmp), str(target))
    except BaseException:
        tmp.unlink(missing_ok=True)
        _native.finish_temporary(str(tmp))
        raise
