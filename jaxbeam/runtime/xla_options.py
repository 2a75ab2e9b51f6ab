"""The XLA compiler options jaxbeam's programs are compiled with, and ``jit`` / ``filter_jit``
that compile a user's own programs (a loss and its gradient over rollouts) with them.

Why: XLA:CPU hands every sum-reduction whose operand holds ≥ 4096 elements to a YNNPACK library
call (``LIBRARY_FUSION_TYPE_REDUCE``, on by default in recent jaxlib). A rod's per-element 3×3
products (:func:`jaxbeam.geometry.lie.mm`) are broadcast-multiply-sums over an axis of 3, so once a stack of
them holds 4096 elements (27 per element or node: from about N = 150 elements, or N·B ≈ 150 for B rods
under ``vmap``) each of them leaves XLA's own fused loops for a library call that is much slower on
such short axes. Turning those reductions off (YNNPACK keeps the matrix products: for jaxbeam's
programs that is neither faster nor slower, for a user's large ones it is YNNPACK's fast case)
makes large single rollouts, batches of rollouts and batched loss-and-gradients about 2–3× faster,
with results equal to round-off.

Two more options: XLA's classic LLVM emitters for the fused kernels
(``xla_cpu_use_fusion_emitters=False``) instead of the MLIR fusion emitters, and region analysis in
copy insertion (fewer loop-carried copies). They shorten compilation and speed up batched explicit
programs a little; forwards and generalized-α are unchanged. ``python benchmarks/xla_options.py``
measures every option on the benchmark programs (``benchmarks/results/xla_options.json``, shown
on the documentation's benchmarks page).

Options passed to one compilation apply to that program only: a jaxbeam function called inside a
user's ``jax.jit`` is compiled as part of the user's program, with the user's options. Hence
:func:`jit` and :func:`filter_jit` (``jax.jit`` / ``equinox.filter_jit`` plus these options) for
the user's outermost program; or set them for the whole process in ``XLA_FLAGS`` before JAX starts
(``--xla_cpu_experimental_ynn_fusion_type=-REDUCE``, ``--xla_cpu_use_fusion_emitters=false``,
``--xla_cpu_copy_insertion_use_region_analysis=true``, space-separated on one line).

The options are decided at the first compilation, not at import (importing jaxbeam does not start
JAX's backend), one by one: an option is left out when ``XLA_FLAGS`` names it (the user's choice
stands) or when the installed jaxlib rejects it (older versions have no YNNPACK fusions either);
``JAXBEAM_XLA_DEFAULTS=1`` turns them all off."""

from __future__ import annotations

import functools
import os

import equinox as eqx
import jax
import numpy as np

from .compilation_cache import enable_compilation_cache

enable_compilation_cache()  # a second run of the same program reads it from disk (opt-out: see the module)

__all__ = ["compiler_options", "jit", "filter_jit"]

_YNN_TYPES = "xla_cpu_experimental_ynn_fusion_type"
_FUSION_EMITTERS = "xla_cpu_use_fusion_emitters"
_REGION_COPIES = "xla_cpu_copy_insertion_use_region_analysis"
#: Each option is applied unless ``XLA_FLAGS`` names it (the user's choice stands) or this jaxlib
#: rejects it. YNNPACK keeps the matrix products (its fast case) and leaves reductions to XLA's
#: own loops; the fused kernels are emitted by XLA's classic LLVM emitters instead of the newer
#: MLIR fusion emitters; copy insertion uses its region analysis (fewer loop-carried copies).
_OPTIONS = {_YNN_TYPES: "LIBRARY_FUSION_TYPE_DOT", _FUSION_EMITTERS: False, _REGION_COPIES: True}


def _accepted(name, value) -> bool:
    try:  # older or newer JAX versions reject an unknown option (or jit's keyword)
        jax.jit(lambda x: x + 1, compiler_options={name: value}).lower(np.float32(0)).compile()
    except Exception:  # noqa: BLE001 - any rejection means: leave this option at XLA's default
        return False
    return True


@functools.cache
def compiler_options() -> dict:
    """The compiler options jaxbeam compiles its programs with (one cached ``dict``: read it, do
    not change it). Empty if ``JAXBEAM_XLA_DEFAULTS=1``; an option that ``XLA_FLAGS`` names, or
    that this JAX does not accept, is left out."""
    if os.environ.get("JAXBEAM_XLA_DEFAULTS", "") not in ("", "0"):
        return {}
    flags = os.environ.get("XLA_FLAGS", "")
    return {k: v for k, v in _OPTIONS.items() if k not in flags and _accepted(k, v)}


def _top_level() -> bool:
    """True where a ``jit`` may carry compiler options: outside every JAX transformation, or under
    eager ``vmap`` only (a batching trace binds the batched jit on its parent, which is then the
    top level). JAX refuses options on a jit staged into another program (``jit``, ``scan``, the
    tangent program of ``grad``), so anything else is "not top level"."""
    try:
        from jax._src import core
        from jax._src.interpreters.batching import BatchTrace
    except ImportError:  # pragma: no cover - a JAX that moved them: compile with XLA's defaults
        return False
    if core.trace_state_clean():
        return True
    trace = core.trace_ctx.trace
    while isinstance(trace, BatchTrace):
        trace = trace.parent_trace
    return trace is core.eval_trace


class _Deferred:
    """A jitted function that carries :func:`compiler_options` (and the caller's own) when it is
    called or lowered as a top-level program (or under an eager ``vmap``), and is a plain jit
    without any compiler options inside another program (traced into a ``jit``, ``scan``,
    ``grad`` ..., where JAX refuses them). Both are built at first use, so that a module
    decorating its functions at import does not start JAX's backend. Forwards calls and the jitted
    function's attributes (``lower``, ``trace``, ``eval_shape`` ...)."""

    def __init__(self, make, fun, own_options=False):
        # name, docstring, __wrapped__ of fun, but not its __dict__ (a wrapped _Deferred's state)
        functools.update_wrapper(self, fun, updated=())
        self._make = make
        self._own = own_options
        self._plain = self._options = None

    def _get(self):
        if self._plain is None:
            self._plain = self._make(None)
            options = compiler_options()
            # no options at all: one jit serves both (a function used at the top level and nested
            # is then traced once, not once per jit object)
            self._options = self._make(options) if (options or self._own) else self._plain
        return self._options if _top_level() else self._plain

    def __call__(self, *args, **kwargs):
        return self._get()(*args, **kwargs)

    def __get__(self, instance, owner=None):  # as a method: bind like a function would
        return self if instance is None else functools.partial(self, instance)

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self._get(), name)


def _with_options(jit_kwargs, options):
    """``jit_kwargs`` without compiler options (``options`` None: a jit nested in a program), or
    with ``options`` updated by the caller's own ``compiler_options``."""
    rest = {k: v for k, v in jit_kwargs.items() if k != "compiler_options"}
    if options is None:
        return rest
    options = {**options, **(jit_kwargs.get("compiler_options") or {})}
    return {**rest, "compiler_options": options} if options else rest


def jit(fun=None, **jit_kwargs):
    """``jax.jit(fun, **jit_kwargs)`` compiled with :func:`compiler_options` (merged under any
    ``compiler_options`` given, which win) when it runs as a top-level program or under an eager
    ``vmap``; inside another transformation a plain ``jax.jit``. Usable as ``@jit`` or
    ``@jit(static_argnames=...)``. Use it for the outermost program that calls jaxbeam (a batched
    loss and its gradient): the options of jaxbeam's own functions do not reach a program they are
    traced into."""
    if fun is None:
        return functools.partial(jit, **jit_kwargs)
    return _Deferred(lambda options: jax.jit(fun, **_with_options(jit_kwargs, options)), fun,
                     bool(jit_kwargs.get("compiler_options")))


def filter_jit(fun=None, **jit_kwargs):
    """``equinox.filter_jit(fun, **jit_kwargs)`` compiled with :func:`compiler_options`, as :func:`jit`."""
    if fun is None:
        return functools.partial(filter_jit, **jit_kwargs)
    return _Deferred(lambda options: eqx.filter_jit(fun, **_with_options(jit_kwargs, options)), fun,
                     bool(jit_kwargs.get("compiler_options")))
