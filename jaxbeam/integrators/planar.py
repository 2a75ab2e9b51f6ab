"""Planar reduced model (the survey's §4.3): motion in the x–z plane, one rotation angle per node.

The discrete 3D model restricted to in-plane motion: nodes carry ``(x, z)`` and the angle ``θ`` of
the section about +y (``R = exp(θ e_y)``), 3 unknowns per node instead of 6. Strains are those of
the 3D model, with separate axial and shear stiffness (not the survey's single C of (4.29)):
``κ_y = (θ_{j+1} − θ_j)/h``, ``ε = R(θ_{j+½})ᵀ(φ_{j+1} − φ_j)/h``. The elastic energy is written
natively in 2D (no SO(3) log/exp); gravity and the magnetic potential are evaluated at the embedded
nodes, and loads and damping are the 3D ones projected onto the plane.

:class:`PlanarLGVI` is the explicit Lie-group variational integrator of the 3D model restricted to
the plane (for one rotation axis the Cayley update reduces to ``Δθ = arcsin(a/J)``), so a planar
run agrees with the 3D run of the same scene to round-off. It implements the common integrator
interface on :class:`RodState`, so ``simulate(scene, PlanarLGVI(dt))`` works as for 3D.

A planar-loaded scene can still buckle out of plane: the reduction is the user's choice
(:func:`check_planar` verifies that the scene is planar, not that it is stable out of plane).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._checks import concrete
from ..environment.loads import DistributedForce, DistributedTorque, EndForce, EndMoment
from ..model.dissipation import dissipative_forces
from ..model.energy import gravity_energy, load_forces, magnetic_energy
from ..model.rod import element_strains
from ..model.scene import RodState, Scene
from .base import AbstractIntegrator, StepStats

__all__ = [
    "PlanarLGVI",
    "check_planar",
    "embed_planar",
    "planar_angles",
    "planar_coordinates",
    "planar_elastic_energy",
    "planar_forces",
]


def _rot_y(theta):
    c, s = jnp.cos(theta), jnp.sin(theta)
    z, o = jnp.zeros_like(theta), jnp.ones_like(theta)
    return jnp.stack([jnp.stack([c, z, s], -1), jnp.stack([z, o, z], -1), jnp.stack([-s, z, c], -1)], -2)


def embed_planar(xz, theta):
    """3D positions (N+1, 3) and rotations (N+1, 3, 3) of planar coordinates."""
    phi = jnp.stack([xz[:, 0], jnp.zeros_like(xz[:, 0]), xz[:, 1]], -1)
    return phi, _rot_y(theta)


def planar_angles(R):
    """Rotation angles θ (N+1,) about +y of in-plane rotations ``R`` (N+1, 3, 3), unwrapped along
    the rod: θ_0 in (−π, π] and every θ_{j+1} − θ_j in (−π, π] (the relative rotation the 3D
    model's ``log(R_jᵀR_{j+1})`` sees), so a rod curled through more than π has no 2π jumps."""
    th = jnp.arctan2(R[:, 0, 2], R[:, 0, 0])
    two_pi = 2 * jnp.pi
    k = jnp.round((th[1:] - th[:-1]) / two_pi)
    return th - two_pi * jnp.concatenate([jnp.zeros((1,), th.dtype), jnp.cumsum(k)])


def planar_coordinates(state: RodState):
    """``(xz, θ, v_xz, ω_y)`` of an in-plane 3D state (θ = rotation angle about +y, unwrapped
    along the rod as :func:`planar_angles`)."""
    return state.phi[:, (0, 2)], planar_angles(state.R), state.v[:, (0, 2)], state.omega[:, 1]


def planar_elastic_energy(rod, xz, theta):
    """Elastic energy of the planar model (equal to the 3D model's for in-plane states)."""
    h = rod.h
    dth = theta[1:] - theta[:-1]
    tm = theta[:-1] + 0.5 * dth
    d = (xz[1:] - xz[:-1]) / h[:, None]
    c, s = jnp.cos(tm), jnp.sin(tm)
    e1 = c * d[:, 0] - s * d[:, 1]  # R_yᵀ applied to (dx, 0, dz): material x and z components
    e3 = s * d[:, 0] + c * d[:, 1]
    de1, de3 = e1 - rod.eps0[:, 0], e3 - rod.eps0[:, 2]
    dk = dth / h - rod.kappa0[:, 1]
    return 0.5 * jnp.sum(h * (rod.C[:, 0] * de1**2 + rod.C[:, 2] * de3**2 + rod.K[:, 1] * dk**2))


def _planar_potential(scene, xz, theta, t):
    V = planar_elastic_energy(scene.rod, xz, theta)
    if scene.gravity is not None or scene.field is not None:
        phi, R = embed_planar(xz, theta)
        if scene.gravity is not None:
            V = V + gravity_energy(scene.rod, scene.gravity, phi)
        if scene.field is not None:
            V = V + magnetic_energy(scene.rod, scene.field, phi, R, t)
    return V


def planar_forces(scene, xz, theta, t):
    """In-plane nodal forces (N+1, 2) and torques about y (N+1,) at time ``t``."""
    gx, gt = jax.grad(_planar_potential, argnums=(1, 2))(scene, xz, theta, t)
    f, tau = -gx, -gt
    if scene.loads:
        fl, tl = load_forces(scene, *embed_planar(xz, theta), t)
        f, tau = f + fl[:, (0, 2)], tau + tl[:, 1]
    return f, tau


def check_planar(scene: Scene, atol=1e-12):
    """Raise ``ValueError`` naming the part of ``scene`` that is not planar in x–z or that the
    planar model does not have (an inextensibility constraint, contact, fluid; rest shape,
    rest frames, gravity, a uniform field, the magnetisation or a load out of plane: a force along
    y or a moment/torque about x or z of an :class:`EndForce`, :class:`DistributedForce`,
    :class:`EndMoment` or :class:`DistributedTorque`). Returns ``scene``. Loads of other types and
    non-uniform fields are not checked (the planar model uses their in-plane projection)."""
    if scene.constraint is not None:
        raise ValueError("the planar model does not support constraint=Inextensible(); use the 3D "
                         "GeneralizedAlpha or ImplicitMidpoint for the Kirchhoff rod")
    for part in ("contact", "fluid"):
        if getattr(scene, part) is not None:
            raise ValueError(f"the planar model does not support scene.{part} (wall contact, friction and fluid "
                             "forces are 3D terms); use the 3D integrators or solve_static")
    rod = scene.rod
    vals = {
        "rod.rest_phi (y components)": concrete(rod.rest_phi[:, 1]),
        "rod.rest_R (rotations not about y)": concrete(rod.rest_R[:, 1, :] - jnp.array([0.0, 1.0, 0.0])),
        "rod.kappa0 (twist or bend about z)": concrete(rod.kappa0[:, (0, 2)]),
        "rod.eps0 (shear along y)": concrete(rod.eps0[:, 1]),
        "rod.mu (y component)": concrete(rod.mu[:, 1]),
    }
    if scene.gravity is not None:
        vals["gravity (y component)"] = concrete(jnp.asarray(scene.gravity)[1])
    if scene.field is not None and hasattr(scene.field, "b"):
        vals["field.b (y component)"] = concrete(scene.field.b[1])
    for i, load in enumerate(scene.loads):
        if isinstance(load, EndForce):
            vals[f"loads[{i}] (EndForce.force y component)"] = concrete(jnp.asarray(load.force)[..., 1])
        elif isinstance(load, DistributedForce):
            vals[f"loads[{i}] (DistributedForce.f y component)"] = concrete(jnp.asarray(load.f)[..., 1])
        elif isinstance(load, EndMoment):
            vals[f"loads[{i}] (EndMoment.moment x/z components)"] = concrete(jnp.asarray(load.moment)[..., (0, 2)])
        elif isinstance(load, DistributedTorque):
            vals[f"loads[{i}] (DistributedTorque.tau x/z components)"] = concrete(jnp.asarray(load.tau)[..., (0, 2)])
    for name, v in vals.items():
        if v is not None and np.max(np.abs(v)) > atol:
            raise ValueError(f"scene is not planar in the x–z plane: {name} is non-zero (max {np.max(np.abs(v)):.3g})")
    return scene


class PlanarLGVI(AbstractIntegrator):
    """Explicit LGVI of the planar model (3 unknowns per node); same settings and stability limit
    as :class:`ExplicitLGVI`, whose step it reproduces exactly for in-plane scenes."""

    dt: float
    check_stability: bool = True

    def check(self, scene, state):
        if not self.dt > 0:
            raise ValueError(f"dt must be positive; got {self.dt}")
        check_planar(scene)
        from .explicit import ExplicitLGVI

        return ExplicitLGVI(self.dt, check_stability=self.check_stability).check(scene, state)  # the report

    def init(self, scene, state, t):
        xz, th, _, _ = planar_coordinates(state)
        f, tau = planar_forces(scene, xz, th, t)
        if scene.damping is None:
            return f, tau
        return (f, tau) + element_strains(state.phi, state.R, scene.rod.h)  # carried as by ExplicitLGVI

    def step(self, scene, state, aux, t, reference):
        dt = jnp.asarray(self.dt, state.phi.dtype)
        rod = scene.rod
        m = rod.node_mass()[:, None]
        J = rod.node_inertia()[:, 1]
        rfree = jnp.asarray(scene.rotation_free())
        xz, th, v, w = planar_coordinates(state)
        f, tau = aux[:2]
        p_half = m * v + 0.5 * dt * f
        xz1 = xz + dt * p_half / m
        Pi_half = J * w + 0.5 * dt * tau
        s = jnp.where(rfree, dt * Pi_half / J, 0.0)  # LGVI for one axis: J sin(Δθ) = a
        ok = jnp.abs(s) < 1.0
        th1 = th + jnp.arcsin(jnp.clip(s, -1.0, 1.0))
        phi1, R1 = embed_planar(xz1, th1)
        t1 = t + dt
        q1 = scene.apply_boundary(RodState(phi1, R1, state.v, state.omega), t1, reference)
        xz1, th1, _, _ = planar_coordinates(q1)
        f1, tau1 = planar_forces(scene, xz1, th1, t1)
        strains1 = element_strains(q1.phi, q1.R, rod.h) if scene.damping is not None else ()
        if scene.damping is not None or scene.drag is not None:
            fd, taud = dissipative_forces(scene, q1.phi, q1.R, state.phi, state.R, dt, prev_strains=aux[2:] or None)
            f1d, tau1d = f1 + 2.0 * fd[:, (0, 2)], tau1 + 2.0 * taud[:, 1]
        else:
            f1d, tau1d = f1, tau1
        p1 = p_half + 0.5 * dt * f1d
        Pi1 = Pi_half + 0.5 * dt * tau1d
        v1, w1 = p1 / m, Pi1 / J
        v3 = jnp.stack([v1[:, 0], jnp.zeros_like(v1[:, 0]), v1[:, 1]], -1)
        w3 = jnp.stack([jnp.zeros_like(w1), w1, jnp.zeros_like(w1)], -1)
        new = scene.apply_boundary(RodState(q1.phi, q1.R, v3, w3), t1, reference)
        stats = StepStats(jnp.asarray(0, jnp.int32), jnp.zeros((), dt.dtype), jnp.all(ok | ~rfree))
        return new, (f1, tau1) + strains1, stats
