"""Small dense Newton solves with implicit-function-theorem derivatives.

:func:`newton_small` solves ``residual(x, args) = 0`` for a small unknown ``x`` (e.g. the 3
Cayley parameters of one node, vmapped over nodes and batch). Its derivative with respect to
``args`` is defined by a ``jax.custom_jvp`` whose tangent is a linear solve with the converged
Jacobian — never a tape of Newton iterations — so forward mode (jvp, jacfwd) and reverse mode
(the transposed solve) both work (DESIGN.md §4).
"""

from __future__ import annotations

import warnings
from functools import partial

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.ad_checkpoint import checkpoint_name

#: Name given to a Newton solve's converged solution inside its derivative rule, so that a
#: rematerialised step can keep it (``jax.checkpoint_policies.save_only_these_names``) and
#: recompute only the linearisation at it, not the iterations.
NEWTON_SOLUTION = "jaxbeam_newton_solution"

__all__ = [
    "AbstractJacobianReuse",
    "FreshJacobian",
    "LaggedJacobian",
    "NewtonStats",
    "as_jacobian_reuse",
    "newton_block",
    "newton_small",
]


# ---------------------------------------------------------------------------------------------
# Jacobian reuse: when a Newton solve assembles and factors its Jacobian
# ---------------------------------------------------------------------------------------------


class AbstractJacobianReuse(eqx.Module):
    """When a Newton solve of an implicit integrator assembles and factors its block-tridiagonal
    Jacobian: at every iteration (:class:`FreshJacobian`, Newton's method) or only when the kept
    factors stop working (:class:`LaggedJacobian`, a simplified Newton; optimistix's ``Chord``
    keeps one Jacobian for the whole solve). The settings are static (part of the compiled
    program). Derivatives do not depend on the choice: the implicit-function tangent always uses
    the exact Jacobian at the converged solution."""


class FreshJacobian(AbstractJacobianReuse):
    """Assemble and factor the Jacobian at every Newton iteration (quadratic convergence; the
    default, and the faster choice under ``vmap``, where a lagged refactorisation of any lane is
    paid by every lane)."""


class LaggedJacobian(AbstractJacobianReuse):
    """Keep the block-LU factors from iteration to iteration and from time step to time step;
    refactor only when a lagged iteration contracts by less than ``theta_max`` (θ = |δ_k|/|δ_{k−1}|),
    breaks down or leaves the trust region (that update is not taken: the next iteration
    refactors at the same point). Lagged iterations converge linearly, so they stop on the
    estimated error θ/(1−θ)·|δ| ≤ tol (Hairer & Wanner IV.8); ``iterations`` counts them too, and
    the ``max_iter`` cap counts each as ¼. Same solution to the Newton tolerance, same
    derivatives, fewer factorisations: 1.4–3× faster single rollouts of ``GeneralizedAlpha``."""

    theta_max: float = eqx.field(static=True, default=0.2)

    def __check_init__(self):
        if not 0.0 < float(self.theta_max) < 1.0:
            raise ValueError(f"theta_max (contraction above which a lagged Jacobian is refreshed) must lie in "
                             f"(0, 1); got {self.theta_max}")


def as_jacobian_reuse(jacobian, theta_max=None, *, owner="", warn=True, stacklevel=4) -> AbstractJacobianReuse:
    """``jacobian`` as a reuse policy: an :class:`AbstractJacobianReuse` as is, the former strings
    ``"fresh"``/``"lagged"`` translated with a ``DeprecationWarning`` naming the new spelling.
    ``theta_max`` (the integrators' former separate setting; None: not given) overrides the
    lagged policy's, with a ``DeprecationWarning`` too. ``owner`` names the integrator in
    messages; ``warn=False`` translates without warning (for a setting already warned about).
    Anything else is a ``ValueError`` naming ``jacobian``."""
    who = f"{owner}: " if owner else ""
    if theta_max is not None and not 0.0 < float(theta_max) < 1.0:
        raise ValueError(f"{who}theta_max (contraction above which a lagged Jacobian is refreshed) must lie in "
                         f"(0, 1); got {theta_max}")
    if isinstance(jacobian, str) and jacobian in ("fresh", "lagged"):
        new = "FreshJacobian()" if jacobian == "fresh" else (
            "LaggedJacobian()" if theta_max is None else f"LaggedJacobian(theta_max={theta_max!r})")
        if warn:
            warnings.warn(f"{who}jacobian={jacobian!r} is deprecated and will be removed in the next release: pass "
                          f"jacobian=jaxbeam.{new}", DeprecationWarning, stacklevel=stacklevel)
        if jacobian == "fresh":
            return FreshJacobian()
        return LaggedJacobian() if theta_max is None else LaggedJacobian(theta_max=theta_max)
    if not isinstance(jacobian, AbstractJacobianReuse):
        # a ValueError naming the parameter, as for every bad setting
        raise ValueError(  # noqa: TRY004
            f"{who}jacobian must be jaxbeam.FreshJacobian() or jaxbeam.LaggedJacobian(theta_max=...); got {jacobian!r}")
    if theta_max is not None:
        if warn:
            warnings.warn(f"{who}theta_max= is deprecated and will be removed in the next release: pass "
                          f"jacobian=jaxbeam.LaggedJacobian(theta_max={theta_max!r})", DeprecationWarning,
                          stacklevel=stacklevel)
        if isinstance(jacobian, LaggedJacobian):
            return LaggedJacobian(theta_max=theta_max)
    return jacobian


def _solve_small(J, r):
    """``J⁻¹ r``; closed form (adjugate / determinant) for 3×3 systems — the per-node Cayley
    solves, vmapped over nodes and batch — so no LAPACK call is emitted there (batched LAPACK
    getrf from several virtual CPU devices was seen to deadlock XLA's CPU runtime)."""
    if J.shape == (3, 3):
        # normalised first: det of a raw 3×3 of tiny rotary inertias (~1e-12) underflows in float32
        scale = jnp.max(jnp.abs(J))
        scale = jnp.where(scale > 0, scale, 1.0)
        J, r = J / scale, r / scale
        a, b, c = J[0], J[1], J[2]
        adjT = jnp.stack([jnp.cross(b, c), jnp.cross(c, a), jnp.cross(a, b)], -1)  # adj(J) = [b×c, c×a, a×b]ᵀᵀ
        det = jnp.dot(a, jnp.cross(b, c))
        return adjT @ r / det
    return jnp.linalg.solve(J, r)


def _iterate(residual, jac, x0, args, rtol, max_iter):
    scale = jnp.maximum(jnp.max(jnp.abs(residual(jnp.zeros_like(x0), args))), jnp.finfo(x0.dtype).tiny)
    tol = rtol * scale

    def cond(c):
        x, r, k = c
        return (jnp.max(jnp.abs(r)) > tol) & (k < max_iter)

    def body(c):
        x, r, k = c
        x = x - _solve_small(jac(x, args), r)
        return x, residual(x, args), k + 1

    x, r, k = jax.lax.while_loop(cond, body, (x0, residual(x0, args), jnp.asarray(0)))
    rel = jnp.max(jnp.abs(r)) / scale
    return x, k, rel


@partial(jax.custom_jvp, nondiff_argnums=(0, 1, 4, 5))
def _solve(residual, jac, x0, args, rtol, max_iter):
    x, k, rel = _iterate(residual, jac, x0, args, rtol, max_iter)
    return x, k.astype(x.dtype), rel


@_solve.defjvp
def _solve_jvp(residual, jac, rtol, max_iter, primals, tangents):
    x0, args = primals
    _, dargs = tangents
    x, k, rel = _solve(residual, jac, x0, args, rtol, max_iter)
    x = checkpoint_name(x, NEWTON_SOLUTION)
    J = jac(x, args)
    _, dr = jax.jvp(lambda a: residual(x, a), (args,), (dargs,))
    dx = -_solve_small(J, dr)
    return (x, k, rel), (dx, jnp.zeros_like(k), jnp.zeros_like(rel))


def newton_small(residual, x0, args, *, rtol=None, max_iter=20, jacobian=None):
    """Solve ``residual(x, args) = 0`` by Newton's method from ``x0``.

    Stops when ``max|r| ≤ rtol · max|residual(0, args)|`` (default ``rtol = 10·eps``) or after
    ``max_iter`` iterations. Returns ``(x, iterations, relative_residual)``; the caller decides
    whether the residual is acceptable. Differentiable in ``args`` (implicit function theorem).
    ``jacobian(x, args)``: the residual's Jacobian in closed form (default: ``jax.jacfwd``)."""
    if rtol is None:
        rtol = 10 * float(jnp.finfo(jnp.result_type(x0)).eps)
    x, k, rel = _solve(residual, jacobian or jax.jacfwd(residual), x0, args, rtol, max_iter)
    return x, jax.lax.stop_gradient(k).astype(jnp.int32), jax.lax.stop_gradient(rel)


# ---------------------------------------------------------------------------------------------
# Global Newton on a rod: block-tridiagonal Jacobian, line search, implicit derivatives
# ---------------------------------------------------------------------------------------------


class NewtonStats(eqx.Module):
    """Report of :func:`newton_block`: ``iterations``; ``residual``, the final max-norm of the
    residual relative to the initial one; ``converged``; ``linear_ok`` (False when a block LU
    broke down)."""

    iterations: jax.Array
    residual: jax.Array
    converged: jax.Array
    linear_ok: jax.Array


def _newton_loop(residual, retract, base0, args, d0, rtol, atol, max_iter, ls_steps, lin_rtol):
    from .blocktri import assemble_block_tridiagonal, block_tridiagonal_solve

    r0 = residual(d0, base0, args)
    n0 = jnp.max(jnp.abs(r0))
    tol = jnp.maximum(rtol * n0, atol)

    def cond(c):
        base, r, k, lin = c
        return (jnp.max(jnp.abs(r)) > tol) & (k < max_iter) & lin

    def body(c):
        base, r, k, lin = c
        J = assemble_block_tridiagonal(lambda d: residual(d, base, args), d0)
        dx, lin_ok = block_tridiagonal_solve(J, -r, rtol=lin_rtol)
        dx = jnp.where(lin_ok, dx, 0.0)
        nr = jnp.max(jnp.abs(r))

        # backtracking on the residual max-norm: α = 1, ½, ¼, … until it decreases
        def ls_cond(s):
            a, rn, i = s
            return ~(jnp.max(jnp.abs(rn)) < nr) & (i < ls_steps)

        def ls_body(s):
            a, rn, i = s
            a = 0.5 * a
            return a, residual(a * dx, base, args), i + 1

        one = jnp.ones((), r.dtype)
        a, _, _ = jax.lax.while_loop(ls_cond, ls_body, (one, residual(dx, base, args), 0))
        new = retract(base, a * dx)
        return new, residual(d0, new, args), k + 1, lin & lin_ok

    init = (base0, r0, jnp.asarray(0), jnp.asarray(True))
    base, r, k, lin = jax.lax.while_loop(cond, body, init)
    res = jnp.max(jnp.abs(r))
    conv = (res <= tol) & jnp.all(jnp.isfinite(r)) & lin
    rel = res / jnp.maximum(n0, jnp.finfo(r.dtype).tiny)
    return base, NewtonStats(k, rel, conv, lin)


@partial(jax.custom_jvp, nondiff_argnums=(0, 1, 5, 6, 7, 8, 9))
def _newton_block(residual, retract, base0, args, d0, rtol, atol, max_iter, ls_steps, lin_rtol):
    return _newton_loop(residual, retract, base0, args, d0, rtol, atol, max_iter, ls_steps, lin_rtol)


@_newton_block.defjvp
def _newton_block_jvp(residual, retract, rtol, atol, max_iter, ls_steps, lin_rtol, primals, tangents):
    from .blocktri import assemble_block_tridiagonal, block_tridiagonal_solve

    base0, args, d0 = primals
    _, dargs, _ = tangents
    base, stats = _newton_block(residual, retract, base0, args, d0, rtol, atol, max_iter, ls_steps, lin_rtol)
    base = checkpoint_name(base, NEWTON_SOLUTION)
    J = assemble_block_tridiagonal(lambda d: residual(d, base, args), d0)
    _, dr = jax.jvp(lambda a: residual(d0, base, a), (args,), (dargs,))
    ddelta, _ = block_tridiagonal_solve(J, -dr, rtol=lin_rtol)
    _, dbase = jax.jvp(lambda d: retract(base, d), (d0,), (ddelta,))
    zero_stats = jax.tree.map(lambda x: jnp.zeros_like(x) if jnp.issubdtype(x.dtype, jnp.inexact)
                              else np.zeros(x.shape, jax.dtypes.float0), stats)
    return (base, stats), (dbase, zero_stats)


def newton_block(
    residual, retract, base0, args, d0, *, rtol=None, atol=0.0, max_iter=30, ls_steps=12, lin_rtol=None
):
    """Newton's method for a rod-shaped problem with a block-tridiagonal Jacobian.

    ``residual(delta, base, args)`` maps an increment ``delta`` (n, b) about the configuration
    ``base`` (any pytree, e.g. positions and rotations) to a residual (n, b) in which block i
    depends only on blocks i−1, i, i+1 of ``delta``; ``retract(base, delta)`` applies an increment
    (e.g. ``φ + dφ``, ``R exp(dθ)``); ``d0`` is the zero increment. Each iteration assembles the
    Jacobian with coloured JVPs, solves it by O(n) block LU, backtracks on the residual max-norm,
    and retracts. Stops at ``max|r| ≤ max(rtol·max|r₀|, atol)`` (default ``rtol = 1e3·eps``).
    ``lin_rtol`` is the block LU's pivot threshold for breakdown (default 100·eps relative to the
    block; pass 0.0 for badly scaled but well-posed Jacobians).

    Returns ``(base, NewtonStats)``. The solution is differentiable with respect to ``args`` by
    the implicit function theorem (one block solve per tangent; reverse mode by transposition),
    never through the iterations. The caller decides what to do with an unconverged result."""
    if rtol is None:
        rtol = 1e3 * float(jnp.finfo(d0.dtype).eps)
    lin = None if lin_rtol is None else float(lin_rtol)
    return _newton_block(residual, retract, base0, args, d0, float(rtol), float(atol), int(max_iter), int(ls_steps), lin)
