"""Poses of field sources as functions of time: a fixed pose, keyframes, or a user function.

A pose at time ``t`` is ``(position (3,), R (3, 3))``: the source's body frame in space (its
columns are the body axes; an axisymmetric source's axis is the third column ``R e_z``).
Orientations are rotation vectors (``R = exp(hat(θ))``), so position and orientation are both
plain differentiable arrays — design variables of a gradient loop (a magnet on a robot arm).
"""

from __future__ import annotations

import abc
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import check_finite
from .lie import exp_so3, log_so3, mm

__all__ = ["AbstractPose", "FixedPose", "KeyframePose", "FunctionPose", "RotatingPose", "as_pose",
           "rotvec_from_axis"]


def rotvec_from_axis(axis):
    """Rotation vector of the smallest rotation taking ``e_z`` to the unit vector along
    ``axis`` (concrete numbers; for building a pose from a direction)."""
    d = np.asarray(axis, float)
    if d.shape != (3,) or not np.linalg.norm(d) > 0:
        raise ValueError(f"axis must be a non-zero 3-vector; got {axis}")
    d = d / np.linalg.norm(d)
    ez = np.array([0.0, 0.0, 1.0])
    c = np.cross(ez, d)
    s, co = np.linalg.norm(c), float(d[2])
    if s < 1e-14:
        return np.zeros(3) if co > 0 else np.array([np.pi, 0.0, 0.0])
    return c / s * np.arctan2(s, co)


class AbstractPose(eqx.Module):
    """``pose(t) -> (position (3,), R (3, 3))``."""

    @abc.abstractmethod
    def __call__(self, t):
        """Position and rotation matrix of the body frame at time ``t``."""

    time_varying: bool = eqx.field(static=True, default=False, kw_only=True)


class FixedPose(AbstractPose):
    """A constant pose: ``position`` (3,) m and rotation vector ``rotvec`` (3,) rad."""

    position: jax.Array
    rotvec: jax.Array

    def __init__(self, position=(0.0, 0.0, 0.0), rotvec=(0.0, 0.0, 0.0)):
        self.position = jnp.asarray(position, jnp.result_type(float))
        self.rotvec = jnp.asarray(rotvec, self.position.dtype)
        for name, a in (("position", self.position), ("rotvec", self.rotvec)):
            if a.shape != (3,):
                raise ValueError(f"FixedPose {name} must have shape (3,); got {a.shape}")
            check_finite(f"{name} (pose)", a)

    @classmethod
    def from_axis(cls, position, axis):
        """Pose whose body ``e_z`` points along ``axis``."""
        return cls(position, rotvec_from_axis(axis))

    def __call__(self, t):
        return self.position, exp_so3(self.rotvec)


class KeyframePose(AbstractPose):
    """Positions ``(K, 3)`` interpolated linearly between ``times`` ``(K,)``; orientations
    ``rotvecs`` ``(K, 3)`` interpolated along the geodesic between neighbouring keyframes
    (``R_k exp(u log(R_kᵀR_{k+1}))``); held outside the time range."""

    times: jax.Array
    positions: jax.Array
    rotvecs: jax.Array

    def __init__(self, times, positions, rotvecs=None):
        self.times = jnp.asarray(times, jnp.result_type(float))
        k = self.times.shape[0] if self.times.ndim == 1 else -1
        if self.times.ndim != 1 or k < 2:
            raise ValueError(f"KeyframePose times must be 1-D with at least 2 entries; got {self.times.shape}")
        self.positions = jnp.asarray(positions, self.times.dtype)
        self.rotvecs = jnp.zeros((k, 3), self.times.dtype) if rotvecs is None else jnp.asarray(rotvecs, self.times.dtype)
        for name, a in (("positions", self.positions), ("rotvecs", self.rotvecs)):
            if a.shape != (k, 3):
                raise ValueError(f"KeyframePose {name} must have shape ({k}, 3); got {a.shape}")
            check_finite(f"{name} (pose)", a)
        self.time_varying = True

    def __call__(self, t):
        ts = self.times
        p = jax.vmap(lambda c: jnp.interp(t, ts, c), in_axes=1)(self.positions)
        i = jnp.clip(jnp.searchsorted(ts, t, side="right") - 1, 0, ts.shape[0] - 2)
        u = jnp.clip((t - ts[i]) / (ts[i + 1] - ts[i]), 0.0, 1.0)
        Ra, Rb = exp_so3(self.rotvecs[i]), exp_so3(self.rotvecs[i + 1])
        return p, mm(Ra, exp_so3(u * log_so3(Ra.T @ Rb)))


class RotatingPose(AbstractPose):
    """A source at ``position`` turning at ``angular_velocity`` (rad/s, (3,), in space) from the
    initial orientation ``rotvec``: ``R(t) = exp(t ω) R₀`` (a rotating-magnet actuator)."""

    position: jax.Array
    angular_velocity: jax.Array
    rotvec: jax.Array

    def __init__(self, position, angular_velocity, rotvec=(0.0, 0.0, 0.0)):
        self.position = jnp.asarray(position, jnp.result_type(float))
        self.angular_velocity = jnp.asarray(angular_velocity, self.position.dtype)
        self.rotvec = jnp.asarray(rotvec, self.position.dtype)
        for name in ("position", "angular_velocity", "rotvec"):
            a = getattr(self, name)
            if a.shape != (3,):
                raise ValueError(f"RotatingPose {name} must have shape (3,); got {a.shape}")
            check_finite(f"{name} (pose)", a)
        self.time_varying = True

    def __call__(self, t):
        return self.position, mm(exp_so3(t * self.angular_velocity), exp_so3(self.rotvec))


class FunctionPose(AbstractPose):
    """Any JAX-traceable ``fn(t) -> (position (3,), R (3, 3))`` (e.g. a robot's forward
    kinematics)."""

    fn: Callable = eqx.field(static=True)

    def __init__(self, fn, time_varying=True):
        self.fn = fn
        self.time_varying = time_varying

    def __call__(self, t):
        return self.fn(t)


def as_pose(pose=None, *, position=None, axis=None):
    """An :class:`AbstractPose` from a pose, or from ``position`` and an ``axis`` (body ``e_z``)."""
    if pose is not None:
        if position is not None or axis is not None:
            raise ValueError("give either pose or position/axis, not both")
        if not isinstance(pose, AbstractPose):
            raise ValueError(f"pose must be an AbstractPose; got {type(pose).__name__}")
        return pose
    position = (0.0, 0.0, 0.0) if position is None else position
    return FixedPose(position, (0.0, 0.0, 0.0) if axis is None else rotvec_from_axis(axis))
