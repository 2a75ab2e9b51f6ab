"""Physical bounds of magnetic designs, and maps from unconstrained parameters onto them.

An optax loop moves unconstrained parameters ``z``; these maps send them into the feasible set
(smoothly where the bound is a box: ``tanh`` scaling), so every iterate is buildable:

* :class:`CurrentLimits` — coil currents bounded per coil ``|Iᵢ| ≤ I_max,i`` and in total
  power ``Σ Rᵢ Iᵢ² ≤ P_max``; :meth:`CurrentLimits.from_unconstrained` (tanh box, then a radial
  scaling onto the power ellipsoid), :meth:`CurrentLimits.project`, :meth:`CurrentLimits.check`;
* :func:`bounded_magnetisation` — a dipole density per length whose magnetisation magnitude
  stays below the material's ``Br/μ₀`` (:data:`REMANENCE`: NdFeB ≈ 1.2–1.45 T, polymer composites
  ≈ 0.1 T);
* :func:`check_field_magnitude` — the field magnitude over a set of points (the rod's nodes, a
  workspace grid) against a limit, warned about above a few tesla.
"""

from __future__ import annotations

import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import check_positive, concrete
from .fields import MU0

__all__ = ["REMANENCE", "FIELD_WARN_T", "CurrentLimits", "bounded_magnetisation", "field_magnitude",
           "check_field_magnitude"]

#: typical maximum remanence (T) of magnet materials
REMANENCE = {"NdFeB": 1.45, "NdFeB_N35": 1.2, "SmCo": 1.1, "ferrite": 0.4, "polymer_composite": 0.1}

#: above this flux density (T) at the rod a field is warned about (clinical systems: ≤ ~0.1 T)
FIELD_WARN_T = 3.0


class CurrentLimits(eqx.Module):
    """Per-coil current limits ``max_current`` (scalar or (n,), A) and, optionally, coil
    resistances ``resistance`` ((n,), Ω) with a total power limit ``max_power`` (W)."""

    max_current: jax.Array
    resistance: jax.Array | None
    max_power: jax.Array | None
    n: int = eqx.field(static=True)

    def __init__(self, max_current, n, resistance=None, max_power=None):
        check_positive("max_current", max_current)
        self.n = int(n)
        self.max_current = jnp.broadcast_to(jnp.asarray(max_current, jnp.result_type(float)), (self.n,))
        if (resistance is None) != (max_power is None):
            raise ValueError("a power limit needs both resistance and max_power")
        if resistance is not None:
            check_positive("resistance", resistance)
            check_positive("max_power", max_power)
            self.resistance = jnp.broadcast_to(jnp.asarray(resistance, self.max_current.dtype), (self.n,))
            self.max_power = jnp.asarray(max_power, self.max_current.dtype)
        else:
            self.resistance = self.max_power = None

    def _check_len(self, I):
        I = jnp.asarray(I)
        if I.shape[-1:] != (self.n,):
            raise ValueError(f"currents: expected {self.n} values (one per coil); got shape {I.shape}")
        return I

    def power(self, I):
        """Total resistive power ``Σ Rᵢ Iᵢ²`` (W) (zero without resistances)."""
        I = self._check_len(I)
        return jnp.zeros(I.shape[:-1]) if self.resistance is None else jnp.sum(self.resistance * I * I, -1)

    def _power_scale(self, I):
        if self.resistance is None:
            return jnp.ones(I.shape[:-1] + (1,), I.dtype)
        P = jnp.sum(self.resistance * I * I, -1, keepdims=True)
        over = P > self.max_power  # (the unused branch sees a safe P: no inf·0 in the gradient)
        return jnp.where(over, jnp.sqrt(self.max_power / jnp.where(over, P, self.max_power)), 1.0)

    def from_unconstrained(self, z):
        """Feasible currents from unconstrained ``z`` (…, n): ``I = I_max tanh(z)``, then scaled
        radially onto the power bound where it is exceeded (continuous, differentiable almost
        everywhere; ``z = 0`` gives zero current)."""
        I = self.max_current * jnp.tanh(self._check_len(z))
        return I * self._power_scale(I)

    def to_unconstrained(self, I):
        """Inverse of the box part of :meth:`from_unconstrained` (for starting an optimiser at
        feasible currents ``I``)."""
        u = jnp.clip(self._check_len(I) / self.max_current, -1 + 1e-12, 1 - 1e-12)
        return jnp.arctanh(u)

    def project(self, I):
        """Feasible currents near ``I``: clipped to the box, then scaled onto the power bound."""
        I = jnp.clip(self._check_len(I), -self.max_current, self.max_current)
        return I * self._power_scale(I)

    def check(self, I, rtol=1e-9):
        """Raise ``ValueError`` if concrete currents ``I`` violate a limit (naming which)."""
        a = concrete(self._check_len(I))
        if a is None:
            return
        over = np.abs(a) > np.asarray(self.max_current) * (1 + rtol)
        if np.any(over):
            i = int(np.argwhere(over.reshape(-1, self.n))[0][1])
            raise ValueError(f"currents: coil {i} exceeds its limit of {float(self.max_current[i]):.4g} A")
        if self.resistance is not None:
            P = np.asarray(self.power(a))
            if np.any(P > float(self.max_power) * (1 + rtol)):
                raise ValueError(f"currents: total power {float(np.max(P)):.4g} W exceeds max_power "
                                 f"{float(self.max_power):.4g} W")


def bounded_magnetisation(z, area, remanence=REMANENCE["NdFeB"]):
    """Dipole density per length (…, 3) (A·m, material frame) from unconstrained ``z`` (…, 3):
    direction ``z/|z|`` and magnetisation ``(Br/μ₀) tanh|z|`` times the section ``area`` (m²),
    so ``|M| < Br/μ₀`` always; smooth, also at ``z = 0``."""
    check_positive("remanence", remanence)
    z = jnp.asarray(z)
    n2 = jnp.sum(z * z, -1, keepdims=True)
    small = n2 < 1e-12
    n = jnp.sqrt(jnp.where(small, 1.0, n2))
    # tanh|z|/|z| → 1 − |z|²/3 at the origin
    ratio = jnp.where(small, 1.0 - n2 / 3.0, jnp.tanh(n) / n)
    return (remanence / MU0) * jnp.asarray(area) * ratio * z


def field_magnitude(field, points, t=0.0):
    """``|b|`` (T) at ``points`` (P, 3) at time ``t``."""
    b = jax.vmap(field, in_axes=(0, None))(jnp.asarray(points), t)
    return jnp.linalg.norm(b, axis=-1)


def check_field_magnitude(field, points, t=0.0, *, limit=None, warn_above=FIELD_WARN_T, name="field"):
    """Largest ``|b|`` (T) over ``points``; raises ``ValueError`` above ``limit`` (if given, e.g.
    a case's ``field_limit_T``) and warns above ``warn_above`` (a few tesla: likely a unit slip,
    25 meant as mT). Returns the maximum as a float."""
    bmax = float(jnp.max(field_magnitude(field, points, t)))
    if limit is not None and bmax > limit:
        raise ValueError(f"{name}: |b| reaches {bmax:.4g} T, above the limit {limit:.4g} T")
    if bmax > warn_above:
        warnings.warn(f"{name}: |b| reaches {bmax:.4g} T at the given points, more than {warn_above:g} T — "
                      "was a value in mT or mm read as T or m?", stacklevel=2)
    return bmax
