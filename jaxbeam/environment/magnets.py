"""External permanent magnets: sphere, axially magnetised cylinder and cuboid, in closed form.

Each magnet is an :class:`~jaxbeam.environment.fields.AbstractField` with a pose that is a function of time
(:mod:`jaxbeam.geometry.poses`: fixed, keyframed, rotating, or a robot's kinematics); the field and its
gradient are exact for the shape (inside and outside the magnet), not the dipole approximation,
and differentiable in the pose and the polarisation. Polarisation ``J = μ₀M`` is in tesla (the
remanence ``Br`` of a permanent magnet), in the magnet's body frame.

* :class:`SphereMagnet` — outside, exactly the dipole of moment ``J V/μ₀``; inside ``2J/3``.
* :class:`CylinderMagnet` — axially magnetised (along body ``e_z``): Derby & Olbert,
  Am. J. Phys. 78, 229 (2010) (:func:`jaxbeam.environment.axisym.sheet_rz`), smooth on the axis.
* :class:`CuboidMagnet` — any polarisation: the closed form of Yang et al. (Supercond. Sci.
  Technol. 3, 1990) / Engel-Herbert & Hesjedal (J. Appl. Phys. 97, 2005), evaluated after a
  reflection into the octant where no term cancels (as Magpylib does); singular only on edges.

:func:`dipole_force_torque` gives the force ``∇(m·b)`` and torque ``m × b`` of a field on a point
dipole (a magnet far from the source, or a device magnet).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._checks import check_finite, check_positive
from ..geometry.poses import AbstractPose, as_pose
from . import axisym
from .coils import dipole_field
from .fields import MU0, AbstractField

__all__ = ["AbstractMagnet", "SphereMagnet", "CylinderMagnet", "CuboidMagnet", "dipole_force_torque",
           "cuboid_field"]


class AbstractMagnet(AbstractField):
    """A permanent magnet with a pose ``pose(t) -> (position, R)``; ``body_field(x_body)`` is its
    field in its own frame."""

    pose: AbstractPose

    def body_field(self, xb):
        raise NotImplementedError

    def body_moment(self):
        """Total dipole moment (A·m²) in the body frame, ``J V/μ₀``."""
        raise NotImplementedError

    def moment(self, t):
        """Dipole moment (A·m²) in space at ``t``."""
        return self.pose(t)[1] @ self.body_moment()

    def __call__(self, x, t):
        p, R = self.pose(t)
        p, R = p.astype(jnp.result_type(x)), R.astype(jnp.result_type(x))
        return R @ self.body_field(R.T @ (x - p))


def _polarisation(polarisation, dtype):
    """The magnet's polarisation (3,) in its body frame: a scalar is along the body z axis."""
    J = jnp.asarray(polarisation, dtype)
    J = J * jnp.array([0.0, 0.0, 1.0], J.dtype) if J.ndim == 0 else J
    if J.shape != (3,):
        raise ValueError(f"polarisation must be a scalar or (3,); got {J.shape}")
    check_finite("polarisation (magnet)", J)
    return J


def _init_pose(self, pose, position, axis):
    self.pose = as_pose(pose, position=position, axis=axis)
    self.time_varying = self.pose.time_varying


class SphereMagnet(AbstractMagnet):
    """Uniformly magnetised sphere of ``radius`` (m) and polarisation ``polarisation`` (T, a
    scalar along body ``e_z`` or (3,) in the body frame). Give ``pose`` or ``position`` (and
    ``axis``, the direction of body ``e_z``)."""

    radius: jax.Array
    polarisation: jax.Array

    def __init__(self, radius, polarisation, *, pose=None, position=None, axis=None):
        check_positive("radius (magnet)", radius)
        self.radius = jnp.asarray(radius, jnp.result_type(float))
        self.polarisation = _polarisation(polarisation, self.radius.dtype)
        _init_pose(self, pose, position, axis)

    def body_moment(self):
        return self.polarisation * (4.0 / 3.0 * jnp.pi * self.radius**3) / MU0

    def body_field(self, xb):
        r2 = jnp.dot(xb, xb)
        inside = r2 < self.radius**2
        far = jnp.array([2.0, 0.0, 0.0], xb.dtype) * self.radius  # a safe point for the unused branch
        outside = dipole_field(jnp.where(inside, far, xb), self.body_moment().astype(xb.dtype))
        return jnp.where(inside, 2.0 / 3.0 * self.polarisation.astype(xb.dtype), outside)


class CylinderMagnet(AbstractMagnet):
    """Axially magnetised cylinder (or ring, ``inner_radius > 0``: the difference of two
    cylinders) of ``radius`` and ``length`` (m) along body ``e_z``, centred at the pose's
    position; ``polarisation`` (T, scalar; negative for the opposite sense)."""

    radius: jax.Array
    length: jax.Array
    polarisation: jax.Array
    inner_radius: jax.Array

    def __init__(self, radius, length, polarisation, *, inner_radius=0.0, pose=None, position=None, axis=None):
        check_positive("radius (magnet)", radius)
        check_positive("length (magnet)", length)
        self.radius = jnp.asarray(radius, jnp.result_type(float))
        self.length = jnp.asarray(length, self.radius.dtype)
        self.inner_radius = jnp.asarray(inner_radius, self.radius.dtype)
        ri, ro = np.asarray(inner_radius), np.asarray(radius)
        if np.any(ri < 0) or np.any(ri >= ro):
            raise ValueError(f"inner_radius ({inner_radius}) must lie in [0, radius = {radius})")
        self.polarisation = jnp.asarray(polarisation, self.radius.dtype)
        if self.polarisation.shape != ():
            raise ValueError("polarisation of an axially magnetised cylinder is a scalar (T)")
        check_finite("polarisation (magnet)", self.polarisation)
        _init_pose(self, pose, position, axis)

    def body_moment(self):
        V = jnp.pi * (self.radius**2 - self.inner_radius**2) * self.length
        return jnp.array([0.0, 0.0, 1.0], V.dtype) * self.polarisation * V / MU0

    def _solid(self, xb, a):
        h = 0.5 * self.length.astype(xb.dtype)

        def exact(r, z):
            br, bz = axisym.sheet_rz(r, z, a, h)
            return br / r, bz

        ez = jnp.array([0.0, 0.0, 1.0], xb.dtype)
        return axisym.axisymmetric(xb, jnp.zeros(3, xb.dtype), ez, a, exact, lambda z: axisym.sheet_on_axis(z, a, h))

    def body_field(self, xb):
        b = self._solid(xb, self.radius.astype(xb.dtype))
        ri = self.inner_radius.astype(xb.dtype)
        hollow = ri > 0
        b_in = self._solid(xb, jnp.where(hollow, ri, 1.0))
        return self.polarisation.astype(xb.dtype) * (b - jnp.where(hollow, b_in, 0.0))


def cuboid_field(x, dimensions, polarisation):
    """B (T) at ``x`` (3,) of a cuboid of side lengths ``dimensions`` (3,) centred at the origin
    with its edges along the axes, uniformly polarised ``polarisation`` (3,) T; exact inside and
    outside, singular only on the edges."""
    # reflect into the octant x ≥ 0, y ≤ 0, z ≤ 0 where the logarithms do not cancel
    sig = jnp.where(x * jnp.array([1.0, -1.0, -1.0], x.dtype) < 0, -1.0, 1.0).astype(x.dtype)
    x, y, z = sig * x
    jx, jy, jz = sig * polarisation
    a, b, c = 0.5 * dimensions
    xma, xpa, ymb, ypb, zmc, zpc = x - a, x + a, y - b, y + b, z - c, z + c
    nrm = lambda u, v, w: jnp.sqrt(u * u + v * v + w * w)
    mmm, pmp, pmm, mmp = nrm(xma, ymb, zmc), nrm(xpa, ymb, zpc), nrm(xpa, ymb, zmc), nrm(xma, ymb, zpc)
    mpm, ppp, ppm, mpp = nrm(xma, ypb, zmc), nrm(xpa, ypb, zpc), nrm(xpa, ypb, zmc), nrm(xma, ypb, zpc)
    log = jnp.log
    ff2x = (log(xma + mmm) + log(xpa + ppm) + log(xpa + pmp) + log(xma + mpp)
            - log(xpa + pmm) - log(xma + mpm) - log(xma + mmp) - log(xpa + ppp))
    ff2y = (log(-ymb + mmm) + log(-ypb + ppm) + log(-ymb + pmp) + log(-ypb + mpp)
            - log(-ymb + pmm) - log(-ypb + mpm) - log(-ymb + mmp) - log(-ypb + ppp))
    ff2z = (log(-zmc + mmm) + log(-zmc + ppm) + log(-zpc + pmp) + log(-zpc + mpp)
            - log(-zmc + pmm) - log(-zmc + mpm) - log(-zpc + mmp) - log(-zpc + ppp))
    at = jnp.arctan2
    ff1x = (at(ymb * zmc, xma * mmm) - at(ymb * zmc, xpa * pmm) - at(ypb * zmc, xma * mpm) + at(ypb * zmc, xpa * ppm)
            - at(ymb * zpc, xma * mmp) + at(ymb * zpc, xpa * pmp) + at(ypb * zpc, xma * mpp) - at(ypb * zpc, xpa * ppp))
    ff1y = (at(xma * zmc, ymb * mmm) - at(xpa * zmc, ymb * pmm) - at(xma * zmc, ypb * mpm) + at(xpa * zmc, ypb * ppm)
            - at(xma * zpc, ymb * mmp) + at(xpa * zpc, ymb * pmp) + at(xma * zpc, ypb * mpp) - at(xpa * zpc, ypb * ppp))
    ff1z = (at(xma * ymb, zmc * mmm) - at(xpa * ymb, zmc * pmm) - at(xma * ypb, zmc * mpm) + at(xpa * ypb, zmc * ppm)
            - at(xma * ymb, zpc * mmp) + at(xpa * ymb, zpc * pmp) + at(xma * ypb, zpc * mpp) - at(xpa * ypb, zpc * ppp))
    bx = jx * ff1x + jy * ff2z + jz * ff2y
    by = jx * ff2z + jy * ff1y - jz * ff2x
    bz = jx * ff2y - jy * ff2x + jz * ff1z
    return sig * jnp.stack([bx, by, bz]) / (4.0 * jnp.pi)


class CuboidMagnet(AbstractMagnet):
    """Uniformly polarised cuboid of side lengths ``dimensions`` (3,) m along its body axes,
    centred at the pose's position; ``polarisation`` (3,) T in the body frame (a scalar: along
    body ``e_z``)."""

    dimensions: jax.Array
    polarisation: jax.Array

    def __init__(self, dimensions, polarisation, *, pose=None, position=None, axis=None):
        self.dimensions = jnp.asarray(dimensions, jnp.result_type(float))
        if self.dimensions.shape != (3,):
            raise ValueError(f"dimensions (magnet) must have shape (3,); got {self.dimensions.shape}")
        check_positive("dimensions (magnet)", self.dimensions)
        self.polarisation = _polarisation(polarisation, self.dimensions.dtype)
        _init_pose(self, pose, position, axis)

    def body_moment(self):
        return self.polarisation * jnp.prod(self.dimensions) / MU0

    def body_field(self, xb):
        return cuboid_field(xb, self.dimensions.astype(xb.dtype), self.polarisation.astype(xb.dtype))


def dipole_force_torque(field, position, moment, t=0.0):
    """Force ``∇(m·b)`` (N) and torque ``m × b`` (N·m) of ``field`` on a point dipole of moment
    ``moment`` (A·m², space frame) at ``position`` (3,) at time ``t``."""
    F = jax.grad(lambda x: jnp.dot(moment, field(x, t)))(position)
    return F, jnp.cross(moment, field(position, t))
