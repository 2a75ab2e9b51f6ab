"""Helpers shared by the implicit integrators and the diffrax route (not public API): free masks,
increments and boundary prescriptions, the state's forces and accelerations, scales of the Newton
residuals. The Newton solves themselves are :mod:`jaxbeam.solvers.newton`'s."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..geometry.lie import exp_so3, log_so3, mtm
from ..model.dissipation import rayleigh_forces
from ..model.scene import RodState

_vexp = jax.vmap(exp_so3)
_vlog = jax.vmap(log_so3)


def free_mask6(scene):
    """(N+1, 6) boolean mask of the free unknowns (position components, then rotation)."""
    pf = jnp.asarray(scene.position_free())[:, None]
    rf = jnp.asarray(scene.rotation_free())[:, None]
    return jnp.concatenate([jnp.broadcast_to(pf, (scene.n_nodes, 3)), jnp.broadcast_to(rf, (scene.n_nodes, 3))], -1)


def retract_linear(base, delta):
    """The Newton unknown is the step increment itself (a vector), so the retraction is ``+``."""
    return base + delta


def configuration(state, dq):
    """``(φ + dφ, R exp(dθ))`` for an increment ``dq`` (N+1, 6)."""
    return state.phi + dq[:, :3], state.R @ _vexp(dq[:, 3:])


def prescribe_increment(scene, state, guess, t1, reference):
    """Overwrite the constrained rows of the increment ``guess`` (N+1, 6) with the increments that
    carry the constrained end nodes of ``state`` to their prescribed pose at ``t1``."""
    phi1, R1 = configuration(state, guess)
    tgt = scene.apply_boundary(RodState(phi1, R1, state.v, state.omega), t1, reference)
    dphi = tgt.phi - state.phi
    dth = _vlog(mtm(state.R, tgt.R))
    pf = jnp.asarray(scene.position_free())[:, None]
    rf = jnp.asarray(scene.rotation_free())[:, None]
    return jnp.concatenate([jnp.where(pf, guess[:, :3], dphi), jnp.where(rf, guess[:, 3:], dth)], -1)


def state_forces(scene, phi, R, v, omega, t):
    """The applied forces (:func:`jaxbeam.model.energy.applied_forces`) and the Rayleigh forces
    (:func:`rayleigh_forces`) at the state ``(φ, R, v, ω)``, time ``t``, as ``((f, τ), (f_d, τ_d))``.
    With contact and friction both evaluate the obstacles' distances and normals at the same Gauss
    points, so they share one evaluation (and a Newton Jacobian one linearisation of it)."""
    from ..model.energy import applied_forces

    contact = scene.contact
    if contact is None or contact.friction is None:
        return applied_forces(scene, phi, R, t), rayleigh_forces(scene, phi, R, v, omega, t)
    from ..environment.contact import contact_and_friction_forces

    fn, fr = contact_and_friction_forces(contact, scene.rod, phi, R, v, omega, t)
    return applied_forces(scene, phi, R, t, contact=fn), rayleigh_forces(scene, phi, R, v, omega, t, friction=fr)


def accelerations(scene, phi, R, v, omega, t):
    """Accelerations ``(v̇, ω̇)`` of the semi-discrete equations of motion (zero on constrained
    rows): ``m v̇ = f``, ``J ω̇ + ω × Jω = τ``."""
    rod = scene.rod
    m = rod.node_mass()[:, None]
    J = rod.node_inertia()
    (f, tau), (fd, td) = state_forces(scene, phi, R, v, omega, t)
    vd = (f + fd) / m
    wd = (tau + td - jnp.cross(omega, J * omega)) / J
    return jnp.concatenate([vd, wd], -1) * free_mask6(scene)


def roundoff_scale(rod, bh2):
    """``1 + bh2·ω_e²`` with ω_e² the largest element stiffness/inertia ratio (max C/(ρA h²) and
    K/(ρJ h²)): the factor by which round-off in the elastic forces is amplified in a residual
    scaled like ``bh2·M⁻¹·force``."""
    h2 = rod.h[:, None] ** 2
    w2 = jnp.maximum(jnp.max(rod.C / (rod.rhoA[:, None] * h2)), jnp.max(rod.K / (rod.rhoJ * h2)))
    return 1.0 + bh2 * jax.lax.stop_gradient(w2)


def node_stiffness(rod):
    """Per-node scalar stiffness estimates ``(k_t, k_r)`` (N+1,) of the diagonal of the tangent
    stiffness: translation Σ max(C)/h over the adjacent elements, rotation
    Σ (max(K)/h + max(C_shear)·h/4) (bending/torsion plus the rotary shear coupling)."""
    h = rod.h
    kt_e = jnp.max(rod.C, -1) / h
    kr_e = jnp.max(rod.K, -1) / h + jnp.max(rod.C[:, 1:], -1) * h / 4
    z = jnp.zeros((1,), h.dtype)
    lump = lambda x: jnp.concatenate([x, z]) + jnp.concatenate([z, x])
    return jax.lax.stop_gradient(lump(kt_e)), jax.lax.stop_gradient(lump(kr_e))
