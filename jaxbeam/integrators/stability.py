"""Stability estimate of explicit time stepping.

The highest natural frequency ``ω_max`` of the discrete rod (linearised about a state) is found by
power iteration on ``M^{-1/2} H M^{-1/2}`` with Hessian-vector products of the potential energy
(constrained degrees of freedom removed). Störmer–Verlet is stable for ``Δt < 2/ω_max`` (cut by
``√(1+ζ²) − ζ`` under Kelvin–Voigt damping of ratio ζ at ω_max); we
report ``dt_max = 0.9 · 2/ω_max`` and the analytic bound ``0.9·min(h/c, 2√(ρI/(kGA)))``
(axial wave and rotary-inertia shear mode, DESIGN.md §3(a)).

The estimate runs on the host with concrete values: under ``jax.jit``/``grad``/``vmap`` the
scene's values are tracers, so :func:`jaxbeam.simulate` skips the check there and says so in
``Solution.stability_check``; call :func:`explicit_stability_limit` on the concrete scene to
check the step of a transformed rollout.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import is_traced
from ..geometry.lie import exp_so3
from ..model.energy import potential_energy
from ..runtime.xla_options import filter_jit

__all__ = ["StabilityEstimate", "explicit_stability_limit", "highest_frequency"]


class StabilityEstimate(eqx.Module):
    """``dt_max`` (s), the highest angular frequency ``omega_max`` (rad/s) and ``dt_formula``."""

    dt_max: float
    omega_max: float
    dt_formula: float


@filter_jit
def _power_iteration(scene, phi, R, iterations):
    rod = scene.rod
    m = rod.node_mass()
    J = rod.node_inertia()
    pf = jnp.asarray(scene.position_free(), phi.dtype)[:, None]
    rf = jnp.asarray(scene.rotation_free(), phi.dtype)[:, None]
    sx = pf / jnp.sqrt(m)[:, None]
    sr = rf / jnp.sqrt(J)

    def V(z):
        dphi, dth = z
        return potential_energy(scene, phi + dphi, R @ jax.vmap(exp_so3)(dth), 0.0)

    grad = jax.grad(V)
    zero = (jnp.zeros_like(phi), jnp.zeros_like(phi))

    def op(u):
        x, r = u
        _, (hx, hr) = jax.jvp(grad, (zero,), ((x * sx, r * sr),))
        return hx * sx, hr * sr

    key = jax.random.PRNGKey(0)
    k1, k2 = jax.random.split(key)
    u = (jax.random.normal(k1, phi.shape, phi.dtype) * pf, jax.random.normal(k2, phi.shape, phi.dtype) * rf)

    def norm(u):
        return jnp.sqrt(jnp.sum(u[0] ** 2) + jnp.sum(u[1] ** 2))

    def body(_, c):
        u, lam = c
        u = jax.tree.map(lambda a: a / norm(u), u)
        w = op(u)
        lam = jnp.sum(w[0] * u[0]) + jnp.sum(w[1] * u[1])
        return w, lam

    _, lam = jax.lax.fori_loop(0, iterations, body, (u, jnp.asarray(0.0, phi.dtype)))
    return lam


def highest_frequency(scene, state=None, iterations=200):
    """Estimate of the highest angular frequency (rad/s) of the linearised rod about ``state``
    (concrete values only: raises ``ValueError`` under ``jit``/``grad``/``vmap``)."""
    if is_traced((scene, state)):
        raise ValueError(
            "the stability estimate needs concrete values, but the scene or state is traced (inside "
            "jax.jit/grad/vmap): call it outside the transformation, on the scene built from concrete "
            "parameters")
    phi = scene.rod.rest_phi if state is None else state.phi
    R = scene.rod.rest_R if state is None else state.R
    with jax.ensure_compile_time_eval():  # concrete values inside an outer trace: evaluate now
        lam = float(_power_iteration(scene, phi, R, iterations))
    return float(np.sqrt(max(lam, 0.0)))


def explicit_stability_limit(scene, state=None, safety=0.9, iterations=200):
    """:class:`StabilityEstimate` of the explicit integrator's largest stable step (concrete
    values only; evaluated at once also when called while an outer ``jit`` is tracing)."""
    with jax.ensure_compile_time_eval():
        return _explicit_stability_limit(scene, state, safety, iterations)


def _explicit_stability_limit(scene, state, safety, iterations):
    rod = scene.rod
    w = highest_frequency(scene, state, iterations)
    h = np.asarray(rod.h)
    c = np.sqrt(np.asarray(rod.C[:, 0]) / np.asarray(rod.rhoA))  # √(EA/ρA) = √(E/ρ)
    shear = 2 * np.sqrt(np.asarray(rod.rhoJ[:, 1:]) / np.asarray(rod.C[:, 1:]).clip(1e-300))
    formula = safety * float(min(np.min(h / c), np.min(shear)))
    dt = safety * 2.0 / w if w > 0 else float("inf")
    if scene.damping is not None and w > 0:
        # Kelvin–Voigt damping applied explicitly: Verlet with damping ratio ζ is stable for
        # ω Δt < 2(√(1+ζ²) − ζ); ζ_max ≈ ½ ω_max · max(F/C, G/K) (stiffness-proportional bound)
        ratio = max(
            float(np.max(np.asarray(jnp.broadcast_to(scene.damping.F, rod.C.shape)) / np.asarray(rod.C).clip(1e-300))),
            float(np.max(np.asarray(jnp.broadcast_to(scene.damping.G, rod.K.shape)) / np.asarray(rod.K).clip(1e-300))),
        )
        zeta = 0.5 * w * ratio
        dt = dt * (np.sqrt(1 + zeta**2) - zeta)
        formula = formula * (np.sqrt(1 + zeta**2) - zeta)
    return StabilityEstimate(dt_max=dt, omega_max=w, dt_formula=formula)
