"""Dissipation: the forces of the Rayleigh potential (3.3) — Kelvin–Voigt damping of the strain
rates, linear drag, and the dissipative parts of contact (friction) and of the fluid (drag
relative to the flow).

Two forms of the same forces, one per kind of integrator: :func:`dissipative_forces` takes a step
``(φ_prev, R_prev) → (φ, R)`` and uses its mean rates (the discrete Lagrange–d'Alembert forces of
the explicit integrators), :func:`rayleigh_forces` takes the state's velocities ``(v, ω)`` (the
implicit integrators, the diffrax route and the power balance of
:mod:`jaxbeam.model.diagnostics`). Both are written in closed form through the strain map's
transpose (:func:`jaxbeam.model.energy.pullback_forces`,
:func:`jaxbeam.geometry.strain_map.strain_pullback`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..environment.contact import friction_forces
from ..environment.fluid import fluid_drag_forces
from ..geometry.lie import log_so3, mtm
from ..geometry.strain_map import strain_geometry, strain_pullback, strain_pushforward
from .energy import pullback_forces
from .rod import element_strains

__all__ = ["dissipative_forces", "rayleigh_forces", "kv_force", "drag_force"]


def _kelvin_voigt_stress(eps, kappa, h, p):
    F, G, eps_prev, kappa_prev, dt = p
    return h[:, None] / dt * F * (eps - eps_prev), h[:, None] / dt * G * (kappa - kappa_prev)


def dissipative_forces(scene, phi, R, phi_prev, R_prev, dt, prev_strains=None, t=0.0):
    """Discrete Lagrange–d'Alembert dissipative forces for the step ``(φ_prev, R_prev) → (φ, R)``.

    Kelvin–Voigt damping uses the strain rates ``(ε(q) − ε(q_prev))/Δt`` and ``(κ(q) − κ(q_prev))/Δt``
    (``prev_strains``: the strains ``(ε, κ)`` of ``q_prev`` when the caller has them, e.g. carried
    from the previous step, so that they are not computed again);
    drag uses ``(φ − φ_prev)/Δt`` and ``log(R_prevᵀR)/Δt``. Each is minus the gradient
    (right-trivialised) of a quadratic pseudo-potential evaluated at ``q``, i.e. the force of the
    Rayleigh potential (3.3) at the step's mean rates (the rotational drag torque is
    ``−c_rot w log(R_prevᵀR)/Δt`` exactly, since ``dexp_r_inv(θ)ᵀθ = θ``). Returns zeros when the
    scene has neither. Contact friction (:func:`jaxbeam.environment.contact.friction_forces`) uses the same
    velocities, with the normal force of ``(φ, R)``, and the obstacles at time ``t``; so does
    the fluid's drag (:func:`jaxbeam.environment.fluid.fluid_drag_forces`, flow at ``t``)."""
    f, tau = jnp.zeros_like(phi), jnp.zeros_like(phi)
    rod = scene.rod
    if scene.damping is not None:
        eps_p, kap_p = element_strains(phi_prev, R_prev, rod.h) if prev_strains is None else prev_strains
        F, G = scene.damping.F, scene.damping.G
        fk, tk = pullback_forces(_kelvin_voigt_stress, phi, R, rod.h, (F, G, eps_p, kap_p, jnp.asarray(dt, phi.dtype)))
        f, tau = f + fk, tau + tk
    if scene.drag is not None:
        w = rod.node_weights()
        if not _static_zero(scene.drag.c):
            f = f - (jnp.broadcast_to(scene.drag.c, w.shape) * w)[:, None] / dt * (phi - phi_prev)
        if not _static_zero(scene.drag.c_rot):  # (a Python 0: no rotational drag, nothing traced)
            cr = (jnp.broadcast_to(scene.drag.c_rot, w.shape) * w)[:, None] / dt
            tau = tau - cr * jax.vmap(log_so3)(mtm(R_prev, R))
    contact = scene.contact
    if contact is not None and contact.friction is not None:  # at the step's mean velocities
        v = (phi - phi_prev) / dt
        omega = jax.vmap(log_so3)(mtm(R_prev, R)) / dt
        ff, tf = friction_forces(contact, rod, phi, R, v, omega, t)
        f, tau = f + ff, tau + tf
    if scene.fluid is not None:
        f = f + fluid_drag_forces(scene.fluid, rod, phi, (phi - phi_prev) / dt, t)
    return f, tau


def _static_zero(x):
    """True for a coefficient given as the Python number 0 (an array, even of zeros, may be a
    design variable and is kept)."""
    return isinstance(x, (int, float)) and x == 0


def kv_force(scene, geometry, eps_dot, kap_dot):
    """Kelvin–Voigt force (spatial f, body τ) at the configuration of ``geometry``
    (:func:`jaxbeam.geometry.strain_map.strain_geometry`) for given strain rates:
    ``−Σ h (F ε̇·∂ε/∂q + G κ̇·∂κ/∂q)`` (right-trivialised), i.e. the strain-map transpose applied to
    the viscous stresses (closed form, differentiable in the rates, so Newton Jacobians and
    implicit-function derivatives see the velocity dependence)."""
    hh = geometry.h[:, None]
    gp, gt = strain_pullback(geometry, hh * scene.damping.F * eps_dot, hh * scene.damping.G * kap_dot)
    return -gp, -gt


def drag_force(scene, v, omega):
    w = scene.rod.node_weights()
    c = jnp.broadcast_to(scene.drag.c, w.shape) * w
    cr = jnp.broadcast_to(scene.drag.c_rot, w.shape) * w
    return -c[:, None] * v, -cr[:, None] * omega


def rayleigh_forces(scene, phi, R, v, omega, t=0.0, friction=None):
    """Dissipative forces of the Rayleigh potential (Kelvin–Voigt + drag, contact friction with
    the obstacles at time ``t``, fluid drag) at the state ``(φ, R, v, ω)``, evaluated from the
    instantaneous velocities (``friction``: the contact friction's forces and torques when the
    caller has them, as :func:`state_forces` does)."""
    f = jnp.zeros_like(phi)
    tau = jnp.zeros_like(phi)
    if scene.damping is not None:  # exact strain rates along (v, ω_body), one strain geometry
        g = strain_geometry(phi, R, scene.rod.h)
        fk, tk = kv_force(scene, g, *strain_pushforward(g, v, omega))
        f, tau = f + fk, tau + tk
    if scene.drag is not None:
        fd, td = drag_force(scene, v, omega)
        f, tau = f + fd, tau + td
    contact = scene.contact
    if contact is not None and contact.friction is not None:  # normal force of (φ, R), walls at t
        from ..environment.contact import friction_forces

        ff, tf = friction_forces(contact, scene.rod, phi, R, v, omega, t) if friction is None else friction
        f, tau = f + ff, tau + tf
    if scene.fluid is not None:  # drag relative to the flow at t
        from ..environment.fluid import fluid_drag_forces

        f = f + fluid_drag_forces(scene.fluid, scene.rod, phi, v, t)
    return f, tau
