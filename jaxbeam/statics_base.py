"""What every static layout shares: the result types, the load-factor scaling of a scene, the
starting configuration, the failure report, and the O(N) lowest mode of a block-tridiagonal
tangent (the stability value).

:mod:`jaxbeam.statics` (the 3D and planar layouts, continuation, entry points) and
:mod:`jaxbeam.statics_kirchhoff` (the inextensible layout) both build on this module, so neither
imports the other's internals.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .blocktri import BlockTridiagonal, block_factor, block_substitute
from .boundary import AbstractLoad, DistributedForce, EndForce
from .fields import AbstractField
from .scene import RodState, Scene

__all__ = ["StaticResult", "StaticPath", "StaticSolveError", "scaled_scene", "unwrap_load", "conservative_loads",
           "lowest_mode", "start_configuration", "raise_if_unconverged"]


class StaticSolveError(RuntimeError):
    """A static solve did not reach the requested load."""


class StaticResult(eqx.Module):
    """Equilibrium ``state`` (velocities zero), internal force ``n`` and moment ``m`` per element
    (N, 3, material frame), ``converged``, ``iterations`` (Jacobian evaluations over all steps:
    Newton corrections and predictor relaxations), ``steps`` (accepted continuation steps),
    ``residual`` (final scaled max-norm), ``load_factor`` reached (1 = the full scene),
    ``stability``: the smallest eigenvalue of the symmetric part of the tangent stiffness on the
    free dofs (for follower loads and end moments, which have no potential: the smallest real part
    of its eigenvalues nearest zero, or of all of them with ``stability="dense"``),
    made dimensionless by ``ℓ³/EI`` (positions) and ``ℓ/EI`` (rotations) and taken per unit length
    (relative to the nodal Voronoi weights ``h_j/ℓ``, so it converges with N instead of scaling
    like 1/N: the minimum over modes of the elastic-plus-load energy over ∫(|dφ/ℓ|² + |dθ|²));
    negative means unstable (NaN when not computed); ``critical_factor``: the load factor of the first accepted point
    past which the stability index (the number of negative eigenvalues of the tangent stiffness,
    or the sign of its determinant for non-conservative loads) had changed: a bifurcation or limit
    point, located to ``10·min_step`` by load control (NaN if none); ``switched``: whether
    ``branch="stable"`` left an unstable equilibrium along its critical mode."""

    state: RodState
    n: jax.Array
    m: jax.Array
    converged: jax.Array
    iterations: jax.Array
    steps: jax.Array
    residual: jax.Array
    load_factor: jax.Array
    stability: jax.Array
    critical_factor: jax.Array
    switched: jax.Array

    @property
    def tip(self):
        """Position of the last node (x = ℓ), (..., 3)."""
        return self.state.phi[..., -1, :]


class StaticPath(eqx.Module):
    """An equilibrium path from :func:`arclength_path`, ``K`` = ``max_points`` slots of which the
    first ``n_points`` are filled (the rest repeat the last point with ``valid`` False).

    ``load_factor`` (K,), ``state`` (:class:`RodState` with a leading axis K), ``arc_length``
    (K,) (dimensionless path length: RMS nodal increments in ℓ and rad, and the load factor),
    ``load_rate`` (K,) (``dλ/ds`` of the unit tangent: it changes sign at a limit point),
    ``index`` (K,) (the number of negative eigenvalues of the tangent stiffness for conservative
    loads, the sign of its determinant otherwise: it changes at bifurcation and limit points),
    ``iterations`` (K,) (Jacobian evaluations of each step), ``valid`` (K,), ``n_points``, ``completed`` (the path left the load bounds, rather than running out of points
    or failing) and ``failed`` (the step size fell below ``min_step``)."""

    load_factor: jax.Array
    state: RodState
    arc_length: jax.Array
    load_rate: jax.Array
    index: jax.Array
    iterations: jax.Array
    valid: jax.Array
    n_points: jax.Array
    completed: jax.Array
    failed: jax.Array

    @property
    def tip(self):
        """Tip positions along the path, (K, 3)."""
        return self.state.phi[..., -1, :]


# --------------------------------------------------------------------------- load factor wrappers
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


_RITZ = 6  # subspace size of the iterative stability analysis (a round rod's bending pair, torsion, three more)
_RITZ_ITERS = (6, 10)  # shift-invert subspace iterations: symmetric (Ritz values converge twice as fast), not


def _ritz_eig_host(H):
    """Smallest-real-part eigenvalue of each (…, p, p) real ``H`` and the real part of its unit
    eigenvector (host numpy: ``eig`` of a non-symmetric matrix has no device kernel everywhere)."""
    w, V = np.linalg.eig(H)
    i = np.argmin(w.real, axis=-1)
    lam = np.take_along_axis(w.real, i[..., None], -1)[..., 0]
    v = np.take_along_axis(V, i[..., None, None], -1)[..., 0].real
    v = v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-300)
    return lam.astype(H.dtype), v.astype(H.dtype)


def lowest_mode(S, shift_w, mask, conservative, offset=0, index=None):
    """Smallest eigenvalue (smallest real part for a non-symmetric ``S``) of the block-tridiagonal
    operator ``S`` on the dofs ``mask`` (N+1, b) and its eigenvector (unit 2-norm, zero off
    ``mask``), in O(N), by shift-invert subspace iteration (``_RITZ`` vectors, ``_RITZ_ITERS``
    iterations, Rayleigh–Ritz). ``index``: the inertia of ``S`` if known (saves a factorisation).

    Symmetric ``S`` (``conservative``): the number of eigenvalues below ``σ`` is the inertia of
    ``S − σ·diag(shift_w)`` less ``offset`` (the negative-pivot count of its block factorisation;
    ``offset`` is the number of constraint rows of a saddle-point ``S``, whose eigenproblem is
    then the one reduced to the constraints' null space, and the dofs off ``mask`` are decoupled
    with positive diagonal). The shift is 0 when no eigenvalue is negative, so the eigenvalues
    nearest zero are the smallest; otherwise it is placed below the most negative eigenvalue (a
    geometric search ``σ = −4^j`` until no eigenvalue lies below it, then four bisections), so the
    subspace converges to the most negative modes. Non-symmetric: shift 0, the Ritz values nearest
    zero, their smallest real part. Each iteration is one block substitution with ``_RITZ``
    right-hand sides; each inertia count one O(N b³) factorisation. The loops are while loops,
    so under ``vmap`` the search runs only while some lane needs it."""
    n1, nb = S.n_blocks, S.block_size
    dtype = S.dtype
    S = jax.tree.map(jax.lax.stop_gradient, S)

    def shifted(sig):
        return BlockTridiagonal(S.lower, S.diag - sig * jax.vmap(jnp.diag)(shift_w), S.upper)

    if conservative:
        def count(sig):
            return block_factor(shifted(sig), 0.0, index="inertia")[2] - offset

        zero, one = jnp.zeros((), dtype), jnp.ones((), dtype)
        i0 = jnp.zeros((), jnp.int32)

        def grow(c):  # lo ← 4 lo until no eigenvalue lies below it; hi keeps the last lo with one
            lo, _, j, _ = c
            lo2 = jnp.where(j == 0, -one, 4 * lo)
            return lo2, lo, j + 1, count(lo2)

        n0 = count(zero) if index is None else jnp.asarray(index, jnp.int32) - offset
        lo, hi, _, _ = jax.lax.while_loop(lambda c: (c[3] > 0) & (c[2] < 40), grow, (zero, zero, i0, n0))

        def bisect(c):
            lo, hi, k = c
            mid = 0.5 * (lo + hi)
            below = count(mid) > 0
            return jnp.where(below, lo, mid), jnp.where(below, mid, hi), k + 1

        sigma, _, _ = jax.lax.while_loop(lambda c: (c[0] < 0) & (c[2] < 4), bisect, (lo, hi, i0))
    else:
        sigma = jnp.zeros((), dtype)
    fac, _ = block_factor(shifted(sigma), 0.0)
    fr = jnp.asarray(mask, dtype)[..., None]

    def orth(Y):
        return jnp.linalg.qr((fr * Y).reshape(n1 * nb, _RITZ))[0].reshape(n1, nb, _RITZ)

    X0 = jnp.asarray(np.random.default_rng(0).standard_normal((n1, nb, _RITZ)), dtype)
    X = jax.lax.fori_loop(0, _RITZ_ITERS[0 if conservative else 1], lambda _, X: orth(block_substitute(fac, X)), orth(X0))
    H = jnp.einsum("nbi,nbj->ij", X, fr * S.matvec(X), precision=jax.lax.Precision.HIGHEST)
    if conservative:
        th, Y = jnp.linalg.eigh(0.5 * (H + H.T))
        lam, y = th[0], Y[:, 0]
    else:
        lam, y = jax.pure_callback(_ritz_eig_host, (jax.ShapeDtypeStruct((), dtype),
                                                    jax.ShapeDtypeStruct((_RITZ,), dtype)), H,
                                   vmap_method="broadcast_all")
    return lam, jnp.einsum("nbi,i->nb", X, y)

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


def raise_if_unconverged(res, what):
    """Raise :class:`StaticSolveError` naming ``what`` when a concrete ``res`` did not converge."""
    c = np.asarray(res.converged) if not isinstance(res.converged, jax.core.Tracer) else None
    if c is not None and not np.all(c):
        lf = np.asarray(res.load_factor).ravel()
        raise StaticSolveError(
            f"{what} did not converge: reached load factor {lf.min():.4g} of the requested level "
            f"(residual {float(np.max(np.asarray(res.residual))):.3g}, {int(np.max(np.asarray(res.iterations)))} "
            "Newton iterations). Try a better initial guess (init=), a smaller first_step, more "
            "max_steps, continuation='arclength' (limit points, sharp turns of the path), or a finer "
            "mesh; pass throw=False to get the partial result.")
