"""Boundary conditions at either end of the rod (the seed's Table 3) and applied loads.

An end is :class:`Free`, :class:`Pinned` (position fixed, section free to rotate) or
:class:`Clamped` (position and rotation fixed, or following a prescribed pose trajectory: a moving
base). Constrained unknowns are removed from every solve (the explicit update skips them, the
Newton systems replace their rows by identities).

Loads (:class:`EndForce`, :class:`EndMoment`, :class:`DistributedForce`,
:class:`DistributedTorque`) give nodal spatial forces ``(N+1, 3)`` and body-frame torques
``(N+1, 3)`` — physical vectors, not the seed's matrix torques (a seed torque Θ ∈ so(3) is the
physical vector ``2 vee(Θ)``, DESIGN.md §1). Dead loads are fixed in space; follower loads turn
with the section they act on. Every load takes an optional time factor ``scale(t)``.
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp

from ._checks import check_finite, check_rotations
from .lie import mtv, mv, vee

__all__ = [
    "AbstractBoundary",
    "Free",
    "Pinned",
    "Clamped",
    "KeyframeMotion",
    "AbstractLoad",
    "EndForce",
    "EndMoment",
    "DistributedForce",
    "DistributedTorque",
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
        from .lie import exp_so3, log_so3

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


def _scale(scale, t, dtype):
    return jnp.asarray(1.0, dtype) if scale is None else jnp.asarray(scale(t), dtype)


class AbstractLoad(eqx.Module):
    """A load: ``nodal(phi, R, t, weights) -> (force (N+1, 3) spatial, torque (N+1, 3) body)``."""

    @abc.abstractmethod
    def nodal(self, phi, R, t, weights):
        """Nodal forces (spatial) and torques (body frame) for state ``(phi, R)`` at time ``t``."""


def _end_index(end):
    if end not in ("left", "right", 0, -1):
        raise ValueError(f"end must be 'left' or 'right'; got {end!r}")
    return 0 if end in ("left", 0) else -1


class EndForce(AbstractLoad):
    """Force ``force`` (3,) N at an end; ``follower=True`` gives it in the end section's frame."""

    force: jax.Array
    end: str = eqx.field(static=True, default="right")
    follower: bool = eqx.field(static=True, default=False)
    scale: Callable | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        _end_index(self.end)
        check_finite("EndForce.force", self.force)

    def nodal(self, phi, R, t, weights):
        j = _end_index(self.end)
        F = jnp.asarray(self.force, phi.dtype) * _scale(self.scale, t, phi.dtype)
        F = R[j] @ F if self.follower else F
        return jnp.zeros_like(phi).at[j].set(F), jnp.zeros_like(phi)


class EndMoment(AbstractLoad):
    """Moment ``moment`` (3,) N·m at an end: dead (fixed in space) or follower (material frame)."""

    moment: jax.Array
    end: str = eqx.field(static=True, default="right")
    follower: bool = eqx.field(static=True, default=False)
    scale: Callable | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        _end_index(self.end)
        check_finite("EndMoment.moment", self.moment)

    def nodal(self, phi, R, t, weights):
        j = _end_index(self.end)
        M = jnp.asarray(self.moment, phi.dtype) * _scale(self.scale, t, phi.dtype)
        Mb = M if self.follower else R[j].T @ M
        return jnp.zeros_like(phi), jnp.zeros_like(phi).at[j].set(Mb)


class DistributedForce(AbstractLoad):
    """Force per unit length ``f`` ((3,) or per node (N+1, 3), N/m), dead or follower."""

    f: jax.Array
    follower: bool = eqx.field(static=True, default=False)
    scale: Callable | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        check_finite("DistributedForce.f", self.f)

    def nodal(self, phi, R, t, weights):
        f = jnp.broadcast_to(jnp.asarray(self.f, phi.dtype), phi.shape) * _scale(self.scale, t, phi.dtype)
        f = mv(R, f) if self.follower else f
        return f * weights[:, None], jnp.zeros_like(phi)


class DistributedTorque(AbstractLoad):
    """Torque per unit length ``tau`` ((3,) or (N+1, 3), N·m/m): dead (spatial) or follower."""

    tau: jax.Array
    follower: bool = eqx.field(static=True, default=False)
    scale: Callable | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        check_finite("DistributedTorque.tau", self.tau)

    def nodal(self, phi, R, t, weights):
        tau = jnp.broadcast_to(jnp.asarray(self.tau, phi.dtype), phi.shape) * _scale(self.scale, t, phi.dtype)
        tau = tau if self.follower else mtv(R, tau)
        return jnp.zeros_like(phi), tau * weights[:, None]
