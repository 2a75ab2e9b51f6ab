"""Newton's method: the one iteration engine of the package, and its policies.

Every nonlinear solve of jaxbeam runs through this module: the step of the implicit integrators
(:class:`~jaxbeam.GeneralizedAlpha`, :class:`~jaxbeam.ImplicitMidpoint`, with or without the
inextensibility multipliers), the static solves of every layout (the continuation corrector of
:mod:`jaxbeam.statics`) and the small per-node solves of the explicit integrators
(:func:`newton_small`). The design follows optimistix's ``iterative_solve``: one loop
(:func:`iterate`, a ``lax.while_loop`` over a typed solver state) that calls a *step* and a
*termination test*; the step is assembled from pluggable policies:

* **Jacobian reuse** (:class:`AbstractJacobianReuse`): :class:`FreshJacobian` assembles and factors
  the block-tridiagonal Jacobian (coloured JVPs, O(N) block LU, :mod:`jaxbeam.solvers.blocktri`) at every
  iteration (Newton's method); :class:`LaggedJacobian` keeps the factors across iterations and
  solves (a simplified Newton, optimistix's ``Chord`` with refreshes) and refactors when a lagged
  iteration contracts by less than ``theta_max`` (θ = |δ_k|/|δ_{k−1}|), breaks down or leaves the
  trust region; that update is not taken and the next iteration refactors at the same point.
* **Line search / damping** (:class:`AbstractLineSearch`), along the Newton correction δ, trial
  steps α = 1, ½, ¼, … (at most ``steps`` halvings; the last trial is taken if none passes):

  - :class:`NoLineSearch`: full steps (α = 1);
  - :class:`Backtracking`: the residual norm must decrease,
    ``‖r(x ⊕ αδ)‖ < (1 − c·α)·‖r(x)‖`` (``c = decrease``; ``c > 0`` is Armijo's sufficient
    decrease of the merit function ‖r‖, whose slope along a Newton step is −‖r‖; ``norm`` the
    2-norm or the max-norm of the row-scaled residual). It is the globalisation to use where full
    Newton steps overshoot and diverge, e.g. a stiff contact (a magnetised rod pressed onto a wall
    by a field): ``GeneralizedAlpha(..., line_search=Backtracking())``. A residual norm is
    dominated by the stiffest rows (stretch, shear), so on stiff rods it can stall at large steps:
    it is off by default where it would change results;
  - :class:`NaturalMonotonicity` (Deuflhard): the *simplified* Newton correction at the trial
    point, ``δ̄ = −J(x)⁻¹ r(x ⊕ αδ)`` with the factors already in hand, must shrink,
    ``‖w·δ̄‖₂ ≤ (1 − α/4)·‖w·δ‖₂``; invariant under row scaling of the residual, so it does not
    stall on stiff rows. The static continuation uses the same test across its passes (with the
    full Newton correction at the trial point, or a tenfold residual decrease).
* **Trust region**: ``max_step`` caps each correction, ``α ← min(α, max_step / max|w·δ|)`` (in
  the units of the weights ``w``: rod lengths and radians). There is no other trust-region
  model (no dogleg, no Levenberg–Marquardt).
* **Termination** (:class:`AbstractTermination`):

  - :class:`ResidualNorm`: ``max|r(x)| ≤ max(rtol·max|r(x₀)|, atol)``, tested before each
    iteration (so a converged start costs no iteration); reported ``residual`` is
    ``max|r|/max|r₀|``. Used by the static solves and the fresh-Jacobian midpoint rule;
  - :class:`CorrectionNorm`: the size of the Newton *correction*,
    ``max|w·δ| ≤ atol + rtol·max|w·(x + δ)|``, then ``x + δ`` is accepted (its error is
    O(|δ|²)); with a lagged Jacobian the iteration converges linearly and stops on the estimated
    error ``θ/(1−θ)·|δ| ≤ tol`` (Hairer & Wanner IV.8). Reported ``residual`` is the last
    ``max|w·δ|``. Used by generalized-α and the lagged midpoint rule: on stiff rods the round-off
    floor of the stiff rows lies above any residual tolerance that would make the soft modes
    accurate, so a residual test stalls at large time steps.

  A solve also stops when the block LU breaks down (a pivot below ``lin_rtol`` of its block) or
  after ``max_iter`` iterations (a lagged one counts ¼); it is *converged* only if the test passed,
  the LU never broke down, the solution is finite and an optional predicate ``accept(x)`` holds
  (e.g. "on the principal branch of exp"). A second initial guess (``fallback``) is tried in the
  same compiled loop when the first attempt fails.

**Derivatives.** The solution is differentiated by the implicit function theorem (a
``jax.custom_jvp``: one block-tridiagonal solve with the *exact* Jacobian at the solution per
tangent, reverse mode by transposition), never through the iterations, so the policies above do
not change derivatives. The converged solution carries the checkpoint name
:data:`NEWTON_SOLUTION`.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from functools import partial
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.ad_checkpoint import checkpoint_name

from .blocktri import (
    BlockLU,
    assemble_block_tridiagonal,
    block_factor,
    block_substitute,
    block_tridiagonal_solve,
)

#: Name given to a Newton solve's converged solution inside its derivative rule, so that a
#: rematerialised step can keep it (``jax.checkpoint_policies.save_only_these_names``) and
#: recompute only the linearisation at it, not the iterations.
NEWTON_SOLUTION = "jaxbeam_newton_solution"

__all__ = [
    "AbstractJacobianReuse",
    "AbstractLineSearch",
    "AbstractTermination",
    "Backtracking",
    "CorrectionNorm",
    "FreshJacobian",
    "LaggedJacobian",
    "NaturalMonotonicity",
    "NewtonState",
    "NewtonStats",
    "NoLineSearch",
    "ResidualNorm",
    "as_jacobian_reuse",
    "empty_factors",
    "iterate",
    "lazy",
    "newton_block",
    "newton_increment",
    "newton_small",
    "newton_solve",
    "trust_region",
]


def iterate(step: Callable[[Any], Any], done: Callable[[Any], jax.Array], state: Any) -> Any:
    """The iteration loop: ``state ← step(state)`` until ``done(state)`` (a traced bool), one
    ``lax.while_loop``. Every solver of the package is a ``step``/``done`` pair over its own typed
    state (:class:`NewtonState` for :func:`newton_solve`; the continuation of
    :mod:`jaxbeam.statics` steps a predictor–corrector state with the same policies). Under
    ``vmap`` the loop runs while some lane is not done; the lanes that are done are carried
    unchanged, and what a step does only on demand (a refactorisation, a line search) is asked
    through :func:`lazy`, so they do not ask for it."""
    return jax.lax.while_loop(lambda s: ~done(s), step, state)


def lazy(pred: jax.Array, fn: Callable[[], Any], default: Any) -> Any:
    """``fn()`` where ``pred`` holds, else ``default`` (same structure), as a while loop of at most
    one pass. Unlike ``lax.cond``, which ``vmap`` turns into a select that runs ``fn`` for every
    lane at every call, it runs ``fn`` only if some lane needs it (then for all lanes, keeping
    ``default`` where not): a lagged Jacobian's refactorisation, a line search, a stability
    analysis stay per lane in what they decide, and cost nothing in a call where no lane wants
    them. Unbatched it is a ``cond``."""
    return jax.lax.while_loop(lambda c: c[0], lambda c: (jnp.zeros_like(c[0]), fn()),
                              (jnp.asarray(pred), default))[1]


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
    default)."""


class LaggedJacobian(AbstractJacobianReuse):
    """Keep the block-LU factors from iteration to iteration and from time step to time step;
    refactor only when a lagged iteration contracts by less than ``theta_max`` (θ = |δ_k|/|δ_{k−1}|),
    breaks down or leaves the trust region (that update is not taken: the next iteration
    refactors at the same point). Lagged iterations converge linearly, so they stop on the
    estimated error θ/(1−θ)·|δ| ≤ tol (Hairer & Wanner IV.8); ``iterations`` counts them too, and
    the ``max_iter`` cap counts each as ¼. Same solution to the Newton tolerance, same
    derivatives, fewer factorisations: 1.4–3× faster single rollouts of ``GeneralizedAlpha``.
    Under ``vmap`` the decision stays per lane (:func:`lazy`): a batched iteration refactors
    only when some lane still iterating needs it, and only those lanes take the new factors."""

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



def trust_region(a, dn, max_step):
    """The step length ``a`` capped so that the step ``a·δ`` stays within the trust region,
    ``min(a, max_step / max|w·δ|)`` (``dn`` = max|w·δ|)."""
    return jnp.minimum(a, max_step / jnp.maximum(dn, jnp.finfo(jnp.result_type(dn)).tiny))


# ---------------------------------------------------------------------------------------------
# Termination: when a Newton solve stops
# ---------------------------------------------------------------------------------------------


def _wmax(x, w):
    return jnp.max(jnp.abs(x * w))


class AbstractTermination(eqx.Module):
    """When a Newton solve has converged (see the module docstring, *Termination*)."""


class ResidualNorm(AbstractTermination):
    """Converged when ``max|r(x)| ≤ max(rtol·max|r(x₀)|, atol)`` (tested before each iteration)."""

    rtol: float = 0.0
    atol: float = 0.0

    def met(self, res, tol):
        """The test on a residual max-norm ``res`` against the absolute tolerance ``tol``. Written
        as ``¬(res > tol)`` so that a NaN residual stops the iteration (unconverged: convergence
        also needs a finite residual)."""
        return ~(res > tol)


class CorrectionNorm(AbstractTermination):
    """Converged when the last correction satisfies ``max|w·δ| ≤ atol + rtol·max|w·(x + δ)|``
    (with a lagged Jacobian: ``θ/(1−θ)·max|w·δ| ≤ tol``, θ the measured contraction)."""

    rtol: float = 1e-10
    atol: float = 1e-12

    def tolerance(self, magnitude):
        """The absolute tolerance on ``max|w·δ|`` for an unknown of size ``magnitude``."""
        return self.atol + self.rtol * magnitude

    def met(self, dn, tol):
        return dn <= tol


# ---------------------------------------------------------------------------------------------
# Line search / damping along the Newton correction
# ---------------------------------------------------------------------------------------------


class AbstractLineSearch(eqx.Module):
    """Damping of a Newton correction δ: trial steps α = 1, ½, ¼, … (at most ``steps`` halvings),
    the first that passes :meth:`accepts` is taken, else the last trial."""

    steps: eqx.AbstractVar[int]

    def accepts(self, trial_norm, norm, a):
        """Whether the trial at step length ``a`` with merit ``trial_norm`` passes against the
        merit ``norm`` at the current iterate."""
        raise NotImplementedError

    def merit(self, r, dx, w):
        """The merit of an iterate from its residual ``r`` (or of a correction ``dx``)."""
        raise NotImplementedError

    def trial_merit(self, r_trial, factors, w):
        raise NotImplementedError

    def search(self, trial, r, dx, factors, w):
        """Step length ``α`` along ``dx``: ``trial(a)`` is the residual at the iterate moved by
        ``a·dx``; ``r`` the residual at the iterate; ``factors`` the block LU in use."""
        n0 = self.merit(r, dx, w)
        one = jnp.ones((), dx.dtype)

        def cond(s):
            a, acc, i = s
            return ~acc & (i < self.steps)

        def body(s):
            a, _, i = s
            a = 0.5 * a
            return a, self.accepts(self.trial_merit(trial(a), factors, w), n0, a), i + 1

        acc0 = self.accepts(self.trial_merit(trial(one), factors, w), n0, one)
        a, _, _ = jax.lax.while_loop(cond, body, (one, acc0, 0))
        return a


class NoLineSearch(AbstractLineSearch):
    """Full Newton steps (α = 1; a trust region may still shorten them)."""

    steps: int = eqx.field(default=0, static=True)

    def search(self, trial, r, dx, factors, w):
        return jnp.ones((), dx.dtype)


class Backtracking(AbstractLineSearch):
    """Backtracking on the residual norm: ``‖r(x ⊕ αδ)‖ < (1 − decrease·α)·‖r(x)‖`` for
    α = 1, ½, … (at most ``steps`` halvings). ``norm``: ``"2"`` (default) or ``"max"`` of the
    row-scaled residual. ``decrease > 0`` is Armijo's sufficient-decrease condition; 0 asks only
    for a decrease."""

    steps: int = eqx.field(default=8, static=True)
    decrease: float = eqx.field(default=1e-4, static=True)
    norm: str = eqx.field(default="2", static=True)

    def __check_init__(self):
        if int(self.steps) < 0:
            raise ValueError(f"Backtracking: steps (most halvings of a Newton step) must be ≥ 0; got {self.steps}")
        if not 0.0 <= float(self.decrease) < 1.0:
            raise ValueError(f"Backtracking: decrease (sufficient-decrease factor) must lie in [0, 1); got "
                             f"{self.decrease}")
        if self.norm not in ("2", "max"):
            raise ValueError(f"Backtracking: norm must be '2' or 'max'; got {self.norm!r}")

    def _norm(self, r):
        return jnp.sqrt(jnp.sum(r * r)) if self.norm == "2" else jnp.max(jnp.abs(r))

    def merit(self, r, dx, w):
        return self._norm(r)

    def trial_merit(self, r_trial, factors, w):
        return self._norm(r_trial)

    def accepts(self, trial_norm, norm, a):
        return jnp.isfinite(trial_norm) & (trial_norm < (1.0 - self.decrease * a) * norm)


class NaturalMonotonicity(AbstractLineSearch):
    """Deuflhard's natural-monotonicity test: the simplified correction at the trial point,
    ``δ̄ = −J⁻¹ r(x ⊕ αδ)`` (the factors in hand), must satisfy
    ``‖w·δ̄‖₂ ≤ (1 − α/4)·‖w·δ‖₂`` (at most ``steps`` halvings)."""

    steps: int = eqx.field(default=8, static=True)

    def __check_init__(self):
        if int(self.steps) < 0:
            raise ValueError(f"NaturalMonotonicity: steps (most halvings of a Newton step) must be ≥ 0; got "
                             f"{self.steps}")

    def merit(self, r, dx, w):
        return jnp.sqrt(jnp.sum((dx * w) ** 2))

    def trial_merit(self, r_trial, factors, w):
        return jnp.sqrt(jnp.sum((block_substitute(factors, -r_trial) * w) ** 2))

    def accepts(self, trial_norm, norm, a):
        return jnp.isfinite(trial_norm) & (trial_norm <= (1.0 - 0.25 * a) * norm)


def as_line_search(line_search, steps, *, owner="", increment=True) -> AbstractLineSearch:
    """The line-search policy of an integrator's settings: a policy object as is (``steps`` is then
    ignored); the strings
    ``"natural"``/``"residual"`` with ``steps`` trials (the former spelling ``ls_steps``; 0: no
    line search). ``increment``: the trials count as in the correction-norm Newton (``steps``
    trials, so ``steps − 1`` halvings); else as in the residual-norm Newton (``steps`` halvings).
    Anything else is a ``ValueError`` naming ``line_search``."""
    who = f"{owner}: " if owner else ""
    if isinstance(line_search, AbstractLineSearch):  # the object's steps= counts its halvings
        return line_search
    if line_search not in ("natural", "residual"):
        raise ValueError(f"{who}line_search must be 'natural', 'residual' or a jaxbeam.solvers.newton line-search object "
                         f"(NoLineSearch(), Backtracking(...), NaturalMonotonicity(...)); got {line_search!r}")
    s = int(steps)
    if s < 0:
        raise ValueError(f"{who}ls_steps must be ≥ 0; got {steps}")
    if s == 0:
        return NoLineSearch()
    halvings = s - 1 if increment else s
    if line_search == "natural":
        return NaturalMonotonicity(steps=halvings)
    return Backtracking(steps=halvings, decrease=0.0, norm="2" if increment else "max")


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

    x, r, k = iterate(body, lambda c: ~cond(c), (x0, residual(x0, args), jnp.asarray(0)))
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
# The engine: typed state, one loop, implicit-function derivatives
# ---------------------------------------------------------------------------------------------


class NewtonStats(eqx.Module):
    """Report of a Newton solve: ``iterations``; ``residual`` (with :class:`ResidualNorm` the final
    max-norm of the residual relative to the initial one, with :class:`CorrectionNorm` the last
    correction max|w·δ|); ``converged``; ``linear_ok`` (False when a block LU broke down)."""

    iterations: jax.Array
    residual: jax.Array
    converged: jax.Array
    linear_ok: jax.Array


class NewtonState(eqx.Module):
    """The state of :func:`newton_solve`'s loop: the iterate ``x``; ``residual`` at it (kept with
    :class:`ResidualNorm`, else None); ``iterations``; ``cost`` (iterations weighted 4 for a
    fresh Jacobian, 1 for a lagged one: the ``max_iter`` budget); ``correction`` (last
    max|w·δ|); ``done`` (the termination test passed); ``linear_ok``; ``attempt`` (0, or 1 once
    the fallback guess is tried); ``factors`` (the block LU kept by a lagged Jacobian, else None),
    ``stale`` (they must be refreshed before use) and ``prev_correction`` (the correction they
    produced last, for the contraction θ)."""

    x: Any
    residual: jax.Array | None
    iterations: jax.Array
    cost: jax.Array
    correction: jax.Array
    done: jax.Array
    linear_ok: jax.Array
    attempt: jax.Array
    factors: BlockLU | None
    stale: jax.Array
    prev_correction: jax.Array


class _VectorProblem:
    """The unknown is a vector ``x`` (n, b) and the residual ``residual(x, args)``."""

    def __init__(self, residual):
        self.residual = residual

    def residual_at(self, x, args):
        return self.residual(x, args)

    def jacobian_at(self, x, args):
        return assemble_block_tridiagonal(lambda d: self.residual(d, args), x)

    def trial(self, x, args, dx):
        return lambda a: self.residual(x + a * dx, args)

    def update(self, x, a, dx):
        return x + a * dx

    def magnitude(self, x, dx, w):
        return _wmax(x + dx, w)

    def tangent(self, x, args, dargs, lin_rtol):
        J = self.jacobian_at(x, args)
        _, dr = jax.jvp(lambda a: self.residual(x, a), (args,), (dargs,))
        return block_tridiagonal_solve(J, -dr, rtol=lin_rtol)[0]


class _RetractProblem:
    """The unknown is a configuration ``base`` (any pytree) moved by increments ``δ`` (n, b):
    ``residual(δ, base, args)``, ``retract(base, δ)``."""

    def __init__(self, residual, retract, shape, dtype):
        self.residual, self.retract, self.shape, self.dtype = residual, retract, shape, dtype

    def _d0(self):
        return jnp.zeros(self.shape, self.dtype)

    def residual_at(self, x, args):
        return self.residual(self._d0(), x, args)

    def jacobian_at(self, x, args):
        return assemble_block_tridiagonal(lambda d: self.residual(d, x, args), self._d0())

    def trial(self, x, args, dx):
        return lambda a: self.residual(a * dx, x, args)

    def update(self, x, a, dx):
        return self.retract(x, a * dx)

    def magnitude(self, x, dx, w):
        return _wmax(dx, w)

    def tangent(self, x, args, dargs, lin_rtol):
        d0 = self._d0()
        J = self.jacobian_at(x, args)
        _, dr = jax.jvp(lambda a: self.residual(d0, x, a), (args,), (dargs,))
        dd, _ = block_tridiagonal_solve(J, -dr, rtol=lin_rtol)
        return jax.jvp(lambda d: self.retract(x, d), (d0,), (dd,))[1]


class _Config(eqx.Module):
    termination: AbstractTermination
    line_search: AbstractLineSearch
    reuse: AbstractJacobianReuse
    max_iter: int
    max_step: float
    lin_rtol: float
    accept: Callable | None


def _where(c, a, b):
    return jax.tree.map(lambda u, v: jnp.where(c, u, v), a, b)


def _run(problem, cfg, x0s, args, w, jac0):
    """The Newton loop (see the module docstring): returns ``(x, NewtonStats, factors)``."""
    term, ls, max_iter, max_step = cfg.termination, cfg.line_search, cfg.max_iter, cfg.max_step
    x0 = x0s[0]
    dtype = w.dtype
    tiny = jnp.finfo(dtype).tiny
    inf = jnp.asarray(jnp.inf, dtype)
    lag = isinstance(cfg.reuse, LaggedJacobian)
    theta_max = cfg.reuse.theta_max if lag else 0.2
    by_res = isinstance(term, ResidualNorm)
    ok_of = (lambda x: jnp.asarray(True)) if cfg.accept is None else cfg.accept
    T, F = jnp.asarray(True), jnp.asarray(False)

    def factor_at(x):
        return block_factor(problem.jacobian_at(x, args), cfg.lin_rtol)

    if by_res:
        r0 = problem.residual_at(x0, args)
        n0 = jnp.max(jnp.abs(r0))
        tol_r = jnp.maximum(term.rtol * n0, term.atol)

    def stop(s: NewtonState) -> jax.Array:
        return s.done | (s.cost >= 4 * max_iter) | ~s.linear_ok

    def step(s: NewtonState) -> NewtonState:
        x = s.x
        if lag:
            # refactor only where stale; under vmap only when some lane still iterating is stale
            # (a lane that has stopped is carried unchanged by the batched loop: it asks for none)
            f, ok_f = lazy(s.stale & ~stop(s), lambda: factor_at(x), (s.factors, jnp.asarray(True)))
            fresh = s.stale
        else:
            f, ok_f = factor_at(x)
            fresh = T
        r = problem.residual_at(x, args) if s.residual is None else s.residual  # kept with ResidualNorm
        dx = block_substitute(f, -r)
        ok = ok_f & jnp.all(jnp.isfinite(dx))
        dx = jnp.where(ok, dx, 0.0)
        dn = _wmax(dx, w)
        if by_res:
            quad, reject, lin_fail = F, F, ~ok
        else:
            tol = term.tolerance(problem.magnitude(x, dx, w))
            if lag:
                known = jnp.isfinite(s.prev_correction) & ~fresh  # θ measured with the same factors
                theta = jnp.where(known, dn / jnp.maximum(s.prev_correction, tiny), 0.0)
                quad = jnp.where(fresh, term.met(dn, tol), known & (theta < 1) & (theta * dn <= (1 - theta) * tol))
                # stale factors that contract too slowly (θ > θ_max), break down, or ask for a step
                # beyond the trust region (no θ yet on a solve's first iteration): the update is not
                # taken, and the next iteration refactors at the same point
                reject = ~fresh & (~ok | (known & (theta > theta_max)) | (dn > max_step))
                lin_fail = fresh & ~ok
            else:
                quad, reject, lin_fail = term.met(dn, tol), F, ~ok
        trial = problem.trial(x, args, dx)
        if isinstance(ls, NoLineSearch):
            a = jnp.ones((), dtype)
        elif by_res:
            a = ls.search(trial, r, dx, f, w)
        else:  # a converged correction is taken whole (the search runs only if some lane needs it)
            a = lazy(~quad & ~stop(s), lambda: ls.search(trial, r, dx, f, w), jnp.ones((), dtype))
        if max_step != float("inf"):
            a = trust_region(a, dn, max_step)  # on max|w·δ|
        x_new = problem.update(x, a, dx)
        if lag:
            x_new = _where(reject, x, x_new)
        quad = quad & ~reject
        cost = jnp.where(fresh, 4, 1)  # the iteration cap counts a lagged iteration as ¼
        if by_res:
            r_new = problem.residual_at(x_new, args)
            done = term.met(jnp.max(jnp.abs(r_new)), tol_r)
        else:
            r_new, done = None, quad
        out = NewtonState(x_new, r_new, s.iterations + 1, s.cost + cost, dn, done, s.linear_ok & ~lin_fail, s.attempt,
                          f if lag else None, reject, jnp.where(reject, inf, dn))
        if len(x0s) == 1:
            return out
        ended = quad | lin_fail | (s.cost + cost >= 4 * max_iter)  # this attempt stops now ...
        failed = ended & ~(quad & ~lin_fail & jnp.all(jnp.isfinite(x_new)) & ok_of(x_new))  # ... without a solution
        restart = failed & (s.attempt == 0)
        fresh_att = NewtonState(x0s[1], None, s.iterations + 1, jnp.asarray(0), inf, F, T, jnp.asarray(1),
                                f if lag else None, T, inf)
        return _where(restart, fresh_att, out)

    if lag:
        f0, valid0 = jac0
        stale0 = ~jnp.asarray(valid0)
    else:  # every iteration refactors: no factors carried
        f0, stale0 = None, T
    init = NewtonState(x0, r0 if by_res else None, jnp.asarray(0), jnp.asarray(0), inf,
                       term.met(n0, tol_r) if by_res else F, T, jnp.asarray(0), f0, stale0, inf)
    s = iterate(step, stop, init)
    if by_res:
        res = jnp.max(jnp.abs(s.residual))
        conv = (res <= tol_r) & jnp.all(jnp.isfinite(s.residual)) & s.linear_ok
        stats = NewtonStats(s.iterations, res / jnp.maximum(n0, tiny), conv, s.linear_ok)
    else:
        conv = s.done & s.linear_ok & jnp.all(jnp.isfinite(s.x)) & ok_of(s.x)
        stats = NewtonStats(s.iterations, jnp.where(jnp.isfinite(s.correction), s.correction, jnp.inf), conv,
                            s.linear_ok)
    return s.x, stats, s.factors


@partial(jax.custom_jvp, nondiff_argnums=(0, 1))
def _engine(problem, cfg, x0s, args, w, jac0):
    return _run(problem, cfg, x0s, args, w, jac0)


def _zero_tangent(tree):
    return jax.tree.map(lambda v: jnp.zeros_like(v) if jnp.issubdtype(v.dtype, jnp.inexact)
                        else np.zeros(v.shape, jax.dtypes.float0), tree)


@_engine.defjvp
def _engine_jvp(problem, cfg, primals, tangents):
    x0s, args, w, jac0 = primals
    dargs = tangents[1]
    x, st, f = _engine(problem, cfg, x0s, args, w, jac0)
    x = checkpoint_name(x, NEWTON_SOLUTION)
    # the exact Jacobian at the solution (lagged factors only steered the iteration)
    dx = problem.tangent(x, args, dargs, cfg.lin_rtol)
    return (x, st, f), (dx, _zero_tangent(st), _zero_tangent(f))


def newton_solve(residual, x0, args, *, retract=None, increment_shape=None, weights=1.0,
                 termination: AbstractTermination = ResidualNorm(), line_search: AbstractLineSearch = NoLineSearch(),
                 jacobian: AbstractJacobianReuse = FreshJacobian(), factors=None, max_iter=25,
                 max_step=float("inf"), lin_rtol=None, fallback=None, accept=None):
    """Solve ``residual = 0`` for a nearest-neighbour-coupled unknown by Newton's method with the
    given policies (see the module docstring).

    Two forms of unknown: with ``retract=None`` the unknown is the array ``x`` (n, b) itself and
    ``residual(x, args)``; otherwise ``x0`` is a configuration (any pytree), ``residual(δ, base,
    args)`` the residual at ``base`` moved by an increment ``δ`` of shape ``increment_shape``
    (n, b), and ``retract(base, δ)`` applies it. Residual block i may depend on unknown blocks
    i−1, i, i+1 only (the Jacobian is block tridiagonal). ``weights`` (broadcast to the increment)
    are the units of the correction norm and of the trust region ``max_step``. ``jacobian``: a
    :class:`LaggedJacobian` needs :class:`CorrectionNorm` and ``factors`` = ``(BlockLU, valid)``
    (:func:`empty_factors` before the first solve). ``fallback``: a second initial guess (vector
    form, :class:`CorrectionNorm`), tried in the same loop when the first attempt fails or ends
    at a solution ``accept(x)`` (a traceable predicate) refuses. ``lin_rtol``: the block LU's
    pivot threshold for breakdown (default 100·eps; 0.0 flags exact zero pivots only).

    Returns ``(x, NewtonStats, factors)`` (``factors`` None unless lagged, then the
    ``BlockLU`` it ended with). Differentiable in ``args`` (implicit function theorem)."""
    reuse = as_jacobian_reuse(jacobian, warn=False)
    problem: _VectorProblem | _RetractProblem
    if retract is None:
        x0 = jnp.asarray(x0)
        shape, dtype = x0.shape, x0.dtype
        problem = _VectorProblem(residual)
    else:
        if increment_shape is None:
            raise ValueError("increment_shape: the (n, b) shape of an increment is needed with retract=")
        dtype = jnp.result_type(*jax.tree.leaves(x0))
        shape = tuple(increment_shape)
        problem = _RetractProblem(residual, retract, shape, dtype)
    if not isinstance(termination, AbstractTermination):
        raise ValueError(f"termination must be ResidualNorm(...) or CorrectionNorm(...); got {termination!r}")
    if not isinstance(line_search, AbstractLineSearch):
        raise ValueError(f"line_search must be NoLineSearch(), Backtracking(...) or NaturalMonotonicity(...); got "
                         f"{line_search!r}")
    correction = isinstance(termination, CorrectionNorm)
    if isinstance(reuse, LaggedJacobian) and (not correction or factors is None):
        raise ValueError("jacobian=LaggedJacobian() needs termination=CorrectionNorm(...) and factors=(BlockLU, valid)")
    if fallback is not None and (retract is not None or not correction):
        raise ValueError("fallback= needs a vector unknown (retract=None) and termination=CorrectionNorm(...)")
    if isinstance(termination, CorrectionNorm) and retract is not None and float(termination.rtol) != 0.0:
        raise ValueError("termination=CorrectionNorm(rtol>0) needs a vector unknown (retract=None): the size of a "
                         "configuration is not defined")
    if int(max_iter) < 1:
        raise ValueError(f"max_iter must be ≥ 1; got {max_iter}")
    lin = 100 * float(jnp.finfo(dtype).eps) if lin_rtol is None else float(lin_rtol)
    w = jax.lax.stop_gradient(jnp.broadcast_to(jnp.asarray(weights, dtype), shape))
    x0s = (x0,) if fallback is None else (x0, fallback)
    jac0 = None if factors is None else jax.tree.map(jax.lax.stop_gradient, factors)
    cfg = _Config(termination, line_search, reuse, int(max_iter), float(max_step), lin, accept)
    x, st, f = _engine(problem, cfg, x0s, args, w, jac0)
    return x, st, None if f is None else jax.tree.map(jax.lax.stop_gradient, f)


def newton_block(
    residual, retract, base0, args, d0, *, rtol=None, atol=0.0, max_iter=30, ls_steps=12, lin_rtol=None
):
    """Newton's method for a rod-shaped problem with a block-tridiagonal Jacobian:
    :func:`newton_solve` with :class:`ResidualNorm` ``(rtol, atol)`` and :class:`Backtracking` on
    the residual max-norm (``ls_steps`` halvings, plain decrease).

    ``residual(delta, base, args)`` maps an increment ``delta`` (n, b) about the configuration
    ``base`` (any pytree, e.g. positions and rotations) to a residual (n, b) in which block i
    depends only on blocks i−1, i, i+1 of ``delta``; ``retract(base, delta)`` applies an increment
    (e.g. ``φ + dφ``, ``R exp(dθ)``); ``d0`` is the zero increment. Stops at
    ``max|r| ≤ max(rtol·max|r₀|, atol)`` (default ``rtol = 1e3·eps``). ``lin_rtol`` is the block
    LU's pivot threshold for breakdown (default 100·eps relative to the block; pass 0.0 for badly
    scaled but well-posed Jacobians).

    Returns ``(base, NewtonStats)``. The solution is differentiable with respect to ``args`` by
    the implicit function theorem (one block solve per tangent; reverse mode by transposition),
    never through the iterations. The caller decides what to do with an unconverged result."""
    if rtol is None:
        rtol = 1e3 * float(jnp.finfo(d0.dtype).eps)
    ls = NoLineSearch() if int(ls_steps) == 0 else Backtracking(steps=int(ls_steps), decrease=0.0, norm="max")
    x, st, _ = newton_solve(residual, base0, args, retract=retract, increment_shape=d0.shape,
                            termination=ResidualNorm(float(rtol), float(atol)), line_search=ls, max_iter=max_iter,
                            lin_rtol=lin_rtol)
    return x, st


def newton_increment(residual, x0, args, weights, *, rtol=1e-10, atol=1e-12, max_iter=25, ls_steps=8, lin_rtol=0.0,
                     natural=False, max_step=float("inf"), fallback=None, accept=None, jacobian=None, theta_max=0.2,
                     line_search=None):
    """Newton's method for ``residual(x, args) = 0`` (x (n, b), nearest-neighbour coupled) that
    stops on the size of the Newton correction (:class:`CorrectionNorm`): :func:`newton_solve`
    in vector form. Damping: ``line_search`` (a policy object), or from the former settings
    ``ls_steps`` trials of backtracking on the residual 2-norm or, with ``natural=True``, of
    Deuflhard's test (0: none). ``max_step``: trust region on ``max|w·δ|``. ``jacobian``: None
    (fresh at every iteration), or ``(factors, valid)`` from a previous solve for a
    :class:`LaggedJacobian` ``(theta_max)``; then the factors it ended with are returned too.
    Returns ``(x, NewtonStats)`` (or ``(x, NewtonStats, factors)``)."""
    if line_search is None:
        line_search = as_line_search("natural" if natural else "residual", ls_steps)
    reuse = FreshJacobian() if jacobian is None else LaggedJacobian(theta_max=theta_max)
    x, st, f = newton_solve(residual, x0, args, weights=weights, termination=CorrectionNorm(float(rtol), float(atol)),
                            line_search=line_search, jacobian=reuse, factors=jacobian, max_iter=max_iter,
                            max_step=max_step, lin_rtol=lin_rtol, fallback=fallback, accept=accept)
    return (x, st) if jacobian is None else (x, st, f)


def empty_factors(n, b, dtype):
    """Placeholder block-LU factors (n blocks of size b) marked invalid, ``(factors, False)``: the
    ``factors`` of a lagged Newton before its first solve."""
    z = jnp.zeros((n, b, b), dtype)
    return BlockLU(z, z, z), jnp.asarray(False)
