"""The package's numba decorator: every compiled function of bicycle_env takes its
compile options from :func:`kernel`, so that they are set in one place.

An *inner* kernel (``kernel(inner=True)``, and the overloads' implementations,
:data:`OVERLOAD_OPTIONS`) is one that only other kernels call. numba links a callee's
whole module into each caller's and optimises and emits the result again, so code deep
in the call tree (the observation under the block kernels under the entry points) was
optimised by LLVM and turned into machine code once per level above it, and each copy
but the entry point's was never run. An inner kernel's module is only linked: the
entry point that calls it (a kernel that Python calls) optimises and emits the whole
tree once (what that saves: docs/performance.md#cold-compile). Its optimisation sees
the same code, and LLVM does not reorder floating-point operations: every env steps
bit for bit as before.

It replaces two pieces of numba's compiler for these kernels (the code library and the
lowering pass that makes it) through numba's ``pipeline_class`` option, and relies on
numba's code library's internals (``numba.core.codegen.JITCodeLibrary``), which
tests/test_inner_kernels.py exercises with the numba installed (written against numba
0.68; pyproject.toml sets no upper bound)."""

from __future__ import annotations

import weakref

import llvmlite.binding as ll
from llvmlite import ir as llvmir
from numba import njit
from numba.core import cgutils
from numba.core.codegen import JITCodeLibrary
from numba.core.compiler import CompilerBase, DefaultPassBuilder
from numba.core.compiler_machinery import register_pass
from numba.core.registry import CPUDispatcher
from numba.core.typed_passes import NativeLowering


#: How numba's function environment globals are named (its mangler's prefix).
_ENVIRONMENT_PREFIX = "_ZN08NumbaEnv"

#: The inner kernels' libraries compiled in this process (environment_readers).
_LINKED_ONLY_LIBRARIES: weakref.WeakSet = weakref.WeakSet()


class _LinkedOnlyLibrary(JITCodeLibrary):
    # The code of an inner kernel: its module and its callees' are linked for the
    # callers to link in turn, neither optimised as a whole nor emitted. numba's own
    # library does both when its function is compiled (NativeLowering asks for the
    # Python wrapper's address), which is the work this saves.

    def __init__(self, codegen, name):
        super().__init__(codegen, name)
        _LINKED_ONLY_LIBRARIES.add(self)

    def _optimize_final_module(self):
        # numba's finalize links the callees' modules into this one, then calls this:
        # the entry point optimises the linked code instead.
        pass

    def _finalize_final_module(self):
        # Where numba would hand the module to the JIT to emit: nothing runs it here.
        self._finalize_dynamic_globals()
        self._finalized = True

    def linked_module(self):
        # The module its callers link: its functions and its callees'.
        return self._get_module_for_linking()

    def get_pointer_to_function(self, name):
        # No machine code, so no address: an inner kernel has no Python wrapper
        # (no_cpython_wrapper) and _InnerKernel refuses calls from Python.
        self._ensure_finalized()
        return 0

    def serialize_using_object_code(self):
        # numba's cache entry of a library is its machine code and the module its
        # callers link. An inner kernel's machine code is an object of its module's
        # environment globals alone (numba sets them when it loads the entry), not of
        # its functions: the load would emit them unoptimised, and a later entry
        # point's calls could bind to those definitions (of two weak definitions, the
        # first loaded wins).
        linked = self._get_module_for_linking()
        environments = self._codegen._create_empty_module(self.name + ".environments")
        for variable in linked.global_variables:
            if variable.name.startswith(_ENVIRONMENT_PREFIX):
                slot = llvmir.GlobalVariable(environments, cgutils.voidptr_t, variable.name)
                slot.linkage = "common"
                slot.initializer = cgutils.get_null_value(cgutils.voidptr_t)
        machine_code = self._codegen._tm.emit_object(ll.parse_assembly(str(environments)))
        return (self.name, "object", (machine_code, linked.as_bitcode()))

    @property
    def codegen(self):
        return _CodegenWithoutEnvironment(super().codegen)


class _CodegenWithoutEnvironment:
    # The codegen, less the setting of the function's environment pointer: that global
    # is defined only once the module is emitted, in an entry point's, after numba set
    # the entry's own. An inner kernel's code must not read it: the Python wrapper it
    # has none of does, and so would object mode, print or an exception built from
    # run-time values (numba then raises "missing Environment"; environment_readers
    # finds such code, and tests/test_inner_kernels.py runs it on the single env).

    def __init__(self, codegen):
        self._codegen = codegen

    def set_env(self, env_name, env):
        pass

    def __getattr__(self, name):
        return getattr(self._codegen, name)


@register_pass(mutates_CFG=True, analysis_only=False)
class _LinkedOnlyLowering(NativeLowering):
    # numba's lowering pass makes the function's code library when it has none: this
    # one makes it a _LinkedOnlyLibrary first, and numba lowers into it as usual.
    _name = "bicycle_env_linked_only_lowering"

    def run_pass(self, state):
        if state.library is None:
            state.library = _LinkedOnlyLibrary(state.targetctx.codegen(), state.func_id.func_qualname)
            state.library.enable_object_caching()
        return super().run_pass(state)


class InnerKernelCompiler(CompilerBase):
    """numba's nopython pipeline with the lowering of an inner kernel (the module's
    docstring): the ``pipeline_class`` of ``kernel(inner=True)`` and of the overloads
    (:data:`OVERLOAD_OPTIONS`)."""

    def define_pipelines(self):
        manager = DefaultPassBuilder.define_nopython_pipeline(self.state)
        passes = [pass_class for pass_class, _ in manager.passes]
        if passes.count(NativeLowering) != 1:  # a parallel kernel lowers through numba's parfor pass
            raise TypeError(f"an inner kernel is lowered by numba's NativeLowering once, not by {passes}")
        manager.passes = [(_LinkedOnlyLowering if pass_class is NativeLowering else pass_class, description)
                          for pass_class, description in manager.passes]
        manager.finalize()
        return [manager]


def environment_readers() -> tuple[int, list[str]]:
    """How many inner kernels' modules this process has compiled, and the names of
    the functions in them that read a function environment (numba's ``NumbaEnv``
    globals), which must be none: an inner kernel's environment pointer is never set
    (_CodegenWithoutEnvironment)."""
    libraries = list(_LINKED_ONLY_LIBRARIES)
    readers = [function.name for library in libraries for function in library.linked_module().functions
               if not function.is_declaration and _ENVIRONMENT_PREFIX in str(function)]
    return len(libraries), readers


class _InnerKernel(CPUDispatcher):
    # The dispatcher of an inner kernel, which has no machine code of its own to run.

    def __call__(self, *args, **kwargs):
        raise TypeError(f"{self.py_func.__module__}.{self.py_func.__qualname__} is an inner kernel, compiled to be "
                        "called from other compiled functions only: call it from a numba.njit function")


def kernel(*, inner: bool = False, **options):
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
      before;
    * ``inner=True``: a kernel that only other kernels call (the module's
      docstring): no Python wrapper, and its code is optimised and emitted only in
      the entry points that call it. Called from Python it raises TypeError."""
    if not inner:
        return njit(cache=True, no_cfunc_wrapper=True, **options)
    if options.get("inline", "never") != "never":
        raise ValueError("an inner kernel is compiled on its own and called: it takes no inline option")
    if options.get("parallel"):
        raise ValueError("an inner kernel cannot be parallel: numba lowers a parallel loop into a library of its own")

    def decorate(function):
        dispatcher = njit(cache=True, no_cfunc_wrapper=True, no_cpython_wrapper=True,
                          pipeline_class=InnerKernelCompiler, **options)(function)
        dispatcher.__class__ = _InnerKernel
        return dispatcher

    return decorate


#: ``jit_options`` of the overloads that choose a kernel's code by a literal argument
#: (the optional stages, the model phases, the road kind's lookups: core.lane_keeping,
#: core.road_kernels): each implementation is compiled once per literal and called,
#: not inlined into its caller's IR (``inline="always"``), which numba does after
#: compiling it on its own all the same, so that the copy was typed and lowered twice
#: (5% of the first single env's Python calls: docs/performance.md). LLVM inlines
#: the calls, which hold a call or two each. The block kernels' error model, and
#: no reference counting: the stages only borrow their caller's arrays. They are
#: inner kernels: numba calls an implementation from compiled code only.
OVERLOAD_OPTIONS = {"error_model": "numpy", "_nrt": False, "no_cfunc_wrapper": True, "no_cpython_wrapper": True,
                    "pipeline_class": InnerKernelCompiler}
