"""The exception every USD path raises for bad input: one clear line naming the file or prim."""

from .._native import SkelcacheError


class UsdInputError(SkelcacheError):
    pass
