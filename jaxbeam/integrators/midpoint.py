"""Implicit variational midpoint integrator (DESIGN.md §3(b)).

Discrete Lagrangian of one step ``q_k → q_{k+1}`` (per node ``Δφ = φ_{k+1} − φ_k``,
``Δθ = log(R_kᵀR_{k+1})``), with the potential at the configuration midpoint:

    L_d = h [ Σ ½ m |Δφ/h|² + ½ (Δθ/h)ᵀ J (Δθ/h) − V(q_mid, t_k + h/2) ],
    q_mid = (½(φ_k + φ_{k+1}), R_k exp(½Δθ)).

The step solves the forced discrete Euler–Lagrange equations in position–momentum form,

    p_k + D₁L_d(q_k, q_{k+1}) + f⁻ = 0,      p_{k+1} = D₂L_d(q_k, q_{k+1}) + f⁺,

for the increment ``(Δφ, Δθ)`` (N+1, 6), with right-trivialised derivatives (autodiff), momenta
``p = (m v, J ω)`` (so the stored ``v, ω`` are the discrete Legendre transform divided by the
lumped inertia). L_d is invariant under rigid motions, so linear and angular momentum of a free,
unloaded rod are conserved exactly (up to the Newton tolerance) — discrete Noether — and the map
is symplectic. Non-potential forces (loads, Kelvin–Voigt damping with strain rates
``(ε_{k+1} − ε_k)/h``, drag with ``Δφ/h``, ``Δθ/h``) are evaluated at q_mid and split
``f⁻ = f⁺ = (h/2)·F`` (discrete Lagrange–d'Alembert), the body torques transported to the frames
of R_k and R_{k+1}. Second order. Useful at moderate steps: with unresolved stiff modes the
energy can grow and Newton can fail (Simo & Tarnow 1992) — use :class:`GeneralizedAlpha` then.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..geometry.lie import mtm, mtv, mv
from ..geometry.strain_map import strain_geometry
from ..model import constraints as K
from ..model.dissipation import drag_force, kv_force
from ..model.energy import load_forces, potential_energy
from ..model.rod import element_strains
from ..model.scene import RodState
from ..solvers.newton import (
    AbstractJacobianReuse,
    AbstractLineSearch,
    CorrectionNorm,
    FreshJacobian,
    LaggedJacobian,
    ResidualNorm,
    as_jacobian_reuse,
    as_line_search,
    empty_factors,
    newton_solve,
)
from . import _common as C
from .base import AbstractIntegrator, StepStats

__all__ = ["ImplicitMidpoint"]


def _mid(phi0, R0, phi1, R1):
    dth = C._vlog(mtm(R0, R1))
    return dth, 0.5 * (phi0 + phi1), R0 @ C._vexp(0.5 * dth)


def _Ld(scene, phi0, R0, phi1, R1, t_mid, h):
    rod = scene.rod
    m = rod.node_mass()
    J = rod.node_inertia()
    dth, phim, Rm = _mid(phi0, R0, phi1, R1)
    dphi = phi1 - phi0
    T = 0.5 * jnp.sum(m * jnp.sum(dphi * dphi, -1)) / (h * h) + 0.5 * jnp.sum(J * dth * dth) / (h * h)
    return h * (T - potential_energy(scene, phim, Rm, t_mid))


def _D(scene, phi0, R0, phi1, R1, t_mid, h, which):
    """Right-trivialised derivative of L_d w.r.t. q_k (which=0) or q_{k+1} (which=1), (N+1, 6)."""
    z = jnp.zeros_like(phi0)

    def fn(e, th):
        if which == 0:
            return _Ld(scene, phi0 + e, R0 @ C._vexp(th), phi1, R1, t_mid, h)
        return _Ld(scene, phi0, R0, phi1 + e, R1 @ C._vexp(th), t_mid, h)

    ge, gt = jax.grad(fn, argnums=(0, 1))(z, z)
    return jnp.concatenate([ge, gt], -1)


def _nonconservative(scene, phi0, R0, phi1, R1, t_mid, h):
    """Loads + damping at the midpoint as (f⁻, f⁺), each (N+1, 6) (or None if there are none)."""
    friction = scene.contact is not None and scene.contact.friction is not None
    fluid = scene.fluid is not None
    if not scene.loads and scene.damping is None and scene.drag is None and not friction and not fluid:
        return None
    rod = scene.rod
    dth, phim, Rm = _mid(phi0, R0, phi1, R1)
    f, tau = load_forces(scene, phim, Rm, t_mid)
    if scene.damping is not None:
        e0, k0 = element_strains(phi0, R0, rod.h)
        e1, k1 = element_strains(phi1, R1, rod.h)
        fk, tk = kv_force(scene, strain_geometry(phim, Rm, rod.h), (e1 - e0) / h, (k1 - k0) / h)
        f, tau = f + fk, tau + tk
    if scene.drag is not None:
        fd, td = drag_force(scene, (phi1 - phi0) / h, dth / h)
        f, tau = f + fd, tau + td
    if friction:  # contact friction at the midpoint, with the step's mean velocities
        from ..environment.contact import friction_forces

        ff, tf = friction_forces(scene.contact, rod, phim, Rm, (phi1 - phi0) / h, dth / h, t_mid)
        f, tau = f + ff, tau + tf
    if fluid:
        from ..environment.fluid import fluid_drag_forces

        f = f + fluid_drag_forces(scene.fluid, rod, phim, (phi1 - phi0) / h, t_mid)
    Em = C._vexp(0.5 * dth)  # body frame at R_mid → body frame at R_k
    tau0 = mv(Em, tau)
    tau1 = mtv(Em, tau)
    return 0.5 * h * jnp.concatenate([f, tau0], -1), 0.5 * h * jnp.concatenate([f, tau1], -1)


def _scale(rod, h):
    m = rod.node_mass()[:, None]
    J = rod.node_inertia()
    s = jnp.concatenate([jnp.broadcast_to(h / (m * rod.length), J.shape), h / J], -1)
    return s / C.roundoff_scale(rod, 0.25 * h * h)


def _residual(delta, base, args):
    scene, st, t_mid, h = args
    rod = scene.rod
    dq = base + delta
    phi1, R1 = C.configuration(st, dq)
    p0 = jnp.concatenate([rod.node_mass()[:, None] * st.v, rod.node_inertia() * st.omega], -1)
    r = p0 + _D(scene, st.phi, st.R, phi1, R1, t_mid, h, 0)
    nc = _nonconservative(scene, st.phi, st.R, phi1, R1, t_mid, h)
    if nc is not None:
        r = r + nc[0]
    r = r * _scale(rod, h)
    return jnp.where(C.free_mask6(scene), r, delta)


def _lam_scale(rod, h):
    """Multiplier unit: λ = s·λ̃ makes the constraint impulse (h/2)λ an O(1) scaled residual."""
    m = jax.lax.stop_gradient(jnp.mean(rod.node_mass()) * rod.length)
    return 2 * m / (h * h) * C.roundoff_scale(rod, 0.25 * h * h)


def _residual_constrained(delta, base, args):
    """RATTLE first stage: ``p_k + D₁L_d + f⁻ + (h/2) f_c(q_k, λ) = 0`` and ``g(q_{k+1}) = 0``;
    unknown (N+1, 9) = (Δq, λ̃) with λ = s·λ̃ (see :mod:`jaxbeam.model.constraints`)."""
    scene, st, t_mid, h = args
    rod = scene.rod
    x = base + delta
    off = K.offset(scene)
    dq, lt = K.unpack(x, off)
    phi1, R1 = C.configuration(st, dq)
    p0 = jnp.concatenate([rod.node_mass()[:, None] * st.v, rod.node_inertia() * st.omega], -1)
    r = p0 + _D(scene, st.phi, st.R, phi1, R1, t_mid, h, 0)
    nc = _nonconservative(scene, st.phi, st.R, phi1, R1, t_mid, h)
    if nc is not None:
        r = r + nc[0]
    fc, tc = K.constraint_forces(rod, st.phi, st.R, _lam_scale(rod, h) * lt)
    r = r + 0.5 * h * jnp.concatenate([fc, tc], -1)
    r = jnp.where(C.free_mask6(scene), r * _scale(rod, h), delta[:, :6])
    g = K.constraint_violation(rod, phi1, R1) * (rod.h / rod.length)[:, None]
    return K.pack_rows(r, g, delta, off)


def _increment_residual(x, args):
    """The step residual as a function of the increment ``x`` itself (the unknown of the
    correction-norm Newton of the lagged Jacobian, :func:`jaxbeam.solvers.newton.newton_solve`); constrained rows
    ``x − target`` in the units of the increment test."""
    scene, target = args[0], args[4]
    return (_residual_constrained if scene.constraint is not None else _residual)(x - target, target, args[:4])


def _unit_weights(rod, b):
    """Units of the increment test: translations in rod lengths, rotations in radians (and the
    scaled multipliers of a constrained rod in units of one)."""
    return jnp.concatenate([jnp.full((3,), 1.0 / rod.length), jnp.ones((b - 3,), rod.h.dtype)])


class ImplicitMidpoint(AbstractIntegrator):
    """Variational midpoint integrator with time step ``dt`` (see the module docstring).

    Newton settings as in :class:`GeneralizedAlpha`: ``rtol``/``atol`` on the dimensionless
    residual (momentum balance scaled to increments in units of ℓ and radians, divided by the
    round-off amplification ``1 + h²ω_e²/4``), ``max_iter``. Damping: ``line_search``, a policy
    object of :mod:`jaxbeam.solvers.newton` (e.g. :class:`~jaxbeam.solvers.newton.Backtracking`), or None (the
    default): backtracking on the residual, ``ls_steps`` halvings (its max-norm with the fresh
    Jacobian, its 2-norm in ``ls_steps`` trials with the lagged one).

    ``jacobian``: :class:`~jaxbeam.FreshJacobian` (default: Newton's method, assembling and
    factoring the Jacobian at every iteration, stopping on the residual) or
    :class:`~jaxbeam.LaggedJacobian` (the simplified Newton of :class:`GeneralizedAlpha`: the
    block-LU factors are kept from iteration to iteration and from step to step and refactored
    only when a lagged iteration contracts by less than ``theta_max``; it stops on the size of
    the Newton correction, ``max|δ| ≤ atol + rtol·max|Δq|`` in units of ℓ and rad, as
    :class:`GeneralizedAlpha` does). Both converge to the same step to the Newton tolerance and
    give the same derivatives (implicit-function tangent with the exact Jacobian at the
    solution)."""

    dt: float
    rtol: float = 1e-10
    atol: float = 1e-12
    max_iter: int = 25
    ls_steps: int = 8
    jacobian: AbstractJacobianReuse | str = FreshJacobian()
    line_search: AbstractLineSearch | None = None

    def __check_init__(self):
        as_jacobian_reuse(self.jacobian, owner="ImplicitMidpoint")
        if self.line_search is not None:
            as_line_search(self.line_search, self.ls_steps, owner="ImplicitMidpoint")
        elif int(self.ls_steps) < 0:
            raise ValueError(f"ImplicitMidpoint: ls_steps must be ≥ 0; got {self.ls_steps}")

    def _line_search(self, lagged):
        if self.line_search is not None:
            return self.line_search
        return as_line_search("residual", self.ls_steps, increment=lagged)

    @property
    def jacobian_reuse(self) -> AbstractJacobianReuse:
        """The Jacobian reuse policy (the former string spellings translated)."""
        return as_jacobian_reuse(self.jacobian, warn=False)

    def check(self, scene, state):
        if not self.dt > 0:
            raise ValueError(f"dt must be positive; got {self.dt}")
        if int(self.max_iter) < 1:
            raise ValueError(f"max_iter must be ≥ 1; got {self.max_iter}")
        K.check_constraint(scene, state)

    def init(self, scene, state, t):
        if isinstance(self.jacobian_reuse, LaggedJacobian):  # block-LU factors carried from step to step
            b = 9 if scene.constraint is not None else 6
            return (empty_factors(state.phi.shape[0], b, state.phi.dtype),)
        return ()

    def step(self, scene, state, aux, t, reference):
        dtype = state.phi.dtype
        h = jnp.asarray(self.dt, dtype)
        t1 = t + h
        t_mid = t + 0.5 * h
        rod = scene.rod
        guess = h * jnp.concatenate([state.v, state.omega], -1)
        guess = C.prescribe_increment(scene, state, guess, t1, reference)
        args = (scene, state, t_mid, h)
        constrained = scene.constraint is not None
        if constrained:
            guess = K.pack(guess, jnp.zeros((rod.n_elements, 3), dtype), K.offset(scene))
        reuse = self.jacobian_reuse
        if isinstance(reuse, LaggedJacobian):  # correction-norm test (the lagged iteration's)
            w = jnp.broadcast_to(_unit_weights(rod, guess.shape[-1]), guess.shape)
            dq, ns, factors = newton_solve(
                _increment_residual, guess, args + (guess,), weights=w,
                termination=CorrectionNorm(float(self.rtol), float(self.atol)), line_search=self._line_search(True),
                jacobian=reuse, factors=aux[0], max_iter=self.max_iter, lin_rtol=0.0,
            )
            aux = ((factors, ns.converged),)
        else:  # residual-norm test about the guess
            dq, ns, _ = newton_solve(
                _residual_constrained if constrained else _residual, guess, args, retract=C.retract_linear,
                increment_shape=guess.shape, termination=ResidualNorm(float(self.rtol), float(self.atol)),
                line_search=self._line_search(False), max_iter=self.max_iter,
            )
        if constrained:
            dq = dq[:, :6]
        phi1, R1 = C.configuration(state, dq)
        p1 = _D(scene, state.phi, state.R, phi1, R1, t_mid, h, 1)
        nc = _nonconservative(scene, state.phi, state.R, phi1, R1, t_mid, h)
        if nc is not None:
            p1 = p1 + nc[1]
        v1 = p1[:, :3] / rod.node_mass()[:, None]
        w1 = p1[:, 3:] / rod.node_inertia()
        new = scene.apply_boundary(RodState(phi1, R1, v1, w1), t1, reference)
        if constrained:  # RATTLE second stage: velocities tangent to the constraint manifold
            v1, w1 = K.project_velocity(scene, new.phi, new.R, new.v, new.omega)
            new = RodState(new.phi, new.R, v1, w1)
        stats = StepStats(ns.iterations.astype(jnp.int32), ns.residual, ns.converged)
        return new, aux, stats
