"""Boundary conditions at either end of the rod (the seed's Table 3).

An end is :class:`Free`, :class:`Pinned` (position fixed, section free to rotate) or
:class:`Clamped` (position and rotation fixed, or following a prescribed pose trajectory: a moving
base). Constrained unknowns are removed from every solve (the explicit update skips them, the
Newton systems replace their rows by identities). Applied loads are in :mod:`jaxbeam.environment.loads`.
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp

from .._checks import check_finite, check_rotations
from ..geometry.lie import vee
from .loads import AbstractLoad, DistributedForce, DistributedTorque, EndForce, EndMoment  # noqa: F401 (former home)

__all__ = [
    "AbstractBoundary",
    "Free",
    "Pinned",
    "Clamped",
    "KeyframeMotion",
]


class AbstractBoundary(eqx.Module):
    """Kinematic condition of one end."""

    fixes_position: eqx.AbstractClassVar[bool]
    fixes_rotation: eqx.AbstractClassVar[bool]

    @abc.abstractmethod
    def pose(self, t, phi0, R0):
        """Prescribed ``(φ, R, v, ω_body)`` of the end node at time ``t`` (given its initial pose)."""


class Free(AbstractBoundary):
    """No kinematic constraint."""

    fixes_position: ClassVar[bool] = False
    fixes_rotation: ClassVar[bool] = False

    def pose(self, t, phi0, R0):
        """Unconstrained: the given pose, at rest (not used to overwrite the node)."""
        return phi0, R0, jnp.zeros_like(phi0), jnp.zeros_like(phi0)


class Pinned(AbstractBoundary):
    """Position held at ``position`` (default: the initial position); rotation free."""

    fixes_position: ClassVar[bool] = True
    fixes_rotation: ClassVar[bool] = False
    position: jax.Array | None = None

    def pose(self, t, phi0, R0):
        """Held position (given or initial), zero velocity; the rotation is not prescribed."""
        p = phi0 if self.position is None else jnp.asarray(self.position, phi0.dtype)
        return p, R0, jnp.zeros_like(phi0), jnp.zeros_like(phi0)


class Clamped(AbstractBoundary):
    """Position and rotation held: at the initial pose, at a given ``(position, rotation)``, or
    following ``motion(t) -> (position (3,), rotation (3, 3))`` (a moving base; velocities come
    from forward-mode autodiff of ``motion``)."""

    fixes_position: ClassVar[bool] = True
    fixes_rotation: ClassVar[bool] = True
    position: jax.Array | None = None
    rotation: jax.Array | None = None
    motion: Callable | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        if self.rotation is not None:
            check_rotations("Clamped.rotation", self.rotation)
        if self.position is not None:
            check_finite("Clamped.position", self.position)

    def pose(self, t, phi0, R0):
        """Held or prescribed pose and its velocities at time ``t``."""
        if self.motion is None:
            p = phi0 if self.position is None else jnp.asarray(self.position, phi0.dtype)
            R = R0 if self.rotation is None else jnp.asarray(self.rotation, R0.dtype)
            return p, R, jnp.zeros_like(phi0), jnp.zeros_like(phi0)
        t = jnp.asarray(t, phi0.dtype)
        (p, R), (v, dR) = jax.jvp(self.motion, (t,), (jnp.ones_like(t),))
        w = vee(R.T @ dR)
        return p.astype(phi0.dtype), R.astype(R0.dtype), v.astype(phi0.dtype), w.astype(phi0.dtype)


class KeyframeMotion:
    """A moving-base path through keyframes for ``Clamped(motion=...)``: positions interpolated
    linearly and rotations along the geodesic ``R_i exp(s·log(R_iᵀR_{i+1}))`` between
    ``times`` (K,) s, held outside ``[times[0], times[-1]]``. ``positions`` (K, 3) m,
    ``rotations`` (K, 3, 3) or None (identity). Hashable (a static field of ``Clamped``), so
    equal paths share a compiled step. Velocities are piecewise constant (from autodiff)."""

    def __init__(self, times, positions, rotations=None):
        import numpy as np

        t = np.asarray(times, float)
        p = np.asarray(positions, float)
        if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0):
            raise ValueError("KeyframeMotion times must be ≥ 2 strictly increasing values (s)")
        if p.shape != (t.size, 3):
            raise ValueError(f"KeyframeMotion positions must have shape ({t.size}, 3); got {p.shape}")
        R = np.broadcast_to(np.eye(3), (t.size, 3, 3)) if rotations is None else np.asarray(rotations, float)
        if R.shape != (t.size, 3, 3):
            raise ValueError(f"KeyframeMotion rotations must have shape ({t.size}, 3, 3); got {R.shape}")
        check_rotations("KeyframeMotion.rotations", jnp.asarray(R))
        self.times, self.positions, self.rotations = tuple(t), tuple(map(tuple, p)), tuple(R.reshape(-1))

    def __call__(self, t):
        from ..geometry.lie import exp_so3, log_so3

        ts = jnp.asarray(self.times, jnp.result_type(t, float))
        P = jnp.asarray(self.positions, ts.dtype)
        Rs = jnp.asarray(self.rotations, ts.dtype).reshape(-1, 3, 3)
        i = jnp.clip(jnp.searchsorted(ts, t, side="right") - 1, 0, ts.size - 2)
        s = jnp.clip((t - ts[i]) / (ts[i + 1] - ts[i]), 0.0, 1.0)
        p = P[i] + s * (P[i + 1] - P[i])
        R = Rs[i] @ exp_so3(s * log_so3(Rs[i].T @ Rs[i + 1]))
        return p, R

    def __hash__(self):
        return hash((self.times, self.positions, self.rotations))

    def __eq__(self, other):
        return isinstance(other, KeyframeMotion) and (self.times, self.positions, self.rotations) == (
            other.times, other.positions, other.rotations)
