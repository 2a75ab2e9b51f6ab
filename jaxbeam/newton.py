"""Small dense Newton solves with implicit-function-theorem derivatives.

:func:`newton_small` solves ``residual(x, args) = 0`` for a small unknown ``x`` (e.g. the 3
Cayley parameters of one node, vmapped over nodes and batch). Its derivative with respect to
``args`` is defined by a ``jax.custom_jvp`` whose tangent is a linear solve with the converged
Jacobian — never a tape of Newton iterations — so forward mode (jvp, jacfwd) and reverse mode
(the transposed solve) both work (DESIGN.md §4).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

__all__ = ["newton_small"]


def _iterate(residual, x0, args, rtol, max_iter):
    scale = jnp.maximum(jnp.max(jnp.abs(residual(jnp.zeros_like(x0), args))), jnp.finfo(x0.dtype).tiny)
    tol = rtol * scale

    def cond(c):
        x, r, k = c
        return (jnp.max(jnp.abs(r)) > tol) & (k < max_iter)

    def body(c):
        x, r, k = c
        J = jax.jacfwd(residual)(x, args)
        x = x - jnp.linalg.solve(J, r)
        return x, residual(x, args), k + 1

    x, r, k = jax.lax.while_loop(cond, body, (x0, residual(x0, args), jnp.asarray(0)))
    rel = jnp.max(jnp.abs(r)) / scale
    return x, k, rel


@partial(jax.custom_jvp, nondiff_argnums=(0, 3, 4))
def _solve(residual, x0, args, rtol, max_iter):
    x, k, rel = _iterate(residual, x0, args, rtol, max_iter)
    return x, k.astype(x.dtype), rel


@_solve.defjvp
def _solve_jvp(residual, rtol, max_iter, primals, tangents):
    x0, args = primals
    _, dargs = tangents
    x, k, rel = _solve(residual, x0, args, rtol, max_iter)
    J = jax.jacfwd(residual)(x, args)
    _, dr = jax.jvp(lambda a: residual(x, a), (args,), (dargs,))
    dx = -jnp.linalg.solve(J, dr)
    return (x, k, rel), (dx, jnp.zeros_like(k), jnp.zeros_like(rel))


def newton_small(residual, x0, args, *, rtol=None, max_iter=20):
    """Solve ``residual(x, args) = 0`` by Newton's method from ``x0``.

    Stops when ``max|r| ≤ rtol · max|residual(0, args)|`` (default ``rtol = 10·eps``) or after
    ``max_iter`` iterations. Returns ``(x, iterations, relative_residual)``; the caller decides
    whether the residual is acceptable. Differentiable in ``args`` (implicit function theorem)."""
    if rtol is None:
        rtol = 10 * float(jnp.finfo(jnp.result_type(x0)).eps)
    x, k, rel = _solve(residual, x0, args, rtol, max_iter)
    return x, jax.lax.stop_gradient(k).astype(jnp.int32), jax.lax.stop_gradient(rel)
