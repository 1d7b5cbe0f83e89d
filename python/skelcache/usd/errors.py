"""The exception every USD path raises for bad input: one clear line naming the file or prim, and
pxr's reason for it."""

from .._native import SkelcacheError


class UsdInputError(SkelcacheError):
    pass


def pxr_reason(error: Exception) -> str:
    """What pxr says went wrong: the first line of the first of its errors (the cause, with the
    line and column of a syntax error; the last one is only "Failed to open layer"), "" when it
    says nothing. pxr quotes the bytes of a corrupt file, and a quote that is not UTF-8 cannot be
    decoded (str() of the whole exception fails): such an error is passed over, and said to be."""
    undecodable = False
    for each in getattr(error, "args", ()):
        try:
            text = str(getattr(each, "commentary", each))
        except UnicodeDecodeError:
            undecodable = True
            continue
        line = text.strip().split("\n")[0].strip()
        if line:
            return f"{line} (an earlier message of pxr's quotes bytes that are not UTF-8)" if undecodable else line
    return "pxr's message quotes bytes of the file that are not UTF-8" if undecodable else ""
