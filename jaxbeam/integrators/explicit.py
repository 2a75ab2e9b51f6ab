"""Explicit Lie-group variational integrator (DESIGN.md §3(a)).

Translation: Störmer–Verlet. Rotation of every section (Lee–Leok–McClamroch with the Cayley
parametrisation of the relative rotation ``F_k = R_kᵀR_{k+1}``, Demoures et al. for the rod):

    a = Δt (Π_k + ½Δt τ_k),   solve  a = 2/(1+|f|²) (J f + f × J f)  for f  (per node Newton),
    R_{k+1} = R_k cay(f),     Π_{k+1} = Fᵀ(Π_k + ½Δt τ_k) + ½Δt τ_{k+1} + Δt τᵈ,

with body momentum ``Π = J ω`` and torques ``τ`` from the energy. Dissipation (Kelvin–Voigt strain
rate damping and drag) enters as the discrete Lagrange–d'Alembert end-of-step force ``Δt·fᵈ``
computed from the step's strain increments, so no extra implicit solve is needed. The step carries
the forces of its end configuration to the next step, and with Kelvin–Voigt damping its strains
too, so each step evaluates the strain map once.
Symplectic and momentum preserving, second order; conditionally stable (see
:func:`jaxbeam.explicit_stability_limit`), and it needs ``|ω Δt| < π`` per node.
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp

from .._checks import concrete, is_traced
from ..geometry.lie import cayley, hat, mm, mtv
from ..geometry.strain_map import STRAIN_GEOMETRY
from ..model.dissipation import dissipative_forces
from ..model.energy import applied_forces
from ..model.rod import element_strains
from ..model.scene import RodState
from ..solvers.newton import NEWTON_SOLUTION, newton_small
from .base import AbstractIntegrator, StepStats
from .outcome import RESULTS
from .stability import explicit_stability_limit

__all__ = ["ExplicitLGVI"]

#: ``Solution.stability_check`` when the check is switched off
STABILITY_DISABLED = "disabled (check_stability=False)"
#: ``Solution.stability_check`` when the scene's values are tracers
STABILITY_SKIPPED_TRACED = (
    "skipped: the scene is traced (under jax.jit/grad/vmap), so its values are unknown when the "
    "rollout is built; run jaxbeam.explicit_stability_limit(scene) on concrete values to check dt")


def _cayley_residual(f, args):
    a, J = args
    Jf = J * f
    return 2.0 / (1.0 + jnp.dot(f, f)) * (Jf + jnp.cross(f, Jf)) - a


def _cayley_jacobian(f, args):
    """``∂r/∂f = s (diag J + hat(f) diag J − hat(J f)) − s² g fᵀ`` with ``s = 2/(1+|f|²)``,
    ``g = J f + f × J f`` (closed form: one fused kernel per Newton iteration)."""
    _, J = args
    s = 2.0 / (1.0 + jnp.dot(f, f))
    Jf = J * f
    g = Jf + jnp.cross(f, Jf)
    return s * (jnp.diag(J) + hat(f) * J[None, :] - hat(Jf)) - s * s * jnp.outer(g, f)


def _cayley_increment(f):
    """``cay(f) − I = 2/(1+|f|²)(f^ + f^²)``, formed without the identity so that the small
    increment of a step keeps its relative precision (:func:`jaxbeam.geometry.lie.cayley` is ``I`` plus it)."""
    F = hat(f)
    return 2.0 / (1 + jnp.dot(f, f)) * (F + mm(F, F))


def _two_sum(a, b):
    """``(s, e)`` with ``s = fl(a + b)`` and ``s + e = a + b`` exactly (Knuth's TwoSum: no ordering
    of ``|a|``, ``|b|`` needed, so a state component that passes through zero stays exact)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


class Compensation(eqx.Module):
    """The low-order parts a compensated step carries (in its ``aux``) beside the state: the
    rollout's exact state is ``(φ + phi, R + R, v + v, ω + omega)``, and each step adds its
    increment to that sum (:func:`_two_sum`), so the state's rounding does not accumulate over
    the steps. Zero on the constrained nodes (their state is prescribed)."""

    phi: jax.Array
    R: jax.Array
    v: jax.Array
    omega: jax.Array

    @staticmethod
    def zeros(state):
        return Compensation(jnp.zeros_like(state.phi), jnp.zeros_like(state.R), jnp.zeros_like(state.v),
                            jnp.zeros_like(state.omega))


def solve_cayley(a, J, rtol=None, max_iter=20):
    """Cayley vector ``f`` with ``2/(1+|f|²)(J f + f × J f) = a`` for one node (diagonal ``J``).
    Returns ``(f, iterations, relative_residual)``."""
    return newton_small(_cayley_residual, a / (2 * J), (a, J), rtol=rtol, max_iter=max_iter,
                        jacobian=_cayley_jacobian)


class ExplicitLGVI(AbstractIntegrator):
    """Explicit Lie-group variational integrator with time step ``dt``.

    ``rtol``/``max_iter`` control the per-node Cayley Newton solve (default ``10·eps``);
    ``check_stability`` makes :func:`jaxbeam.simulate` refuse a ``dt`` above the estimated stability
    limit (the error reports the estimate); ``newton_tol`` is the relative residual above which a
    step counts as unconverged.

    The stability check runs on the host with concrete values before the rollout is compiled.
    Under ``jax.jit``/``grad``/``vmap`` of a scene built from traced parameters it cannot run and
    is skipped; ``Solution.stability_check`` then says so (check the step with
    :func:`jaxbeam.explicit_stability_limit` on concrete values). Kelvin–Voigt damping lowers the
    stable step, often by an order of magnitude, because the explicit damping force of the
    stiffest modes is the binding limit: for damped rods with large steps use
    :class:`GeneralizedAlpha`."""

    dt: float
    rtol: float | None = None
    max_iter: int = 20
    check_stability: bool = True
    newton_tol: float | None = None
    #: Compensated summation of the state updates (position, rotation, velocities): the step
    #: carries the rounding error of each stored state component in its ``aux``
    #: (:class:`Compensation`) and adds it back with the next increment, the rotation's as the
    #: increment ``R(cay(f) − I)`` formed on its own. Without it, in float32 the rounding of
    #: ``cay(f)`` (entries near 1 carrying an increment of order ``|ω|Δt``) costs orthogonality
    #: alike at every step, and the tip error grows linearly with the step count (up to about
    #: 0.4·steps·eps of the length, :mod:`jaxbeam.runtime.precision`); with it a float32 step takes
    #: about 1.2× as long. ``None``: on for dtypes narrower than float64, off in float64 (whose
    #: rounding is negligible at any affordable step count; the float64 step is then the plain
    #: one, unchanged).
    compensated: bool | None = None
    #: Inside a √-block a recomputed step also keeps the strain map's logarithms θ and half
    #: rotations exp(θ/2) (3 + 9 numbers per element): a faster gradient for about 20 % more
    #: memory (the gradient records in benchmarks/results).
    remat_keep: ClassVar[tuple[str, ...]] = (NEWTON_SOLUTION, STRAIN_GEOMETRY)
    #: An unconverged step is the per-node rotation update's (Cayley) solve.
    unconverged_result: ClassVar = RESULTS.rotation_unconverged

    def check(self, scene, state):
        """Validate the settings and, with ``check_stability``, the step against the stability
        estimate (raises ``ValueError``). Returns the stability report that
        :func:`jaxbeam.simulate` puts in ``Solution.stability_check``."""
        dt = concrete(self.dt)
        if dt is None:
            raise ValueError("dt must be a concrete number (it sets the number of steps); it is traced here")
        dt = float(dt)
        if not dt > 0:
            raise ValueError(f"dt must be positive; got {dt}")
        if scene.constraint is not None:
            raise ValueError("ExplicitLGVI does not support constraint=Inextensible() (an explicit "
                             "step cannot enforce it); use GeneralizedAlpha or ImplicitMidpoint")
        if not self.check_stability:
            return STABILITY_DISABLED
        if is_traced(scene):
            return STABILITY_SKIPPED_TRACED
        # the estimate linearises about the state; a traced initial configuration (gradient with
        # respect to it) is replaced by the rest shape, whose highest mode is practically the same
        about_rest = is_traced((state.phi, state.R))
        est = explicit_stability_limit(scene, None if about_rest else state)
        if dt > est.dt_max:
            damped = ""
            if scene.damping is not None and est.omega_max > 0:
                free = 0.9 * 2.0 / est.omega_max  # the same estimate's undamped limit
                damped = (
                    f" Kelvin–Voigt damping (scene.damping) lowers the explicit stable step here by a factor "
                    f"{free / est.dt_max:.3g} (dt_max = {free:.3g} s without it): a damped rod is best run "
                    "with GeneralizedAlpha (implicit, unconditionally stable), whose step is set by the "
                    "motion instead of the stiffest damped mode.")
            raise ValueError(
                f"dt = {dt:.3g} s exceeds the explicit stability estimate "
                f"dt_max = {est.dt_max:.3g} s (highest mode ω_max = {est.omega_max:.3g} rad/s; "
                f"analytic bound 0.9·min(h/c, 2√(ρI/kGA)) = {est.dt_formula:.3g} s).{damped} Reduce dt, "
                "or use an implicit integrator (GeneralizedAlpha) for large steps; pass "
                "check_stability=False to run anyway."
            )
        where = ", estimated about the rest shape because state0 is traced" if about_rest else ""
        return f"passed (dt = {dt:.3g} s ≤ dt_max = {est.dt_max:.3g} s{where})"

    def is_compensated(self, dtype) -> bool:
        """Whether a rollout in ``dtype`` runs compensated (``compensated``, or by default: the
        dtype is narrower than float64)."""
        if self.compensated is None:
            return jnp.finfo(dtype).bits < 64
        return bool(self.compensated)

    def init(self, scene, state, t):
        f, tau = applied_forces(scene, state.phi, state.R, t)
        aux = (f, tau)
        if scene.damping is not None:
            aux = aux + element_strains(state.phi, state.R, scene.rod.h)
        if self.is_compensated(state.phi.dtype):
            aux = aux + (Compensation.zeros(state),)
        return aux

    def step(self, scene, state, aux, t, reference):
        dt = jnp.asarray(self.dt, state.phi.dtype)
        rod = scene.rod
        m = rod.node_mass()[:, None]
        J = rod.node_inertia()
        rfree = jnp.asarray(scene.rotation_free())
        comp = self.is_compensated(state.phi.dtype)
        aux, lo = (aux[:-1], aux[-1]) if comp else (aux, None)  # split off the Compensation
        f, tau = aux[:2]
        # translation: half kick + drift
        if comp:  # φ + φ_lo += Δt (v + v_lo + ½Δt f/m)
            phi1, phi_lo = _two_sum(state.phi, dt * (state.v + (lo.v + 0.5 * dt * f / m)) + lo.phi)
        else:
            p_half = m * state.v + 0.5 * dt * f
            phi1 = state.phi + dt * p_half / m
        # rotation: implicit Cayley equation per node (constrained nodes get a = 0)
        if comp:
            Pi_half = J * state.omega + (J * lo.omega + 0.5 * dt * tau)
        else:
            Pi_half = J * state.omega + 0.5 * dt * tau
        a = jnp.where(rfree[:, None], dt * Pi_half, 0.0)
        fc, iters, res = jax.vmap(lambda a_, J_: solve_cayley(a_, J_, self.rtol, self.max_iter))(a, J)
        if comp:  # R + R_lo ← (R + R_lo)(I + G), G = cay(f) − I, the increment formed on its own
            G = jax.vmap(_cayley_increment)(fc)
            F = jnp.eye(3, dtype=G.dtype) + G
            R1, R_lo = _two_sum(state.R, mm(state.R, G) + mm(lo.R, F))
        else:
            F = jax.vmap(cayley)(fc)
            R1 = mm(state.R, F)
        t1 = t + dt
        q1 = scene.apply_boundary(RodState(phi1, R1, state.v, state.omega), t1, reference)
        f1, tau1 = applied_forces(scene, q1.phi, q1.R, t1)
        # Kelvin–Voigt: the previous strains are carried; the new ones share the forces' strain map
        strains1 = element_strains(q1.phi, q1.R, rod.h) if scene.damping is not None else ()
        fd, taud = dissipative_forces(scene, q1.phi, q1.R, state.phi, state.R, dt, prev_strains=aux[2:] or None,
                                      t=t1)
        if comp:  # v + v_lo += ½Δt(f + f₁)/m + Δt fᵈ/m;  ω + ω_lo += (Gᵀ Π + ½Δt(τ + τ₁) + Δt τᵈ)/J
            v1, v_lo = _two_sum(state.v, (0.5 * dt * (f + f1) + dt * fd) / m + lo.v)
            w1, w_lo = _two_sum(state.omega, (mtv(G, Pi_half) + 0.5 * dt * (tau + tau1) + dt * taud) / J + lo.omega)
            new = scene.apply_boundary(RodState(q1.phi, q1.R, v1, w1), t1, reference)
            pf = jnp.asarray(scene.position_free())[:, None]
            rf = rfree[:, None]
            lo = Compensation(jnp.where(pf, phi_lo, 0.0), jnp.where(rf[..., None], R_lo, 0.0),
                              jnp.where(pf, v_lo, 0.0), jnp.where(rf, w_lo, 0.0))
        else:
            p1 = p_half + 0.5 * dt * f1 + dt * fd
            Pi1 = mtv(F, Pi_half) + 0.5 * dt * tau1 + dt * taud
            new = scene.apply_boundary(RodState(q1.phi, q1.R, p1 / m, Pi1 / J), t1, reference)
        tol = self.newton_tol if self.newton_tol is not None else 1e3 * float(jnp.finfo(dt.dtype).eps)
        rmax = jnp.max(jnp.where(rfree, res, 0.0))
        stats = StepStats(jnp.max(jnp.where(rfree, iters, 0)), rmax, rmax <= tol)
        return new, (f1, tau1) + strains1 + ((lo,) if comp else ()), stats
