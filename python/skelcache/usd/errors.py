"""The exception every USD path raises for bad input: one clear line naming the file or prim."""

from .._native import SkelcacheError


class UsdInputError(SkelcacheError):
    pass


def pxr_reason(error: Exception) -> str:
    """The message of a pxr Tf error without its C++ frames: each error's quoted text, the first
    (the parser's `file:line:column: what`) first."""
    import re

    text = str(error)
    reasons = re.findall(r"in file \S+ : '(.*?)'\s*(?=\n\s*Error in |\Z)", text, flags=re.S)
    return "; ".join(r.strip() for r in reasons) if reasons else text.strip().splitlines()[-1] if text.strip() else type(error).__name__
