"""Applied loads: end forces and moments, distributed forces and torques.

Loads (:class:`EndForce`, :class:`EndMoment`, :class:`DistributedForce`,
:class:`DistributedTorque`) give nodal spatial forces ``(N+1, 3)`` and body-frame torques
``(N+1, 3)`` — physical vectors, not the seed's matrix torques (a seed torque Θ ∈ so(3) is the
physical vector ``2 vee(Θ)``, DESIGN.md §1). Dead loads are fixed in space; follower loads turn
with the section they act on. Every load takes an optional time factor ``scale(t)``.
"""

from __future__ import annotations

import abc
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp

from .._checks import check_finite
from ..geometry.lie import mtv, mv

__all__ = ["AbstractLoad", "EndForce", "EndMoment", "DistributedForce", "DistributedTorque"]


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
