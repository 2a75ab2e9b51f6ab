"""Rod definition: rest geometry, per-element section and material data, magnetisation.

Nodes ``j = 0..N`` carry ``(φ_j, R_j)``; element ``j`` joins nodes ``j`` and ``j+1``. Every
property is per element, so it may vary along the rod. Standard tensors are used (DESIGN.md §1):

* ``C = diag(EA, k·GA_y, k·GA_z)`` (stretch/shear stiffness, N),
* ``K = diag(GJ, EI_y, EI_z)`` (twist/bending stiffness, N·m²),
* ``rhoA`` (kg/m) and ``rhoJ = ρ·(I_p, I_y, I_z)`` (kg·m, the standard section inertia per length),
* ``mu``: magnetic dipole moment per unit length in the material frame (A·m); the seed's ``m ϱ₀``.

The seed writes rotational inertia and bending stiffness with non-standard tensors
``J = ½tr(J_s)I − J_s`` (2.21); :func:`seed_tensor` / :func:`standard_tensor` convert.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._checks import (
    check_finite,
    check_nonnegative,
    check_positive,
    check_rotations,
    concrete,
)
from ..geometry.lie import exp_so3, log_so3, mm, mtm, mtv
from ..runtime.xla_options import jit

__all__ = [
    "Rod",
    "Material",
    "CircularSection",
    "TubeSection",
    "RectangularSection",
    "seed_tensor",
    "standard_tensor",
    "arc_centreline",
    "element_strains",
    "nodal_weights",
]


def seed_tensor(S):
    """The seed's non-standard tensor (2.21): ``½ tr(S) I − S`` for a standard tensor ``S``."""
    S = jnp.asarray(S)
    return 0.5 * jnp.trace(S, axis1=-2, axis2=-1)[..., None, None] * jnp.eye(3, dtype=S.dtype) - S


def standard_tensor(J):
    """Inverse of :func:`seed_tensor`: ``tr(J) I − J``."""
    J = jnp.asarray(J)
    return jnp.trace(J, axis1=-2, axis2=-1)[..., None, None] * jnp.eye(3, dtype=J.dtype) - J


class Material(eqx.Module):
    """Linear elastic isotropic material: Young's modulus ``E`` (Pa), density ``rho`` (kg/m³) and
    either Poisson's ratio ``nu`` or shear modulus ``G`` (Pa). Scalars or per-element arrays."""

    E: jax.Array
    G: jax.Array
    rho: jax.Array

    def __init__(self, E, rho, nu=None, G=None):
        if (nu is None) == (G is None):
            raise ValueError("Material needs exactly one of nu (Poisson ratio) or G (shear modulus)")
        check_positive("E (Young's modulus)", E)
        check_positive("rho (density)", rho)
        if nu is not None:
            a = np.asarray(nu, np.float64) if not isinstance(nu, jax.core.Tracer) else None  # float32 0.5 is not above 0.5 + 1e-12
            if a is not None and (np.any(a <= -1) or np.any(a >= 0.5 + 1e-12)):
                raise ValueError(f"nu (Poisson ratio) must lie in (-1, 0.5]; got {nu}")
            G = jnp.asarray(E) / (2 * (1 + jnp.asarray(nu)))
        check_positive("G (shear modulus)", G)
        self.E, self.G, self.rho = jnp.asarray(E), jnp.asarray(G), jnp.asarray(rho)


class CircularSection(eqx.Module):
    """Solid circle of radius ``radius`` (m)."""

    radius: jax.Array

    def __check_init__(self):
        check_positive("radius", self.radius)

    def properties(self):
        """``(A, I_y, I_z, J_t)``: area, second moments about y and z, torsion constant."""
        r = jnp.asarray(self.radius)
        A = jnp.pi * r**2
        I = jnp.pi * r**4 / 4
        return A, I, I, 2 * I  # A, I_y, I_z, torsion constant J_t


class TubeSection(eqx.Module):
    """Circular tube, outer radius ``outer_radius`` > inner radius ``inner_radius`` ≥ 0 (m)."""

    outer_radius: jax.Array
    inner_radius: jax.Array

    def __check_init__(self):
        check_positive("outer_radius", self.outer_radius)
        check_nonnegative("inner_radius", self.inner_radius)
        a, b = concrete(self.outer_radius), concrete(self.inner_radius)
        if a is not None and b is not None and np.any(b >= a):
            raise ValueError(f"inner_radius ({b}) must be smaller than outer_radius ({a})")

    def properties(self):
        """``(A, I_y, I_z, J_t)``: area, second moments about y and z, torsion constant."""
        ro, ri = jnp.asarray(self.outer_radius), jnp.asarray(self.inner_radius)
        A = jnp.pi * (ro**2 - ri**2)
        I = jnp.pi * (ro**4 - ri**4) / 4
        return A, I, I, 2 * I


class RectangularSection(eqx.Module):
    """Rectangle of width ``width`` along the material y axis and height ``height`` along z (m).

    Torsion constant from the classical series approximation (Roark):
    ``J_t = a b³ (1/3 − 0.21 (b/a)(1 − b⁴/(12 a⁴)))`` with ``a ≥ b`` the half-free sides."""

    width: jax.Array
    height: jax.Array

    def __check_init__(self):
        check_positive("width", self.width)
        check_positive("height", self.height)

    def properties(self):
        """``(A, I_y, I_z, J_t)``: area, second moments about y and z, torsion constant."""
        w, t = jnp.asarray(self.width), jnp.asarray(self.height)
        A = w * t
        I_y = w * t**3 / 12  # bending about material y (deflection along z)
        I_z = t * w**3 / 12
        a, b = jnp.maximum(w, t), jnp.minimum(w, t)
        J_t = a * b**3 * (1.0 / 3 - 0.21 * (b / a) * (1 - b**4 / (12 * a**4)))
        return A, I_y, I_z, J_t


def _per_element(name, x, n, dtype, width=None):
    x = jnp.asarray(x, dtype=dtype)
    shape = (n,) if width is None else (n, width)
    try:
        return jnp.broadcast_to(x, shape)
    except ValueError:
        raise ValueError(f"{name} must be a scalar or have shape {shape}; got {x.shape}") from None


def _triples_per_element(x, n, dtype, from_scalars, name, message):
    """``x`` as (N, 3) per-element triples: a scalar or an (N,) / (N, 1) array goes through
    ``from_scalars`` (N,) → (N, 3), a (3,) triple is the same for every element, (N, 3) or (1, 3)
    is per element (broadcast), and leading batch axes are kept (a stack of rods). With N = 3 a
    (3,) array is read as one triple; pass (3, 1) for per-element scalars."""
    x = jnp.asarray(x, dtype=dtype)
    if x.ndim == 0:
        return from_scalars(jnp.broadcast_to(x, (n,)))
    if x.shape == (3,):
        return jnp.broadcast_to(x, (n, 3))
    if x.shape in ((n,), (n, 1)):
        return from_scalars(x.reshape(n))
    if x.shape in ((n, 3), (1, 3)):
        return jnp.broadcast_to(x, (n, 3))
    if x.ndim > 2 and x.shape[-2:] == (n, 3):
        return x
    raise ValueError(f"{name} must be {message}; got shape {x.shape}")


def _dipole_per_element(mu, n, dtype):
    """``mu`` as the (N, 3) dipole density in the material frame: a scalar or an (N,) / (N, 1)
    array is the magnitude along the material axis e_x (the rod's tangent at rest), a (3,) vector
    is the same for every element, (N, 3) is per element."""
    return _triples_per_element(
        mu, n, dtype, lambda m: m[:, None] * jnp.asarray([1.0, 0.0, 0.0], dtype), "mu (dipole moment per length)",
        f"a scalar or (N,) = ({n},) magnitude along the rod's axis, a (3,) vector in the material frame, or "
        f"(N, 3) = ({n}, 3) per element")


def _inertia_per_element(rhoJ, n, dtype):
    """``rhoJ`` as the (N, 3) rotary inertia per length ρ(I_p, I_y, I_z): a scalar or (N,) array
    is the polar value ρ(I_y + I_z), split evenly between the two bending axes (a round section);
    a (3,) triple is the same for every element; (N, 3) is per element."""
    return _triples_per_element(
        rhoJ, n, dtype, lambda rj: jnp.stack([rj, 0.5 * rj, 0.5 * rj], -1), "rhoJ (rotary inertia per length)",
        f"a scalar or (N,) = ({n},) polar value ρ(I_y+I_z), a (3,) triple ρ(I_p, I_y, I_z), or (N, 3) = ({n}, 3) "
        "per element")


def nodal_weights(h):
    """Voronoi lengths of the nodes, ``(h_{j-1} + h_j)/2``, shape ``(N+1,)``."""
    return _lump(h)


@jit
def element_strains(phi, R, h):
    """Discrete strains of every element: ``(ε, κ)``, each ``(N, 3)``, in the material frame.

    ``λ_j = R_jᵀR_{j+1}``, ``κ_j = log(λ_j)/h_j``; ``ε_j = R_{j+½}ᵀ(φ_{j+1} − φ_j)/h_j`` with the
    geodesic midpoint ``R_{j+½} = R_j exp(½ log λ_j)`` (second order and frame indifferent)."""
    lam = mtm(R[:-1], R[1:])
    theta = jax.vmap(log_so3)(lam)
    Rmid = mm(R[:-1], jax.vmap(exp_so3)(0.5 * theta))
    d = (phi[1:] - phi[:-1]) / h[:, None]
    eps = mtv(Rmid, d)
    return eps, theta / h[:, None]


def _frame_along(d):
    """The minimal rotation taking e_x to the unit vector ``d`` (the straight rod's rest frame)."""
    return _min_rotation(np.array([1.0, 0.0, 0.0]), d)


def _min_rotation(a, b):
    """Rotation matrix of the smallest rotation taking unit vector ``a`` to unit vector ``b``."""
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(np.dot(a, b))
    if s < 1e-14:
        if c > 0:
            return np.eye(3)
        p = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        p /= np.linalg.norm(p)
        return 2 * np.outer(p, p) - np.eye(3)
    return np.asarray(exp_so3(jnp.asarray(axis / s * np.arctan2(s, c))))


def arc_centreline(radius, angle, n_elements, *, origin=(0.0, 0.0, 0.0), direction=(1.0, 0.0, 0.0),
                   normal=(0.0, 1.0, 0.0), tangents=False):
    """Nodes (N+1, 3) of a circular arc of ``radius`` (m) and ``angle`` (rad) starting at
    ``origin`` along ``direction`` and curving towards ``normal`` (its part orthogonal to
    ``direction``), equally spaced in arc length — e.g. for :meth:`Rod.from_centreline`.
    ``tangents=True`` returns ``(nodes, exact unit tangents)``."""
    if not radius > 0 or not angle > 0:
        raise ValueError(f"radius and angle must be positive; got radius={radius}, angle={angle}")
    d = np.asarray(direction, float)
    d /= np.linalg.norm(d)
    m = np.asarray(normal, float) - np.dot(normal, d) * d
    if np.linalg.norm(m) < 1e-12:
        raise ValueError("normal must not be parallel to direction")
    m /= np.linalg.norm(m)
    a = np.linspace(0.0, angle, n_elements + 1)
    P = np.asarray(origin, float) + radius * (np.sin(a)[:, None] * d + (1 - np.cos(a))[:, None] * m)
    if tangents:
        return P, np.cos(a)[:, None] * d + np.sin(a)[:, None] * m
    return P


class Rod(eqx.Module):
    """A discretised Cosserat rod (see the module docstring for the meaning of each field).

    Build it with :meth:`Rod.straight` or :meth:`Rod.from_rest_shape`; the default constructor
    takes every per-element array explicitly."""

    # shapes in jaxtyping notation (documentation only: not checked at run time); N elements
    rest_phi: Float[Array, "N+1 3"]  # rest centreline
    rest_R: Float[Array, "N+1 3 3"]  # rest section frames
    h: Float[Array, " N"]  # rest element lengths
    C: Float[Array, "N 3"]  # EA, kGA_y, kGA_z
    K: Float[Array, "N 3"]  # GJ, EI_y, EI_z
    rhoA: Float[Array, " N"]
    rhoJ: Float[Array, "N 3"]  # ρ(I_p, I_y, I_z)
    eps0: Float[Array, "N 3"]  # rest strains
    kappa0: Float[Array, "N 3"]  # rest curvatures
    mu: Float[Array, "N 3"]  # dipole moment per length, material frame (A·m)
    allow_zero_stiffness: bool = eqx.field(static=True, default=False)

    def __check_init__(self):
        self.validate()

    def validate(self):
        """Check shapes and physical ranges (concrete values only); raise ``ValueError`` naming
        the field. Returns the rod."""
        n = self.h.shape[0]
        if n < 1:
            raise ValueError("a rod needs at least one element (n_elements >= 1)")
        for name, arr, shape in [
            ("rest_phi", self.rest_phi, (n + 1, 3)),
            ("rest_R", self.rest_R, (n + 1, 3, 3)),
            ("C", self.C, (n, 3)),
            ("K", self.K, (n, 3)),
            ("rhoA", self.rhoA, (n,)),
            ("rhoJ", self.rhoJ, (n, 3)),
            ("eps0", self.eps0, (n, 3)),
            ("kappa0", self.kappa0, (n, 3)),
            ("mu", self.mu, (n, 3)),
        ]:
            if arr.shape[-len(shape):] != shape:
                raise ValueError(f"{name} must have shape {shape}; got {arr.shape}")
        check_positive("h (element rest length)", self.h)
        stiff = check_nonnegative if self.allow_zero_stiffness else check_positive
        stiff("C (stretch/shear stiffness EA, kGA)", self.C)
        stiff("K (twist/bending stiffness GJ, EI)", self.K)
        check_positive("rhoA (mass per length)", self.rhoA)
        check_positive("rhoJ (rotary inertia per length)", self.rhoJ)
        check_rotations("rest_R", self.rest_R)
        for name in ("rest_phi", "eps0", "kappa0", "mu"):
            check_finite(name, getattr(self, name))
        return self

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_rest_shape(
        cls,
        rest_phi,
        rest_R,
        *,
        EA,
        GA,
        GJ,
        EI,
        rhoA,
        rhoJ,
        GA_z=None,
        EI_z=None,
        mu=0.0,
        allow_zero_stiffness=False,
    ):
        """Rod from a rest centreline ``(N+1, 3)`` and rest frames ``(N+1, 3, 3)``.

        Every property is a scalar or per element ``(N,)``. ``GA`` (shear along y, already
        including the shear correction factor) and ``EI`` (bending about y) also serve for z unless
        ``GA_z`` / ``EI_z`` are given. ``rhoJ`` is scalar/``(N,)`` (then taken as the polar value
        ``ρ(I_y+I_z)`` split evenly), a triple ``(3,)`` ``ρ(I_p, I_y, I_z)`` for every element, or
        ``(N, 3)``. ``mu`` (dipole moment per length, A·m) is a scalar/``(N,)`` magnitude along the
        material axis e_x (the first column of ``rest_R``), a ``(3,)`` vector in the material frame
        or ``(N, 3)``. (With N = 3 a ``(3,)`` array is read as the vector/triple.) Rest strains are
        computed with the same discrete strain map as the dynamics, so the rest shape is exactly
        stress free."""
        rest_phi = jnp.asarray(rest_phi)
        dtype = jnp.result_type(rest_phi.dtype, float)
        rest_phi = rest_phi.astype(dtype)
        rest_R = jnp.asarray(rest_R, dtype)
        check_finite("rest_phi", rest_phi)
        check_rotations("rest_R", rest_R)
        if rest_phi.ndim != 2 or rest_phi.shape[1] != 3 or rest_phi.shape[0] < 2:
            raise ValueError(f"rest_phi must have shape (N+1, 3) with N >= 1; got {rest_phi.shape}")
        n = rest_phi.shape[0] - 1
        h = jnp.linalg.norm(rest_phi[1:] - rest_phi[:-1], axis=-1)
        check_positive("h (element rest length; coincident rest nodes?)", h)
        eps0, kappa0 = element_strains(rest_phi, rest_R, h)
        GA = jnp.stack([_per_element("GA", GA, n, dtype), _per_element("GA_z", GA if GA_z is None else GA_z, n, dtype)], -1)
        EI = jnp.stack([_per_element("EI", EI, n, dtype), _per_element("EI_z", EI if EI_z is None else EI_z, n, dtype)], -1)
        C = jnp.concatenate([_per_element("EA", EA, n, dtype)[:, None], GA], -1)
        K = jnp.concatenate([_per_element("GJ", GJ, n, dtype)[:, None], EI], -1)
        rhoJ = _inertia_per_element(rhoJ, n, dtype)
        mu = _dipole_per_element(mu, n, dtype)
        return cls(
            rest_phi=rest_phi,
            rest_R=rest_R,
            h=h,
            C=C,
            K=K,
            rhoA=_per_element("rhoA", rhoA, n, dtype),
            rhoJ=rhoJ,
            eps0=eps0,
            kappa0=kappa0,
            mu=mu,
            allow_zero_stiffness=allow_zero_stiffness,
        )

    @classmethod
    def from_centreline(cls, positions, section, material, *, frames=None, tangents=None, shear_correction=1.0,
                        mu=0.0, dtype=None):
        """Pre-curved rod through the rest nodes ``positions`` (N+1, 3) with a section and
        material (possibly per element). ``frames`` (N+1, 3, 3) are the rest material frames
        (first column the tangent direction); default: the straight rod's frame at the first
        tangent, parallel-transported (rotation-minimising) along the nodal ``tangents`` (N+1, 3)
        — given, or estimated to second order (mean of the adjacent chord directions inside,
        ``2·chord − neighbour`` at the ends) — i.e. no rest twist. The rest shape is stress free."""
        P = np.asarray(positions, float)
        if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 2:
            raise ValueError(f"positions must have shape (N+1, 3) with N ≥ 1; got {P.shape}")
        chords = np.diff(P, axis=0)
        L = np.linalg.norm(chords, axis=1)
        if np.any(L <= 0):
            raise ValueError(f"positions: element {int(np.argmin(L))} has zero length (coincident nodes)")
        n = P.shape[0] - 1
        dtype = dtype or jnp.result_type(float)
        if frames is None:
            if tangents is None:
                c = chords / L[:, None]
                t = np.concatenate([c[:1], c[:-1] + c[1:], c[-1:]], 0)
                t /= np.linalg.norm(t, axis=1, keepdims=True)
                if n >= 2:
                    t[0], t[-1] = 2 * c[0] - t[1], 2 * c[-1] - t[-2]
            else:
                t = np.asarray(tangents, float)
                if t.shape != P.shape:
                    raise ValueError(f"tangents must have shape {P.shape}; got {t.shape}")
            t = t / np.linalg.norm(t, axis=1, keepdims=True)
            R = [_frame_along(t[0])]
            for j in range(1, n + 1):
                R.append(_min_rotation(t[j - 1], t[j]) @ R[-1])
            frames = np.stack(R)
        base = cls.straight(float(L.sum()), n, section, material, shear_correction=shear_correction, mu=mu,
                            dtype=dtype)
        return cls.from_rest_shape(
            jnp.asarray(P, dtype), jnp.asarray(frames, dtype), EA=base.C[:, 0], GA=base.C[:, 1], GA_z=base.C[:, 2],
            GJ=base.K[:, 0], EI=base.K[:, 1], EI_z=base.K[:, 2], rhoA=base.rhoA, rhoJ=base.rhoJ, mu=base.mu)

    @classmethod
    def straight(
        cls,
        length,
        n_elements,
        section,
        material,
        *,
        shear_correction=1.0,
        mu=0.0,
        origin=(0.0, 0.0, 0.0),
        direction=(1.0, 0.0, 0.0),
        dtype=None,
    ):
        """Straight rod of rest length ``length`` along ``direction`` from ``origin``, ``n_elements``
        equal elements, section and material possibly varying per element.

        The material frame is ``e_x`` along the rod; for ``direction = e_x`` the rest frames are the
        identity. ``mu`` is the dipole moment per length (A·m) in the material frame: a scalar
        ``M·A`` or an ``(N,)`` array gives an axial magnetisation (along e_x, the rod's axis), or
        pass a ``(3,)`` vector or ``(N, 3)``."""
        if not isinstance(n_elements, (int, np.integer)) or n_elements < 1:
            raise ValueError(f"n_elements must be a positive integer; got {n_elements!r}")
        check_positive("length", length)
        dtype = dtype or jnp.result_type(float)
        d = np.asarray(direction, dtype=float)
        if d.shape != (3,) or np.linalg.norm(d) == 0:
            raise ValueError(f"direction must be a non-zero 3-vector; got {direction}")
        d = d / np.linalg.norm(d)
        # rest frame: rotation taking e_x to d (minimal rotation)
        ex = np.array([1.0, 0, 0])
        axis = np.cross(ex, d)
        s, c = np.linalg.norm(axis), float(np.dot(ex, d))
        if s < 1e-12:
            R0 = np.eye(3) if c > 0 else np.diag([-1.0, -1.0, 1.0])
        else:
            R0 = np.asarray(exp_so3(jnp.asarray(axis / s * np.arctan2(s, c))))
        x = jnp.linspace(0.0, 1.0, n_elements + 1, dtype=dtype) * jnp.asarray(length, dtype)
        rest_phi = jnp.asarray(origin, dtype) + x[:, None] * jnp.asarray(d, dtype)
        rest_R = jnp.broadcast_to(jnp.asarray(R0, dtype), (n_elements + 1, 3, 3))
        A, I_y, I_z, J_t = section.properties()
        E, G, rho = material.E, material.G, material.rho
        mu = _dipole_per_element(mu, n_elements, dtype)
        k = jnp.asarray(shear_correction, dtype)
        return cls.from_rest_shape(
            rest_phi,
            rest_R,
            EA=E * A,
            GA=k * G * A,
            GJ=G * J_t,
            EI=E * I_y,
            EI_z=E * I_z,
            rhoA=rho * A,
            rhoJ=jnp.stack(jnp.broadcast_arrays(*(jnp.broadcast_to(x, (n_elements,)) for x in (rho * (I_y + I_z), rho * I_y, rho * I_z))), -1),
            mu=mu,
        )

    # ------------------------------------------------------------------ derived quantities
    @property
    def n_elements(self) -> int:
        return self.h.shape[-1]

    @property
    def n_nodes(self) -> int:
        return self.h.shape[-1] + 1

    @property
    def length(self):
        return jnp.sum(self.h, axis=-1)

    @property
    def dtype(self):
        return self.h.dtype

    def node_weights(self):
        """Voronoi length of each node (N+1,)."""
        return nodal_weights(self.h)

    def node_mass(self):
        """Lumped nodal masses (N+1,) kg."""
        return _lump(self.rhoA * self.h)

    def node_inertia(self):
        """Lumped nodal rotary inertias (N+1, 3) kg·m², material frame, principal axes."""
        return _lump(self.rhoJ * self.h[:, None])

    def node_dipole(self):
        """Lumped nodal magnetic dipoles (N+1, 3) A·m², material frame."""
        return _lump(self.mu * self.h[:, None])

    def arc_length(self):
        """Rest arc-length coordinate of the nodes (N+1,)."""
        return jnp.concatenate([jnp.zeros((1,), self.h.dtype), jnp.cumsum(self.h)])

    def with_(self, **changes):
        """A copy with some fields replaced (``eqx.tree_at`` in one call). ``mu`` and ``rhoJ``
        take the shapes their constructors take (e.g. ``mu`` per element along the axis)."""
        names = list(changes)
        norm = {"mu": _dipole_per_element, "rhoJ": _inertia_per_element}
        vals = [norm[k](changes[k], self.n_elements, self.dtype) if k in norm else jnp.asarray(changes[k], self.dtype)
                for k in names]
        return eqx.tree_at(lambda r: [getattr(r, k) for k in names], self, vals).validate()


def _lump(x):
    """Element quantity (N, ...) split half-and-half onto the nodes (N+1, ...)."""
    z = jnp.zeros((1,) + x.shape[1:], x.dtype)
    return 0.5 * (jnp.concatenate([x, z]) + jnp.concatenate([z, x]))
