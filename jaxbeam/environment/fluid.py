"""A surrounding fluid: anisotropic slender-body drag relative to a prescribed flow, and buoyancy.

**Drag** (resistive-force form) per unit length of element ``j``, on its velocity relative to the
flow at its midpoint, ``w = ½(v_j + v_{j+1}) − u(x_mid, t)``, split along the element's tangent
``e`` and normal to it:

    f = −c_t (w·e) e − c_n w_⊥ − ½ ρ_f C_d (2a) |w_⊥| w_⊥,        w_⊥ = w − (w·e) e,

half of ``h_j f`` on each of its nodes. Defaults (:meth:`Fluid.blood`, or ``c_normal`` /
``c_tangential`` left None) are the slender-body coefficients of a prolate body of the rod's length
``L`` and radius ``a`` in Stokes flow (Batchelor 1970; Chwang & Wu 1975),
``c_t = 2πμ/(ln(L/a) − ½)``, ``c_n = 4πμ/(ln(L/a) + ½)``: under the same weight a rod sinks
end-on faster than broadside, ``V_∥/V_⊥ = c_n/c_t`` (→ 2 as the rod gets slender). The
optional quadratic (Morison) term with drag coefficient ``C_d`` (≈ 1.2 for a cylinder at
Re ≈ 10³–10⁵) is for fast devices or flow; it is off by default, as the Reynolds number of a
catheter in blood is small (1 mm at 1 cm/s: Re ≈ 3). Added mass is not modelled.

**Buoyancy**: with gravity ``g`` in the scene, the displaced fluid's weight ``−ρ_f A g`` per length
(``A = π a²`` of the outer radius), lumped on the nodes like the rod's mass; a potential term
(in :func:`jaxbeam.potential_energy`).

The flow ``u(x, t)`` is a user function (pulsatile flow: a function of ``t``), static like
``Clamped.motion``. Blood: ρ_f = 1060 kg/m³, μ = 3.5 mPa·s (Newtonian, large vessels).
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp

from .._checks import check_nonnegative, check_positive
from .obstacles import safe_norm, safe_unit

__all__ = ["Fluid", "fluid_drag_forces", "buoyancy_energy", "buoyancy_forces", "slender_body_coefficients",
           "BLOOD_DENSITY", "BLOOD_VISCOSITY"]

BLOOD_DENSITY = 1060.0  # kg/m³
BLOOD_VISCOSITY = 3.5e-3  # Pa·s


def slender_body_coefficients(viscosity, length, radius):
    """``(c_t, c_n)`` (N·s/m²) of a slender prolate body of ``length`` and ``radius`` in Stokes
    flow: ``2πμ/(ln(L/a) − ½)``, ``4πμ/(ln(L/a) + ½)``."""
    lg = jnp.log(jnp.asarray(length) / jnp.asarray(radius))
    return 2 * jnp.pi * viscosity / (lg - 0.5), 4 * jnp.pi * viscosity / (lg + 0.5)


class Fluid(eqx.Module):
    """A Newtonian fluid around the rod: ``density`` (kg/m³), ``viscosity`` (Pa·s), the rod's
    outer ``radius`` (m, scalar or per element), drag coefficients ``c_tangential``,
    ``c_normal`` (N·s/m²: None for the slender-body values of :func:`slender_body_coefficients`
    with the rod's length), quadratic drag coefficient ``drag_coefficient`` (dimensionless, 0:
    off) and the flow velocity ``flow(x, t) -> (3,)`` (m/s; None: fluid at rest)."""

    radius: jax.Array
    density: float | jax.Array = BLOOD_DENSITY
    viscosity: float | jax.Array = BLOOD_VISCOSITY
    c_tangential: jax.Array | None = None
    c_normal: jax.Array | None = None
    drag_coefficient: float | jax.Array = 0.0
    flow: Callable | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        check_positive("Fluid.radius", self.radius)
        check_nonnegative("Fluid.density", self.density)
        check_nonnegative("Fluid.viscosity", self.viscosity)
        check_nonnegative("Fluid.drag_coefficient", self.drag_coefficient)
        for n in ("c_tangential", "c_normal"):
            if getattr(self, n) is not None:
                check_nonnegative(f"Fluid.{n}", getattr(self, n))
        if self.flow is not None and not callable(self.flow):
            raise ValueError("Fluid.flow must be a callable u(x, t) -> (3,) or None")

    @classmethod
    def blood(cls, radius, **kw):
        """Blood at body temperature: ρ = 1060 kg/m³, μ = 3.5 mPa·s."""
        return cls(radius, BLOOD_DENSITY, BLOOD_VISCOSITY, **kw)

    def coefficients(self, rod):
        """``(c_t, c_n)`` used for ``rod``."""
        ct, cn = slender_body_coefficients(self.viscosity, rod.length, jnp.max(jnp.asarray(self.radius)))
        ct = ct if self.c_tangential is None else jnp.asarray(self.c_tangential)
        cn = cn if self.c_normal is None else jnp.asarray(self.c_normal)
        return ct, cn


def _lump(x):
    z = jnp.zeros((1,) + x.shape[1:], x.dtype)
    return 0.5 * (jnp.concatenate([x, z]) + jnp.concatenate([z, x]))


def _displaced_mass(fluid, rod):
    a = jnp.broadcast_to(jnp.asarray(fluid.radius, rod.dtype), rod.h.shape)
    return _lump(fluid.density * jnp.pi * a * a * rod.h)


def buoyancy_energy(fluid, rod, gravity, phi):
    """``+Σ_j m_f,j gᵀφ_j`` with the nodal displaced fluid masses (J)."""
    return jnp.sum(_displaced_mass(fluid, rod) * (phi @ jnp.asarray(gravity, phi.dtype)))


def buoyancy_forces(fluid, rod, gravity, phi):
    """``−m_f,j g`` per node (N+1, 3)."""
    return -_displaced_mass(fluid, rod)[:, None] * jnp.asarray(gravity, phi.dtype)


def fluid_drag_forces(fluid, rod, phi, v, t):
    """Nodal drag forces (N+1, 3) for nodal velocities ``v`` at positions ``φ`` and time ``t``."""
    dtype = phi.dtype
    ct, cn = fluid.coefficients(rod)
    a = jnp.broadcast_to(jnp.asarray(fluid.radius, dtype), rod.h.shape)
    xm = 0.5 * (phi[1:] + phi[:-1])
    w = 0.5 * (v[1:] + v[:-1])
    if fluid.flow is not None:
        tt = jnp.asarray(t, dtype)
        w = w - jax.vmap(lambda x: jnp.asarray(fluid.flow(x, tt), dtype))(xm)
    chord = phi[1:] - phi[:-1]
    e = safe_unit(chord)
    wt = jnp.sum(w * e, -1, keepdims=True) * e
    wn = w - wt
    f = -ct * wt - cn * wn
    if not (isinstance(fluid.drag_coefficient, (int, float)) and fluid.drag_coefficient == 0):
        f = f - (fluid.density * fluid.drag_coefficient * a)[:, None] * safe_norm(wn)[:, None] * wn
    fe = 0.5 * rod.h[:, None] * f
    z = jnp.zeros((1, 3), dtype)
    return jnp.concatenate([fe, z]) + jnp.concatenate([z, fe])
