"""The inextensible, unshearable (Kirchhoff / Euler–Bernoulli) rod: the seed's (4.6), (4.27).

``Scene(rod, ..., constraint=Inextensible())`` replaces the axial and shear energy of every
element by the constraint

    g_e(q) = ε_e(q) − ε₀_e = 0   ∈ ℝ³     (ε_e = R_{e+½}ᵀ(φ_{e+1} − φ_e)/h_e, as in the full model)

with a Lagrange multiplier λ_e ∈ ℝ³ per element. The constraint potential ``Σ_e h_e λ_e·g_e``
enters exactly where the stretching energy ``Σ_e h_e ½ (ε−ε₀)ᵀC(ε−ε₀)`` did, so λ_e *is* the
internal force ``n_e`` in the material frame (the seed's remark after (4.27)); the bending and
torsion energy, inertia, fields, loads and damping are those of the full model. With ``ε₀`` the
rest strain, a rod built from a curved rest shape keeps its discrete rest stretch, and the deformed
length (3.24) ``Σ h_e |ε_e|`` equals the rest length to solver tolerance.

The unknowns of a Newton solve become 9 per node, ``(dφ_j, dθ_j, λ̃)``: the multiplier of element
e is stored with the node e+1 (or e when the right end is the one with a held position), so each
block pairs a free node with the constraint of an element it closes and the clamped end's block
holds 3 dummy slots (equal to zero). The Jacobian stays block tridiagonal with nonsingular 9×9
saddle-point blocks that the block LU (pivoting inside blocks) factors in O(N). This needs one
end whose position is free (clamped–free, pinned–free, free–free: every catheter, guidewire and
cantilever); with both end positions held the constraints cannot be paired with nodes block by
block, and the scene is refused with that reason. Supported by :class:`~jaxbeam.GeneralizedAlpha` (index-3 with scaled
constraint rows and multipliers, Arnold & Brüls 2007), :class:`~jaxbeam.ImplicitMidpoint`
(RATTLE: position constraint at the end of the step, then an M-orthogonal velocity projection, so
the discrete flow stays symplectic on the constraint manifold and velocities are tangent) and
:func:`~jaxbeam.solve_static`. The explicit and planar integrators refuse constrained scenes.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..geometry.lie import exp_so3
from ..solvers.blocktri import assemble_block_tridiagonal, block_tridiagonal_solve
from .rod import element_strains

__all__ = ["Inextensible", "constraint_violation", "constraint_forces", "velocity_violation",
           "project_velocity", "pack", "unpack"]

_vexp = jax.vmap(exp_so3)


class Inextensible(eqx.Module):
    """Kirchhoff constraint: no stretch and no shear (``ε = ε₀`` in every element). The
    constraint rows are scaled like increments in units of ℓ and the multipliers like forces per
    iteration-matrix stiffness, so Newton sees an O(1) saddle-point system at any step size."""


def constraint_violation(rod, phi, R):
    """``g_e = ε_e − ε₀_e`` per element, (N, 3) (dimensionless)."""
    eps, _ = element_strains(phi, R, rod.h)
    return eps - rod.eps0


def constraint_forces(rod, phi, R, lam):
    """Spatial nodal forces and body torques ``−∇(Σ_e h_e λ_e·g_e)`` (right-trivialised) of the
    multipliers ``lam`` (N, 3, material-frame forces), each (N+1, 3)."""

    def pot(p, th):
        return jnp.sum(rod.h[:, None] * lam * constraint_violation(rod, p, R @ _vexp(th)))

    gp, gt = jax.grad(pot, argnums=(0, 1))(phi, jnp.zeros_like(phi))
    return -gp, -gt


def velocity_violation(rod, phi, R, v, omega):
    """Rate of the constraint along the velocity ``(v, ω_body)``: ``ġ = ε̇`` (N, 3) in 1/s."""
    fn = lambda p, th: constraint_violation(rod, p, R @ _vexp(th))
    _, gd = jax.jvp(fn, (phi, jnp.zeros_like(phi)), (v, omega))
    return gd


def constraint_curvature(rod, phi, R, v, omega):
    """``d²/ds² g(φ + s v, R exp(s ω))`` at s = 0 (N, 3): the velocity term of the acceleration
    constraint ``G a + g''(v, v) = 0`` (accelerations in the same Lie-group convention)."""
    fn = lambda s: constraint_violation(rod, phi + s * v, R @ _vexp(s * omega))
    d1 = lambda s: jax.jvp(fn, (s,), (jnp.ones_like(s),))[1]
    return jax.jvp(d1, (jnp.zeros((), phi.dtype),), (jnp.ones((), phi.dtype),))[1]


def offset(scene):
    """1 when element e's multiplier lives in the block of node e+1 (left end position held, or
    both free), 0 when it lives with node e (right end position held)."""
    pf = scene.position_free()
    if not pf[0] and not pf[-1]:
        raise ValueError(
            "constraint=Inextensible() needs one end whose position is free (clamped–free, "
            "pinned–free or free–free); with both end positions held use the full (extensible) "
            "model, e.g. with a large EA and GA")
    return 0 if not pf[-1] else 1


def pack(dq, lam, off):
    """``(N+1, 6)`` increments and ``(N, 3)`` multipliers → the ``(N+1, 9)`` Newton unknown
    (``off`` from :func:`offset`; the unused slot holds zeros)."""
    z = jnp.zeros((1, 3), lam.dtype)
    lam = jnp.concatenate([z, lam] if off else [lam, z], 0)
    return jnp.concatenate([dq, lam], -1)


def unpack(x, off):
    """Inverse of :func:`pack`: ``(increments (N+1, 6), multipliers (N, 3))``."""
    return x[:, :6], (x[1:, 6:] if off else x[:-1, 6:])


def pack_rows(r6, g, x, off):
    """Residual ``(N+1, 9)`` from the node rows ``r6`` (N+1, 6) and constraint rows ``g``
    (N, 3); the unused slot's rows equal the unknown ``x`` there (so it solves to zero)."""
    dummy = x[:1, 6:] if off else x[-1:, 6:]
    g = jnp.concatenate([dummy, g] if off else [g, dummy], 0)
    return jnp.concatenate([r6, g], -1)


def _mean_mass(rod):
    return jax.lax.stop_gradient(jnp.mean(rod.node_mass()))


def project_velocity(scene, phi, R, v, omega):
    """The M-orthogonal projection of ``(v, ω)`` onto the velocities that keep the constraint
    (``ε̇ = 0``) with the constrained end nodes' velocities held: ``V ← V + M⁻¹Gᵀμ`` with
    ``G M⁻¹ Gᵀ μ = −ġ(V)`` (one O(N) block-tridiagonal solve; the matrix couples neighbouring
    elements). Returns ``(v, ω)``. Exact for the linear velocity constraint."""
    rod = scene.rod
    m = rod.node_mass()[:, None]
    J = rod.node_inertia()
    pf = jnp.asarray(scene.position_free())[:, None]
    rf = jnp.asarray(scene.rotation_free())[:, None]
    scale = _mean_mass(rod) * jax.lax.stop_gradient(jnp.mean(rod.h))

    def corrected(mu):
        f, tau = constraint_forces(rod, phi, R, scale * mu)
        return v + jnp.where(pf, f / m, 0.0), omega + jnp.where(rf, tau / J, 0.0)

    def gdot(mu):
        return velocity_violation(rod, phi, R, *corrected(mu))

    z = jnp.zeros((rod.n_elements, 3), phi.dtype)
    A = assemble_block_tridiagonal(gdot, z)
    mu, _ = block_tridiagonal_solve(A, -gdot(z), rtol=0.0)
    return corrected(mu)


def check_constraint(scene, state, rtol=1e-8):
    """Host-side check that ``state`` satisfies the constraint (positions and velocities) of a
    constrained scene; raises ``ValueError`` with the size of the violation and a remedy."""
    if scene.constraint is None:
        return
    if any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves((scene.rod, state))):
        return  # traced (under jit/grad): nothing concrete to check
    rod = scene.rod
    g = np.max(np.abs(np.asarray(constraint_violation(rod, state.phi, state.R))))
    if not g <= rtol:
        raise ValueError(
            f"state violates the Inextensible constraint: max|ε − ε₀| = {g:.3g} (> {rtol:g}). Start "
            "from a configuration with the rest stretch and no shear (e.g. the rest shape, or an "
            "equilibrium from solve_static of the constrained scene).")
    vs = float(np.max(np.abs(np.asarray(state.v)))) / float(rod.length) + float(np.max(np.abs(np.asarray(state.omega))))
    gd = np.max(np.abs(np.asarray(velocity_violation(rod, state.phi, state.R, state.v, state.omega))))
    if not gd <= rtol * max(vs, 1e-300) + 1e-300 and vs > 0:
        raise ValueError(
            f"state.v/state.omega violate the Inextensible constraint: max|ε̇| = {gd:.3g} 1/s for "
            f"velocities of order {vs:.3g} 1/s. Project them first: "
            "v, omega = jaxbeam.model.constraints.project_velocity(scene, phi, R, v, omega).")
