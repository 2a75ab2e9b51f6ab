"""Electromagnet systems: fields linear in the coil currents, ``b(x, t) = B(x) I(t)``.

``B(x)`` is ``(3, n)``: column ``i`` is coil ``i``'s field per ampere (T/A). Coil models:

* :class:`LoopCoil` — a circular loop (``turns`` turns of radius ``radius``), the exact closed
  form with complete elliptic integrals (:func:`jaxbeam.environment.axisym.loop_rz`), finite and smoothly
  differentiable on the axis and at the centre;
* :class:`LoopPack` — a coil as a sum of coaxial loops (a finite solenoid or a thick winding
  discretised into loops, a Helmholtz or Maxwell pair wired in series);
* :class:`SheetSolenoid` — a thin finite solenoid in closed form (a cylindrical current sheet);
* :class:`DipoleCoil` — the calibrated models of electromagnetic navigation systems: each coil a
  sum of point dipoles with position and moment per ampere (A·m²/A).

Every coil is itself an :class:`~jaxbeam.environment.fields.AbstractField` carrying a fixed ``current``;
:class:`CoilSystem` combines coils with a current schedule (constant, keyframes, or a function of
time). All arrays (geometry and currents) are differentiable design variables.

The closed forms are our own rather than a JAX field library's: magpylib-jax 3.0 was evaluated
(its loop and cylinder fields agree with Magpylib to 1e-15 of the largest field, and it runs
1000 points in about a millisecond here), but its derivatives are NaN where a design loop needs
them: with respect to a loop's or a cylinder magnet's position at points on their axis, and at
the loop's centre. Magpylib itself (NumPy) is the reference in the tests.
"""

from __future__ import annotations

import abc
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import check_finite, check_positive, concrete
from . import axisym
from .fields import MU0, AbstractField

__all__ = [
    "AbstractCoil",
    "LoopCoil",
    "LoopPack",
    "SheetSolenoid",
    "DipoleCoil",
    "AbstractCurrents",
    "ConstantCurrents",
    "KeyframeCurrents",
    "FunctionCurrents",
    "CoilSystem",
    "helmholtz_pair",
    "maxwell_pair",
    "dipole_field",
    "eight_coil_geometry",
]


def _vec3(name, v, dtype=None):
    a = jnp.asarray(v, dtype or jnp.result_type(float))
    if a.shape != (3,):
        raise ValueError(f"{name} must have shape (3,); got {a.shape}")
    check_finite(name, a)
    c = concrete(a)
    return a, c


def _axis(name, v):
    a, c = _vec3(name, v)
    if c is not None and not np.linalg.norm(c) > 0:
        raise ValueError(f"{name} must be a non-zero vector; got {c}")
    return a


def dipole_field(r, m):
    """Field (T) at offset ``r`` (3,) from a point dipole of moment ``m`` (A·m²):
    ``μ₀/(4π) (3 r (r·m)/|r|² − m)/|r|³`` (singular at the dipole; kept finite there)."""
    d2 = jnp.dot(r, r)
    safe = d2 > 0
    d2s = jnp.where(safe, d2, 1.0)
    b = MU0 / (4 * jnp.pi) * (3 * r * jnp.dot(r, m) / d2s - m) / (d2s * jnp.sqrt(d2s))
    return jnp.where(safe, b, 0.0)


class AbstractCoil(AbstractField):
    """A coil: field per ampere ``unit_field(x)`` (3,) T/A; as a field it carries ``current``
    (A) and gives ``unit_field(x)·current``."""

    current: jax.Array = eqx.field(default=1.0, kw_only=True)

    @abc.abstractmethod
    def unit_field(self, x):
        """Field per ampere at ``x`` (3,)."""

    def __call__(self, x, t):
        return self.unit_field(x) * self.current


class LoopCoil(AbstractCoil):
    """``turns`` circular turns of radius ``radius`` (m) centred at ``centre`` in the plane
    normal to ``axis`` (right-handed: a positive current gives a field along ``+axis`` at the
    centre)."""

    radius: jax.Array
    centre: jax.Array
    axis: jax.Array
    turns: jax.Array

    def __init__(self, radius, centre=(0.0, 0.0, 0.0), axis=(0.0, 0.0, 1.0), turns=1.0, *, current=1.0):
        check_positive("radius (coil)", radius)
        self.radius = jnp.asarray(radius, jnp.result_type(float))
        self.centre, _ = _vec3("centre (coil)", centre)
        self.axis = _axis("axis (coil)", axis)
        check_finite("turns (coil)", turns)
        self.turns = jnp.asarray(turns, self.radius.dtype)
        self.current = jnp.asarray(current)

    def unit_field(self, x):
        a = self.radius.astype(jnp.result_type(x))
        return self.turns * axisym.axisymmetric(
            x, self.centre, self.axis, a, lambda r, z: axisym.loop_rz(r, z, a), lambda z: axisym.loop_on_axis(z, a))


class LoopPack(AbstractCoil):
    """A coil as a sum of coaxial loops in series: radii ``radii`` (k,), axial offsets
    ``offsets`` (k,) from ``centre`` along ``axis``, and turns ``turns`` (k,) each (negative
    turns wind the other way, as in a Maxwell pair)."""

    radii: jax.Array
    offsets: jax.Array
    turns: jax.Array
    centre: jax.Array
    axis: jax.Array

    def __init__(self, radii, offsets, turns, centre=(0.0, 0.0, 0.0), axis=(0.0, 0.0, 1.0), *, current=1.0):
        check_positive("radii (coil)", radii)
        self.radii = jnp.atleast_1d(jnp.asarray(radii, jnp.result_type(float)))
        k = self.radii.shape[0]
        self.offsets = jnp.broadcast_to(jnp.asarray(offsets, self.radii.dtype), (k,))
        self.turns = jnp.broadcast_to(jnp.asarray(turns, self.radii.dtype), (k,))
        check_finite("offsets (coil)", self.offsets)
        check_finite("turns (coil)", self.turns)
        self.centre, _ = _vec3("centre (coil)", centre)
        self.axis = _axis("axis (coil)", axis)
        self.current = jnp.asarray(current)

    @classmethod
    def solenoid(cls, radius, length, turns, n_loops, centre=(0.0, 0.0, 0.0), axis=(0.0, 0.0, 1.0), **kw):
        """A finite solenoid as ``n_loops`` loops at the midpoints of equal slices of its length
        (converges to :class:`SheetSolenoid` at second order in ``n_loops`` away from the
        winding)."""
        check_positive("length (coil)", length)
        if n_loops < 1:
            raise ValueError(f"n_loops must be >= 1; got {n_loops}")
        z = (np.arange(n_loops) + 0.5) / n_loops * length - 0.5 * length
        return cls(jnp.full((n_loops,), radius), z, turns / n_loops, centre, axis, **kw)

    @classmethod
    def thick(cls, inner_radius, outer_radius, length, turns, n_radial, n_axial, centre=(0.0, 0.0, 0.0),
              axis=(0.0, 0.0, 1.0), **kw):
        """A thick winding (rectangular cross-section) as ``n_radial × n_axial`` loops at the
        midpoints of its cells, each carrying an equal share of ``turns``."""
        check_positive("inner_radius (coil)", inner_radius)
        if not outer_radius > inner_radius:
            raise ValueError(f"outer_radius ({outer_radius}) must exceed inner_radius ({inner_radius})")
        r = inner_radius + (np.arange(n_radial) + 0.5) / n_radial * (outer_radius - inner_radius)
        z = (np.arange(n_axial) + 0.5) / n_axial * length - 0.5 * length
        R, Z = np.meshgrid(r, z, indexing="ij")
        return cls(R.ravel(), Z.ravel(), turns / (n_radial * n_axial), centre, axis, **kw)

    def unit_field(self, x):
        dt = jnp.result_type(x)
        n = self.axis / jnp.linalg.norm(self.axis)

        def one(a, dz, w):
            a = a.astype(dt)
            return w * axisym.axisymmetric(x, self.centre + dz * n, self.axis, a,
                                           lambda r, z: axisym.loop_rz(r, z, a), lambda z: axisym.loop_on_axis(z, a))

        return jnp.sum(jax.vmap(one)(self.radii, self.offsets, self.turns), 0)


class SheetSolenoid(AbstractCoil):
    """A thin finite solenoid in closed form: ``turns`` turns evenly over ``length`` on a
    cylinder of radius ``radius``, centred at ``centre`` along ``axis`` (Derby & Olbert's
    current-sheet field, :func:`jaxbeam.environment.axisym.sheet_rz`, with polarisation ``μ₀ turns/length``
    per ampere)."""

    radius: jax.Array
    length: jax.Array
    turns: jax.Array
    centre: jax.Array
    axis: jax.Array

    def __init__(self, radius, length, turns, centre=(0.0, 0.0, 0.0), axis=(0.0, 0.0, 1.0), *, current=1.0):
        check_positive("radius (coil)", radius)
        check_positive("length (coil)", length)
        check_finite("turns (coil)", turns)
        self.radius = jnp.asarray(radius, jnp.result_type(float))
        self.length = jnp.asarray(length, self.radius.dtype)
        self.turns = jnp.asarray(turns, self.radius.dtype)
        self.centre, _ = _vec3("centre (coil)", centre)
        self.axis = _axis("axis (coil)", axis)
        self.current = jnp.asarray(current)

    def unit_field(self, x):
        dt = jnp.result_type(x)
        a, h = self.radius.astype(dt), 0.5 * self.length.astype(dt)

        def exact(r, z):
            br, bz = axisym.sheet_rz(r, z, a, h)
            return br / r, bz

        J = MU0 * self.turns / self.length
        return J * axisym.axisymmetric(x, self.centre, self.axis, a, exact, lambda z: axisym.sheet_on_axis(z, a, h))


class DipoleCoil(AbstractCoil):
    """A calibrated coil model: the sum of point dipoles at ``positions`` (k, 3) with moments
    per ampere ``moments`` (k, 3) (A·m²/A). :meth:`from_directions` takes unit ``directions``
    and scalar ``coefficients`` instead. Valid away from the source points (outside the coil)."""

    positions: jax.Array
    moments: jax.Array

    def __init__(self, positions, moments, *, current=1.0):
        self.positions = jnp.atleast_2d(jnp.asarray(positions, jnp.result_type(float)))
        self.moments = jnp.atleast_2d(jnp.asarray(moments, self.positions.dtype))
        k = self.positions.shape[0]
        if self.positions.shape != (k, 3) or self.moments.shape != (k, 3):
            raise ValueError(f"DipoleCoil positions and moments must have shape (k, 3); got "
                             f"{self.positions.shape} and {self.moments.shape}")
        check_finite("positions (dipole coil)", self.positions)
        check_finite("moments (dipole coil)", self.moments)
        self.current = jnp.asarray(current)

    @classmethod
    def from_directions(cls, positions, directions, coefficients, **kw):
        d = jnp.atleast_2d(jnp.asarray(directions, jnp.result_type(float)))
        d = d / jnp.linalg.norm(d, axis=-1, keepdims=True)
        return cls(positions, d * jnp.reshape(jnp.asarray(coefficients, d.dtype), (-1, 1)), **kw)

    def unit_field(self, x):
        return jnp.sum(jax.vmap(lambda p, m: dipole_field(x - p, m))(self.positions, self.moments), 0)


# ------------------------------------------------------------------------------------ currents
class AbstractCurrents(eqx.Module):
    """A current schedule ``I(t)`` (n,) in amperes."""

    @abc.abstractmethod
    def __call__(self, t):
        """Currents (n,) at time ``t``."""

    @property
    @abc.abstractmethod
    def n(self) -> int:
        """Number of coils."""

    time_varying: bool = eqx.field(static=True, default=False, kw_only=True)


class ConstantCurrents(AbstractCurrents):
    """Constant currents ``values`` (n,) A."""

    values: jax.Array

    def __init__(self, values):
        self.values = jnp.atleast_1d(jnp.asarray(values, jnp.result_type(float)))
        if self.values.ndim != 1:
            raise ValueError(f"currents must have shape (n,); got {self.values.shape}")
        check_finite("currents", self.values)

    @property
    def n(self):
        return self.values.shape[0]

    def __call__(self, t):
        return self.values


class KeyframeCurrents(AbstractCurrents):
    """Currents ``values`` (K, n) at ``times`` (K,), interpolated linearly (held outside)."""

    times: jax.Array
    values: jax.Array

    def __init__(self, times, values):
        self.times = jnp.asarray(times, jnp.result_type(float))
        self.values = jnp.asarray(values, self.times.dtype)
        if self.times.ndim != 1 or self.times.shape[0] < 2:
            raise ValueError(f"current keyframe times must be 1-D with at least 2 entries; got {self.times.shape}")
        if self.values.ndim != 2 or self.values.shape[0] != self.times.shape[0]:
            raise ValueError(f"current keyframe values must have shape ({self.times.shape[0]}, n); got "
                             f"{self.values.shape}")
        check_finite("currents (keyframes)", self.values)
        self.time_varying = True

    @property
    def n(self):
        return self.values.shape[1]

    def __call__(self, t):
        return jax.vmap(lambda c: jnp.interp(t, self.times, c), in_axes=1)(self.values)


class FunctionCurrents(AbstractCurrents):
    """Any JAX-traceable ``fn(t) -> (n,)`` currents; ``n`` is stated so it can be checked."""

    fn: Callable = eqx.field(static=True)
    n_coils: int = eqx.field(static=True)

    def __init__(self, fn, n, time_varying=True):
        self.fn, self.n_coils, self.time_varying = fn, int(n), time_varying

    @property
    def n(self):
        return self.n_coils

    def __call__(self, t):
        return self.fn(t)


def _as_currents(currents):
    if isinstance(currents, AbstractCurrents):
        return currents
    if callable(currents):
        raise ValueError("a current function must be wrapped as FunctionCurrents(fn, n) so that its length is known")
    return ConstantCurrents(currents)


class CoilSystem(AbstractField):
    """Coils driven by a current schedule: ``b(x, t) = Σᵢ Bᵢ(x) Iᵢ(t)`` (the coils' own
    ``current`` is not used). ``currents`` is an :class:`AbstractCurrents` or an array (n,)."""

    coils: tuple
    currents: AbstractCurrents

    def __init__(self, coils, currents=None):
        self.coils = tuple(coils)
        if not self.coils:
            raise ValueError("coils: a CoilSystem needs at least one coil")
        for i, c in enumerate(self.coils):
            if not isinstance(c, AbstractCoil):
                raise ValueError(f"coils[{i}] must be an AbstractCoil; got {type(c).__name__}")
        n = len(self.coils)
        self.currents = _as_currents(jnp.zeros(n) if currents is None else currents)
        if self.currents.n != n:
            raise ValueError(f"currents: expected {n} values (one per coil); got {self.currents.n}")
        self.time_varying = self.currents.time_varying

    @property
    def n_coils(self) -> int:
        return len(self.coils)

    def with_currents(self, currents):
        """The same coils with another schedule (or constant currents (n,))."""
        return CoilSystem(self.coils, currents)

    def unit_fields(self, x):
        """``B(x)`` (3, n): each coil's field per ampere at ``x``. Coils of the same type and
        array shapes are stacked and evaluated by one ``vmap`` (one traced copy of the field
        per type, not per coil: an eight-coil system compiles about as fast as one coil)."""
        groups = {}
        for i, c in enumerate(self.coils):
            leaves, tdef = jax.tree.flatten(c)
            groups.setdefault((tdef, tuple(jnp.shape(v) for v in leaves)), []).append(i)
        cols = [None] * len(self.coils)
        for idx in groups.values():
            if len(idx) == 1:
                cols[idx[0]] = self.coils[idx[0]].unit_field(x)
                continue
            stacked = jax.tree.map(lambda *a: jnp.stack(a), *(self.coils[i] for i in idx))
            vals = jax.vmap(lambda c: c.unit_field(x))(stacked)
            for k, i in enumerate(idx):
                cols[i] = vals[k]
        return jnp.stack(cols, -1)

    def __call__(self, x, t):
        return self.unit_fields(x) @ self.currents(t).astype(jnp.result_type(x))


def helmholtz_pair(radius, turns=1.0, centre=(0.0, 0.0, 0.0), axis=(0.0, 0.0, 1.0), **kw):
    """Two coaxial loops a radius apart, in series with the same sense: the field at the centre
    is uniform to fourth order, ``(4/5)^{3/2} μ₀ N I / R``."""
    return LoopPack([radius, radius], [-0.5 * radius, 0.5 * radius], [turns, turns], centre, axis, **kw)


def maxwell_pair(radius, turns=1.0, centre=(0.0, 0.0, 0.0), axis=(0.0, 0.0, 1.0), **kw):
    """Two coaxial loops √3 radii apart carrying opposite currents (the one at ``+axis`` in the
    positive sense): zero field at the centre and a gradient uniform there to fourth order,
    ``∂B_z/∂z = 3μ₀NI R²d/(R²+d²)^{5/2}`` with ``d = (√3/2)R`` (≈ 0.6413 μ₀NI/R²)."""
    d = 0.5 * np.sqrt(3.0) * radius
    return LoopPack([radius, radius], [-d, d], [-turns, turns], centre, axis, **kw)


def eight_coil_geometry(distance=0.12):
    """Centres (8, 3) and unit axes (8, 3) of an OctoMag-like eight-coil layout around a
    workspace at the origin: four coils in the horizontal plane at azimuths 45°, 135°, 225°,
    315°, and four above it at 45° elevation and azimuths 0°, 90°, 180°, 270°, each at
    ``distance`` (m) from the origin with its axis pointing at it (a positive current gives a
    field along ``axis`` at the workspace, away from the coil)."""
    dirs = []
    for k in range(4):
        a = np.pi / 4 + k * np.pi / 2
        dirs.append([np.cos(a), np.sin(a), 0.0])
        b = k * np.pi / 2
        dirs.append([np.cos(b) / np.sqrt(2), np.sin(b) / np.sqrt(2), 1 / np.sqrt(2)])
    d = np.asarray(dirs)
    return distance * d, -d
