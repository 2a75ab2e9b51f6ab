"""Rigid obstacles as signed distances ``d(x, t)`` (m): positive in free space, negative inside
the solid, ``|∇d| = 1`` near the surface.

Every obstacle is an ``eqx.Module`` with ``distance(x, t)`` for one point ``x`` (3,) and a time
``t`` (vmapped by the contact model, :mod:`jaxbeam.environment.contact`); ``gradient(x, t)`` is its automatic
gradient (the outward normal of the free space near the surface) and ``velocity(x, t)`` the
velocity of the obstacle's material at ``x`` (zero unless it moves). Every array field is a
differentiable design variable (a wall radius, a plane's height). Norms are guarded at zero
(:func:`safe_norm`), so values and gradients are finite everywhere: on a tube's axis, at a sphere's
centre, on a capsule's segment.

Solids: :class:`HalfSpace`, :class:`Sphere`, :class:`Capsule`, :class:`Cylinder` (finite, flat
caps). Lumens — free space inside, the wall is the solid: :class:`Tube` (straight),
:class:`TorusSection` (a curved vessel), :class:`VesselTree` (a union of lumens around polyline
centrelines with a radius per point, blended smoothly where they meet, as vascular models are
distributed). Combinators: :class:`Union` and :class:`Intersection` of solids (exact min/max, or
the C² polynomial smooth min/max of width ``smoothing``), :class:`Complement` (swap solid and free
space: the inside of a sphere as a bowl), and :class:`Moving` (a rigid motion ``pose(t)``).
"""

from __future__ import annotations

import abc
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import check_finite, check_positive, concrete

__all__ = [
    "AbstractObstacle",
    "HalfSpace",
    "Sphere",
    "Capsule",
    "Cylinder",
    "Tube",
    "TorusSection",
    "VesselTree",
    "Union",
    "Intersection",
    "Complement",
    "Moving",
    "smooth_min",
    "smooth_max",
]


def safe_norm(v):
    """|v| with a zero (not NaN) gradient at v = 0 (the double-``where`` guard)."""
    s = jnp.sum(v * v, -1)
    pos = s > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, s, 1.0)), 0.0)


def safe_unit(v):
    """``v/|v|``, and 0 with a zero derivative at ``v = 0`` (double ``where``: a guard such as
    ``v/max(|v|, tiny)`` gives NaN derivatives there, since ``tiny²`` underflows)."""
    n = safe_norm(v)[..., None]
    pos = n > 0
    return jnp.where(pos, v / jnp.where(pos, n, 1.0), 0.0)


def smooth_min(a, b, k):
    """C² polynomial smooth minimum of width ``k`` ≥ 0: ``min(a, b) − k h³/6``,
    ``h = max(k − |a − b|, 0)/k``; equal to ``min`` where ``|a − b| ≥ k`` (``k = 0``: exact)."""
    if isinstance(k, (int, float)) and k == 0:
        return jnp.minimum(a, b)
    kk = jnp.maximum(k, jnp.finfo(jnp.result_type(a, b)).tiny)
    h = jnp.maximum(kk - jnp.abs(a - b), 0.0) / kk
    return jnp.minimum(a, b) - kk * h**3 / 6.0


def smooth_max(a, b, k):
    """C² polynomial smooth maximum (``−smooth_min(−a, −b, k)``)."""
    return -smooth_min(-a, -b, k)


def _vec(name, x, shape=(3,)):
    x = jnp.asarray(x)
    x = x.astype(jnp.result_type(x, float))
    if x.shape != shape:
        raise ValueError(f"{name} must have shape {shape}; got {x.shape}")
    check_finite(name, x)
    return x


def _unit(name, x):
    x = _vec(name, x)
    a = concrete(x)
    if a is not None and np.linalg.norm(a) == 0:
        raise ValueError(f"{name} must be a non-zero vector")
    return x / safe_norm(x)


def _segment(x, a, b):
    """Closest-point parameter ``s`` ∈ [0, 1] on the segment ``a → b`` and the distance."""
    ab = b - a
    L2 = jnp.dot(ab, ab)
    s = jnp.clip(jnp.dot(x - a, ab) / jnp.where(L2 > 0, L2, 1.0), 0.0, 1.0)
    return s, safe_norm(x - (a + s * ab))


class AbstractObstacle(eqx.Module):
    """A rigid obstacle: ``distance(x, t)`` > 0 in free space, < 0 in the solid."""

    @abc.abstractmethod
    def distance(self, x, t):
        """Signed distance (m) of point ``x`` (3,) at time ``t``."""

    def __call__(self, x, t=0.0):
        return self.distance(x, t)

    def gradient(self, x, t=0.0):
        """``∇d(x, t)`` (3,), by automatic differentiation."""
        return jax.grad(self.distance)(jnp.asarray(x), t)

    def velocity(self, x, t=0.0):
        """Velocity (m/s) of the obstacle's material at ``x``: zero for a fixed obstacle."""
        return jnp.zeros_like(jnp.asarray(x))

    @property
    def name(self) -> str:
        return type(self).__name__


class HalfSpace(AbstractObstacle):
    """Solid below the plane through ``point`` with unit ``normal`` pointing into free space:
    ``d = (x − point)·n`` (a floor: ``normal = (0, 0, 1)``)."""

    point: jax.Array
    normal: jax.Array

    def __init__(self, point=(0.0, 0.0, 0.0), normal=(0.0, 0.0, 1.0)):
        self.point = _vec("HalfSpace.point", point)
        self.normal = _unit("HalfSpace.normal", normal)

    def distance(self, x, t):
        return jnp.dot(x - self.point, self.normal)


class Sphere(AbstractObstacle):
    """Solid ball of ``radius`` about ``centre``: ``d = |x − c| − r``."""

    centre: jax.Array
    radius: jax.Array

    def __init__(self, centre, radius):
        self.centre = _vec("Sphere.centre", centre)
        check_positive("Sphere.radius", radius)
        self.radius = jnp.asarray(radius, self.centre.dtype)

    def distance(self, x, t):
        return safe_norm(x - self.centre) - self.radius


class Capsule(AbstractObstacle):
    """Solid capsule: the points within ``radius`` of the segment ``a → b``."""

    a: jax.Array
    b: jax.Array
    radius: jax.Array

    def __init__(self, a, b, radius):
        self.a, self.b = _vec("Capsule.a", a), _vec("Capsule.b", b)
        check_positive("Capsule.radius", radius)
        self.radius = jnp.asarray(radius, self.a.dtype)

    def distance(self, x, t):
        return _segment(x, self.a, self.b)[1] - self.radius


class Cylinder(AbstractObstacle):
    """Solid finite cylinder of ``radius`` with flat caps at ``a`` and ``b`` (exact signed
    distance, including the rims)."""

    a: jax.Array
    b: jax.Array
    radius: jax.Array

    def __init__(self, a, b, radius):
        self.a, self.b = _vec("Cylinder.a", a), _vec("Cylinder.b", b)
        check_positive("Cylinder.radius", radius)
        _check_length("Cylinder", self.a, self.b)
        self.radius = jnp.asarray(radius, self.a.dtype)

    def distance(self, x, t):
        ab = self.b - self.a
        L = safe_norm(ab)
        e = ab / L
        y = x - self.a
        z = jnp.dot(y, e)
        rho = safe_norm(y - z * e)
        dr = rho - self.radius  # radial excess
        dz = jnp.abs(z - 0.5 * L) - 0.5 * L  # axial excess
        outside = safe_norm(jnp.stack([jnp.maximum(dr, 0.0), jnp.maximum(dz, 0.0)]))
        return outside + jnp.minimum(jnp.maximum(dr, dz), 0.0)


class Tube(AbstractObstacle):
    """Lumen of a straight tube of inner ``radius`` around the axis through ``a`` and ``b``: free
    space inside, ``d = r − dist(x, axis)``. ``capped=False`` (default): the axis is the infinite
    line (an open sheath); ``capped=True``: the segment, so the lumen ends in hemispheres."""

    a: jax.Array
    b: jax.Array
    radius: jax.Array
    capped: bool = eqx.field(static=True, default=False)

    def __init__(self, a, b, radius, capped=False):
        self.a, self.b = _vec("Tube.a", a), _vec("Tube.b", b)
        check_positive("Tube.radius", radius)
        _check_length("Tube", self.a, self.b)
        self.radius = jnp.asarray(radius, self.a.dtype)
        self.capped = bool(capped)

    def distance(self, x, t):
        if self.capped:
            return self.radius - _segment(x, self.a, self.b)[1]
        e = (self.b - self.a) / safe_norm(self.b - self.a)
        y = x - self.a
        return self.radius - safe_norm(y - jnp.dot(y, e) * e)


class TorusSection(AbstractObstacle):
    """Lumen of a curved vessel: free space within ``radius`` of a circular arc of radius
    ``bend_radius`` about ``centre`` in the plane normal to ``axis``, from the direction ``start``
    (a vector from the centre in that plane) over ``angle`` rad (right-handed about ``axis``). Past
    the arc's ends the lumen is closed by hemispheres (union it with tubes to continue it)."""

    centre: jax.Array
    axis: jax.Array
    start: jax.Array
    bend_radius: jax.Array
    radius: jax.Array
    angle: jax.Array

    def __init__(self, centre, axis, start, bend_radius, radius, angle):
        self.centre = _vec("TorusSection.centre", centre)
        self.axis = _unit("TorusSection.axis", axis)
        s = _vec("TorusSection.start", start)
        s = s - jnp.dot(s, self.axis) * self.axis
        self.start = _unit("TorusSection.start (component normal to axis)", s)
        check_positive("TorusSection.bend_radius", bend_radius)
        check_positive("TorusSection.radius", radius)
        check_positive("TorusSection.angle", angle)
        self.bend_radius = jnp.asarray(bend_radius, self.centre.dtype)
        self.radius = jnp.asarray(radius, self.centre.dtype)
        self.angle = jnp.asarray(angle, self.centre.dtype)

    def distance(self, x, t):
        y = x - self.centre
        e1, e3 = self.start, self.axis
        e2 = jnp.cross(e3, e1)
        u, v = jnp.dot(y, e1), jnp.dot(y, e2)
        # polar angle measured from the middle of the arc so that clamping is symmetric; the
        # guarded atan2 keeps a finite gradient on the bend axis (u = v = 0)
        half = 0.5 * self.angle
        c, s = jnp.cos(half), jnp.sin(half)
        um, vm = c * u + s * v, -s * u + c * v
        r2 = um * um + vm * vm
        safe = r2 > 0
        th = jnp.where(safe, jnp.arctan2(jnp.where(safe, vm, 0.0), jnp.where(safe, um, 1.0)), 0.0)
        th = jnp.clip(th, -half, half) + half
        p = self.centre + self.bend_radius * (jnp.cos(th) * e1 + jnp.sin(th) * e2)
        return self.radius - safe_norm(x - p)


class VesselTree(AbstractObstacle):
    """Lumen of a vessel tree: the union of tubes around polyline centrelines with a radius per
    point (linear in arc length along each segment), blended where they meet.

    ``centrelines``: a sequence of (P_i, 3) point arrays (m); ``radii``: a matching sequence of
    (P_i,) radii (m, > 0). Each segment's lumen is ``r(s) − |x − c(s)|`` at the closest point
    ``c(s)`` (exact for a constant radius, a cone's distance to first order in its taper); the
    tree's is their C² smooth maximum (:func:`smooth_max`, width ``smoothing``, default 0.2 × the
    smallest radius): consecutive segments and branches at a bifurcation join without gaps
    (every segment ends in a hemisphere of its end radius) and the concave creases where lumens
    meet (the carina, the inner side of a polyline kink) are rounded over ``smoothing`` instead of
    leaving a ridge that would catch a rod."""

    a: jax.Array  # (S, 3) segment starts
    b: jax.Array  # (S, 3) segment ends
    ra: jax.Array  # (S,) radii at the starts
    rb: jax.Array  # (S,) radii at the ends
    smoothing: jax.Array

    def __init__(self, centrelines, radii, smoothing=None):
        if len(centrelines) == 0 or len(centrelines) != len(radii):
            raise ValueError("VesselTree needs one radius array per centreline (and at least one centreline)")
        A, B, RA, RB = [], [], [], []
        for i, (c, r) in enumerate(zip(centrelines, radii)):
            c = jnp.asarray(c)
            c = c.astype(jnp.result_type(c, float))
            r = jnp.asarray(r, c.dtype)
            if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] < 2:
                raise ValueError(f"VesselTree centrelines[{i}] must have shape (P, 3) with P ≥ 2; got {c.shape}")
            r = jnp.broadcast_to(r, c.shape[:1]) if r.ndim == 0 else r
            if r.shape != c.shape[:1]:
                raise ValueError(f"VesselTree radii[{i}] must have shape ({c.shape[0]},); got {r.shape}")
            check_finite(f"VesselTree centrelines[{i}]", c)
            check_positive(f"VesselTree radii[{i}] (radius along the centreline)", r)
            cn = concrete(c)
            if cn is not None and np.any(np.linalg.norm(np.diff(cn, axis=0), axis=1) == 0):
                raise ValueError(f"VesselTree centrelines[{i}] has coincident consecutive points")
            A.append(c[:-1]), B.append(c[1:]), RA.append(r[:-1]), RB.append(r[1:])
        self.a, self.b = jnp.concatenate(A), jnp.concatenate(B)
        self.ra, self.rb = jnp.concatenate(RA), jnp.concatenate(RB)
        if smoothing is None:
            smoothing = 0.2 * jnp.min(jnp.concatenate([self.ra, self.rb]))
        check_positive("VesselTree.smoothing", smoothing, allow_zero=True)
        self.smoothing = jnp.asarray(smoothing, self.a.dtype)

    def segment_distances(self, x):
        """Lumen distance of every segment (S,)."""
        def one(a, b, ra, rb):
            s, dist = _segment(x, a, b)
            return ra + s * (rb - ra) - dist

        return jax.vmap(one)(self.a, self.b, self.ra, self.rb)

    def distance(self, x, t):
        d = self.segment_distances(x)
        k = self.smoothing
        out, _ = jax.lax.scan(lambda m, di: (smooth_max(m, di, k), None), d[0], d[1:])
        return out


class Union(AbstractObstacle):
    """Union of solids: ``min`` of the distances, or its C² smooth version of width
    ``smoothing`` (m) where the surfaces meet (a rounded fillet instead of a crease)."""

    obstacles: tuple
    smoothing: float | jax.Array = 0.0

    def __check_init__(self):
        _check_members("Union", self.obstacles)

    def distance(self, x, t):
        d = self.obstacles[0].distance(x, t)
        for o in self.obstacles[1:]:
            d = smooth_min(d, o.distance(x, t), self.smoothing)
        return d

    def velocity(self, x, t=0.0):
        return _nearest_velocity(self.obstacles, x, t, jnp.argmin)


class Intersection(AbstractObstacle):
    """Intersection of solids: ``max`` of the distances (smooth over ``smoothing``). The union of
    lumens (free spaces) is the intersection of their walls."""

    obstacles: tuple
    smoothing: float | jax.Array = 0.0

    def __check_init__(self):
        _check_members("Intersection", self.obstacles)

    def distance(self, x, t):
        d = self.obstacles[0].distance(x, t)
        for o in self.obstacles[1:]:
            d = smooth_max(d, o.distance(x, t), self.smoothing)
        return d

    def velocity(self, x, t=0.0):
        return _nearest_velocity(self.obstacles, x, t, jnp.argmax)


class Complement(AbstractObstacle):
    """Solid and free space swapped: ``−d`` (e.g. ``Complement(Sphere(c, R))`` is a spherical
    cavity)."""

    obstacle: AbstractObstacle

    def __check_init__(self):
        _check_members("Complement", (self.obstacle,))

    def distance(self, x, t):
        return -self.obstacle.distance(x, t)

    def velocity(self, x, t=0.0):
        return self.obstacle.velocity(x, t)


class Moving(AbstractObstacle):
    """``obstacle`` carried by the rigid motion ``pose(t) -> (position (3,), rotation (3, 3))``
    (its body frame in space): ``d(x, t) = d_body(Rᵀ(x − p), t)``; the wall's velocity
    ``ṗ + Ṙ Rᵀ(x − p)`` comes from forward-mode autodiff of ``pose`` (friction acts on the
    velocity relative to it). ``pose`` is static (hashable), like ``Clamped.motion``."""

    obstacle: AbstractObstacle
    pose: Callable = eqx.field(static=True)

    def __check_init__(self):
        _check_members("Moving", (self.obstacle,))
        if not callable(self.pose):
            raise ValueError("Moving.pose must be a callable t -> (position (3,), rotation (3, 3))")

    def distance(self, x, t):
        p, R = self.pose(jnp.asarray(t, jnp.result_type(x)))
        return self.obstacle.distance(R.T @ (x - p), t)

    def velocity(self, x, t=0.0):
        t = jnp.asarray(t, jnp.result_type(x))
        (p, R), (v, dR) = jax.jvp(self.pose, (t,), (jnp.ones_like(t),))
        xb = R.T @ (x - p)
        return v + dR @ xb + R @ self.obstacle.velocity(xb, t)


def _check_length(name, a, b):
    a, b = concrete(a), concrete(b)
    if a is not None and b is not None and float(np.linalg.norm(b - a)) == 0:
        raise ValueError(f"{name}: a and b must differ (zero length)")


def _check_members(name, obstacles):
    if not isinstance(obstacles, tuple) or not obstacles or not all(isinstance(o, AbstractObstacle) for o in obstacles):
        raise ValueError(f"{name} needs a non-empty tuple of obstacles (HalfSpace, Sphere, Tube, ...)")


def _nearest_velocity(obstacles, x, t, pick):
    d = jnp.stack([o.distance(x, t) for o in obstacles])
    v = jnp.stack([o.velocity(x, t) for o in obstacles])
    return v[pick(d)]
