"""Helpers shared by the implicit integrators and the diffrax route (not public API)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..lie import exp_so3, log_so3
from ..rod import element_strains
from ..scene import RodState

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
    dth = _vlog(jnp.einsum("nji,njk->nik", state.R, tgt.R))
    pf = jnp.asarray(scene.position_free())[:, None]
    rf = jnp.asarray(scene.rotation_free())[:, None]
    return jnp.concatenate([jnp.where(pf, guess[:, :3], dphi), jnp.where(rf, guess[:, 3:], dth)], -1)


def strain_rates(rod, phi, R, v, omega):
    """Exact strain rates ``(ε̇, κ̇)`` of the discrete strains along the velocity ``(v, ω_body)``."""
    fn = lambda p, th: element_strains(p, R @ _vexp(th), rod.h)
    _, (de, dk) = jax.jvp(fn, (phi, jnp.zeros_like(phi)), (v, omega))
    return de, dk


def kv_force(scene, phi, R, eps_dot, kap_dot):
    """Kelvin–Voigt force (spatial f, body τ) at ``(φ, R)`` for given strain rates: the
    right-trivialised gradient of −Σ h (Fε̇·ε + Gκ̇·κ) with the rates held fixed."""
    rod = scene.rod
    Fd = jnp.broadcast_to(scene.damping.F, eps_dot.shape)
    Gd = jnp.broadcast_to(scene.damping.G, kap_dot.shape)
    ed, kd = jax.lax.stop_gradient(Fd * eps_dot), jax.lax.stop_gradient(Gd * kap_dot)

    def pseudo(p, th):
        eps, kap = element_strains(p, R @ _vexp(th), rod.h)
        return jnp.sum(rod.h * (jnp.sum(ed * eps, -1) + jnp.sum(kd * kap, -1)))

    gp, gt = jax.grad(pseudo, argnums=(0, 1))(phi, jnp.zeros_like(phi))
    return -gp, -gt


def drag_force(scene, v, omega):
    w = scene.rod.node_weights()
    c = jnp.broadcast_to(scene.drag.c, w.shape) * w
    cr = jnp.broadcast_to(scene.drag.c_rot, w.shape) * w
    return -c[:, None] * v, -cr[:, None] * omega


def rayleigh_forces(scene, phi, R, v, omega):
    """Dissipative forces of the Rayleigh potential (Kelvin–Voigt + drag) at the state
    ``(φ, R, v, ω)``, evaluated from the instantaneous velocities."""
    f = jnp.zeros_like(phi)
    tau = jnp.zeros_like(phi)
    if scene.damping is not None:
        de, dk = strain_rates(scene.rod, phi, R, v, omega)
        fk, tk = kv_force(scene, phi, R, de, dk)
        f, tau = f + fk, tau + tk
    if scene.drag is not None:
        fd, td = drag_force(scene, v, omega)
        f, tau = f + fd, tau + td
    return f, tau


def accelerations(scene, phi, R, v, omega, t):
    """Accelerations ``(v̇, ω̇)`` of the semi-discrete equations of motion (zero on constrained
    rows): ``m v̇ = f``, ``J ω̇ + ω × Jω = τ``."""
    from ..energy import applied_forces

    rod = scene.rod
    m = rod.node_mass()[:, None]
    J = rod.node_inertia()
    f, tau = applied_forces(scene, phi, R, t)
    fd, td = rayleigh_forces(scene, phi, R, v, omega)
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
