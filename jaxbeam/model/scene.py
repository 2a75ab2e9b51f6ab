"""A scene: a rod with its boundary conditions, fields, loads and damping; the rod's state.

A scene holds only what it uses: ``gravity``, ``field``, ``damping``, ``drag``, ``contact``
(obstacles, :class:`jaxbeam.environment.contact.Contact`) and ``fluid`` (:class:`jaxbeam.environment.fluid.Fluid`) are
``None`` when absent and ``loads`` is empty,
and each absent term is left out of the compiled step (the
branches are taken in Python at trace time).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._checks import check_finite, check_nonnegative, check_rotations
from ..environment.boundary import AbstractBoundary, Clamped, Free
from ..environment.contact import Contact, check_penetration
from ..environment.fields import AbstractField
from ..environment.fluid import Fluid
from ..environment.loads import AbstractLoad
from .constraints import Inextensible
from .rod import Rod

__all__ = ["Scene", "RodState", "KelvinVoigt", "Drag"]


class RodState(eqx.Module):
    """State of the rod: positions ``phi`` (N+1, 3), rotations ``R`` (N+1, 3, 3), velocities
    ``v`` (N+1, 3) and body angular velocities ``omega`` (N+1, 3). Batch axes go first."""

    # shapes in jaxtyping notation (documentation only: not checked at run time); "*B" are
    # leading batch or save axes
    phi: Float[Array, "*B N+1 3"]
    R: Float[Array, "*B N+1 3 3"]
    v: Float[Array, "*B N+1 3"]
    omega: Float[Array, "*B N+1 3"]

    def check(self, name="state"):
        """Raise ``ValueError`` naming the field if it holds NaN/inf or a non-rotation."""
        for f in ("phi", "v", "omega"):
            check_finite(f"{name}.{f}", getattr(self, f))
        check_rotations(f"{name}.R", self.R)
        return self


def _coeff(name, x, shape, dtype):
    x = jnp.asarray(x, dtype)
    check_nonnegative(name, x)
    try:
        return jnp.broadcast_to(x, shape)
    except ValueError:
        raise ValueError(f"{name} must be a scalar or broadcast to {shape}; got {x.shape}") from None


class KelvinVoigt(eqx.Module):
    """Strain-rate (Kelvin–Voigt) damping: the seed's Rayleigh potential (3.3) in standard form,
    ``Z = ½ ε̇ᵀ F ε̇ + ½ κ̇ᵀ G κ̇`` per unit length. ``F`` (N·s) and ``G`` (N·m²·s) are scalars,
    ``(3,)`` or ``(N, 3)``. Use :meth:`from_ratio` for ``F = α C``, ``G = α K``."""

    F: jax.Array
    G: jax.Array

    def __check_init__(self):
        check_nonnegative("KelvinVoigt.F", self.F)
        check_nonnegative("KelvinVoigt.G", self.G)

    @classmethod
    def from_ratio(cls, rod, alpha):
        """Stiffness-proportional damping ``F = α C, G = α K`` (``α`` in seconds)."""
        return cls(F=alpha * rod.C, G=alpha * rod.K)


class Drag(eqx.Module):
    """External viscous drag per unit length: force ``−c v`` (``c`` in N·s/m²) and torque
    ``−c_rot ω`` (``c_rot`` in N·s), scalars or per node ``(N+1,)``."""

    c: float | jax.Array = 0.0
    c_rot: float | jax.Array = 0.0

    def __check_init__(self):
        check_nonnegative("Drag.c", self.c)
        check_nonnegative("Drag.c_rot", self.c_rot)


class Scene(eqx.Module):
    """Everything that defines a simulation except the integrator and the initial state.

    ``constraint=Inextensible()`` selects the Kirchhoff (inextensible, unshearable) rod: the
    axial/shear energy is replaced by the constraint ε = ε₀ with multipliers (see
    :mod:`jaxbeam.model.constraints`); supported by the implicit integrators and statics."""

    rod: Rod
    left: AbstractBoundary = Clamped()
    right: AbstractBoundary = Free()
    gravity: jax.Array | None = None
    field: AbstractField | None = None
    loads: tuple = ()
    damping: KelvinVoigt | None = None
    drag: Drag | None = None
    constraint: Inextensible | None = None
    contact: Contact | None = None
    fluid: Fluid | None = None

    def __check_init__(self):
        if not isinstance(self.rod, Rod):
            raise ValueError(f"rod must be a jaxbeam.Rod; got {type(self.rod).__name__}")
        for side in ("left", "right"):
            if not isinstance(getattr(self, side), AbstractBoundary):
                raise ValueError(f"{side} must be a boundary condition (Free, Pinned, Clamped)")
        if self.gravity is not None:
            g = np.asarray(self.gravity) if not isinstance(self.gravity, jax.core.Tracer) else None
            if g is not None and g.shape != (3,):
                raise ValueError(f"gravity must be a 3-vector (m/s²); got shape {g.shape}")
            check_finite("gravity", self.gravity)
        if self.field is not None and not isinstance(self.field, AbstractField):
            raise ValueError("field must be a jaxbeam field (UniformField, DipoleSource, ...)")
        if not isinstance(self.loads, tuple) or not all(isinstance(l, AbstractLoad) for l in self.loads):
            raise ValueError("loads must be a tuple of loads (EndForce, EndMoment, ...)")
        if self.constraint is not None and not isinstance(self.constraint, Inextensible):
            raise ValueError(f"constraint must be None or jaxbeam.Inextensible(); got {type(self.constraint).__name__}")
        if self.constraint is not None:
            from .constraints import offset
            offset(self)
        for name, cls in (("contact", Contact), ("fluid", Fluid)):  # both carry the rod's surface radius
            term = getattr(self, name)
            if term is None:
                continue
            if not isinstance(term, cls):
                raise ValueError(f"{name} must be None or a jaxbeam.{cls.__name__}; got {type(term).__name__}")
            r = np.shape(term.radius)
            if r not in ((), (self.rod.n_elements,)):
                raise ValueError(f"{name}.radius must be a scalar or one per element ({self.rod.n_elements},); got shape {r}")

    # ------------------------------------------------------------------ helpers
    @property
    def n_nodes(self) -> int:
        return self.rod.n_nodes

    def position_free(self) -> np.ndarray:
        """Static boolean mask (N+1,) of nodes whose position is an unknown."""
        m = np.ones(self.n_nodes, bool)
        m[0] &= not self.left.fixes_position
        m[-1] &= not self.right.fixes_position
        return m

    def rotation_free(self) -> np.ndarray:
        """Static boolean mask (N+1,) of nodes whose rotation is an unknown."""
        m = np.ones(self.n_nodes, bool)
        m[0] &= not self.left.fixes_rotation
        m[-1] &= not self.right.fixes_rotation
        return m

    def boundary_poses(self, t, phi, R):
        """Prescribed ``(φ, R, v, ω)`` of both end nodes at ``t`` (each a pair left/right)."""
        return self.left.pose(t, phi[0], R[0]), self.right.pose(t, phi[-1], R[-1])

    def initial_state(self, phi=None, R=None, v=None, omega=None) -> RodState:
        """The rest configuration at rest (or the given parts), with boundary poses at t=0. With
        contact, a configuration that starts inside an obstacle is refused
        (:func:`jaxbeam.environment.contact.check_penetration`)."""
        rod = self.rod
        phi = rod.rest_phi if phi is None else jnp.asarray(phi, rod.dtype)
        R = rod.rest_R if R is None else jnp.asarray(R, rod.dtype)
        v = jnp.zeros_like(phi) if v is None else jnp.asarray(v, rod.dtype)
        omega = jnp.zeros_like(phi) if omega is None else jnp.asarray(omega, rod.dtype)
        state = RodState(phi, R, v, omega).check("initial state")
        state = self.apply_boundary(state, jnp.zeros((), rod.dtype), state)
        if self.contact is not None:
            check_penetration(self.contact, state.phi, 0.0)
        return state

    def apply_boundary(self, state: RodState, t, reference: RodState) -> RodState:
        """Overwrite constrained end nodes of ``state`` with their prescribed values at ``t``.
        ``reference`` supplies the held pose of ends without an explicit target."""
        phi, R, v, w = state.phi, state.R, state.v, state.omega
        for j, bc in ((0, self.left), (-1, self.right)):
            p, Rb, vb, wb = bc.pose(t, reference.phi[j], reference.R[j])
            if bc.fixes_position:
                phi, v = phi.at[j].set(p), v.at[j].set(vb)
            if bc.fixes_rotation:
                R, w = R.at[j].set(Rb), w.at[j].set(wb)
        return RodState(phi, R, v, w)
