"""The package's numba decorator: every compiled function of bicycle_env takes its
compile options from :func:`kernel`, so that they are set in one place."""

from __future__ import annotations

from numba import njit


def kernel(**options):
    """``numba.njit`` with the package's options, and ``options`` (njit's own:
    ``error_model``, ``inline``, ``forceinline``, ``parallel``, ``_nrt``) beside them:

    * ``cache=True``: compiled once per machine, then loaded from numba's cache
      (which :mod:`bicycle_env.common.kernel_cache` keys on the package's whole
      source);
    * ``no_cfunc_wrapper=True``: numba makes no C-callable wrapper for the
      function. Only a function passed as a first-class function value is called
      through it, and no kernel here is; its lowering and machine code were 2.7% of
      the first single env's cold compile (docs/performance.md). A kernel is still
      called from Python (through numba's Python wrapper) and from other kernels as
      before."""
    return njit(cache=True, no_cfunc_wrapper=True, **options)


#: ``jit_options`` of the overloads that choose a kernel's code by a literal argument
#: (the optional stages, the model phases, the road kind's lookups: core.lane_keeping,
#: core.road_kernels): each implementation is compiled once per literal and called,
#: not inlined into its caller's IR (``inline="always"``), which numba does after
#: compiling it on its own all the same, so that the copy was typed and lowered twice
#: (5% of the first single env's Python calls: docs/performance.md). LLVM inlines
#: the calls, which hold a call or two each. The block kernels' error model, and
#: no reference counting: the stages only borrow their caller's arrays.
OVERLOAD_OPTIONS = {"error_model": "numpy", "_nrt": False, "no_cfunc_wrapper": True}
