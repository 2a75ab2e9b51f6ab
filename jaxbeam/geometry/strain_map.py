"""The discrete strain map, its linearisation and its transpose, in closed form.

The strains of element ``j`` (see :func:`jaxbeam.model.rod.element_strains`) are ``κ = θ/h`` with
``θ = log λ``, ``λ = R_aᵀR_b``, and ``ε = R_mᵀ d`` with ``d = (φ_b − φ_a)/h`` and the geodesic
midpoint ``R_m = R_a E``, ``E = exp(θ/2)`` (``a = j``, ``b = j+1``). Perturbing the nodes by
``δφ`` and on the right by ``R exp(hat(α))`` (node a), ``R exp(hat(β))`` (node b):

    λ → λ exp(hat(w)),     w = β − λᵀα,
    δκ = J_r⁻¹(θ) w / h,
    R_m → R_m exp(hat(γ)),  γ = Eᵀα + ½ J_r(θ/2) J_r⁻¹(θ) w,
    δε = ε × γ + R_mᵀ(δφ_b − δφ_a)/h,

with the right Jacobian ``J_r`` of exp (:func:`jaxbeam.geometry.lie.dexp_r`). The transpose maps section
stresses ``(ν, μ)`` per element (the cotangents of ``(ε, κ)``) to right-trivialised nodal
generalised forces:

    g_φb = −g_φa = R_m ν / h,
    c = J_r⁻¹(θ)ᵀ [μ/h + ½ J_r(θ/2)ᵀ (ν × ε)],    g_β = c,    g_α = E (ν × ε) − λ c.

With ``ν = h C(ε − ε₀)``, ``μ = h K(κ − κ₀)`` this is the gradient of the elastic energy, i.e.
minus the internal forces. :func:`strain_pullback_tangent` differentiates the transpose along
the configuration, with the stresses' increments: the tangent stiffness, geometric terms
included, applied to a vector (:func:`jaxbeam.model.energy.pullback_forces` uses it as the forces'
derivative). Writing it out (instead of differentiating the energy by automatic
differentiation) makes the forces a first-order expression: their linearisation — which every
gradient through a rollout and every Newton Jacobian needs — is then first-order automatic
differentiation of a short formula rather than a second derivative of the energy, with
fewer intermediate values for reverse mode to store. Every 3×3 Jacobian is applied to vectors
(``v ± b x×v + c x×(x×v)``), never formed.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jax.ad_checkpoint import checkpoint_name

from .lie import (
    dexp_inv_coefficient,
    exp_coefficients,
    exp_so3,
    hat,
    log_so3,
    mm,
    mtm,
    mtv,
    mv,
    small_angle_threshold,
)

#: Name of the strain map's logarithms θ and half rotations E = exp(θ/2) (the transcendental part
#: of :func:`strain_geometry`), so that a rematerialised step can keep them
#: (``jax.checkpoint_policies.save_only_these_names``) and recompute only the products and the
#: linearisation from them (:attr:`jaxbeam.ExplicitLGVI.remat_keep`).
STRAIN_GEOMETRY = "jaxbeam_strain_geometry"

__all__ = ["StrainGeometry", "strain_geometry", "strain_pushforward", "strain_pullback", "strain_pullback_tangent"]

_vexp = jax.vmap(exp_so3)
_vlog = jax.vmap(log_so3)


class StrainGeometry(eqx.Module):
    """Per-element quantities of the strain map at a configuration (each leading axis N):
    ``lam`` (λ), ``theta`` (θ = log λ), ``E`` (exp(θ/2)), ``Rm`` (R_m), ``eps`` (ε), ``kappa``
    (κ), ``h`` (element lengths)."""

    lam: jax.Array
    theta: jax.Array
    E: jax.Array
    Rm: jax.Array
    eps: jax.Array
    kappa: jax.Array
    h: jax.Array


def strain_geometry(phi, R, h) -> StrainGeometry:
    """The strain map's per-element quantities at ``(φ, R)``; ``eps``/``kappa`` equal
    :func:`jaxbeam.model.rod.element_strains`."""
    lam = mtm(R[:-1], R[1:])
    theta = _vlog(lam)
    E = _vexp(0.5 * theta)
    theta, E = checkpoint_name(theta, STRAIN_GEOMETRY), checkpoint_name(E, STRAIN_GEOMETRY)
    Rm = mm(R[:-1], E)
    d = (phi[1:] - phi[:-1]) / h[:, None]
    eps = mtv(Rm, d)
    return StrainGeometry(lam, theta, E, Rm, eps, theta / h[:, None], h)


def _t2(x):
    return jnp.sum(x * x, -1, keepdims=True)


def _mv_e(H, v):
    """Rows ``H_n v_n`` of (n, 3, 3) matrices and (n, 3) vectors by ``einsum`` (a dot: faster than
    :func:`jaxbeam.geometry.lie.mv` where many tangents are vmapped at once)."""
    return jnp.einsum("nij,nj->ni", H, v)


def _mtv_e(H, v):
    """Rows ``H_nᵀ v_n`` by ``einsum``."""
    return jnp.einsum("nji,nj->ni", H, v)


def _jr(x, v, transpose=False, X=None, matvec=_mv_e):
    """``J_r(x) v`` (or ``J_r(x)ᵀ v``) for rows of ``x``, ``v`` (n, 3). With ``X = hat(x)``
    precomputed the cross products are matrix products with it, ``matvec`` (default ``einsum``; the
    stiffness applies these maps to many tangents at once in a vmapped Newton Jacobian, where
    that is faster than ``jnp.cross``)."""
    _, b, c = exp_coefficients(_t2(x))
    xv = jnp.cross(x, v) if X is None else matvec(X, v)
    return v + (b if transpose else -b) * xv + c * (jnp.cross(x, xv) if X is None else matvec(X, xv))


def _jr_inv(x, v, transpose=False, X=None, matvec=_mv_e):
    """``J_r(x)⁻¹ v`` (or its transpose applied to ``v``) for rows of ``x``, ``v`` (n, 3); ``X``,
    ``matvec`` as in :func:`_jr`."""
    d = dexp_inv_coefficient(_t2(x))
    xv = jnp.cross(x, v) if X is None else matvec(X, v)
    return v + (-0.5 if transpose else 0.5) * xv + d * (jnp.cross(x, xv) if X is None else matvec(X, xv))


def _djr_t(x, X, dx, v, V, matvec=_mv_e):
    """Derivative of ``J_r(x)ᵀ v = v + b x×v + c x×(x×v)`` along a tangent ``dx`` at fixed ``v``
    (rows; ``X = hat(x)``, ``V = hat(v)`` precomputed), with ``b' = (a − 2b)/(2t²)``,
    ``c' = (b − 3c)/(2t²)`` the derivatives of the coefficients with respect to ``t² = |x|²``
    (series below the threshold of :func:`jaxbeam.geometry.lie.exp_coefficients`)."""
    t2 = _t2(x)
    a, b, c = exp_coefficients(t2)
    small = t2 < small_angle_threshold(t2.dtype)
    t2s = jnp.where(small, jnp.ones_like(t2), t2)
    db = jnp.where(small, -1.0 / 24 + t2 / 360 - t2 * t2 / 13440, (a - 2 * b) / (2 * t2s))
    dc = jnp.where(small, -1.0 / 120 + t2 / 2520 - t2 * t2 / 120960, (b - 3 * c) / (2 * t2s))
    xv = jnp.cross(x, v)
    xxv = jnp.cross(x, xv)
    s = 2 * jnp.sum(x * dx, -1, keepdims=True)
    # dx×v = −V dx,  dx×(x×v) = −hat(x×v) dx,  x×(dx×v) = −X V dx
    return s * (db * xv + dc * xxv) - b * matvec(V, dx) - c * (matvec(hat(xv), dx) + matvec(X, matvec(V, dx)))


def _to_nodes(ga, gb):
    z = jnp.zeros_like(ga[:1])
    return jnp.concatenate([ga, z]) + jnp.concatenate([z, gb])


def strain_pushforward(g: StrainGeometry, dphi, dth):
    """Strain increments ``(δε, δκ)`` (N, 3) of nodal increments ``dphi`` (spatial) and ``dth``
    (right-trivialised rotation increments), both (N+1, 3) — the Jacobian of the strain map
    applied to them (equal to ``jax.jvp`` of :func:`jaxbeam.model.rod.element_strains`)."""
    alpha, beta = dth[:-1], dth[1:]
    w = beta - _mtv_e(g.lam, alpha)
    dtheta = _jr_inv(g.theta, w)
    gamma = _mtv_e(g.E, alpha) + 0.5 * _jr(0.5 * g.theta, dtheta)
    dd = (dphi[1:] - dphi[:-1]) / g.h[:, None]
    de = jnp.cross(g.eps, gamma) + _mtv_e(g.Rm, dd)
    return de, dtheta / g.h[:, None]


def strain_pullback(g: StrainGeometry, nu, mu):
    """Nodal generalised forces ``(g_φ, g_θ)`` (N+1, 3) of element stresses ``nu``, ``mu`` (N, 3),
    the cotangents of ``(ε, κ)``: the transpose of :func:`strain_pushforward` (equal to
    ``jax.vjp`` of :func:`jaxbeam.model.rod.element_strains`). ``g_φ`` is spatial, ``g_θ`` the
    right-trivialised (body-frame) rotation component."""
    hh = g.h[:, None]
    u = jnp.cross(nu, g.eps)
    c = _jr_inv(g.theta, mu / hh + 0.5 * _jr(0.5 * g.theta, u, True), True)
    ga = mv(g.E, u) - mv(g.lam, c)
    f = mv(g.Rm, nu) / hh
    return _to_nodes(-f, f), _to_nodes(ga, c)


def strain_pullback_tangent(g: StrainGeometry, nu, mu, dphi, dth, stress_increment, broadcast=False):
    """Derivative of :func:`strain_pullback` ``(g(q), ν(q), μ(q))`` along nodal increments ``dphi``
    (spatial) and ``dth`` (right-trivialised), (N+1, 3): the tangent stiffness of the forces of
    stresses that depend on the strains, applied to a vector, geometric terms included.
    ``stress_increment(δε, δκ) -> (δν, δμ)`` gives the stress increments of strain increments.
    ``broadcast``: form the 3×3 products by broadcasting (:func:`jaxbeam.geometry.lie.mv`) rather than
    ``einsum`` — faster for one tangent, slower for many vmapped at once.

    With ``w``, ``δθ = J_r⁻¹(θ) w``, ``ζ = ½ J_r(θ/2) δθ``, ``γ = Eᵀα + ζ`` of
    :func:`strain_pushforward` (``δλ = λ hat(w)``, ``δE = E hat(ζ)``, ``δR_m = R_m hat(γ)``):

        δu = δν × ε + ν × δε,
        δc = J_r⁻ᵀ(θ) [δμ/h + ½ δ(J_r(θ/2)ᵀ) u + ½ J_r(θ/2)ᵀ δu − δ(J_r(θ)ᵀ) c],
        δg_β = δc,   δg_α = E (ζ × u + δu) − λ (w × c + δc),   δg_φb = −δg_φa = R_m (γ × ν + δν)/h,

    using ``δ(A⁻ᵀ) = −A⁻ᵀ δ(Aᵀ) A⁻ᵀ``, so only the derivatives of ``J_r``'s coefficients appear
    (:func:`_djr_t`), never that of ``J_r⁻¹``'s, whose series cancels badly near 0."""
    mv_, mtv_ = (mv, mtv) if broadcast else (_mv_e, _mtv_e)
    hh = g.h[:, None]
    half = 0.5 * g.theta
    T, Th, Eps = hat(g.theta), hat(half), hat(g.eps)
    alpha, beta = dth[:-1], dth[1:]
    # pushforward
    w = beta - mtv_(g.lam, alpha)
    dtheta = _jr_inv(g.theta, w, X=T, matvec=mv_)
    zeta = 0.5 * _jr(half, dtheta, X=Th, matvec=mv_)
    gamma = mtv_(g.E, alpha) + zeta
    dd = (dphi[1:] - dphi[:-1]) / hh
    de = mv_(Eps, gamma) + mtv_(g.Rm, dd)
    dnu, dmu = stress_increment(de, dtheta / hh)
    # pullback at the configuration, and its derivative (a×δ = hat(a) δ, δ×a = −hat(a) δ)
    u = jnp.cross(nu, g.eps)
    c = _jr_inv(g.theta, mu / hh + 0.5 * _jr(half, u, True), True)
    U, Cc, Nu = hat(u), hat(c), hat(nu)
    du = mv_(Nu, de) - mv_(Eps, dnu)
    ds = (dmu / hh + 0.5 * (_djr_t(half, Th, 0.5 * dtheta, u, U, mv_) + _jr(half, du, True, X=Th, matvec=mv_))
          - _djr_t(g.theta, T, dtheta, c, Cc, mv_))
    dc = _jr_inv(g.theta, ds, True, X=T, matvec=mv_)
    dga = mv_(g.E, du - mv_(U, zeta)) - mv_(g.lam, dc - mv_(Cc, w))
    df = mv_(g.Rm, dnu - mv_(Nu, gamma)) / hh
    return _to_nodes(-df, df), _to_nodes(dga, dc)
