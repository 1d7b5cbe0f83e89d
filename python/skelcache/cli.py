"""The ``skelcache`` console script: exactly the subcommands and flags of the Rust binary.

It registers the readers written in Python (Alembic; USD when available) and hands argv to the
native clap command line, so there is one command surface. Any failure is one line on stderr and
exit code 1, never a traceback.
"""

from __future__ import annotations

import sys
from typing import Optional, Sequence


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        from . import _native, _register_readers

        _register_readers()
        # Rust writes to the same file descriptors: let Python's buffered output go first.
        sys.stdout.flush()
        sys.stderr.flush()
        _hand_signals_to_native()
        return int(_native.run_cli(["skelcache", *args]))
    except KeyboardInterrupt:
        print("skelcache: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # never a traceback: one line naming what is wrong
        from ._terminal import shown

        text = str(e).strip().splitlines()
        print(f"skelcache: error: {shown(text[0]) if text else type(e).__name__}", file=sys.stderr)
        return 1


def _hand_signals_to_native() -> None:
    """The native command line takes SIGINT and SIGTERM over (src/cli/signals.rs, installed as
    run_cli starts). Python's own table is set back to the default first: at finalisation Python
    resets every signal it still handles to the default action, which would undo the native stop
    while the process ends (a stop then killed it, with no line, after the output was whole).
    Between the two a signal has its default action: nothing is written yet."""
    import signal

    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, signal.SIG_DFL)


if __name__ == "__main__":
    sys.exit(main())
