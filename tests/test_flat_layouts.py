"""common.layout: the flat layouts' offsets, in Python and as compile-time constants
in compiled code (their own numba type, not a tuple of ints)."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from numba.core.errors import TypingError

from bicycle_env.common.layout import Layout, LayoutType, index_of
from bicycle_env.core.block import BLOCK_SIZE, ROW

ABC = index_of(("a", "b", "c"), "AbcIndex", stride=4, start=2)


def test_offsets_follow_start_and_stride():
    assert (ABC.a, ABC.b, ABC.c) == (2, 6, 10)
    assert list(ABC) == [2, 6, 10]
    assert len(ABC) == 3
    assert ABC._fields == ("a", "b", "c")
    assert repr(ABC) == "AbcIndex(a=2, b=6, c=10)"
    # The block rows: one row of BLOCK_SIZE slots a name, in the order of the names.
    assert ROW.vy - ROW.vx == BLOCK_SIZE


def test_a_layout_is_read_only():
    with pytest.raises(AttributeError, match="read-only"):
        ABC.a = 3
    with pytest.raises(AttributeError, match="read-only"):
        del ABC.b
    assert ABC.a == 2


@pytest.mark.parametrize("names, message", [
    (("a", "b", "a"), "repeated"),
    (("a", "_fields"), "leading underscore"),
    (("a", "not a name"), "identifiers"),
    (("a", "class"), "keywords"),
])
def test_bad_names_are_refused_naming_them(names, message):
    with pytest.raises(ValueError, match=message):
        index_of(names, "BadIndex")


def test_compiled_code_reads_the_offsets_as_integers():
    @numba.njit
    def second_slot_of_b(buf):
        return buf[ABC.b + 1], ABC.c - ABC.a

    buf = np.arange(12.0)
    value, span = second_slot_of_b(buf)
    assert value == 7.0 and span == 8
    assert isinstance(numba.typeof(ABC), LayoutType) and isinstance(ABC, Layout)
    # The fields type as intp, as a named tuple's int fields do, so a kernel's types
    # (and its specialisations) are what they were.
    assert second_slot_of_b.nopython_signatures[0].return_type == numba.types.Tuple(
        (numba.types.float64, numba.types.intp))


def test_an_unknown_field_fails_to_compile():
    @numba.njit
    def read_missing(buf):
        return buf[ABC.d]

    with pytest.raises(TypingError, match=r"attribute 'd'"):
        read_missing(np.zeros(12))


def test_a_parallel_loop_reads_a_layout():
    # numba's parfor array analysis takes a global tuple of ints for an array shape;
    # a layout is not a tuple, so a prange body may read one.
    @numba.njit(parallel=True)
    def fill_rows(buf, m):
        for j in numba.prange(m):
            buf[ROW.vx + j] = j
            buf[ROW.vy + j] = 2.0 * j

    buf = np.zeros(ROW.vy + BLOCK_SIZE)
    fill_rows(buf, 4)
    assert list(buf[ROW.vx:ROW.vx + 4]) == [0, 1, 2, 3]
    assert list(buf[ROW.vy:ROW.vy + 4]) == [0, 2, 4, 6]
