"""Text for a terminal: names read from input files can hold control characters (ESC starts an
escape sequence, CR rewrites the line, a newline forges a line of our own), so every line the
command line prints shows them escaped, as the Rust side does (src/cli/terminal.rs)."""

from __future__ import annotations

import re

_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f]")


def shown(text: str) -> str:
    """`text` with each control character written as \\u{..}."""
    return _CONTROL.sub(lambda m: "\\u{%x}" % ord(m.group()), text)
