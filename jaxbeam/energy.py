"""Discrete energies of a scene and the generalised forces they produce.

Energy first: elastic (2.8) with rest strains, gravity and magnetic potential (2.10), kinetic
(2.7). Forces are minus the gradient of the discrete potential with rotations perturbed on the
right, ``R_j exp(hat(δθ_j))``, so torques come out as physical body-frame vectors. They are
written out in closed form (the elastic ones through the transpose of the strain map,
:mod:`jaxbeam.strain_map`), so that their derivatives — Newton Jacobians, gradients through
rollouts — are first-order automatic differentiation, not second derivatives of the energy; a
test checks them against the automatic gradient of the energies. The magnetic torque ``μ × Rᵀb``
and force ``(∂φb)ᵀRμ`` follow from the energy with the correct sign (the seed's (2.43)/(3.1)
print the couple with the opposite sign; its power balance (3.6) has it right).
"""

from __future__ import annotations

from functools import partial

import equinox as eqx
import jax
import jax.numpy as jnp

from .lie import log_so3
from .rod import Rod, element_strains
from .strain_map import strain_geometry, strain_pullback

__all__ = [
    "elastic_energy",
    "gravity_energy",
    "magnetic_energy",
    "potential_energy",
    "kinetic_energy",
    "applied_forces",
    "load_forces",
    "elastic_forces",
    "magnetic_forces",
    "internal_forces",
    "dissipative_forces",
]


@partial(jax.jit, static_argnames="stretch")
def elastic_energy(rod: Rod, phi, R, stretch=True):
    """Σ_j h_j [½(ε−ε₀)ᵀC(ε−ε₀) + ½(κ−κ₀)ᵀK(κ−κ₀)]; ``stretch=False`` leaves out the axial and
    shear term (the Kirchhoff rod, whose stretch and shear are constrained instead)."""
    eps, kappa = element_strains(phi, R, rod.h)
    de, dk = eps - rod.eps0, kappa - rod.kappa0
    e = jnp.sum(rod.K * dk * dk, -1)
    if stretch:
        e = e + jnp.sum(rod.C * de * de, -1)
    return 0.5 * jnp.sum(rod.h * e)


def gravity_energy(rod: Rod, gravity, phi):
    """−Σ_j m_j gᵀφ_j (``gravity`` is the acceleration vector, e.g. (0, 0, −9.81))."""
    return -jnp.sum(rod.node_mass() * (phi @ jnp.asarray(gravity, phi.dtype)))


def magnetic_energy(rod: Rod, field, phi, R, t):
    """−Σ_j b(φ_j, t)ᵀ R_j μ_j with the lumped nodal dipoles μ_j (material frame)."""
    b = jax.vmap(field, in_axes=(0, None))(phi, t)
    m_space = jnp.einsum("nij,nj->ni", R, rod.node_dipole())
    return -jnp.sum(b * m_space)


def potential_energy(scene, phi, R, t):
    """Elastic + gravity + magnetic potential of the scene; absent terms are not traced."""
    V = elastic_energy(scene.rod, phi, R, stretch=getattr(scene, "constraint", None) is None)
    if scene.gravity is not None:
        V = V + gravity_energy(scene.rod, scene.gravity, phi)
    if scene.field is not None:
        V = V + magnetic_energy(scene.rod, scene.field, phi, R, t)
    return V


@jax.jit
def kinetic_energy(rod: Rod, v, omega):
    """Σ_j ½ m_j|v_j|² + ½ ω_jᵀ J_j ω_j (lumped; ``omega`` in the body frame)."""
    return 0.5 * jnp.sum(rod.node_mass() * jnp.sum(v * v, -1)) + 0.5 * jnp.sum(
        rod.node_inertia() * omega * omega
    )


def elastic_forces(rod: Rod, phi, R, stretch=True):
    """Minus the gradient of :func:`elastic_energy`: nodal spatial forces and body torques
    (N+1, 3), in closed form (:func:`jaxbeam.strain_map.strain_pullback` of the section stresses
    ``h C(ε−ε₀)``, ``h K(κ−κ₀)``)."""
    g = strain_geometry(phi, R, rod.h)
    hh = rod.h[:, None]
    nu = hh * rod.C * (g.eps - rod.eps0) if stretch else jnp.zeros_like(g.eps)
    gp, gt = strain_pullback(g, nu, hh * rod.K * (g.kappa - rod.kappa0))
    return -gp, -gt


def magnetic_forces(rod: Rod, field, phi, R, t):
    """Minus the gradient of :func:`magnetic_energy`: the field-gradient force ``(∂φb)ᵀRμ`` and
    the body torque ``μ × Rᵀb`` of the nodal dipoles."""
    mu = rod.node_dipole()
    b, pull = jax.vjp(lambda p: jax.vmap(field, in_axes=(0, None))(p, t), phi)
    (f,) = pull(jnp.einsum("nij,nj->ni", R, mu))
    return f, jnp.cross(mu, jnp.einsum("nji,nj->ni", R, b))


@eqx.filter_jit
def applied_forces(scene, phi, R, t):
    """Nodal spatial forces ``f`` (N+1, 3) and body torques ``tau`` (N+1, 3) from the potential
    (minus its gradient with rotations perturbed on the right, in closed form) and the external
    loads, at time ``t``. Constrained nodes are not masked here."""
    f, tau = elastic_forces(scene.rod, phi, R, stretch=getattr(scene, "constraint", None) is None)
    if scene.gravity is not None:
        f = f + scene.rod.node_mass()[:, None] * jnp.asarray(scene.gravity, phi.dtype)
    if scene.field is not None:
        fm, tm = magnetic_forces(scene.rod, scene.field, phi, R, t)
        f, tau = f + fm, tau + tm
    fl, tl = load_forces(scene, phi, R, t)
    return f + fl, tau + tl


def load_forces(scene, phi, R, t):
    """Sum of the external loads' nodal forces and body torques (N+1, 3) at ``(φ, R)``, time
    ``t`` (zeros when the scene has none)."""
    f, tau = jnp.zeros_like(phi), jnp.zeros_like(phi)
    w = scene.rod.node_weights()
    for load in scene.loads:
        fl, tl = load.nodal(phi, R, t, w)
        f, tau = f + fl, tau + tl
    return f, tau


def dissipative_forces(scene, phi, R, phi_prev, R_prev, dt, prev_strains=None):
    """Discrete Lagrange–d'Alembert dissipative forces for the step ``(φ_prev, R_prev) → (φ, R)``.

    Kelvin–Voigt damping uses the strain rates ``(ε(q) − ε(q_prev))/Δt`` and ``(κ(q) − κ(q_prev))/Δt``
    (``prev_strains``: the strains ``(ε, κ)`` of ``q_prev`` when the caller has them, e.g. carried
    from the previous step, so that they are not computed again);
    drag uses ``(φ − φ_prev)/Δt`` and ``log(R_prevᵀR)/Δt``. Each is minus the gradient
    (right-trivialised) of a quadratic pseudo-potential evaluated at ``q``, i.e. the force of the
    Rayleigh potential (3.3) at the step's mean rates (the rotational drag torque is
    ``−c_rot w log(R_prevᵀR)/Δt`` exactly, since ``dexp_r_inv(θ)ᵀθ = θ``). Returns zeros when the
    scene has neither."""
    f, tau = jnp.zeros_like(phi), jnp.zeros_like(phi)
    rod = scene.rod
    if scene.damping is not None:
        g = strain_geometry(phi, R, rod.h)
        eps_p, kap_p = element_strains(phi_prev, R_prev, rod.h) if prev_strains is None else prev_strains
        hh = rod.h[:, None] / dt
        gp, gt = strain_pullback(g, hh * scene.damping.F * (g.eps - eps_p), hh * scene.damping.G * (g.kappa - kap_p))
        f, tau = f - gp, tau - gt
    if scene.drag is not None:
        w = rod.node_weights()
        if not _static_zero(scene.drag.c):
            f = f - (jnp.broadcast_to(scene.drag.c, w.shape) * w)[:, None] / dt * (phi - phi_prev)
        if not _static_zero(scene.drag.c_rot):  # (a Python 0: no rotational drag, nothing traced)
            cr = (jnp.broadcast_to(scene.drag.c_rot, w.shape) * w)[:, None] / dt
            tau = tau - cr * jax.vmap(log_so3)(jnp.einsum("nji,njk->nik", R_prev, R))
    return f, tau


def _static_zero(x):
    """True for a coefficient given as the Python number 0 (an array, even of zeros, may be a
    design variable and is kept)."""
    return isinstance(x, (int, float)) and x == 0


def internal_forces(rod: Rod, phi, R):
    """Internal force ``n = C(ε−ε₀)`` and moment ``m = K(κ−κ₀)`` per element (N, 3), physical
    vectors in the element's material frame (the seed's M of (2.16) is ``½ hat(m)``)."""
    eps, kappa = element_strains(phi, R, rod.h)
    return rod.C * (eps - rod.eps0), rod.K * (kappa - rod.kappa0)
