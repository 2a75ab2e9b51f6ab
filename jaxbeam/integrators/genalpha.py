"""Lie-group generalized-α (DESIGN.md §3(c); Arnold & Brüls 2007, Brüls–Cardona–Arnold 2012).

Configuration space ℝ³ × SO(3) per node (positions spatial, rotations perturbed on the right,
angular velocity in the body frame). With step ``h``, generalized velocities ``V = (v, ω)``, true
accelerations ``V̇`` and the algorithmic accelerations ``a``:

    Δq_n   = h V_n + h²(½ − β) a_n + h² β a_{n+1},   φ_{n+1} = φ_n + Δφ,  R_{n+1} = R_n exp(Δθ),
    V_{n+1} = V_n + h(1 − γ) a_n + h γ a_{n+1},
    (1 − α_m) a_{n+1} + α_m a_n = (1 − α_f) V̇_{n+1} + α_f V̇_n,
    m v̇_{n+1} = f(q_{n+1}, V_{n+1}, t_{n+1}),   J ω̇_{n+1} + ω × Jω = τ(q_{n+1}, V_{n+1}, t_{n+1}),

with α_m = (2ρ∞−1)/(ρ∞+1), α_f = ρ∞/(ρ∞+1), γ = ½ + α_f − α_m, β = ¼(γ + ½)²: second order,
unconditionally stable on linear problems, spectral radius ρ∞ at h·ω → ∞ (ρ∞ = 1: no numerical
damping, the trapezoidal rule). The unknown of the Newton solve is the increment Δq (N+1, 6); the
residual is the equation of motion scaled by β h²/(m ℓ) (translation) and β h²/J (rotation), so
it is dimensionless and its Jacobian ≈ identity + (β h² ω²)·stiffness; it is further divided by
``1 + β h² ω_e²`` (ω_e² = stiffest element stiffness over its inertia), the factor by which
round-off in the elastic forces grows, so ``atol`` is a tolerance above the round-off floor. Forces: the potential
(elastic, gravity, field), the loads, Kelvin–Voigt damping from the exact strain rates of V and
drag, all at t_{n+1}. Constrained nodes: their rows are ``r = delta`` about the prescribed
increment (moving bases included); their v, ω are then set by ``scene.apply_boundary``.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from ..energy import applied_forces
from ..newton import newton_block
from ..scene import RodState
from . import _common as C
from .base import AbstractIntegrator, StepStats

__all__ = ["GeneralizedAlpha", "genalpha_parameters"]


def genalpha_parameters(rho_inf):
    """``(α_m, α_f, γ, β)`` of the Chung–Hulbert family for spectral radius ``ρ∞`` ∈ [0, 1]
    (``ρ∞`` may be a JAX array, e.g. to vmap over it or avoid recompiling)."""
    r = rho_inf if isinstance(rho_inf, jax.Array) else float(rho_inf)
    am = (2 * r - 1) / (r + 1)
    af = r / (r + 1)
    g = 0.5 + af - am
    b = 0.25 * (g + 0.5) ** 2
    return am, af, g, b


def _kinematics(dq, V_n, a_n, vd_n, h, am, af, g, b):
    a1 = (dq - h * V_n - h * h * (0.5 - b) * a_n) / (h * h * b)
    V1 = V_n + h * (1 - g) * a_n + h * g * a1
    vd1 = ((1 - am) * a1 + am * a_n - af * vd_n) / (1 - af)
    return a1, V1, vd1


def _residual(delta, base, args):
    scene, st, a_n, vd_n, t1, h, coef = args
    am, af, g, b = coef
    rod = scene.rod
    dq = base + delta
    phi1, R1 = C.configuration(st, dq)
    V_n = jnp.concatenate([st.v, st.omega], -1)
    _, V1, vd1 = _kinematics(dq, V_n, a_n, vd_n, h, am, af, g, b)
    v1, w1 = V1[:, :3], V1[:, 3:]
    f, tau = applied_forces(scene, phi1, R1, t1)
    fd, td = C.rayleigh_forces(scene, phi1, R1, v1, w1)
    m = rod.node_mass()[:, None]
    J = rod.node_inertia()
    ell = rod.length
    rt = (m * vd1[:, :3] - f - fd) * (b * h * h / (m * ell))
    rr = (J * vd1[:, 3:] + jnp.cross(w1, J * w1) - tau - td) * (b * h * h / J)
    r = jnp.concatenate([rt, rr], -1) / C.roundoff_scale(rod, b * h * h)
    return jnp.where(C.free_mask6(scene), r, delta)


class GeneralizedAlpha(AbstractIntegrator):
    """Lie-group generalized-α with time step ``dt`` and spectral radius ``rho_inf`` ∈ [0, 1].

    Newton (block-tridiagonal Jacobian by coloured JVPs, O(N) block LU, backtracking line search)
    stops at ``max|r| ≤ max(rtol·max|r₀|, atol)`` on the dimensionless residual (increments in
    units of the rod length and radians) or after ``max_iter`` iterations; an unconverged step is
    reported in :class:`StepStats` and :func:`jaxbeam.simulate` raises ``SimulationError`` naming
    the step and time (``throw=False`` returns the flagged Solution instead)."""

    dt: float
    rho_inf: float = 0.8
    rtol: float = 1e-10
    atol: float = 1e-12
    max_iter: int = 25
    ls_steps: int = 8

    def check(self, scene, state):
        if not self.dt > 0:
            raise ValueError(f"dt must be positive; got {self.dt}")
        if not 0.0 <= float(self.rho_inf) <= 1.0:
            raise ValueError(f"rho_inf (spectral radius at infinite frequency) must lie in [0, 1]; got {self.rho_inf}")
        if int(self.max_iter) < 1:
            raise ValueError(f"max_iter must be ≥ 1; got {self.max_iter}")

    def init(self, scene, state, t):
        vd0 = C.accelerations(scene, state.phi, state.R, state.v, state.omega, t)
        return vd0, vd0  # (a_0, V̇_0)

    def step(self, scene, state, aux, t, reference):
        dtype = state.phi.dtype
        h = jnp.asarray(self.dt, dtype)
        coef = genalpha_parameters(self.rho_inf)
        am, af, g, b = coef
        a_n, vd_n = aux
        t1 = t + h
        V_n = jnp.concatenate([state.v, state.omega], -1)
        guess = h * V_n + h * h * 0.5 * a_n  # predictor a_{n+1} = a_n
        guess = C.prescribe_increment(scene, state, guess, t1, reference)
        args = (scene, state, a_n, vd_n, t1, h, coef)
        dq, ns = newton_block(
            _residual, C.retract_linear, guess, args, jnp.zeros_like(guess),
            rtol=self.rtol, atol=self.atol, max_iter=self.max_iter, ls_steps=self.ls_steps,
        )
        a1, V1, vd1 = _kinematics(dq, V_n, a_n, vd_n, h, am, af, g, b)
        phi1, R1 = C.configuration(state, dq)
        new = scene.apply_boundary(RodState(phi1, R1, V1[:, :3], V1[:, 3:]), t1, reference)
        stats = StepStats(ns.iterations.astype(jnp.int32), ns.residual, ns.converged)
        return new, (a1, vd1), stats
