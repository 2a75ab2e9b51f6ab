"""Shared benchmark timing: compile once (timed), then the best of several compiled runs."""

import time

import jax
import numpy as np


def compile_and_time(fn, arg, repeat=3):
    """``(compile_s, best_run_s, output, compiled)`` for the jitted ``fn`` applied to ``arg``."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(arg).compile()
    compile_s = time.perf_counter() - t0
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(arg))
        best = min(best, time.perf_counter() - t0)
    return compile_s, best, out, compiled
