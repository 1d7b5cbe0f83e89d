"""The exception every USD path raises for bad input: one clear line naming the file or prim."""


class UsdInputError(ValueError):
    pass
