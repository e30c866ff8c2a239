"""Flat layouts generated from a tuple of names.

The compiled kernels keep their data in flat float64 arrays (a vehicle's parameters,
a record, the task constants, a block buffer). Each layout is declared once, as a
tuple of names, and :func:`index_of` turns it into a :class:`Layout` of offsets that
numba reads as compile-time constants: ``record[REC.cursor]``, ``buf[ROW.vx + j]``.
Adding a name is then a one-place change, and no index is counted by hand.

In compiled code a layout has a type of its own, :class:`LayoutType`, whose fields
lower to integer constants and which holds no data. numba would type a named tuple as a
tuple of ints and build the whole tuple (a hundred fields for the block rows) as a
constant at every use, with a reference-count walk over its fields, which made each
``buf[ROW.vx + j]`` costly to compile (docs/performance.md, "Cold compile").
"""

from __future__ import annotations

import keyword

from numba.core import types
from numba.core.imputils import lower_constant
from numba.core.typing.templates import AttributeTemplate
from numba.extending import infer_getattr, lower_getattr_generic, models, register_model, typeof_impl


class LayoutType(types.Dummy):
    """numba's type of a layout made by :func:`index_of`: field ``name`` types as an
    intp, as the named tuple's field would, and lowers to its offset as a constant. A
    layout is a global of the kernels, never an argument (it has no unboxing)."""

    def __init__(self, typename: str, offsets: tuple[tuple[str, int], ...]):
        self.offsets = offsets
        self._offset_of = dict(offsets)
        super().__init__(name=f"Layout[{typename}]")

    @property
    def key(self):
        return self.name, self.offsets

    def offset_of(self, name: str) -> int | None:
        return self._offset_of.get(name)


register_model(LayoutType)(models.OpaqueModel)


@lower_constant(LayoutType)
def _layout_constant(context, builder, ty, pyval):
    return context.get_dummy_value()


@infer_getattr
class _LayoutAttributes(AttributeTemplate):
    key = LayoutType

    def generic_resolve(self, layout, attr):
        offset = layout.offset_of(attr)
        return None if offset is None else types.intp


@lower_getattr_generic(LayoutType)
def _layout_field(context, builder, ty, value, attr):
    return context.get_constant(types.intp, ty.offset_of(attr))


class Layout:
    """Named offsets into a flat array, made by :func:`index_of`: read-only integer
    attributes, iterated (and ``len``) in the order of the names, ``_fields`` the
    names, as a named tuple has them; no indexing, ``_asdict`` or equality, which no
    caller needs. Not a tuple: numba's parallel array analysis takes any global tuple
    of ints for an array shape."""

    def __init__(self, typename: str, names: tuple[str, ...], offsets: tuple[int, ...]):
        for name, offset in zip(names, offsets):
            object.__setattr__(self, name, offset)
        object.__setattr__(self, "_fields", tuple(names))
        object.__setattr__(self, "_typename", typename)
        object.__setattr__(self, "_numba_type", LayoutType(typename, tuple(zip(names, offsets))))

    def __setattr__(self, name, value):
        raise AttributeError(f"{self._typename} is read-only")

    def __delattr__(self, name):
        raise AttributeError(f"{self._typename} is read-only")

    def __iter__(self):
        return (getattr(self, name) for name in self._fields)

    def __len__(self) -> int:
        return len(self._fields)

    def __repr__(self) -> str:
        return f"{self._typename}({', '.join(f'{name}={getattr(self, name)}' for name in self._fields)})"


@typeof_impl.register(Layout)
def _typeof_layout(layout, context):
    return layout._numba_type


def index_of(names: tuple[str, ...], typename: str, stride: int = 1, start: int = 0) -> Layout:
    """A :class:`Layout` whose field ``names[k]`` holds ``start + k * stride``."""
    if len(set(names)) != len(names):
        raise ValueError(f"{typename}: repeated names in {names}")
    bad = [name for name in names if not name.isidentifier() or keyword.iskeyword(name) or name.startswith("_")]
    if bad:
        raise ValueError(f"{typename}: names must be identifiers, not keywords, without a leading underscore, "
                         f"got {bad}")
    return Layout(typename, tuple(names), tuple(range(start, start + stride * len(names), stride)))
