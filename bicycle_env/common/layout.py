"""Flat layouts generated from a tuple of names.

The compiled kernels keep their data in flat float64 arrays (a vehicle's parameters,
a record, the task constants, a block buffer). Each layout is declared once, as a
tuple of names, and :func:`index_of` turns it into a named tuple of offsets that
numba reads as compile-time constants: ``record[REC.cursor]``, ``buf[ROW.vx + j]``.
Adding a name is then a one-place change, and no index is counted by hand.
"""

from __future__ import annotations

from collections import namedtuple


def index_of(names: tuple[str, ...], typename: str, stride: int = 1, start: int = 0):
    """A named tuple whose field ``names[k]`` holds ``start + k * stride``."""
    if len(set(names)) != len(names):
        raise ValueError(f"{typename}: repeated names in {names}")
    return namedtuple(typename, names)(*range(start, start + stride * len(names), stride))
