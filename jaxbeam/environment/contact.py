"""Contact of the rod's surface with rigid obstacles, and regularised Coulomb friction.

**Geometry.** The rod's surface is the tube of radius ``r_j`` (per element) about its centreline.
The gap of element ``j`` at the Gauss point ``x = (1−s)φ_j + sφ_{j+1}`` is ``g = d(x, t) − r_j``
for each obstacle's signed distance ``d`` (:mod:`jaxbeam.environment.obstacles`; exact for planes, spheres,
cylinders and tubes, whose surface offset by ``r`` is again their level set). ``n_points`` Gauss–
Legendre points per element (default 3) — not only the nodes, so a coarse rod does not pass
through a thin edge or a convex bump between its nodes.

**Potential.** Contact is a C² penalty in the energy, per unit rest length, of the penetration
``p = −g``:

    e(p) = k p³/(6δ)                                   0 ≤ p ≤ δ,
    e(p) = k δ²/6 + (kδ/2)(p − δ) + (k/2)(p − δ)²       p > δ,

(zero for ``p ≤ 0``): stiffness ``k`` (N/m², force per length per penetration) reached over the
smoothing layer ``δ`` (m). Its normal force per length ``e'(p)`` is ``k p²/(2δ)`` then
``k(p − δ/2)``, so a line load ``w ≥ kδ/2`` is carried at the penetration ``δ/2 + w/k``
(:meth:`Contact.penetration`): that is the stated tolerance. :meth:`Contact.for_rod` picks
``k = max(min_j EI_j/h_j⁴, w/(0.75·tol))`` and ``δ = tol/2``: the beam-on-foundation length
``(EI/k)^¼`` of the contact is at most the softest element's length (a stiffer penalty makes
features the mesh cannot resolve and only stiffens the step), and the design load ``w``
(default: the rod's weight per length at 1 g) penetrates by at most ``tol``. The forces are minus the gradient of the
energy (positions only: the torque of a normal force on a round section is zero), so the implicit
integrators' Newton and :func:`jaxbeam.solve_static` see the contact stiffness through their
usual automatic Jacobians, and derivatives flow through it. A penalty, not a log barrier: a
Newton iterate that overshoots into the wall gets a finite, growing restoring force instead of an
undefined energy, which large implicit steps need.

**Friction** (:class:`Friction`): regularised Coulomb at each Gauss point, on the velocity of the
surface point ``x − r n`` relative to the wall, ``v_c = v(x) + ω(x) × (−r n) − v_wall`` (``n``
the unit normal, ``v``, spatial ``ω`` interpolated like ``x``), split in the tangent plane into
its component ``v_a`` along the rod's axial direction ``a`` (its tangent projected on the plane)
and the transverse rest ``v_⊥``. The friction cone is elliptic (anisotropic Coulomb):

    f = −f_n (μ_a² v_a a + μ_t² v_⊥) / √(μ_a² v_a² + μ_t² |v_⊥|² + μ̄² v_s²)     per unit length,

``μ̄² = ½(μ_a² + μ_t²)``, ``f_n = e'(p)`` the normal force of the same configuration, ``v_s`` the
stick velocity, measured in the cone's norm ``√(μ_a² v_a² + μ_t² |v_⊥|²)/μ̄``: the force is viscous
below ``v_s μ̄/μ_a`` sliding axially and ``v_s μ̄/μ_t`` transversely (``v_s`` in every direction when
the cone is round); above, it tends to ``μ_a f_n`` sliding axially,
``μ_t f_n`` sliding transversely and ``μ f_n`` in every direction when ``μ_a = μ_t = μ``
(isotropic Coulomb — not ``√2 μ f_n`` obliquely, as two separately regularised components would
give). It is the gradient in the velocity of the convex pseudo-potential
``f_n √(μ_a² v_a² + μ_t² |v_⊥|² + μ̄² v_s²)``; applied at the surface point, it gives the nodes
forces and the torque ``(−r n) × f`` — friction acts on the spin too (torque transmission when
the proximal end is rotated). The normal force is **not lagged**: it is evaluated at the
configuration the friction acts on (the end of the step, or the midpoint), inside the implicit
solve, and Newton
differentiates it. The integrators call it as a dissipative force: the explicit step and
:func:`jaxbeam.dissipative_forces` with the step's velocities ``(φ − φ_prev)/Δt``,
``log(R_prevᵀR)/Δt`` (discrete Lagrange–d'Alembert), generalized-α with its ``v_{n+1}``,
``ω_{n+1}``. Statics is frictionless. Self-contact of the rod is not modelled.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import check_nonnegative, check_positive, concrete
from ..geometry.lie import mtv, mv
from .obstacles import AbstractObstacle, safe_unit

__all__ = [
    "Contact",
    "Friction",
    "contact_energy",
    "contact_forces",
    "friction_forces",
    "contact_gaps",
    "check_penetration",
]


class Friction(eqx.Module):
    """Regularised Coulomb friction with an elliptic cone: ``axial`` and ``transverse``
    coefficients (≥ 0) and the stick velocity ``stick_velocity`` (m/s, > 0) below which the force
    is viscous (exactly so when the coefficients are equal; sliding along an axis of an elongated
    cone the threshold is scaled by μ̄/μ, μ̄² the mean of the squared coefficients: see the module
    docstring)."""

    axial: jax.Array
    transverse: jax.Array
    stick_velocity: jax.Array | float = 1e-4

    def __check_init__(self):
        check_nonnegative("Friction.axial (friction coefficient)", self.axial)
        check_nonnegative("Friction.transverse (friction coefficient)", self.transverse)
        check_positive("Friction.stick_velocity", self.stick_velocity)


class Contact(eqx.Module):
    """Contact of the rod's surface (``radius`` per element, m: scalar or (N,)) with
    ``obstacles`` (a tuple of :class:`~jaxbeam.environment.obstacles.AbstractObstacle`), as the C² penalty of
    stiffness ``stiffness`` (N/m²) over the smoothing layer ``width`` (m) at ``n_points`` Gauss
    points per element; ``friction`` a :class:`Friction` or None. ``max_initial_penetration``:
    the depth, as a fraction of the radius, beyond which a starting state is refused
    (:func:`check_penetration`)."""

    obstacles: tuple
    radius: jax.Array
    stiffness: jax.Array
    width: jax.Array
    friction: Friction | None = None
    n_points: int = eqx.field(static=True, default=3)
    max_initial_penetration: float = eqx.field(static=True, default=0.5)

    def __check_init__(self):
        if not isinstance(self.obstacles, tuple) or not self.obstacles or not all(
                isinstance(o, AbstractObstacle) for o in self.obstacles):
            raise ValueError("Contact.obstacles must be a non-empty tuple of obstacles (HalfSpace, Tube, VesselTree, ...)")
        check_positive("Contact.radius (rod surface radius)", self.radius)
        check_positive("Contact.stiffness", self.stiffness)
        check_positive("Contact.width (smoothing layer)", self.width)
        if self.friction is not None and not isinstance(self.friction, Friction):
            raise ValueError(f"Contact.friction must be a jaxbeam.Friction or None; got {type(self.friction).__name__}")
        if not isinstance(self.n_points, int) or self.n_points < 1:
            raise ValueError(f"Contact.n_points must be a positive integer; got {self.n_points!r}")

    @classmethod
    def for_rod(cls, rod, obstacles, radius, *, tolerance=None, load=None, friction=None, n_points=3):
        """Contact with the stiffness set from the rod: ``δ = tolerance/2`` and
        ``k = max(min_j EI_j/h_j⁴, load/(0.75·tolerance))``, so that a line load ``load`` (N/m,
        default the rod's largest weight per length at 9.81 m/s²) penetrates by at most
        ``tolerance`` (default 2 % of the smallest radius). The first term is taken at the
        softest element (bending stiffness over element length to the fourth): a graded device's
        stiff shaft or stiffened magnets would otherwise set a penalty far stiffer than its soft
        tip resolves, and a stiffer penalty only makes the implicit step's Newton harder. Where
        the field or the feeder presses the rod on a wall much harder than its weight (a
        magnetic tip), pass that line load as ``load`` to keep the stated tolerance."""
        r = jnp.asarray(radius, rod.dtype)
        tol = 0.02 * jnp.min(r) if tolerance is None else jnp.asarray(tolerance, rod.dtype)
        check_positive("tolerance (penetration)", tol)
        w = 9.81 * jnp.max(rod.rhoA) if load is None else jnp.asarray(load, rod.dtype)
        check_positive("load (design line load)", w)
        k = jnp.maximum(jnp.min(jnp.min(rod.K[:, 1:], -1) / rod.h**4), w / (0.75 * tol))
        obstacles = obstacles if isinstance(obstacles, tuple) else (obstacles,)
        return cls(obstacles, r, k, 0.5 * tol, friction=friction, n_points=n_points)

    def penetration(self, load):
        """Penetration (m) at which the penalty carries the line load ``load`` (N/m)."""
        k, d = self.stiffness, self.width
        w = jnp.asarray(load)
        return jnp.where(w >= 0.5 * k * d, 0.5 * d + w / k, jnp.sqrt(2 * d * w / k))

    def normal_force(self, p):
        """Normal force per unit length ``e'(p)`` (N/m) at penetration ``p``."""
        return _penalty_force(p, self.stiffness, self.width)

    def element_radius(self, n):
        return jnp.broadcast_to(self.radius, (n,))


def _gauss(n, dtype):
    x, w = np.polynomial.legendre.leggauss(n)
    return jnp.asarray(0.5 * (x + 1.0), dtype), jnp.asarray(0.5 * w, dtype)


def _penalty(p, k, d):
    pc = jnp.clip(p, 0.0, d)
    q = jnp.maximum(p - d, 0.0)
    return k * pc**3 / (6 * d) + 0.5 * k * d * q + 0.5 * k * q * q


def _penalty_force(p, k, d):
    pc = jnp.clip(p, 0.0, d)
    q = jnp.maximum(p - d, 0.0)
    return k * pc * pc / (2 * d) + k * q


def _points(contact, phi):
    """Gauss points (N, G, 3), their parameters s (G,) and weights (G,)."""
    s, w = _gauss(contact.n_points, phi.dtype)
    x = (1 - s)[None, :, None] * phi[:-1, None, :] + s[None, :, None] * phi[1:, None, :]
    return x, s, w


def contact_gaps(contact, phi, t=0.0):
    """Gaps ``d(x, t) − r_j`` (m) of every obstacle at every Gauss point, (O, N, G)."""
    x, _, _ = _points(contact, phi)
    r = contact.element_radius(phi.shape[0] - 1)[:, None]
    t = jnp.asarray(t, phi.dtype)
    dist = lambda o: jax.vmap(jax.vmap(lambda y: o.distance(y, t)))(x)
    return jnp.stack([dist(o) - r for o in contact.obstacles])


def contact_energy(contact, rod, phi, t):
    """``Σ_obstacles Σ_j h_j Σ_g w_g e(r_j − d(x_jg, t))`` (J)."""
    _, _, w = _points(contact, phi)
    g = contact_gaps(contact, phi, t)
    e = _penalty(-g, contact.stiffness, contact.width)
    return jnp.sum(e * (rod.h[:, None] * w[None, :])[None])


def _point_distances(contact, phi, t):
    """Gauss points (N, G, 3), their parameters s (G,) and weights (G,), and per obstacle the
    distance ``d`` (N, G) and its gradient ``∇d`` (N, G, 3) there: the one evaluation of the
    obstacles that the normal forces and the friction share."""
    x, s, w = _points(contact, phi)
    t = jnp.asarray(t, phi.dtype)
    vg = lambda o: jax.vmap(jax.vmap(jax.value_and_grad(o.distance), in_axes=(0, None)), in_axes=(0, None))(x, t)
    return x, s, w, tuple(vg(o) for o in contact.obstacles)


def _to_nodes(fa, fb):
    z = jnp.zeros_like(fa[:1])
    return jnp.concatenate([fa, z]) + jnp.concatenate([z, fb])


def contact_forces(contact, rod, phi, t):
    """Nodal contact forces (N+1, 3): minus the gradient of :func:`contact_energy` in ``φ`` (the
    torques are zero), ``Σ h_j w_g e'(p) ∇d(x_jg)`` shared by the element's nodes as ``1 − s``,
    ``s``: the chain rule written out, so that a Newton Jacobian differentiates each point's
    ``∇d`` (forward over reverse mode, per point) instead of the reverse pass of the whole
    energy."""
    return _normal_forces(contact, rod, phi, _point_distances(contact, phi, t))


def _normal_forces(contact, rod, phi, pts):
    _, s, w, dg = pts
    r = contact.element_radius(phi.shape[0] - 1)[:, None]
    wgt = rod.h[:, None] * w[None, :]
    F = 0.0
    for d, g in dg:
        F = F + (_penalty_force(r - d, contact.stiffness, contact.width) * wgt)[..., None] * g  # (N, G, 3)
    return _to_nodes(jnp.sum((1 - s)[None, :, None] * F, 1), jnp.sum(s[None, :, None] * F, 1))


def friction_forces(contact, rod, phi, R, v, omega, t):
    """Regularised Coulomb friction (see the module docstring) for nodal velocities ``v``
    (N+1, 3) and body angular velocities ``omega`` (N+1, 3) at the configuration ``(φ, R)``:
    nodal spatial forces and body torques (N+1, 3). Zeros when ``contact.friction`` is None."""
    if contact.friction is None:
        return jnp.zeros_like(phi), jnp.zeros_like(phi)
    return _friction(contact, rod, phi, R, v, omega, t, _point_distances(contact, phi, t))


def contact_and_friction_forces(contact, rod, phi, R, v, omega, t):
    """:func:`contact_forces` and :func:`friction_forces` together, ``(f_n, (f_f, τ_f))``, from one
    evaluation of the obstacles' distances and normals at the Gauss points (an implicit step's
    residual needs both at the same configuration)."""
    pts = _point_distances(contact, phi, t)
    fn = _normal_forces(contact, rod, phi, pts)
    if contact.friction is None:
        return fn, (jnp.zeros_like(phi), jnp.zeros_like(phi))
    return fn, _friction(contact, rod, phi, R, v, omega, t, pts)


def _friction(contact, rod, phi, R, v, omega, t, pts):
    fr = contact.friction
    dtype = phi.dtype
    t = jnp.asarray(t, dtype)
    x, s, wg, dg = pts
    r = contact.element_radius(phi.shape[0] - 1)
    ws = mv(R, omega)  # spatial angular velocities
    chord = phi[1:] - phi[:-1]
    e = safe_unit(chord)
    mu_a, mu_t, vs = (jnp.asarray(fr.axial, dtype), jnp.asarray(fr.transverse, dtype),
                      jnp.asarray(fr.stick_velocity, dtype))
    m2 = jnp.maximum(0.5 * (mu_a * mu_a + mu_t * mu_t), jnp.finfo(dtype).tiny ** 0.5)  # μ̄² (> 0 if μ = 0)

    def point(o, x, d, n, va, vb, wa, wb, ej, rj, sg):
        n = safe_unit(n)  # zero on a lumen's axis (no contact there)
        fn = _penalty_force(rj - d, contact.stiffness, contact.width)
        c = -rj * n  # surface point relative to the centreline
        vc = (1 - sg) * va + sg * vb + jnp.cross((1 - sg) * wa + sg * wb, c) - o.velocity(x + c, t)
        vt = vc - jnp.dot(vc, n) * n
        a = ej - jnp.dot(ej, n) * n
        a = safe_unit(a)
        va_ = jnp.dot(vt, a)
        vp = vt - va_ * a
        q = mu_a * mu_a * va_ * va_ + mu_t * mu_t * jnp.sum(vp * vp) + m2 * vs * vs
        F = -fn * (mu_a * mu_a * va_ * a + mu_t * mu_t * vp) / jnp.sqrt(q)
        return F, jnp.cross(c, F)

    f = jnp.zeros_like(phi)
    tau = jnp.zeros_like(phi)
    wgt = rod.h[:, None] * wg[None, :]
    for o, (d, n) in zip(contact.obstacles, dg):
        per_el = jax.vmap(  # elements
            jax.vmap(point, in_axes=(None, 0, 0, 0, None, None, None, None, None, None, 0)),  # Gauss points
            in_axes=(None, 0, 0, 0, 0, 0, 0, 0, 0, 0, None))
        F, T = per_el(o, x, d, n, v[:-1], v[1:], ws[:-1], ws[1:], e, r, s)  # (N, G, 3)
        Fa = jnp.sum(((1 - s) * wgt)[..., None] * F, 1)
        Fb = jnp.sum((s * wgt)[..., None] * F, 1)
        Ta = jnp.sum(((1 - s) * wgt)[..., None] * T, 1)
        Tb = jnp.sum((s * wgt)[..., None] * T, 1)
        f = f.at[:-1].add(Fa).at[1:].add(Fb)
        tau = tau.at[:-1].add(Ta).at[1:].add(Tb)
    return f, mtv(R, tau)


def check_penetration(contact, phi, t=0.0):
    """Raise ``ValueError`` naming the element, the obstacle and the depth if the rod's surface
    penetrates an obstacle by more than ``max_initial_penetration`` × its radius at ``φ`` (a rod
    that starts inside an obstacle). Concrete values only (skipped under a transformation)."""
    phi_c = concrete(phi)
    if phi_c is None:
        return
    g = np.asarray(contact_gaps(contact, jnp.asarray(phi), t))  # (O, N, G)
    r = np.broadcast_to(np.asarray(contact.radius), (g.shape[1],))
    depth = -g.min(axis=2)  # (O, N)
    bad = depth > contact.max_initial_penetration * r[None, :]
    if np.any(bad):
        o, j = (int(i) for i in np.argwhere(bad)[0])
        name = contact.obstacles[o].name
        raise ValueError(
            f"the rod starts inside an obstacle: element {j} penetrates obstacle {o} ({name}) by "
            f"{depth[o, j]:.4g} m (its radius is {r[j]:.4g} m; allowed {contact.max_initial_penetration:g} × radius). "
            "Move the rod or the obstacle so that the rod starts in free space.")
