"""Tangent stiffness and natural modes about an equilibrium (dense: N ≲ 200)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..model.energy import applied_forces
from ..model.scene import Scene
from ..runtime.xla_options import filter_jit
from ..solvers.blocktri import assemble_block_tridiagonal
from .layouts import free6, retract_cosserat
from .results import StaticResult

__all__ = ["Modes", "natural_modes", "tangent_stiffness"]


def _raw_residual(scene, phi, R, t):
    """Unscaled (−f, −τ) with constrained rows zeroed."""
    f, tau = applied_forces(scene, phi, R, t)
    pf = jnp.asarray(scene.position_free())[:, None]
    rf = jnp.asarray(scene.rotation_free())[:, None]
    return jnp.where(pf, -f, 0.0), jnp.where(rf, -tau, 0.0)


def _stiffness_dense(scene, phi, R, t):
    """Dense tangent stiffness ∂(−f,−τ)/∂(dφ,dθ) (6(N+1) square), node-major, constrained rows
    and columns zeroed."""
    n1 = phi.shape[0]
    d0 = jnp.zeros((n1, 6), phi.dtype)

    def r(delta):
        p, Rr = retract_cosserat((phi, R), delta)
        a, b = _raw_residual(scene, p, Rr, t)
        return jnp.concatenate([a, b], -1)

    return assemble_block_tridiagonal(r, d0).to_dense()


def _free_mask(scene):
    return free6(scene).reshape(-1)


def tangent_stiffness(scene, state_or_phi, R=None, t=0.0):
    """Tangent stiffness on the free dofs: ``(K, free)`` with ``K`` the dense Jacobian of
    ``−(f, τ)`` w.r.t. ``(dφ_j, dθ_j)`` (node-major, 6 per node) restricted to the free dofs
    (boolean mask ``free`` over the 6(N+1) dofs). Not symmetric for follower loads."""
    phi, R = (state_or_phi.phi, state_or_phi.R) if R is None else (state_or_phi, R)
    free = _free_mask(scene)
    K = _stiffness_dense(scene, phi, R, t)
    return K[np.ix_(free, free)], free


class Modes(eqx.Module):
    """Natural angular frequencies ``omega`` (k,) rad/s (negative values: ``−√|ω²|`` of an
    unstable mode), ``frequencies`` in Hz and mode shapes ``shapes`` (k, N+1, 6): ``(dφ, dθ)``
    per node, mass-normalised (xᵀ M x = 1)."""

    omega: jax.Array
    shapes: jax.Array

    @property
    def frequencies(self):
        """Natural frequencies in Hz."""
        return self.omega / (2 * jnp.pi)


def natural_modes(scene: Scene, equilibrium=None, n_modes=6, t=0.0) -> Modes:
    """Small vibrations about an equilibrium (a :class:`StaticResult` or :class:`RodState`;
    default the rest state): the generalised eigenproblem ``K x = ω² M x`` on the free dofs with
    the symmetric part of the tangent stiffness (prestress, field and follower loads included) and
    ``M = diag(m_j, m_j, m_j, J_j)`` (lumped). Dense ``eigh``: N ≲ 200."""
    st = scene.initial_state() if equilibrium is None else (
        equilibrium.state if isinstance(equilibrium, StaticResult) else equilibrium)
    return _modes(scene, st.phi, st.R, jnp.asarray(t, st.phi.dtype), int(n_modes))


@filter_jit
def _modes(scene, phi, R, t, n_modes):
    K, free = tangent_stiffness(scene, phi, R, t)
    rod = scene.rod
    mass = jnp.concatenate([jnp.repeat(rod.node_mass()[:, None], 3, 1), rod.node_inertia()], 1).reshape(-1)[free]
    w = 1 / jnp.sqrt(mass)
    A = 0.5 * (K + K.T) * w[:, None] * w[None, :]
    lam, V = jnp.linalg.eigh(A)
    lam, V = lam[:n_modes], V[:, :n_modes] * w[:, None]
    full = jnp.zeros((free.size, V.shape[1]), V.dtype).at[np.nonzero(free)[0]].set(V)
    shapes = full.T.reshape(V.shape[1], phi.shape[0], 6)
    return Modes(jnp.sign(lam) * jnp.sqrt(jnp.abs(lam)), shapes)
