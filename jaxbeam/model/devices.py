"""Magnetic devices as built: discrete permanent magnets on the rod, and graded rods.

A :class:`RingMagnet` (a ring or, with ``inner_diameter = 0``, a cylinder) sits at arc length
``start`` (its proximal face) with its dipole moment ``Br V/μ₀`` along a material-frame
direction (default ``e_x``, along the rod towards the tip). :func:`add_magnets` puts magnets on
a :class:`~jaxbeam.model.rod.Rod` through its per-element arrays, by the fraction ``f_e`` of each
element the magnet covers (so the totals are exact at any mesh, and everything is
differentiable in the magnet's position along the rod):

* moment: ``μ_e += (m/L) f_e`` (dipole per length), alongside any distributed magnetisation —
  the rod's nodal dipoles then feel the torque ``m × b`` and the force ``(∇b)ᵀm``;
* mass and rotary inertia: ``ρA_e += (M/L) f_e``, ``ρJ_e += ρ_m (I_p, I, I) f_e``;
* stiffness: the covered part is ``stiffening`` times stiffer than the polymer section, in
  series with the rest of the element, ``K_e ← K_e / (1 − f_e (1 − 1/stiffening))`` (same for
  ``C``): a rigid magnet in a compliant tube.

:func:`graded_rod` builds a straight rod from segments (stiff shaft, soft tip) with their own
element counts; :func:`device_from_case` builds a case file's catheter (e.g. C1) with its
magnets.
"""

from __future__ import annotations

import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import check_finite, check_nonnegative, check_positive, concrete
from ..environment.fields import MU0
from ..geometry.lie import exp_so3
from .rod import Material, Rod, TubeSection

__all__ = ["RingMagnet", "Segment", "add_magnets", "graded_rod", "device_from_case", "magnet_coverage"]


def _frame_along_x(d):
    """Rotation of the smallest angle taking ``e_x`` to the unit vector ``d``."""
    ex = np.array([1.0, 0.0, 0.0])
    c = np.cross(ex, d)
    s, co = np.linalg.norm(c), float(d[0])
    if s < 1e-14:
        return np.eye(3) if co > 0 else np.diag([-1.0, -1.0, 1.0])
    return np.asarray(exp_so3(jnp.asarray(c / s * np.arctan2(s, co))))


class RingMagnet(eqx.Module):
    """An axially (or otherwise) magnetised ring magnet on the device: proximal face at arc
    length ``start`` (m), ``length`` (m), ``outer_diameter`` > ``inner_diameter`` ≥ 0 (m),
    remanence ``remanence`` (T), ``density`` (kg/m³), moment along ``direction`` (material
    frame, normalised; ``(1, 0, 0)`` points along the rod towards the tip)."""

    start: jax.Array
    length: jax.Array
    outer_diameter: jax.Array
    inner_diameter: jax.Array
    remanence: jax.Array
    density: jax.Array
    direction: jax.Array

    def __init__(self, start, length, outer_diameter, inner_diameter=0.0, remanence=1.45, density=7500.0,
                 direction=(1.0, 0.0, 0.0)):
        dt = jnp.result_type(float)
        check_nonnegative("start (magnet arc-length position)", start)
        check_positive("length (magnet)", length)
        check_positive("outer_diameter (magnet)", outer_diameter)
        check_nonnegative("inner_diameter (magnet)", inner_diameter)
        check_finite("remanence (magnet)", remanence)
        check_positive("density (magnet)", density)
        do, di = concrete(outer_diameter), concrete(inner_diameter)
        if do is not None and di is not None and np.any(di >= do):
            raise ValueError(f"inner_diameter ({di}) must be smaller than outer_diameter ({do}) of a magnet")
        d = jnp.asarray(direction, dt)
        if d.shape != (3,):
            raise ValueError(f"direction (magnet) must have shape (3,); got {d.shape}")
        dc = concrete(d)
        if dc is not None and not np.linalg.norm(dc) > 0:
            raise ValueError("direction (magnet) must be a non-zero vector")
        self.start, self.length = jnp.asarray(start, dt), jnp.asarray(length, dt)
        self.outer_diameter, self.inner_diameter = jnp.asarray(outer_diameter, dt), jnp.asarray(inner_diameter, dt)
        self.remanence, self.density = jnp.asarray(remanence, dt), jnp.asarray(density, dt)
        self.direction = d

    @property
    def volume(self):
        return 0.25 * jnp.pi * (self.outer_diameter**2 - self.inner_diameter**2) * self.length

    @property
    def mass(self):
        return self.density * self.volume

    def moment(self):
        """Dipole moment (A·m²) in the material frame: ``Br V/μ₀`` along ``direction``."""
        return self.remanence * self.volume / MU0 * self.direction / jnp.linalg.norm(self.direction)

    def section_inertia(self):
        """``(I_p, I, I)`` of the ring's cross-section (m⁴)."""
        I = jnp.pi * (self.outer_diameter**4 - self.inner_diameter**4) / 64.0
        return jnp.stack([2 * I, I, I])


def magnet_coverage(rod: Rod, start, length):
    """Fraction (N,) of each element's rest length covered by ``[start, start + length]``
    (piecewise linear, hence differentiable almost everywhere, in ``start`` and ``length``)."""
    s = rod.arc_length()
    lo = jnp.maximum(s[:-1], start)
    hi = jnp.minimum(s[1:], start + length)
    return jnp.maximum(hi - lo, 0.0) / rod.h


def add_magnets(rod: Rod, magnets, *, stiffening=100.0) -> Rod:
    """The rod with ``magnets`` (:class:`RingMagnet`\\ s) added: moment, mass, rotary inertia
    and the stiffening of the covered elements (module docstring). A magnet reaching beyond the
    rod is refused. ``stiffening`` ≥ 1 (use ``1`` for a magnet that leaves the stiffness)."""
    magnets = tuple(magnets)
    L = concrete(rod.length)
    check_positive("stiffening", stiffening)
    sc = concrete(stiffening)
    if sc is not None and np.any(sc < 1):
        raise ValueError(f"stiffening must be >= 1; got {sc}")
    mu, rhoA, rhoJ, K, C = rod.mu, rod.rhoA, rod.rhoJ, rod.K, rod.C
    for i, m in enumerate(magnets):
        if not isinstance(m, RingMagnet):
            raise ValueError(f"magnets[{i}] must be a RingMagnet; got {type(m).__name__}")
        s0, ln = concrete(m.start), concrete(m.length)
        if L is not None and s0 is not None and ln is not None and s0 + ln > L * (1 + 1e-12):
            raise ValueError(f"magnets[{i}] lies beyond the rod's length: start {float(s0):.6g} + length "
                             f"{float(ln):.6g} > rod length {float(L):.6g} m")
        f = magnet_coverage(rod, m.start, m.length).astype(rod.dtype)
        mu = mu + f[:, None] * (m.moment() / m.length).astype(rod.dtype)
        rhoA = rhoA + f * (m.mass / m.length).astype(rod.dtype)
        rhoJ = rhoJ + f[:, None] * (m.density * m.section_inertia()).astype(rod.dtype)
        soft = (1.0 - f * (1.0 - 1.0 / jnp.asarray(stiffening, rod.dtype)))[:, None]
        K, C = K / soft, C / soft
    return eqx.tree_at(lambda r: (r.mu, r.rhoA, r.rhoJ, r.K, r.C), rod, (mu, rhoA, rhoJ, K, C))


class Segment(eqx.Module):
    """A straight stretch of a graded device: ``length`` (m), ``n_elements``, a section and a
    material (:class:`~jaxbeam.model.rod.TubeSection`, :class:`~jaxbeam.model.rod.Material`, ...), and an
    optional distributed dipole density ``mu`` (A·m, material frame; scalar = axial)."""

    length: float = eqx.field(static=True)
    n_elements: int = eqx.field(static=True)
    section: eqx.Module
    material: Material
    mu: jax.Array | float = 0.0

    def __check_init__(self):
        check_positive("length (segment)", self.length)
        if not isinstance(self.n_elements, (int, np.integer)) or self.n_elements < 1:
            raise ValueError(f"n_elements (segment) must be a positive integer; got {self.n_elements!r}")


def graded_rod(segments, magnets=(), *, stiffening=100.0, origin=(0.0, 0.0, 0.0), direction=(1.0, 0.0, 0.0),
               shear_correction=1.0, dtype=None) -> Rod:
    """A straight rod made of ``segments`` (:class:`Segment`, base first), each with its own
    element count and properties, with ``magnets`` (:class:`RingMagnet`, arc length from the
    base) added by :func:`add_magnets`."""
    segments = tuple(segments)
    if not segments:
        raise ValueError("segments: a graded rod needs at least one segment")
    dtype = dtype or jnp.result_type(float)
    pieces = [np.zeros(1)]
    props: dict[str, list[jax.Array]] = {k: [] for k in ("EA", "GA", "GA_z", "GJ", "EI", "EI_z", "rhoA", "rhoJ", "mu")}
    offset = 0.0
    for seg in segments:
        n = seg.n_elements
        pieces.append(offset + np.linspace(0.0, seg.length, n + 1)[1:])
        offset += seg.length
        A, Iy, Iz, Jt = seg.section.properties()
        E, G, rho = seg.material.E, seg.material.G, seg.material.rho
        k = shear_correction
        full = lambda v: jnp.broadcast_to(jnp.asarray(v, dtype), (n,))
        for name, v in (("EA", E * A), ("GA", k * G * A), ("GA_z", k * G * A), ("GJ", G * Jt), ("EI", E * Iy),
                        ("EI_z", E * Iz), ("rhoA", rho * A)):
            props[name].append(full(v))
        props["rhoJ"].append(jnp.stack([full(rho * (Iy + Iz)), full(rho * Iy), full(rho * Iz)], -1))
        mu = jnp.asarray(seg.mu, dtype)
        mu = mu * jnp.array([1.0, 0.0, 0.0], dtype) if mu.ndim == 0 else mu
        props["mu"].append(jnp.broadcast_to(mu, (n, 3)))
    s = np.concatenate(pieces)
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    rest_phi = jnp.asarray(np.asarray(origin, float) + s[:, None] * d, dtype)
    rest_R = jnp.broadcast_to(jnp.asarray(_frame_along_x(d), dtype), (s.shape[0], 3, 3))
    cat = {k: jnp.concatenate(v, 0) for k, v in props.items()}
    rod = Rod.from_rest_shape(rest_phi, rest_R, **cat)
    return add_magnets(rod, magnets, stiffening=stiffening) if magnets else rod


def device_from_case(case, n_shaft=10, n_tip=10, *, stiffening=100.0, dtype=None, origin=(0.0, 0.0, 0.0),
                     direction=(1.0, 0.0, 0.0)):
    """``(rod, magnets)`` of a catheter case (a dict, or a path to its JSON, in the format of
    the navigation case C1: ``shaft``/``tip`` with length, modulus, Poisson ratio and density,
    tube diameters, and ``magnets`` placed from the start of the tip segment), straight along
    ``direction`` from ``origin``, base (node 0) at the shaft's proximal end."""
    if not isinstance(case, dict):
        with open(case) as fh:
            case = json.load(fh)
    ro, ri = 0.5 * case["outer_diameter_m"], 0.5 * case["inner_diameter_m"]
    sec = TubeSection(ro, ri)
    segs = []
    for part, n in (("shaft", n_shaft), ("tip", n_tip)):
        p = case[part]
        mat = Material(E=p["youngs_modulus_Pa"], rho=p["density_kg_m3"], nu=p["poisson_ratio"])
        segs.append(Segment(float(p["length_m"]), int(n), sec, mat))
    shaft = float(case["shaft"]["length_m"])
    mags = []
    for i, m in enumerate(case.get("magnets", ())):
        sense = m.get("magnetisation_direction", "along the rod axis, towards the tip")
        if "towards the tip" not in sense:
            raise ValueError(f"magnets[{i}] magnetisation_direction {sense!r} is not understood")
        mags.append(RingMagnet(shaft + m["at_arclength_from_tip_start_m"], m["length_m"], m["outer_diameter_m"],
                               m.get("inner_diameter_m", 0.0), m["remanence_T"], m.get("density_kg_m3", 7500.0)))
    return graded_rod(segs, mags, stiffening=stiffening, dtype=dtype, origin=origin, direction=direction), tuple(mags)
