"""Axisymmetric closed-form fields: the circular current loop, the cylindrical current sheet
(a finite solenoid, or equivalently an axially magnetised cylinder), and their evaluation at a
point in space, finite and smoothly differentiable on the axis.

An axisymmetric field is ``b = B_z n + (B_r / r) ρ`` with ``n`` the unit axis, ``z = n·(x − c)``
and ``ρ = (x − c) − z n`` (``r = |ρ|``). The exact expressions are functions of ``r`` and not of
``r²``, so automatic differentiation through ``r = |ρ|`` gives ``0/0`` on the axis (which is
where a catheter lying along a coil's or magnet's axis sits) and loses the second derivatives
(a Newton Jacobian's) near it. Within ``r < 1e-4 a`` of the axis (``a`` the source radius) the
field is therefore taken from its off-axis expansion in the on-axis field ``B₀(z)``:

    B_z = B₀ − r²/4 B₀'' + O(r⁴),     B_r / r = −B₀'/2 + r²/16 B₀''' + O(r⁴),

polynomials in ``r² = |ρ|²`` whose truncation error there is ~1e-16 relative, and the exact
branch is evaluated at a safe radius (no NaN in either branch's derivative).
"""

from __future__ import annotations

import jax.numpy as jnp

from .elliptic import cel, cel_continued
from .fields import MU0

__all__ = ["loop_rz", "loop_on_axis", "sheet_rz", "sheet_on_axis", "axisymmetric", "NEAR_AXIS"]

#: radius (relative to the source radius) inside which the off-axis series is used
NEAR_AXIS = 1e-4


def loop_rz(r, z, a):
    """``(B_r/r, B_z)`` (T per A) of a circular loop of radius ``a`` in the plane ``z = 0``,
    at cylindrical ``(r, z)``: Ortner et al. (Magnetism 3, 11–31, 2023), whose ``H_r`` carries a
    factor ``r`` that is divided out analytically here (so ``B_r/r`` is stable down to the axis).
    Singular only on the wire (``r = a, z = 0``), where it is kept finite."""
    rr, zz = r / a, z / a
    z2 = zz * zz
    x0 = z2 + (rr + 1.0) ** 2
    k2 = 4.0 * rr / x0
    tiny = jnp.finfo(x0.dtype).tiny ** 0.5
    q2 = jnp.maximum((z2 + (rr - 1.0) ** 2) / x0, tiny)
    q = jnp.sqrt(q2)
    p = 1.0 + q
    pf = MU0 / (4.0 * jnp.pi * a * jnp.sqrt(x0) * q2)
    cc_r = 16.0 * zz / (x0 * x0)  # (k2·4z/x0)/rr
    ss_r = 2.0 * cc_r * q / p
    br_over_r = pf * cel_continued(q, p, cc_r, ss_r, p, q) / a  # per metre of r
    k4 = k2 * k2
    cc = k4 - (q2 + 1.0) * (4.0 / x0)
    ss = 2.0 * q * (k4 / p - (4.0 / x0) * p)
    bz = -pf * cel_continued(q, p, cc, ss, p, q)
    return br_over_r, bz


def _inv_powers(u, a):
    """``g(u) = (a² + u²)^{-3/2}`` and its first three derivatives, in closed form."""
    w = a * a + u * u
    g = w**-1.5
    return g, -3.0 * u * w**-2.5, (12.0 * u * u - 3.0 * a * a) * w**-3.5, (45.0 * a * a * u - 60.0 * u**3) * w**-4.5


def loop_on_axis(z, a):
    """On-axis field (T per A) of a circular loop of radius ``a``, ``μ₀a²/(2(a²+z²)^{3/2})``,
    and its first three derivatives in ``z`` (a tuple of four)."""
    c = 0.5 * MU0 * a * a
    return tuple(c * d for d in _inv_powers(z, a))


def sheet_rz(r, z, a, half_length):
    """``(B_r, B_z)`` (T per tesla of polarisation) of a cylindrical current sheet of radius
    ``a`` and length ``2·half_length`` centred at ``z = 0`` carrying the azimuthal surface
    current ``J/μ₀`` — an axially magnetised cylinder of polarisation ``J`` (its B field,
    inside and out) or a thin solenoid of ``n`` turns per metre with ``J = μ₀ n I``. Derby &
    Olbert, Am. J. Phys. 78, 229–235 (2010), in Bulirsch's ``cel``. Singular only on the rims."""
    rr, zz, z0 = r / a, z / a, half_length / a
    zph, zmh = zz + z0, zz - z0
    dpr, dmr = 1.0 + rr, 1.0 - rr
    sq0 = jnp.sqrt(zmh**2 + dpr**2)
    sq1 = jnp.sqrt(zph**2 + dpr**2)
    tiny = jnp.finfo(sq0.dtype).eps ** 2
    k1 = jnp.sqrt(jnp.maximum((zph**2 + dmr**2) / sq1**2, tiny))
    k0 = jnp.sqrt(jnp.maximum((zmh**2 + dmr**2) / sq0**2, tiny))
    gamma = dmr / dpr
    one = jnp.ones_like(k0)
    br = (cel(k1, one, one, -one) / sq1 - cel(k0, one, one, -one) / sq0) / jnp.pi
    bz = (zph * cel(k1, gamma**2, one, gamma) / sq1 - zmh * cel(k0, gamma**2, one, gamma) / sq0) / (jnp.pi * dpr)
    return br, bz


def sheet_on_axis(z, a, half_length):
    """On-axis field per tesla of polarisation of :func:`sheet_rz`,
    ``½[f(z+h) − f(z−h)]`` with ``f(u) = u/√(u²+a²)``, and its first three derivatives in ``z``
    (``f' = a²(u²+a²)^{-3/2}``; a tuple of four)."""
    u, v = z + half_length, z - half_length
    gu, gv = _inv_powers(u, a)[:3], _inv_powers(v, a)[:3]
    b0 = 0.5 * (u / jnp.sqrt(u * u + a * a) - v / jnp.sqrt(v * v + a * a))
    return (b0,) + tuple(0.5 * a * a * (p - q) for p, q in zip(gu, gv))


def axisymmetric(x, centre, axis, a, exact, on_axis):
    """Field (3,) at ``x`` of an axisymmetric source of radius ``a`` centred at ``centre`` with
    axis ``axis`` (any length; normalised here, so it may be a design variable).
    ``exact(r, z) -> (B_r/r, B_z)`` for ``r ≥ NEAR_AXIS·a``; ``on_axis(z)`` returns ``B₀(z)`` and
    its first three derivatives for the near-axis series (module docstring), in closed form
    (nested automatic derivatives here would be differentiated again by every force and
    Jacobian, and compile slowly)."""
    n = axis / jnp.linalg.norm(axis)
    d = x - centre
    z = jnp.dot(d, n)
    rho = d - z * n
    r2 = jnp.dot(rho, rho)
    close = r2 < (NEAR_AXIS * a) ** 2
    r = jnp.sqrt(jnp.where(close, (2 * NEAR_AXIS * a) ** 2, r2))
    br_r, bz = exact(r, z)
    b0, d1, d2, d3 = on_axis(z)
    br_r = jnp.where(close, -0.5 * d1 + r2 * d3 / 16.0, br_r)
    bz = jnp.where(close, b0 - 0.25 * r2 * d2, bz)
    return bz * n + br_r * rho
