"""Shared benchmark helpers: compile once (timed), then the best of several compiled runs, or of
several programs timed interleaved; a rollout with a dynamic step count per save (one compilation
for every step size). Programs are compiled as ``jaxbeam.jit`` compiles them (jaxbeam's compiler
options, :mod:`jaxbeam.runtime.xla_options`), the way a user's outermost program should be."""

import argparse
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxbeam as jb


def confine_threads(argv):
    """Apply ``--threads K`` (CPU affinity) before JAX initialises its CPU client; the script's own parser
    declares the option too (for ``--help``). Returns the number of cores the process may use."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--threads", type=int, default=None)
    k = pre.parse_known_args(argv)[0].threads
    if k is not None:
        cores = sorted(os.sched_getaffinity(0))
        if not 1 <= k <= len(cores):
            raise SystemExit(f"--threads must be between 1 and {len(cores)}; got {k}")
        os.sched_setaffinity(0, set(cores[:k]))
    return len(os.sched_getaffinity(0))


def compile_and_time(fn, arg, repeat=3, xla_defaults=False, options=None):
    """``(compile_s, best_run_s, output, compiled)`` for the jitted ``fn`` applied to ``arg``;
    ``xla_defaults``: a plain ``jax.jit`` (XLA's default options) instead of ``jaxbeam.jit``;
    ``options``: a ``jax.jit`` with exactly these compiler options."""
    t0 = time.perf_counter()
    if options is not None:
        compiled = jax.jit(fn, compiler_options=options).lower(arg).compile()
    else:
        compiled = (jax.jit if xla_defaults else jb.jit)(fn).lower(arg).compile()
    compile_s = time.perf_counter() - t0
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(arg))
        best = min(best, time.perf_counter() - t0)
    return compile_s, best, out, compiled


def time_interleaved(fns, arg, repeat=5, budget_s=2.0, xla_defaults=(), options=None):
    """Compile each of ``fns`` (:func:`compile_and_time`, one run), then time them interleaved —
    f, g, f, g, … — keeping each one's best, so that drift on a shared machine moves all of them
    alike and their ratios hold. At least ``repeat`` rounds, more for short programs (up to 50,
    about ``budget_s`` seconds), since the best of few runs of a millisecond program scatters.
    ``xla_defaults``: indices of ``fns`` compiled with a plain ``jax.jit``; ``options``: ``{index:
    compiler options}`` for those compiled with exactly the options given.
    Returns ``[(compile_s, best_run_s, compiled), ...]`` in the order of ``fns``."""
    options = options or {}
    out = [list(compile_and_time(fn, arg, repeat=1, xla_defaults=i in xla_defaults, options=options.get(i)))
           for i, fn in enumerate(fns)]
    rounds = int(min(50, max(repeat, budget_s / sum(o[1] for o in out))))
    for _ in range(rounds):
        for o in out:
            t0 = time.perf_counter()
            jax.block_until_ready(o[3](arg))
            o[1] = min(o[1], time.perf_counter() - t0)
    return [(c, best, compiled) for c, best, _, compiled in out]


@jb.filter_jit
def rollout_tips(scene, integ, n_per_save, n_saves: int):
    """``(tips (n_saves, 3), ok, max Newton iterations)`` at ``n_saves`` save points
    ``n_per_save`` (dynamic) steps apart, from rest; ``ok``: every step converged and finite."""
    s0 = scene.initial_state()
    aux = integ.init(scene, s0, jnp.zeros(()))

    def interval(c, i):
        def body(k, c):
            s, a, ok, it = c
            t = (i * n_per_save + k) * integ.dt
            s, a, st = integ.step(scene, s, a, t, s0)
            return s, a, ok & st.converged & jnp.all(jnp.isfinite(s.phi)), jnp.maximum(it, st.iterations)

        c = jax.lax.fori_loop(0, n_per_save, body, c)
        return c, c[0].phi[-1]

    c, tips = jax.lax.scan(interval, (s0, aux, jnp.asarray(True), jnp.asarray(0, jnp.int32)), jnp.arange(n_saves))
    return tips, c[2], c[3]
