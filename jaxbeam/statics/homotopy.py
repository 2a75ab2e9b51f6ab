"""The homotopy of a static solve: the scene with its loads scaled by a load factor, the
interpolation between two scenes' leaves that continuation follows, the starting configuration,
and the tolerance floor of the scaled residual."""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp

from ..environment.boundary import AbstractLoad, DistributedForce, EndForce
from ..environment.fields import AbstractField
from ..model.scene import RodState, Scene
from .results import StaticResult

__all__ = ["conservative_loads", "make_homotopy", "residual_tolerance", "scaled_scene", "scales", "shared_leaves",
           "start_configuration", "unwrap_load"]


class _ScaledField(AbstractField):
    field: AbstractField
    s: jax.Array

    def __call__(self, x, t):
        return self.s * self.field(x, t)


class _ScaledLoad(AbstractLoad):
    load: AbstractLoad
    s: jax.Array

    def nodal(self, phi, R, t, weights):
        f, tau = self.load.nodal(phi, R, t, weights)
        return self.s * f, self.s * tau


def scaled_scene(scene: Scene, s) -> Scene:
    """The scene with gravity, field and every load multiplied by ``s`` (no damping/drag; every
    other field of the scene is kept)."""
    s = jnp.asarray(s, scene.rod.dtype)
    return dataclasses.replace(
        scene,
        gravity=None if scene.gravity is None else s * jnp.asarray(scene.gravity, scene.rod.dtype),
        field=None if scene.field is None else _ScaledField(scene.field, s),
        loads=tuple(_ScaledLoad(l, s) for l in scene.loads),
        damping=None,
        drag=None,
    )

def unwrap_load(l):
    """The load inside the load-factor wrappers of :func:`scaled_scene`."""
    while isinstance(l, _ScaledLoad):
        l = l.load
    return l


def conservative_loads(scene):
    """Whether every load has a potential (dead forces; gravity and fields always do)."""
    return all(isinstance(l, (EndForce, DistributedForce)) and not l.follower
               for l in map(unwrap_load, scene.loads))



def start_configuration(scene, init, t):
    """``(φ, R)`` to start a solve from: the rest state, a :class:`~jaxbeam.RodState` or a previous
    :class:`StaticResult`, with the boundary poses at ``t`` applied."""
    if init is None:
        st = scene.initial_state()
    elif isinstance(init, StaticResult):
        st = init.state
    elif isinstance(init, RodState):
        st = init
    else:
        raise ValueError(f"init must be None, a RodState or a StaticResult; got {type(init).__name__}")
    st = scene.apply_boundary(st, jnp.asarray(t, scene.rod.dtype), st)
    return st.phi, st.R




def scales(rod):
    """``(ℓ, EI)`` (stop-gradient): the length and the largest bending stiffness that make the
    residual dimensionless (force rows × ℓ²/EI, torque rows × ℓ/EI)."""
    L = jax.lax.stop_gradient(rod.length)
    EI = jax.lax.stop_gradient(jnp.max(rod.K[:, 1:]))
    return L, EI


def residual_tolerance(tol, rod):
    """Tolerance on the scaled residual, never below its round-off floor ~ eps·(EA ℓ²/EI)·(ℓ/h).
    Computed in the graph (from stop-gradient rod values), so it also holds when the rod's
    stiffnesses are traced (differentiating with respect to them)."""
    sg = jax.lax.stop_gradient
    L, EA, EI, h = (sg(jnp.asarray(x)) for x in (rod.length, rod.C, rod.K[:, 1:], rod.h))
    floor = 10 * jnp.finfo(h.dtype).eps * jnp.max(EA) * L**2 / jnp.max(EI) * L / jnp.min(h)
    return jnp.maximum(jnp.asarray(tol, h.dtype), floor)


def shared_leaves(dA, dB):
    """Which floating-point leaves two partitioned scenes share (the same array object, so the same
    value): a tuple of bools in leaf order, static. A load continuation between one scene at two
    load factors shares every leaf but the load scales; :func:`make_homotopy` takes such leaves
    from the end scene instead of interpolating them, so they stay unbatched under ``vmap`` over
    load factors (interpolated, every rod leaf would carry the batch axis and every product with a
    stiffness would become a batched small matrix product)."""
    la, lb = jax.tree.leaves(dA), jax.tree.leaves(dB)
    if len(la) != len(lb):
        return None
    return tuple(a is b for a, b in zip(la, lb))


def make_homotopy(static, t, layout, shared=None):
    """``residual(delta, base, args)`` of the homotopy, ``args = (pA, pB, lam)`` with
    ``pX = (scene leaves, imperfection (N+1, b))`` interpolated linearly in ``lam``; and
    ``scene_of(args)``. The imperfection is a generalised force in scaled residual units.
    ``layout``: the unknowns (:class:`~jaxbeam.statics.layouts.AbstractLayout`). ``shared``
    (:func:`shared_leaves`, static; None: none): scene leaves equal in A and B, taken from B (their
    derivative is then carried by B's leaf alone, which is the same array as A's)."""

    def lerp(lam):
        return lambda a, b: (1 - lam) * a + lam * b

    def interp(args):
        pA, pB, lam = args
        (sa, ia), (sb, ib) = pA, pB
        if shared is None:
            sc = jax.tree.map(lerp(lam), sa, sb)
        else:
            la, tdef = jax.tree.flatten(sa)
            lb = jax.tree.leaves(sb)
            if len(la) != len(shared) or len(lb) != len(shared):
                raise ValueError(f"shared: {len(shared)} flags for scenes of {len(la)} and {len(lb)} leaves")
            sc = jax.tree.unflatten(tdef, [b if sh else lerp(lam)(a, b) for a, b, sh in zip(la, lb, shared)])
        return sc, lerp(lam)(ia, ib)

    def scene_of(args):
        return eqx.combine(interp(args)[0], static)

    def residual(delta, base, args):
        dyn, imp = interp(args)
        scene = eqx.combine(dyn, static)
        free = jnp.asarray(layout.free(scene))
        # constrained increments do not enter the configuration (their rows are δ = 0), so the
        # Jacobian has no free-row/constrained-column coupling: on the free dofs it is the
        # tangent stiffness, symmetric after column scaling for conservative loads
        r = layout.residual(scene, base, delta, free, t) - imp
        return jnp.where(free, r, delta)

    return residual, scene_of
