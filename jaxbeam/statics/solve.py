"""The entry points of the static solves: :func:`solve_static` (one equilibrium),
:func:`static_sweep` (a warm-started sequence in one ``lax.scan``) and :func:`arclength_path` (an
equilibrium path). They check the options, pick the layout (:mod:`jaxbeam.statics.layouts`: the
3D Cosserat rod, the planar reduced model, or the Kirchhoff rod of a constrained scene), build the
homotopy between the scene at its start and requested load factors and call the compiled cores of
:mod:`jaxbeam.statics.continuation`."""

from __future__ import annotations

import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float

from .._checks import concrete
from ..integrators.planar import check_planar, embed_planar, planar_angles
from ..model import constraints as K
from ..model.scene import RodState, Scene
from .continuation import make_options, path_core, solve_core, sweep_core
from .homotopy import scaled_scene, shared_leaves, start_configuration
from .layouts import Kirchhoff, layout_of
from .results import StaticPath, StaticResult, raise_if_unconverged

__all__ = ["arclength_path", "solve_static", "static_sweep"]

KIRCHHOFF = Kirchhoff()


def _throw_of(throw, raise_on_failure, what):
    """The failure switch: ``throw``, or the deprecated spelling ``raise_on_failure`` (warns; it
    takes precedence over the default ``throw=True``, and contradicting ``throw=False`` is an
    error)."""
    if raise_on_failure is None:
        return bool(throw)
    warnings.warn(f"{what}: raise_on_failure= is deprecated and will be removed in the next release; "
                  "use throw= (same meaning)", DeprecationWarning, stacklevel=3)
    if not throw and raise_on_failure:
        raise ValueError(f"{what}: throw=False and the deprecated raise_on_failure=True disagree; pass throw= only")
    return bool(raise_on_failure)


def _stability_mode(stability):
    """``(on, dense)`` of the ``stability`` option: True (the O(N) default), False or ``"dense"``."""
    if isinstance(stability, str):
        if stability != "dense":
            raise ValueError(f"stability must be True, False or 'dense'; got {stability!r}")
        return True, True
    if not isinstance(stability, (bool, np.bool_)):
        raise ValueError(f"stability must be True, False or 'dense'; got {stability!r}")
    return bool(stability), False


def _model_layout(scene, model):
    """The layout of a scene and ``model`` ('3d' or 'planar'): :class:`~.layouts.Kirchhoff` for a
    scene with a constraint (``model="3d"``), else ``model``'s; for 'planar' the scene is checked
    to be planar (:func:`~jaxbeam.integrators.planar.check_planar`, which also refuses constrained scenes)."""
    layout = layout_of(model)
    if not isinstance(scene, Scene):
        raise ValueError(f"scene must be a jaxbeam.Scene; got {type(scene).__name__}")
    if layout.name == "planar":
        check_planar(scene)
    elif scene.constraint is not None:
        return KIRCHHOFF
    return layout


def _planar_start(phi, R, L):
    """An in-plane start ``(φ, R)`` re-embedded exactly in the x–z plane; ``ValueError`` naming
    ``init`` if it is out of plane (concrete values only)."""
    y, Ry = concrete(phi[:, 1]), concrete(R[:, 1, :] - jnp.asarray([0.0, 1.0, 0.0], R.dtype))
    Lc = concrete(L)
    if y is not None and Lc is not None and np.max(np.abs(y)) > 1e-9 * float(Lc):
        raise ValueError(f"init: model='planar' needs an initial configuration in the x–z plane; its y "
                         f"positions reach {np.max(np.abs(y)):.3g}")
    if Ry is not None and np.max(np.abs(Ry)) > 1e-9:
        raise ValueError("init: model='planar' needs an initial configuration in the x–z plane; its rotations "
                         f"are not about y (max |R e_y − e_y| = {np.max(np.abs(Ry)):.3g})")
    return embed_planar(phi[:, (0, 2)], planar_angles(R))


def _start_for(layout, scene, init, t):
    phi0, R0 = start_configuration(scene, init, t)
    if layout.name == "planar":
        phi0, R0 = _planar_start(phi0, R0, scene.rod.length)
    if layout.name == "kirchhoff":  # a start off the constraint manifold is refused (concrete values)
        K.check_constraint(scene, RodState(phi0, R0, jnp.zeros_like(phi0), jnp.zeros_like(phi0)), rtol=1e-6)
    return phi0, R0



def solve_static(scene: Scene, init: RodState | StaticResult | None = None, *,
                 load_factor: float | Float[ArrayLike, ""] = 1.0,
                 start_factor: float | Float[ArrayLike, ""] | None = None, t: float | Float[ArrayLike, ""] = 0.0,
                 tol=1e-10,
                 max_iter=15, max_steps=200, first_step=0.25, min_step=1e-4, ls_steps=4, trust_region=1.0,
                 continuation="load", max_step=None, branch="path", imperfection=0.05, stability=True,
                 throw=True, model="3d", raise_on_failure=None) -> StaticResult:
    """Equilibrium of ``scene`` with its external loads (gravity, field, loads) scaled by
    ``load_factor``, by continuation from ``start_factor`` (default 0, or ``load_factor`` when
    ``init`` is given: a warm start) at time ``t`` (for loads with ``scale(t)``).

    ``init``: an initial configuration (:class:`RodState` or a previous :class:`StaticResult`),
    default the rest shape. ``tol``: max-norm of the scaled residual.

    ``continuation="load"`` (default) steps the load factor: ``first_step`` (fraction of the load
    range) first, ×1.5 after easy converged steps, halved after failures, giving up below
    ``min_step`` or after ``max_steps`` tries (``max_step`` caps a step, default 1). A step across
    which the stability index changes is halved down to ``10·min_step`` (this locates critical
    points, ``critical_factor``, and redoes steps that jumped onto an unstable branch).
    ``continuation="arclength"`` follows the equilibrium path by pseudo-arc-length steps (the load
    factor is an unknown; ``max_step`` caps Δs, default 0.1; ``first_step`` is the first step's
    load increment) through limit points and sharp turns until the load crosses the requested
    level, then solves there: use it when the load–displacement path folds (snap-through), where
    load control jumps or fails. Each Newton correction is capped at ``trust_region`` in
    ``max|dφ|/ℓ, max|dθ|`` (rad) and damped by a natural-monotonicity test (``ls_steps``
    halvings); ``max_iter`` corrections per step.

    ``branch="stable"``: if the equilibrium reached is unstable (``stability < 0``, e.g. a straight
    rod in an antiparallel field beyond buckling), the continuation is redone with an imperfection
    along the critical eigenvector of the tangent stiffness (a generalised force of relative size
    ``imperfection``; its sign picks the side) and the imperfection is then removed at the full
    load: the result is the post-buckled branch, ``switched`` True. ``branch="path"`` (default)
    returns the equilibrium continued along the path, stable or not.

    ``model="planar"``: the planar reduced model (:mod:`jaxbeam.integrators.planar`) of an in-plane scene
    (checked by :func:`~jaxbeam.integrators.planar.check_planar`, which raises ``ValueError`` for a non-planar
    or constrained scene): Newton on 3 unknowns per node ``(dx, dz, dθ_y)`` with 3×3 blocks and the
    planar model's forces, instead of 6; the result is the same :class:`StaticResult` of the
    embedded 3D state (the same equilibrium as the 3D solve, to round-off, and the same
    derivatives). Its ``stability``, ``critical_factor`` and ``branch="stable"`` see **in-plane**
    perturbations only: a planar equilibrium can be unstable out of plane (lateral–torsional
    buckling, a rod in an antiparallel field); the 3D solve or :func:`natural_modes` tells.
    ``init`` must then be in the x–z plane.

    ``stability``: ``True`` (default) fills ``stability`` with the smallest eigenvalue of the
    tangent stiffness by shift-invert subspace iteration on its block-tridiagonal factorisation,
    in O(N): a few block solves after the continuation (and, for an unstable equilibrium, a few
    factorisations that place the shift below the most negative eigenvalue), about the cost of a
    few Newton passes. It adds of the order of a tenth to a fifth to a small, quick solve
    (N ≈ 16, a vmapped sweep) and less to larger ones; ``False`` saves that in a loop that needs
    only the equilibrium. It sees the eigenvalues nearest zero (for non-conservative loads, the
    smallest real part among them). ``"dense"``: a dense eigendecomposition of the whole tangent
    stiffness (every eigenvalue; O(N³): tens of seconds at N = 200 for non-conservative loads,
    whose eigenvalues are computed on the host); ``False``: not computed (NaN). Whatever
    ``stability`` says, the stability index behind ``critical_factor`` and the load-step control
    is computed (it is the negative-pivot count of the factorisation each Newton pass makes
    anyway), and ``branch="stable"`` computes the critical mode it needs. ``benchmarks/statics_stability.py`` measures ``True`` against
    ``False``.

    ``throw`` (default True): raise :class:`StaticSolveError` if the solve does not reach the
    requested load; ``throw=False`` returns the partial result (read ``converged``,
    ``load_factor``, ``residual``). ``raise_on_failure=`` is the deprecated spelling of ``throw=``
    (it still works, with a ``DeprecationWarning``).

    Damping and drag are ignored. Differentiable (IFT) w.r.t. every floating-point leaf of
    ``scene`` and ``load_factor``. Jittable and vmappable with ``throw=False``. Every numerical
    option is traced: one compilation per scene structure and size serves all of them
    (``stability="dense"`` compiles its own program)."""
    throw = _throw_of(throw, raise_on_failure, "solve_static")
    on, dense = _stability_mode(stability)
    layout = _model_layout(scene, model)
    phi0, R0 = _start_for(layout, scene, init, t)
    if start_factor is None:
        start_factor = 0.0 if init is None else load_factor
    dtype = scene.rod.dtype
    lf = jnp.asarray(load_factor, dtype)
    sf = jnp.asarray(start_factor, dtype)
    A, B = scaled_scene(scene, sf), scaled_scene(scene, lf)
    dA, static = eqx.partition(A, eqx.is_inexact_array)
    dB, _ = eqx.partition(B, eqx.is_inexact_array)
    if max_step is None:
        max_step = 0.1 if continuation == "arclength" else 1.0
    opts = make_options(dtype, tol=tol, first_step=first_step, min_step=min_step, max_step=max_step, trust=trust_region,
                 imperfection=imperfection, max_iter=max_iter, max_steps=max_steps, ls_steps=ls_steps,
                 continuation=continuation, branch=branch, stability=on)
    res = solve_core(static, dA, dB, jnp.stack([sf, lf]), phi0, R0, jnp.asarray(t, dtype), opts, layout, dense,
                     shared_leaves(dA, dB))
    if throw:
        raise_if_unconverged(res, "solve_static")
    return res


def _refuse_moving_ends(dyn):
    """A sweep continues each equilibrium from the last with the ends held where the first scene
    puts them: a held position or rotation that changes along the sweep is refused by name (it
    would be ignored)."""
    for end in ("left", "right"):
        bc = getattr(dyn, end, None)
        for part in ("position", "rotation"):
            x = concrete(getattr(bc, part, None)) if bc is not None else None
            if x is not None and x.ndim >= 1 and x.shape[0] > 1 and not np.allclose(x, x[:1]):
                raise ValueError(f"static_sweep: scenes.{end}.{part} changes along the sweep; the sweep holds "
                                 "the ends where the first scene puts them. Solve each scene with solve_static "
                                 "(warm-started by init=) or vmap solve_static over the scenes")


def static_sweep(scenes: Scene, init: RodState | StaticResult | None = None, *,
                 load_factors: Float[ArrayLike, " K"] | None = None, t=0.0, tol=1e-10, max_iter=15,
                 max_steps=100, first_step=1.0, min_step=1e-4, ls_steps=4, trust_region=1.0,
                 continuation="load", max_step=None, branch="path", imperfection=0.05, stability=True,
                 throw=True, model="3d", raise_on_failure=None) -> StaticResult:
    """Quasi-static sweep in one compiled ``lax.scan``: warm-started equilibria of a sequence.

    Either ``scenes`` is one scene and ``load_factors`` (K,) the load levels, or ``scenes`` is a
    scene whose floating-point leaves carry a leading axis K (e.g. ``jax.vmap`` of a scene
    constructor over field values). Each equilibrium continues from the previous one (a homotopy
    that interpolates the scenes' leaves; the first from the rest state with zero load, or from
    ``init`` at the first level). Options as :func:`solve_static` (``model="planar"``: the planar
    reduced model, every scene checked planar; ``throw``, ``stability`` as there). Returns a
    :class:`StaticResult` with a leading axis K."""
    throw = _throw_of(throw, raise_on_failure, "static_sweep")
    on, dense = _stability_mode(stability)
    if load_factors is not None:
        layout = _model_layout(scenes, model)
        lfs = jnp.asarray(load_factors, scenes.rod.dtype)
        if lfs.ndim != 1 or lfs.shape[0] < 1:
            raise ValueError(f"load_factors must be a non-empty 1-D sequence; got shape {lfs.shape}")
        base_scene = scenes
        stacked = jax.vmap(lambda s: eqx.partition(scaled_scene(base_scene, s), eqx.is_inexact_array)[0])(lfs)
        _, static = eqx.partition(scaled_scene(base_scene, 0.0), eqx.is_inexact_array)
        A0 = eqx.partition(scaled_scene(base_scene, 0.0 if init is None else lfs[0]), eqx.is_inexact_array)[0]
        lf0 = jnp.asarray(0.0 if init is None else lfs[0], lfs.dtype)
    else:
        dyn, static0 = eqx.partition(scenes, eqx.is_inexact_array)
        leaves = jax.tree.leaves(dyn)
        if not leaves or any(x.ndim < 1 or x.shape[0] != leaves[0].shape[0] for x in leaves):
            raise ValueError("scenes must carry a common leading axis K on every floating-point leaf "
                             "(or pass one scene and load_factors=)")
        K = leaves[0].shape[0]
        _refuse_moving_ends(dyn)
        lfs = jnp.ones((K,), leaves[0].dtype)
        s0 = eqx.combine(jax.tree.map(lambda x: x[0], dyn), static0)
        layout = _model_layout(s0, model)
        if layout.name == "planar":
            for k in range(K):
                _model_layout(eqx.combine(jax.tree.map(lambda x: x[k], dyn), static0), model)
        stacked = jax.vmap(lambda d: eqx.partition(scaled_scene(eqx.combine(d, static0), 1.0), eqx.is_inexact_array)[0])(dyn)
        _, static = eqx.partition(scaled_scene(s0, 1.0), eqx.is_inexact_array)
        base_scene = s0
        A0 = eqx.partition(scaled_scene(s0, 0.0 if init is None else 1.0), eqx.is_inexact_array)[0]
        lf0 = jnp.asarray(0.0 if init is None else 1.0, lfs.dtype)
    phi0, R0 = _start_for(layout, base_scene, init, t)
    dtype = base_scene.rod.dtype
    if max_step is None:
        max_step = 0.1 if continuation == "arclength" else 1.0
    opts = make_options(dtype, tol=tol, first_step=first_step, min_step=min_step, max_step=max_step, trust=trust_region,
                 imperfection=imperfection, max_iter=max_iter, max_steps=max_steps, ls_steps=ls_steps,
                 continuation=continuation, branch=branch, stability=on)
    res = sweep_core(static, A0, lf0, stacked, lfs, phi0, R0, jnp.asarray(t, dtype), opts, layout, dense)
    if throw:
        raise_if_unconverged(res, "static_sweep")
    return res



def arclength_path(scene: Scene, init: RodState | StaticResult | None = None, *, load_max=1.0, load_min=-np.inf, max_points=100, first_step=0.05,
                   max_step=0.1, min_step=1e-6, t=0.0, tol=1e-10, max_iter=15, ls_steps=4, trust_region=1.0,
                   max_steps=None, model="3d") -> StaticPath:
    """The equilibrium path of ``scene`` under its loads scaled by a load factor λ, by
    pseudo-arc-length continuation (Riks/Crisfield: λ is an unknown, the bordered system is solved
    with two block-tridiagonal solves per iteration, O(N)), from the rest state (or ``init``, an
    equilibrium at λ = 0) in the direction of increasing λ, through limit points, until λ leaves
    ``[load_min, load_max]`` or ``max_points`` points are recorded — in one compiled
    ``lax.while_loop``.

    The arc length is dimensionless: RMS over nodes of the increments (positions in ℓ, rotations in
    rad) and the load factor. ``first_step``: the first step's load increment; ``max_step``: the
    largest Δs; steps grow ×1.5 after easy steps and halve after failures (the path fails below
    ``min_step`` or after ``max_steps`` tries, default 4·``max_points``); a step across which the
    stability index changes is halved down to ``10·min_step``, so bifurcation and limit points are
    located to that arc length (and the step size is restored after them). Returns a
    :class:`StaticPath`: locate limit points by the sign changes of ``load_rate`` and bifurcation
    and limit points by the changes of ``index``. Not differentiable (use :func:`solve_static` at a
    point of the path, with ``init=``, for derivatives). ``model="planar"``: the planar reduced
    model, as :func:`solve_static` (its ``index`` counts in-plane modes only)."""
    layout = _model_layout(scene, model)
    K = int(max_points)
    if K < 2:
        raise ValueError(f"max_points must be ≥ 2; got {max_points}")
    if not float(load_max) > 0:
        raise ValueError(f"load_max must be positive; got {load_max}")
    if not float(load_min) < float(load_max):
        raise ValueError(f"load_min must be below load_max; got {load_min}")
    dtype = scene.rod.dtype
    phi0, R0 = _start_for(layout, scene, init, t)
    A, B = scaled_scene(scene, 0.0), scaled_scene(scene, 1.0)
    dA, static = eqx.partition(A, eqx.is_inexact_array)
    dB, _ = eqx.partition(B, eqx.is_inexact_array)
    opts = make_options(dtype, tol=tol, first_step=first_step, min_step=min_step, max_step=max_step, trust=trust_region,
                 imperfection=0.0, max_iter=max_iter, max_steps=4 * K if max_steps is None else max_steps,
                 ls_steps=ls_steps, continuation="arclength")
    return path_core(static, dA, dB, phi0, R0, jnp.asarray(t, dtype), opts, jnp.asarray(load_min, dtype),
                     jnp.asarray(load_max, dtype), K, layout, shared_leaves(dA, dB))
