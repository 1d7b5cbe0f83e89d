"""Outputs appear whole or not at all (the Python side of src/formats/atomic.rs): the temporary is
tracked by the native module, so that a command stopped by a signal removes it, and renamed into
place under the same lock.

A writer that fails says why in the OS's words (issue 33): pxr reports a failed save with an empty
message or only returns False, and Alembic's C++ writer cannot report one at all (it runs in a
process of its own, skelcache.alembic). When a write into the temporary fails, the same folder is
written to with Python I/O, whose OSError carries the OS's reason (a full disk, a file size limit,
a quota, an I/O error), and that reason is the error; the temporary, and whatever the writer put
beside it under its name, is removed."""

from __future__ import annotations

import errno
import os
import re
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Optional

from . import _native

# How much a failed write is retried with Python I/O when the writer says nothing of its size,
# and at most.
PROBE_BYTES = 1 << 20
PROBE_LIMIT = 1 << 30


class WriteFailed(OSError):
    """A writer (pxr, Alembic) failed to write its temporary without saying why."""


def os_write_error(tmp: Path, nbytes: int) -> Optional[str]:
    """The OS's reason writing about `nbytes` more to `tmp` fails now, or None when it does not.
    A folder with less room than that is full; otherwise the bytes are appended to the writer's own
    temporary, where the writer put its own (the same file system, the same per-file size limit,
    quota), at most PROBE_LIMIT of them. The caller removes the temporary afterwards."""
    try:
        fs = os.statvfs(tmp.parent)
        room = (fs.f_bfree if os.geteuid() == 0 else fs.f_bavail) * fs.f_frsize
        if room < nbytes:
            return os.strerror(errno.ENOSPC)
    except (OSError, AttributeError):
        pass
    nbytes = min(nbytes, PROBE_LIMIT)
    chunk = bytes(min(max(nbytes, 1), 1 << 20))
    try:
        with open(tmp, "ab", buffering=0) as f:
            left = max(nbytes, 1)
            while left > 0:
                written = f.write(chunk[: min(left, len(chunk))])
                left -= written or 0
            os.fsync(f.fileno())  # a file system that allocates late (NFS, delayed allocation) says so here
    except OSError as e:
        return e.strerror or str(e)
    return None


def _remove_beside(tmp: Path) -> None:
    """Removes the temporary and the files a writer made beside it under its name (pxr saves
    through a temporary of its own, `.NAME.tmp-PID.XXXXXX`): ours, as the stem ends in our PID."""
    tmp.unlink(missing_ok=True)
    prefix = f"{tmp.stem}."
    try:
        entries = list(os.scandir(tmp.parent))
    except OSError:
        return
    for entry in entries:
        if entry.name.startswith(prefix):
            try:
                os.unlink(entry.path)
            except OSError:
                pass


def _described(e: BaseException) -> str:
    """The first thing an exception says: of pxr's "Error in 'F' at line N in file P : 'WHAT'", WHAT."""
    for line in str(e).splitlines():
        line = line.strip()
        if line:
            what = re.match(r"Error in '.*' at line \d+ in file .* : '(.*)'$", line)
            return what.group(1) if what else line
    return f"the writer failed ({type(e).__name__})"


def save_layer(layer, target: Path) -> None:
    """Saves a pxr layer, refusing a save that returns False (pxr's report of some failures)."""
    if not layer.Save():
        raise WriteFailed(f"{target}: the USD writer did not save it")


@contextmanager
def replacing(target: str | os.PathLike, expected_bytes: int = PROBE_BYTES) -> Iterator[Path]:
    """A temporary path beside `target` (same extension, which pxr and Alembic go by), renamed over
    `target` when the block succeeds and removed when it fails. A failure while the block writes
    (anything but skelcache's own refusals) is named by the OS's reason when a Python write of
    `expected_bytes` (about the output's size) beside it fails too: "No space left on device"."""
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
        try:
            yield tmp
        except Exception as e:
            if isinstance(e, _native.SkelcacheError) and not isinstance(e, OSError):
                raise  # a refusal of skelcache's own, not a failed write
            reason = os_write_error(tmp, expected_bytes)
            if reason is not None:
                raise OSError(f"{target}: {reason}") from None
            if type(e).__name__ == "ErrorException" and not str(e).split("\n", 1)[0].strip():
                # pxr's errors (Tf.ErrorException) start with a newline: the one line shown would be empty.
                raise OSError(f"{target}: {_described(e)}") from None
            raise
        _native.finish_temporary(str(tmp), str(target))
    except BaseException:
        _remove_beside(tmp)
        _native.finish_temporary(str(tmp))
        raise
