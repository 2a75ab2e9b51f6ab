"""Magnetic flux-density fields b(x, t) (tesla) acting on the rod's dipoles.

Every field is an ``eqx.Module`` with ``__call__(x, t) -> (3,)`` for one point ``x`` (3,); the
rod evaluates it at its nodes with ``vmap``. Forces come from autodiff of the potential
``−b(φ, t)ᵀRμ``: the gradient force ``(∂φb)ᵀRμ`` of a non-uniform field needs no special case.
All array fields are differentiable design variables.
"""

from __future__ import annotations

import abc
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp

from .._checks import check_finite

__all__ = [
    "AbstractField",
    "UniformField",
    "GradientField",
    "PiecewiseLinearField",
    "SplineField",
    "DipoleSource",
    "FunctionField",
    "SumField",
    "MU0",
]

MU0 = 4e-7 * jnp.pi  # vacuum permeability (T·m/A); the exact pre-2019 value, well within 1e-9


class AbstractField(eqx.Module):
    """A magnetic flux density ``b(x, t)`` in tesla."""

    @abc.abstractmethod
    def __call__(self, x, t):
        """Field at point ``x`` (3,) and time ``t``."""

    #: Whether the field depends on time (the power term of (3.14) is then non-zero).
    time_varying: bool = eqx.field(static=True, default=False, kw_only=True)


class UniformField(AbstractField):
    """Constant uniform field ``b`` (3,) T."""

    b: jax.Array

    def __init__(self, b):
        self.b = jnp.asarray(b)
        if self.b.shape != (3,):
            raise ValueError(f"UniformField b must have shape (3,); got {self.b.shape}")
        check_finite("b (field)", self.b)

    def __call__(self, x, t):
        return self.b.astype(jnp.result_type(x))


class GradientField(AbstractField):
    """Uniform field plus a constant gradient: ``b(x) = b0 + G (x − origin)`` (T, T/m, m), e.g.
    the centre region of a Maxwell or gradient coil. In a current-free region ∇·b = 0 and
    ∇×b = 0, i.e. ``G`` symmetric and trace free: that is checked (relative to max|G|, 1e-9) unless
    ``allow_nonphysical=True``."""

    b0: jax.Array
    gradient: jax.Array
    origin: jax.Array

    def __init__(self, b0, gradient, origin=(0.0, 0.0, 0.0), *, allow_nonphysical=False):
        self.b0 = jnp.asarray(b0)
        self.gradient = jnp.asarray(gradient, self.b0.dtype)
        self.origin = jnp.asarray(origin, self.b0.dtype)
        for name, a, shape in (("b0", self.b0, (3,)), ("gradient", self.gradient, (3, 3)), ("origin", self.origin, (3,))):
            if a.shape != shape:
                raise ValueError(f"GradientField {name} must have shape {shape}; got {a.shape}")
            check_finite(f"{name} (field)", a)
        if not allow_nonphysical and not isinstance(self.gradient, jax.core.Tracer):
            import numpy as np

            G = np.asarray(self.gradient, float)
            scale = max(np.max(np.abs(G)), 1e-300)
            if np.max(np.abs(G - G.T)) > 1e-9 * scale or abs(np.trace(G)) > 1e-9 * scale:
                raise ValueError(
                    "GradientField gradient must be symmetric and trace free (∇×b = 0, ∇·b = 0 in a "
                    f"current-free region); got asymmetry {np.max(np.abs(G - G.T)):.3g} and trace "
                    f"{np.trace(G):.3g} T/m. Pass allow_nonphysical=True to use it anyway.")

    def __call__(self, x, t):
        dt = jnp.result_type(x)
        return (self.b0 + self.gradient @ (x - self.origin)).astype(dt)


def _check_path(times, values, name):
    times, values = jnp.asarray(times), jnp.asarray(values)
    if times.ndim != 1 or times.shape[0] < 2:
        raise ValueError(f"{name} times must be 1-D with at least 2 control points; got {times.shape}")
    if values.shape != (times.shape[0], 3):
        raise ValueError(f"{name} values must have shape ({times.shape[0]}, 3); got {values.shape}")
    check_finite(f"{name} values", values)
    return times, values


class PiecewiseLinearField(AbstractField):
    """Uniform field interpolated linearly between control points ``values[i]`` at ``times[i]``
    (held constant outside). ``values`` is the design variable."""

    times: jax.Array
    values: jax.Array

    def __init__(self, times, values):
        self.times, self.values = _check_path(times, values, "PiecewiseLinearField")
        self.time_varying = True

    def __call__(self, x, t):
        return jax.vmap(lambda v: jnp.interp(t, self.times, v), in_axes=1)(self.values)


class SplineField(AbstractField):
    """Uniform field given by a natural... smooth cubic Hermite (Catmull–Rom) spline through
    control points at *equally spaced* ``times`` (C¹ in time), held constant outside."""

    times: jax.Array
    values: jax.Array

    def __init__(self, times, values):
        self.times, self.values = _check_path(times, values, "SplineField")
        self.time_varying = True

    def __call__(self, x, t):
        ts, v = self.times, self.values
        n = ts.shape[0]
        dt = (ts[-1] - ts[0]) / (n - 1)
        s = jnp.clip((t - ts[0]) / dt, 0.0, n - 1.0)
        i = jnp.clip(jnp.floor(s).astype(int), 0, n - 2)
        u = s - i
        # Catmull-Rom tangents, one-sided at the ends
        vp = jnp.concatenate([v[:1], v, v[-1:]])
        m = 0.5 * (vp[2:] - vp[:-2])
        h00 = 2 * u**3 - 3 * u**2 + 1
        h10 = u**3 - 2 * u**2 + u
        h01 = -2 * u**3 + 3 * u**2
        h11 = u**3 - u**2
        return h00 * v[i] + h10 * m[i] + h01 * v[i + 1] + h11 * m[i + 1]


class DipoleSource(AbstractField):
    """Point dipole (a permanent magnet) of moment ``moment`` (A·m², (3,)) at ``position`` (3,).

    ``b(x) = μ₀/(4π) (3 r̂(r̂·m) − m)/|r|³`` with ``r = x − position``. For a moving magnet give
    ``path``: control times ``(K,)`` with ``position`` ``(K, 3)`` (and optionally ``moment``
    ``(K, 3)``), interpolated linearly. Position and moment are differentiable design variables.
    The field is singular at the source: keep the rod a finite distance away."""

    position: jax.Array
    moment: jax.Array
    times: jax.Array | None

    def __init__(self, position, moment, times=None):
        self.position, self.moment = jnp.asarray(position), jnp.asarray(moment)
        self.times = None if times is None else jnp.asarray(times)
        check_finite("position (dipole source)", self.position)
        check_finite("moment (dipole source)", self.moment)
        if self.times is None:
            if self.position.shape != (3,) or self.moment.shape != (3,):
                raise ValueError("DipoleSource position and moment must have shape (3,)")
        else:
            k = self.times.shape[0]
            if self.position.shape != (k, 3):
                raise ValueError(f"DipoleSource position must have shape ({k}, 3) for a path")
            if self.moment.shape not in ((3,), (k, 3)):
                raise ValueError(f"DipoleSource moment must have shape (3,) or ({k}, 3)")
            self.time_varying = True

    def pose(self, t):
        """Source position and moment at time ``t``."""
        if self.times is None:
            return self.position, self.moment
        lerp = lambda a: jax.vmap(lambda c: jnp.interp(t, self.times, c), in_axes=1)(a)
        mom = self.moment if self.moment.ndim == 1 else lerp(self.moment)
        return lerp(self.position), mom

    def __call__(self, x, t):
        p, m = self.pose(t)
        r = x - p
        d2 = jnp.dot(r, r)
        d = jnp.sqrt(d2)
        return MU0 / (4 * jnp.pi) * (3 * r * jnp.dot(r, m) / d2 - m) / (d2 * d)


class FunctionField(AbstractField):
    """Any JAX-traceable function ``fn(x, t) -> (3,)``; declare ``time_varying`` honestly."""

    fn: Callable = eqx.field(static=True)

    def __init__(self, fn, time_varying=True):
        self.fn = fn
        self.time_varying = time_varying

    def __call__(self, x, t):
        return self.fn(x, t)


class SumField(AbstractField):
    """Superposition of several fields."""

    fields: tuple

    def __init__(self, *fields):
        self.fields = tuple(fields)
        self.time_varying = any(f.time_varying for f in fields)

    def __call__(self, x, t):
        return sum(f(x, t) for f in self.fields)
