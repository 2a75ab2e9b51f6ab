"""Diagnostics of a state: energies (3.5), power terms (3.14), momenta (3.15)/(3.17), length
(3.24) and internal forces. All functions take one state; ``jax.vmap`` them over save times."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from ..geometry.lie import mv
from .dissipation import rayleigh_forces
from .energy import (
    applied_forces,
    elastic_energy,
    gravity_energy,
    internal_forces,
    kinetic_energy,
    magnetic_energy,
)
from .scene import RodState, Scene

__all__ = [
    "feeder_reaction",
    "Energies",
    "energies",
    "field_power",
    "load_power",
    "linear_momentum",
    "angular_momentum",
    "momentum_scales",
    "deformed_length",
    "internal_forces",
]


class Energies(eqx.Module):
    """Parts of the total energy H = K + E + U (J)."""

    kinetic: jax.Array
    elastic: jax.Array
    gravity: jax.Array
    magnetic: jax.Array

    @property
    def total(self):
        return self.kinetic + self.elastic + self.gravity + self.magnetic


def energies(scene: Scene, state: RodState, t=0.0) -> Energies:
    """Kinetic (2.7), elastic (2.8) and potential (2.10) energy of the discrete rod."""
    rod = scene.rod
    z = jnp.zeros((), state.phi.dtype)
    grav = z if scene.gravity is None else gravity_energy(rod, scene.gravity, state.phi)
    mag = z if scene.field is None else magnetic_energy(rod, scene.field, state.phi, state.R, t)
    return Energies(kinetic_energy(rod, state.v, state.omega), elastic_energy(rod, state.phi, state.R, stretch=scene.constraint is None), grav, mag)


def field_power(scene: Scene, state: RodState, t):
    """The last term of (3.14): −Σ_j (∂_t b(φ_j, t))ᵀ R_j μ_j, the power fed in by a time-varying
    field (zero for a static one)."""
    field = scene.field
    if field is None:
        return jnp.zeros((), state.phi.dtype)
    t = jnp.asarray(t, state.phi.dtype)
    db = jax.vmap(lambda x: jax.jvp(lambda s: field(x, s), (t,), (jnp.ones_like(t),))[1])(state.phi)
    m_space = mv(state.R, scene.rod.node_dipole())
    return -jnp.sum(db * m_space)


def load_power(scene: Scene, state: RodState, t):
    """Power of the external loads: Σ f·v + τ·ω (the f and Θ terms of (3.14))."""
    p = jnp.zeros((), state.phi.dtype)
    w = scene.rod.node_weights()
    for load in scene.loads:
        f, tau = load.nodal(state.phi, state.R, t, w)
        p = p + jnp.sum(f * state.v) + jnp.sum(tau * state.omega)
    return p


def linear_momentum(scene: Scene, state: RodState):
    """Total linear momentum Σ m_j v_j (3.15)."""
    return jnp.sum(scene.rod.node_mass()[:, None] * state.v, 0)


def angular_momentum(scene: Scene, state: RodState, origin=None):
    """Total angular momentum Σ φ_j × m_j v_j + R_j J_j ω_j about ``origin`` (3.17), as a vector
    (the seed's matrix form is ½ hat of it)."""
    rod = scene.rod
    x = state.phi if origin is None else state.phi - origin
    p = rod.node_mass()[:, None] * state.v
    spin = mv(state.R, rod.node_inertia() * state.omega)
    return jnp.sum(jnp.cross(x, p) + spin, 0)


def momentum_scales(scene: Scene, state: RodState):
    """Non-zero normalisers Σ|p_j| and Σ(|φ_j × p_j| + |π_j|) for momentum errors."""
    rod = scene.rod
    p = rod.node_mass()[:, None] * state.v
    pi = rod.node_inertia() * state.omega
    lin = jnp.sum(jnp.linalg.norm(p, axis=-1))
    ang = jnp.sum(jnp.linalg.norm(jnp.cross(state.phi, p), axis=-1) + jnp.linalg.norm(pi, axis=-1))
    return lin, ang


def deformed_length(state: RodState):
    """Length of the deformed centreline Σ|φ_{j+1} − φ_j| (3.24)."""
    return jnp.sum(jnp.linalg.norm(state.phi[1:] - state.phi[:-1], axis=-1))


def feeder_reaction(scene, state, t, acceleration=None, end="left"):
    """Force (spatial, N) and torque (spatial, N·m) that a clamp (a feeder) exerts on the rod's
    end node: ``m a − f`` and ``R(J ω̇ + ω × Jω − τ)`` with the node's applied forces ``f, τ``
    (elastic, contact, gravity, field, loads) and dissipative forces at the state; ``acceleration``
    (6,) = (a, ω̇_body) of the node (default zero: the quasi-static reaction). The insertion force
    along the rod axis ``x₀`` is ``force · R[:, 0]`` of the end."""
    j = 0 if end == "left" else -1
    f, tau = applied_forces(scene, state.phi, state.R, t)
    fd, td = rayleigh_forces(scene, state.phi, state.R, state.v, state.omega)
    rod = scene.rod
    m = rod.node_mass()[j]
    J = rod.node_inertia()[j]
    acc = jnp.zeros(6, state.phi.dtype) if acceleration is None else jnp.asarray(acceleration, state.phi.dtype)
    w = state.omega[j]
    F = m * acc[:3] - f[j] - fd[j]
    T = J * acc[3:] + jnp.cross(w, J * w) - tau[j] - td[j]
    return F, state.R[j] @ T
