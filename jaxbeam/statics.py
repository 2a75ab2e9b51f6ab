"""Static equilibria: Newton on (R³ × SO(3))^(N+1) with load or arc-length continuation, branch
switching, stability and modes.

**Residual.** The unknowns are increments ``(dφ_j, dθ_j)`` (N+1, 6) about a configuration,
retracted as ``φ + dφ``, ``R exp(hat(dθ))``. The residual is the negative nodal force/torque
balance of :func:`jaxbeam.applied_forces` (elastic, gravity, field, every load — follower loads and
3D end moments included, so it is a residual, not a minimisation, and its Jacobian is not
symmetric); constrained rows are the increments themselves. Force rows are scaled by ``ℓ²/EI`` and
torque rows by ``ℓ/EI`` (``EI`` the largest bending stiffness), so the tolerance is dimensionless
and the Jacobian on the dimensionless unknowns ``z = (dφ/ℓ, dθ)`` is the dimensionless tangent
stiffness.

**Homotopy.** Large loads are reached by continuation in a parameter ``λ ∈ [0, 1]`` that
interpolates every floating-point leaf between two scenes (the scene with its loads scaled by the
start and the requested load factor, or two scenes of a sweep). :func:`_continuation` is one
``lax.while_loop`` whose every pass evaluates the residual, its block-tridiagonal Jacobian and
``∂r/∂λ`` with a single linearisation (coloured JVPs plus one seed for ``λ``), factors the Jacobian
once (O(N) block LU) and solves for two right-hand sides: the Newton correction ``a = −J⁻¹r`` and
the tangent ``b = −J⁻¹ ∂r/∂λ``. The pass then does one of: a position relaxation after a predictor
(rotations held: removes the stiff stretch/shear residual the predictor leaves, which otherwise
costs several damped Newton iterations), a Newton correction (full steps capped by a trust region
on ``max|z|``, damped by a natural-monotonicity test on successive corrections: a residual-norm line
search stalls on stiff rods, whose stretch rows dominate any residual norm), or the acceptance of a
converged point followed by the next predictor. Two ways of stepping share that loop:

* *load control*: ``λ`` is prescribed per step; tangent predictor ``Δλ·b``; steps grow ×1.5 after
  easy steps and halve after failures;
* *pseudo-arc-length* (Riks/Crisfield): ``λ`` is an unknown and each step adds the constraint
  ``⟨t_z, Δz⟩ + t_λ Δλ = Δs`` with the unit tangent ``t`` of the last point (``⟨·,·⟩`` the mean over
  nodes). The bordered system ``[J ∂r/∂λ; t_zᵀ t_λ]`` is solved by bordering with the two
  block-tridiagonal solves above (``dλ = −(g + ⟨t_z, a⟩)/(⟨t_z, b⟩ + t_λ)``, ``dz = a + dλ b``), so
  the path goes through limit points (folds) where ``J`` is singular and load control jumps.

A converged point whose distance from its predictor exceeds the predictor step (and 0.25 in ``z``)
is rejected as a branch jump and the step halved. Every factorisation also yields a *stability
index*: for conservative loads the number of negative eigenvalues of the tangent stiffness (block
elimination is a congruence, so by Haynsworth's inertia additivity it is the sum over the 6×6
Schur complements; it sees two eigenvalues crossing together, as the in- and out-of-plane modes
of a round rod do), otherwise the sign of ``det J``. A step across which the index changes is
halved until it is shorter than ``10·min_step``: this locates critical points (bifurcations,
limit points; the first is reported as ``critical_factor``) and redoes steps that jumped past an
imperfect bifurcation onto the unstable branch, which a predictor–corrector alone does not notice.
Constrained increments do not enter the configuration, so the Jacobian has no coupling between
free rows and constrained columns and its free block is the tangent stiffness itself.

**Branch switching.** Newton happily converges to unstable equilibria (a rod in an antiparallel
field stays straight). With ``branch="stable"``, a converged equilibrium with negative stability
is left along its critical mode: the continuation is rerun from the start with an imperfection —
a generalised force ``η·w_j·v_j`` along the critical eigenvector ``v`` of the tangent stiffness
(``w_j`` the nodal Voronoi weights over ℓ) — which selects the branch bending along ``v``, then
the imperfection is removed by continuation in ``η`` at the full load. All passes run in one
compiled loop (a ``lax.scan`` over the three phases).

**Planar model.** ``model="planar"`` solves an in-plane scene (:func:`jaxbeam.planar.check_planar`)
with the planar reduced model: 3 unknowns per node ``(dx, dz, dθ_y)``, retracted as
``φ + (dx, 0, dz)``, ``R exp(dθ_y e_y)``, and the residual of :func:`jaxbeam.planar.planar_forces`
(the gradient of the planar potential plus the projected loads, scaled as above), so the
Jacobian has 3×3 blocks and ``3·min(N+1, 3)`` coloured JVPs. The machinery below is generic in
a static *layout* (:class:`_Layout`: block size, number of position components, retraction, free
mask, z weights, scaled residual); the base configuration is the embedded 3D ``(φ, R)`` for both,
so results, paths and derivatives have the same form. Its stability index and ``stability``
see in-plane perturbations only.

**Derivatives.** The result is attached to the scene by the implicit function theorem at the
reached parameter (:func:`_implicit`, using the loop's last Jacobian), never through the
iterations. A dead end moment's body torque ``R_Nᵀ M`` is exact for any rotation; continuation
carries the configuration through turns beyond π so the unwrapped rotation Σ log λ_j is the one
reached.

**Stability.** The index comes free with each factorisation (above). The ``stability`` value, the
smallest eigenvalue of the tangent stiffness, and the critical mode are computed in O(N) by
shift-invert subspace iteration with the block LU (:func:`_stability_iterative`; the shift is
placed below the most negative eigenvalue by the inertia of shifted factorisations), or on request
by a dense eigendecomposition (``stability="dense"``). :func:`natural_modes` uses a dense ``eigh``
(fine for N ≲ 200).
"""

from __future__ import annotations

import functools
import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._checks import concrete
from .blocktri import (
    BlockTridiagonal,
    assemble_block_tridiagonal,
    block_factor,
    block_substitute,
    block_tridiagonal_solve,
)
from .energy import applied_forces, internal_forces
from .lie import exp_so3
from .scene import RodState, Scene
from .statics_base import (
    StaticPath,
    StaticResult,
    StaticSolveError,
    conservative_loads,
    lowest_mode,
    raise_if_unconverged,
    scaled_scene,
    start_configuration,
)
from .xla_options import filter_jit

__all__ = [
    "StaticResult",
    "StaticPath",
    "StaticSolveError",
    "solve_static",
    "static_sweep",
    "arclength_path",
    "tangent_stiffness",
    "Modes",
    "natural_modes",
]


def _check_scene(scene, what):
    if not isinstance(scene, Scene):
        raise ValueError(f"scene must be a jaxbeam.Scene; got {type(scene).__name__}")
    if getattr(scene, "constraint", None) is not None:
        raise ValueError(f"scene.constraint: {what} does not support constrained (inextensible) scenes yet")


# --------------------------------------------------------------------------- residual builder
def _retract(base, delta):
    phi, R = base
    return phi + delta[:, :3], R @ jax.vmap(exp_so3)(delta[:, 3:])


def _scales(rod):
    L = jax.lax.stop_gradient(rod.length)
    EI = jax.lax.stop_gradient(jnp.max(rod.K[:, 1:]))
    return L, EI


def _free6(scene):
    pf, rf = scene.position_free(), scene.rotation_free()
    return np.concatenate([np.repeat(pf[:, None], 3, 1), np.repeat(rf[:, None], 3, 1)], 1)


def _raw_residual(scene, phi, R, t):
    """Unscaled (−f, −τ) with constrained rows zeroed."""
    f, tau = applied_forces(scene, phi, R, t)
    pf = jnp.asarray(scene.position_free())[:, None]
    rf = jnp.asarray(scene.rotation_free())[:, None]
    return jnp.where(pf, -f, 0.0), jnp.where(rf, -tau, 0.0)


def _zscale(rod, dtype):
    """Weights taking an increment (dφ, dθ) to the dimensionless z = (dφ/ℓ, dθ)."""
    L = jax.lax.stop_gradient(rod.length)
    return jnp.concatenate([jnp.full((3,), 1.0, dtype) / L, jnp.ones((3,), dtype)])


class _Layout:
    """The unknowns of a static problem (a static, hashable description shared by the
    continuation, Jacobian, LU, IFT and stability machinery): ``b`` unknowns per node, the first
    ``npos`` of them positions, the rest rotations. The base configuration is always the 3D
    ``(φ, R)``. Subclasses give the retraction ``base + δ → base``, the free mask ``(N+1, b)``, the
    weights to the dimensionless ``z`` and the scaled residual at a configuration."""

    name = ""
    b = 0
    npos = 0

    def __repr__(self):
        return f"_Layout({self.name!r})"


class _Layout3D(_Layout):
    """The full model: ``(dφ, dθ)`` per node, retraction ``φ + dφ, R exp(hat(dθ))``."""

    name, b, npos = "3d", 6, 3

    def retract(self, base, delta):
        return _retract(base, delta)

    def free(self, scene):
        return _free6(scene)

    def zscale(self, rod, dtype):
        return _zscale(rod, dtype)

    def residual(self, scene, base, delta, free, t):
        """Scaled residual (−f ℓ²/EI, −τ ℓ/EI) at the base retracted by the free increments."""
        phi, R = _retract(base, jnp.where(free, delta, 0.0))
        L, EI = _scales(scene.rod)
        f, tau = applied_forces(scene, phi, R, t)
        return jnp.concatenate([-f * (L * L / EI), -tau * (L / EI)], -1)


class _LayoutPlanar(_Layout):
    """The planar reduced model (:mod:`jaxbeam.planar`): ``(dx, dz, dθ_y)`` per node on an in-plane
    base, retraction ``φ + (dx, 0, dz), R exp(dθ_y e_y)``; the residual is the planar model's
    (:func:`~jaxbeam.planar.planar_forces`: gradient of the planar potential plus projected loads)."""

    name, b, npos = "planar", 3, 2

    def retract(self, base, delta):
        phi, R = base
        dphi = jnp.stack([delta[:, 0], jnp.zeros_like(delta[:, 0]), delta[:, 1]], -1)
        return phi + dphi, R @ _planar_mod()._rot_y(delta[:, 2])

    def free(self, scene):
        pf, rf = scene.position_free(), scene.rotation_free()
        return np.stack([pf, pf, rf], 1)

    def zscale(self, rod, dtype):
        L = jax.lax.stop_gradient(rod.length)
        return jnp.concatenate([jnp.full((2,), 1.0, dtype) / L, jnp.ones((1,), dtype)])

    def residual(self, scene, base, delta, free, t):
        """Scaled residual (−f_xz ℓ²/EI, −τ_y ℓ/EI) of the planar model at ``base + δ``."""
        pl = _planar_mod()
        phi, R = base
        d = jnp.where(free, delta, 0.0)
        xz = phi[:, (0, 2)] + d[:, :2]
        theta = pl.planar_angles(R) + d[:, 2]
        L, EI = _scales(scene.rod)
        f, tau = pl.planar_forces(scene, xz, theta, t)
        return jnp.concatenate([-f * (L * L / EI), -tau[:, None] * (L / EI)], -1)


def _planar_mod():
    from . import planar

    return planar


_LAYOUTS = {"3d": _Layout3D(), "planar": _LayoutPlanar()}


def _layout_of(model):
    if not isinstance(model, str) or model not in _LAYOUTS:
        raise ValueError(f"model must be '3d' or 'planar'; got {model!r}")
    return _LAYOUTS[model]


def _make_residual(static, t, layout=_LAYOUTS["3d"]):
    """``residual(delta, base, args)`` of the homotopy, ``args = (pA, pB, lam)`` with
    ``pX = (scene leaves, imperfection (N+1, b))`` interpolated linearly in ``lam``; and
    ``scene_of(args)``. The imperfection is a generalised force in scaled residual units.
    ``layout``: the unknowns (:class:`_Layout`)."""

    def interp(args):
        pA, pB, lam = args
        return jax.tree.map(lambda a, b: (1 - lam) * a + lam * b, pA, pB)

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


def _tol(tol, rod):
    """Tolerance on the scaled residual, never below its round-off floor ~ eps·(EA ℓ²/EI)·(ℓ/h).
    Computed in the graph (from stop-gradient rod values), so it also holds when the rod's
    stiffnesses are traced (differentiating with respect to them)."""
    sg = jax.lax.stop_gradient
    L, EA, EI, h = (sg(jnp.asarray(x)) for x in (rod.length, rod.C, rod.K[:, 1:], rod.h))
    floor = 10 * jnp.finfo(h.dtype).eps * jnp.max(EA) * L**2 / jnp.max(EI) * L / jnp.min(h)
    return jnp.maximum(jnp.asarray(tol, h.dtype), floor)


# --------------------------------------------------------------------------- linear algebra
def _jacobian(fn, x, lam):
    """``(r, J, r_λ)`` of ``fn(x, lam)`` (x (n, b), nearest-neighbour coupled) from one
    linearisation: the block-tridiagonal ``J = ∂r/∂x`` by ``min(n, 3)·b`` coloured JVPs (as
    :func:`~jaxbeam.blocktri.assemble_block_tridiagonal`) and ``∂r/∂λ`` by one more seed."""
    n, b = x.shape
    ncol = min(n, 3)
    node_in_color = np.arange(n)[None, :] % 3 == np.arange(ncol)[:, None]
    seeds = node_in_color[:, None, :, None] & np.eye(b, dtype=bool)[None, :, None, :]
    seeds = np.concatenate([seeds.reshape(ncol * b, n, b), np.zeros((1, n, b), bool)])
    lseeds = np.zeros(ncol * b + 1)
    lseeds[-1] = 1.0
    y, lin = jax.linearize(fn, x, lam)
    cols = jax.vmap(lin)(jnp.asarray(seeds, x.dtype), jnp.asarray(lseeds, x.dtype))
    rl = cols[-1]
    cols = cols[:-1].reshape(ncol, b, n, b)

    def gather(colors, rows):
        return jnp.swapaxes(cols[colors, :, rows, :], -1, -2)

    i = np.arange(n)
    J = BlockTridiagonal(lower=gather((i[1:] - 1) % 3, i[1:]), diag=gather(i % 3, i),
                         upper=gather((i[:-1] + 1) % 3, i[:-1]))
    return y, J, rl


def _positions_only(J, npos=3):
    """``J`` with the rotation rows and columns (all but the first ``npos`` of a block) replaced
    by the identity (the position sub-problem at fixed rotations)."""
    b = J.block_size
    keep = np.zeros((b, b), bool)
    keep[:npos, :npos] = True
    rot = np.zeros((b, b))
    rot[npos:, npos:] = np.eye(b - npos)
    rot = jnp.asarray(rot, J.dtype)
    return BlockTridiagonal(lower=jnp.where(keep, J.lower, 0.0), diag=jnp.where(keep, J.diag, rot),
                            upper=jnp.where(keep, J.upper, 0.0))


# --------------------------------------------------------------------------- continuation
class _Opts(eqx.Module):
    """Numerical options and mode flags, all traced: changing them does not recompile."""

    tol: jax.Array
    first_step: jax.Array
    min_step: jax.Array
    max_step: jax.Array  # arc-length: largest Δs; load control: largest Δλ
    trust: jax.Array  # largest max|z| of one Newton correction
    imperfection: jax.Array
    max_iter: jax.Array
    max_steps: jax.Array
    ls_steps: jax.Array
    arclength: jax.Array  # bool
    switch: jax.Array  # bool: branch="stable"
    stability: jax.Array  # bool


def _opts(dtype, *, tol, first_step, min_step, max_step, trust, imperfection, max_iter, max_steps, ls_steps,
          continuation="load", branch="path", stability=True):
    for name, v in (("tol", tol), ("first_step", first_step), ("min_step", min_step), ("max_step", max_step),
                    ("trust_region", trust)):
        if not (isinstance(v, jax.core.Tracer) or float(v) > 0):
            raise ValueError(f"{name} must be positive; got {v}")
    for name, v in (("max_iter", max_iter), ("max_steps", max_steps)):
        if int(v) < 1:
            raise ValueError(f"{name} must be ≥ 1; got {v}")
    if int(ls_steps) < 0:
        raise ValueError(f"ls_steps must be ≥ 0; got {ls_steps}")
    if continuation not in ("load", "arclength"):
        raise ValueError(f"continuation must be 'load' or 'arclength'; got {continuation!r}")
    if branch not in ("path", "stable"):
        raise ValueError(f"branch must be 'path' or 'stable'; got {branch!r}")
    f = lambda v: jnp.asarray(v, dtype)
    i = lambda v: jnp.asarray(int(v), jnp.int32)
    b = lambda v: jnp.asarray(bool(v))
    return _Opts(f(tol), f(first_step), f(min_step), f(max_step), f(trust), f(imperfection), i(max_iter),
                 i(max_steps), i(ls_steps), b(continuation == "arclength"), b(branch == "stable"), b(stability))


def _where(c, a, b):
    return jax.tree.map(lambda x, y: jnp.where(c, x, y), a, b)


def _continuation(residual, base0, args0, lam0, target, tol, opts, zw, *, symmetric, record=1,
                  bounds=(-np.inf, np.inf), active=True, arclength=None, layout=_LAYOUTS["3d"]):
    """Path following in the homotopy ``residual(delta, base, (pA, pB, lam))`` from ``base0``, an
    equilibrium (or a guess, corrected first) at ``lam0``. One ``lax.while_loop``; every pass
    evaluates ``(r, J, ∂r/∂λ)`` once and solves ``J [a b] = −[r ∂r/∂λ]`` with one block LU.

    Load control (``opts.arclength`` False): steps in ``λ`` to ``target``. Arc-length: steps
    ``Δs`` along the path; with ``record == 1`` until ``λ`` crosses ``target``, then a
    load-controlled solve at ``target``; with ``record = K > 1`` (arc-length only), K recorded
    points or until ``λ`` leaves ``bounds``. ``arclength`` (traced bool) overrides the option.
    ``symmetric``: the problem is conservative (the stability index is then the inertia).
    ``layout``: the unknowns (``b`` per node; ``zw`` (b,) their weights). Returns a dict: ``base``,
    ``lam``, ``J`` and its stability ``index`` (at ``base``),
    ``res``, ``ok``, counters, ``crit`` and the recorded ``path``; on failure the last accepted
    point."""
    pA, pB = args0
    phi0, R0 = base0
    dtype = phi0.dtype
    n1 = phi0.shape[0]
    nb = layout.b
    retract = layout.retract
    d0 = jnp.zeros((n1, nb), dtype)
    one = jnp.ones((), dtype)
    tiny = jnp.finfo(dtype).tiny
    zw = jnp.broadcast_to(zw, (n1, nb))
    colscale = 1.0 / zw[0]  # J's columns times these: the dimensionless stiffness ∂r/∂z
    posmask = jnp.asarray(np.tile(np.arange(nb) < layout.npos, (n1, 1)))
    lam0 = jnp.asarray(lam0, dtype)
    target = jnp.asarray(target, dtype)
    lo, hi = (jnp.asarray(b, dtype) for b in bounds)
    arc = jnp.asarray(True) if record > 1 else (opts.arclength if arclength is None else arclength)
    max_evals = opts.max_steps * (opts.max_iter + opts.ls_steps + 2) + opts.max_iter + 1
    K = int(record)
    T, F = jnp.asarray(True), jnp.asarray(False)
    i0 = jnp.asarray(0, jnp.int32)

    def inner(x, y):  # ⟨x, y⟩ of increments in z units, mean over nodes
        return jnp.sum((x * zw) * (y * zw)) / n1

    def zmax(x):
        return jnp.max(jnp.abs(x * zw))

    eye = jnp.broadcast_to(jnp.eye(nb, dtype=dtype), (n1, nb, nb))
    J0 = BlockTridiagonal(jnp.zeros((n1 - 1, nb, nb), dtype), eye, jnp.zeros((n1 - 1, nb, nb), dtype))
    path0 = dict(lam=jnp.full((K,), jnp.nan, dtype), phi=jnp.broadcast_to(phi0, (K,) + phi0.shape),
                 R=jnp.broadcast_to(R0, (K,) + R0.shape), s=jnp.zeros((K,), dtype), rate=jnp.zeros((K,), dtype),
                 index=jnp.zeros((K,), jnp.int32), it=jnp.zeros((K,), jnp.int32), count=i0)
    c0 = dict(
        # current iterate; its accumulated increment from the step start and the predictor part
        base=base0, lam=lam0, xacc=d0, pred=d0,
        # last accepted point: configuration, λ, tangent du/dλ, orientation, |(b, 1)|, Jacobian, index
        start=base0, lam_s=lam0, b_s=d0, tdir=one, tnorm=one, J_s=J0, res_s=jnp.asarray(jnp.inf, dtype),
        index_s=i0,
        step=opts.first_step, flip_step=0 * one, fixed=T, goal=lam0, relax=F,
        # backtracking memory
        prev_base=base0, prev_lam=lam0, prev_xacc=d0, prev_dx=d0, prev_dl=0 * one,
        prev_n=jnp.asarray(jnp.inf, dtype), prev_res=jnp.asarray(jnp.inf, dtype), has_prev=F, a=one, ls=i0, k=i0,
        # counters and reports
        evals=i0, evals_s=i0, accepted=jnp.asarray(-1, jnp.int32), tries=i0, sarc=0 * one,
        done=~jnp.asarray(active), failed=F, index0=i0, crit=jnp.asarray(jnp.nan, dtype), path=path0,
    )

    def predict(c, base_p, lam_p, b, tdir, tnorm, step, fixed, goal):
        """Tangent predictor from the accepted point ``(base_p, lam_p)``, capped in size by the
        trust region (an arc-length step is shortened with it)."""
        dlp = jnp.where(fixed, goal - lam_p, step * tdir / tnorm)
        dxp = dlp * b
        s = jnp.minimum(one, opts.trust / jnp.maximum(zmax(dxp), tiny))
        dxp = dxp * s
        dlp = jnp.where(fixed, dlp, dlp * s)
        step = jnp.where(fixed, step, step * s)
        return {**c, "start": base_p, "lam_s": lam_p, "b_s": b, "tdir": tdir, "tnorm": tnorm, "step": step,
                "fixed": fixed, "goal": goal, "base": retract(base_p, dxp), "lam": lam_p + dlp, "xacc": dxp,
                "pred": dxp, "relax": T, "has_prev": F, "k": i0, "ls": i0, "a": one}

    def toward(lam_p, step):
        return jnp.where(target >= lam_p, jnp.minimum(lam_p + step, target), jnp.maximum(lam_p - step, target))

    def body(c):
        base, lam = c["base"], c["lam"]
        r, J, rl = _jacobian(lambda d, l: residual(d, base, (pA, pB, l)), d0, lam)
        M = _where(c["relax"], _positions_only(J, layout.npos), J)
        f, lin_ok, index = block_factor(M, 0.0, index="inertia" if symmetric else "det_sign", colscale=colscale)
        sol = block_substitute(f, jnp.stack([jnp.where(c["relax"], -r * posmask, -r), -rl], -1))
        a_, b_ = sol[..., 0], sol[..., 1]
        finite = jnp.all(jnp.isfinite(sol)) & jnp.all(jnp.isfinite(r)) & lin_ok
        res = jnp.max(jnp.abs(r))
        # bordering with the arc-length constraint g = ⟨t_z, x⟩ + t_λ (λ − λ_s) − Δs = 0
        tz, tl = c["tdir"] * c["b_s"] / c["tnorm"], c["tdir"] / c["tnorm"]
        g = inner(tz, c["xacc"]) + tl * (lam - c["lam_s"]) - c["step"]
        dl = jnp.where(c["fixed"], 0.0, -(g + inner(tz, a_)) / (inner(tz, b_) + tl))
        dx = a_ + dl * b_
        nrm = jnp.sqrt(inner(dx, dx) + dl * dl)
        # converged: residual within tolerance after at least one Newton correction from the
        # predictor (a predictor can pass a round-off-limited tolerance, e.g. in float32, while the
        # soft modes are still off), and at the final load a last correction below √eps (ℓ, rad)
        final = c["fixed"] & (lam == target) & (K == 1)
        small = zmax(c["a"] * c["prev_dx"]) <= jnp.sqrt(jnp.finfo(dtype).eps)
        conv = finite & (res <= tol) & ~c["relax"] & (c["k"] >= 1) & (~final | small)
        c = {**c, "evals": c["evals"] + 1}

        def do_relax(c):  # positions relaxed at fixed rotations after a predictor
            return {**c, "base": retract(base, a_ * posmask), "xacc": c["xacc"] + a_ * posmask, "relax": F}

        def do_backtrack(c):  # the last correction did not shrink the next one: halve it
            a = 0.5 * c["a"]
            return {**c, "base": retract(c["prev_base"], a * c["prev_dx"]), "lam": c["prev_lam"] + a * c["prev_dl"],
                    "xacc": c["prev_xacc"] + a * c["prev_dx"], "a": a, "ls": c["ls"] + 1}

        def do_newton(c):  # full step within the trust region
            a = jnp.minimum(one, opts.trust / jnp.maximum(zmax(dx), tiny))
            return {**c, "prev_base": base, "prev_lam": lam, "prev_xacc": c["xacc"], "prev_dx": dx, "prev_dl": dl,
                    "prev_n": nrm, "prev_res": res, "has_prev": T, "a": a, "ls": i0, "k": c["k"] + 1,
                    "base": retract(base, a * dx), "lam": lam + a * dl, "xacc": c["xacc"] + a * dx}

        def do_fail(c):  # halve the step and predict again from the last accepted point
            load = c["fixed"] & ~arc  # a failed target solve of an arc-length run steps on by arc length
            tried = jnp.where(load, jnp.abs(c["goal"] - c["lam_s"]), c["step"])
            step = 0.5 * jnp.minimum(c["step"], tried)
            dead = (c["accepted"] < 0) | (step < opts.min_step) | (c["tries"] + 1 >= opts.max_steps)
            cn = predict(c, c["start"], c["lam_s"], c["b_s"], c["tdir"], c["tnorm"], step, load,
                         toward(c["lam_s"], step))
            # a step halved only to locate a change of the stability index resumes its size after
            cn = {**cn, "tries": c["tries"] + 1,
                  "flip_step": jnp.where(flip & conv, jnp.maximum(c["flip_step"], c["step"]), c["flip_step"])}
            return _where(dead, {**c, "done": T, "failed": T}, cn)

        def do_accept(c):
            first = c["accepted"] < 0
            index0 = jnp.where(first, index, c["index0"])
            crit = jnp.where(jnp.isnan(c["crit"]) & (index != index0), lam, c["crit"])
            bn = jnp.sqrt(inner(b_, b_) + 1.0)
            # orientation: keep the direction of travel (first step: towards the target)
            dot = (inner(b_, c["b_s"]) + 1.0) * c["tdir"] / (bn * c["tnorm"])
            tdir = jnp.where(first, jnp.where(target >= lam0, one, -one), jnp.where(dot >= 0, one, -one))
            ds = jnp.sqrt(inner(c["xacc"], c["xacc"]) + (lam - c["lam_s"]) ** 2)
            sarc = c["sarc"] + jnp.where(first, 0.0, ds)
            P = c["path"]
            i = jnp.minimum(P["count"], K - 1)
            P = dict(lam=P["lam"].at[i].set(lam), phi=P["phi"].at[i].set(base[0]), R=P["R"].at[i].set(base[1]),
                     s=P["s"].at[i].set(sarc), rate=P["rate"].at[i].set(tdir / bn), index=P["index"].at[i].set(index),
                     it=P["it"].at[i].set(c["evals"] - c["evals_s"]), count=P["count"] + 1)
            grow = jnp.where(c["k"] <= 4, 1.5, jnp.where(c["k"] <= 7, 1.0, 0.7))
            step = jnp.where(first, c["step"], jnp.where(c["flip_step"] > 0, c["flip_step"], c["step"] * grow))
            tries = c["tries"] + jnp.where(first, 0, 1)
            upd = {"accepted": c["accepted"] + 1, "index0": index0, "crit": crit, "sarc": sarc, "path": P,
                   "tries": tries, "flip_step": 0 * one}
            here = {"J_s": J, "res_s": res, "index_s": index, "evals_s": c["evals"]}
            # load control: the next λ towards the target
            step_l = jnp.minimum(step, opts.max_step)
            nxt_l = predict(c, base, lam, b_, tdir, bn, step_l, T, toward(lam, step_l))
            fin_l = lam == target
            # arc length (the first step: Δs such that Δλ = first_step)
            step_a = jnp.minimum(jnp.where(first, opts.first_step * bn, step), opts.max_step)
            nxt_a = predict(c, base, lam, b_, tdir, bn, step_a, F, lam)
            if K > 1:
                fin_a = (~first & ((lam >= hi) | (lam <= lo))) | (P["count"] >= K)
                nxt_a = {**nxt_a, **upd, **here}
            else:
                fin_a = (c["fixed"] & ~first) | (first & (lam0 == target))
                crossed = ~first & ~c["fixed"] & ((lam - target) * (c["lam_s"] - target) <= 0)
                # λ crossed the target: solve there, from the secant of the last step (the point
                # beyond is not kept)
                frac = (target - c["lam_s"]) / jnp.where(lam != c["lam_s"], lam - c["lam_s"], one)
                cross = {**c, **upd, "fixed": T, "goal": target, "base": retract(c["start"], frac * c["xacc"]),
                         "lam": target, "xacc": frac * c["xacc"], "pred": frac * c["xacc"], "relax": T,
                         "has_prev": F, "k": i0, "ls": i0, "a": one}
                nxt_a = _where(crossed, cross, {**nxt_a, **upd, **here})
            nxt = _where(arc, nxt_a, {**nxt_l, **upd, **here})
            finish = jnp.where(arc, fin_a, fin_l)
            # out of tries: stop (failed) at the accepted point
            spent = ~finish & (tries >= opts.max_steps)
            stop = {**c, **upd, **here, "done": T, "failed": spent, "start": base, "lam_s": lam}
            return _where(finish | spent, stop, nxt)

        # a converged point further from its predictor than the predictor step: a branch jump
        far = (c["accepted"] >= 0) & (zmax(c["xacc"] - c["pred"]) > jnp.maximum(zmax(c["pred"]), 0.25))
        # a step across which the stability index changed is halved until it is below
        # 10·min_step (so a critical point is located to that accuracy, and a step that jumped
        # past an imperfect bifurcation onto the unstable branch is redone)
        size = jnp.where(c["fixed"], jnp.abs(lam - c["lam_s"]), c["step"])
        flip = (c["accepted"] >= 0) & (index != c["index_s"]) & (size > 10 * opts.min_step)
        far = far | flip
        # a trial point is kept if the next correction is smaller (natural monotonicity) or if the
        # residual fell tenfold (singular directions, e.g. a symmetry orbit, inflate corrections)
        bad_trial = c["has_prev"] & ~conv & ~(finite & ((nrm <= (1 - 0.25 * c["a"]) * c["prev_n"]) |
                                                        (res <= 0.1 * c["prev_res"])))
        give_up = ~finite | (c["k"] >= opts.max_iter) | (bad_trial & (c["ls"] >= opts.ls_steps)) | (conv & far)
        kind = jnp.where(c["relax"] & finite, 0,
                         jnp.where(conv & ~far, 4, jnp.where(give_up, 3, jnp.where(bad_trial, 1, 2))))
        return jax.lax.switch(kind, [do_relax, do_backtrack, do_newton, do_fail, do_accept], c)

    c = jax.lax.while_loop(lambda c: ~c["done"] & (c["evals"] < max_evals), body, c0)
    ok = c["done"] & ~c["failed"] & (c["accepted"] >= 0) & jnp.asarray(active)
    return dict(base=c["start"], lam=c["lam_s"], J=c["J_s"], index=c["index_s"], res=c["res_s"], ok=ok,
                evals=c["evals"], accepted=jnp.maximum(c["accepted"], 0), crit=c["crit"], path=c["path"],
                failed=c["failed"])


# --------------------------------------------------------------------------- IFT attachment
@functools.partial(jax.custom_jvp, nondiff_argnums=(0, 1))
def _implicit(static, layout, base, args, J, t):
    """Identity on a converged ``base`` whose tangent w.r.t. the homotopy ``args`` is the IFT solve
    ``dδ = −J⁻¹ ∂r/∂args · dargs`` (``J`` the Jacobian at the solution, held constant). Every traced
    value is an argument (the residual is rebuilt from the non-array ``static`` inside the rule), so
    the rule captures nothing of an enclosing ``jit``; reverse mode transposes the tangent (a JVP of
    the residual and a block solve by ``custom_linear_solve``). Nothing is computed unless the
    result is differentiated. ``layout``: the unknowns (:class:`_Layout`)."""
    return base


@_implicit.defjvp
def _implicit_jvp(static, layout, primals, tangents):
    base, args, J, t = primals
    dargs = tangents[1]
    residual, _ = _make_residual(static, t, layout)
    d0 = jnp.zeros(base[0].shape[:-1] + (layout.b,), base[0].dtype)
    _, dr = jax.jvp(lambda a: residual(d0, base, a), (args,), (dargs,))
    dd, _ = block_tridiagonal_solve(J, -dr, rtol=0.0)
    _, dbase = jax.jvp(lambda d: layout.retract(base, d), (d0,), (dd,))
    return base, dbase


# --------------------------------------------------------------------------- stability
def _smallest_mode(Ks, conservative):
    """Smallest eigenvalue (of the symmetric part, or smallest real part) and its eigenvector."""
    if conservative:
        w, V = jnp.linalg.eigh(0.5 * (Ks + Ks.T))
        return w[0], V[:, 0]

    def cb(a):
        w, V = np.linalg.eig(a)
        i = int(np.argmin(w.real))
        v = V[:, i].real
        return w[i].real.astype(a.dtype), (v / max(np.linalg.norm(v), 1e-300)).astype(a.dtype)

    shape = (jax.ShapeDtypeStruct((), Ks.dtype), jax.ShapeDtypeStruct(Ks.shape[:1], Ks.dtype))
    return jax.pure_callback(cb, shape, Ks, vmap_method="sequential")


def _stiffness_scales(scene, J, layout):
    """Per-dof factors ``(free, colscale, sw)`` (each (N+1, b)) of the per-unit-length
    dimensionless stiffness ``Ks = W^-½ J C W^-½`` on the free dofs: ``C`` the columns to z units
    (ℓ for positions, 1 for rotations), ``W`` the nodal Voronoi weights over ℓ, ``sw = √w``."""
    n1, nb, npos = J.n_blocks, layout.b, layout.npos
    L, _ = _scales(scene.rod)
    free = jnp.asarray(layout.free(scene), J.dtype)
    col = jnp.broadcast_to(jnp.concatenate([jnp.full((npos,), L, J.dtype), jnp.ones((nb - npos,), J.dtype)]),
                           (n1, nb))
    sw = jnp.broadcast_to(jnp.sqrt(jax.lax.stop_gradient(scene.rod.node_weights()) / L)[:, None], (n1, nb))
    return free, col, sw


def _stability_dense(scene, J, layout=_LAYOUTS["3d"]):
    """:func:`_stability_from_jacobian` by a dense eigendecomposition of ``Ks`` (O(N³); for
    non-conservative loads a host ``numpy.linalg.eig``): every eigenvalue is seen."""
    n1, nb = J.n_blocks, layout.b
    free_m = layout.free(scene).reshape(-1)
    _, col, sw = _stiffness_scales(scene, J, layout)
    col, w = col.reshape(-1), (sw * sw).reshape(-1)[free_m]
    Ks = (J.to_dense() * col[None, :])[np.ix_(free_m, free_m)] / jnp.sqrt(w[:, None] * w[None, :])
    lam, v = _smallest_mode(Ks, conservative_loads(scene))
    full = jnp.zeros((nb * n1,), J.dtype).at[np.nonzero(free_m)[0]].set(v / jnp.sqrt(w))
    i = jnp.argmax(jnp.abs(full))
    return lam, (full / full[i]).reshape(n1, nb)


def _stability_iterative(scene, J, layout=_LAYOUTS["3d"], index=None):
    """:func:`_stability_from_jacobian` in O(N): :func:`lowest_mode` of the block-tridiagonal
    ``Ks = W^-½ J C W^-½`` (constrained dofs decoupled with a positive diagonal)."""
    free, col, sw = _stiffness_scales(scene, J, layout)
    r, c = 1 / sw, col / sw
    Ks = BlockTridiagonal(r[1:, :, None] * J.lower * c[:-1, None, :], r[:, :, None] * J.diag * c[:, None, :],
                          r[:-1, :, None] * J.upper * c[1:, None, :])
    lam, v = lowest_mode(Ks, free, free, conservative_loads(scene), index=index)
    v = v / sw
    i = jnp.argmax(jnp.abs(v))
    return lam, v / v.reshape(-1)[i]


def _stability_from_jacobian(scene, J, layout=_LAYOUTS["3d"], dense=False, index=None):
    """``(stability, critical mode (N+1, b) in z units, unit max-norm)`` from the scaled residual's
    Jacobian ``J`` at an equilibrium: the smallest eigenvalue (of the symmetric part; the smallest
    real part for non-conservative loads) of the dimensionless stiffness ``∂r/∂z`` on the free
    dofs, per unit length (``Ks = W^-½ K W^-½`` with ``W`` the nodal Voronoi weights over ℓ), so
    that it approximates that of the continuum operator and does not scale with N. ``dense``
    (static): by a dense eigendecomposition (:func:`_stability_dense`) instead of the O(N)
    subspace iteration (:func:`_stability_iterative`); ``index``: the continuation's stability
    index at ``J`` (the inertia, for conservative loads), if known."""
    if dense:
        return _stability_dense(scene, J, layout)
    return _stability_iterative(scene, J, layout, index if conservative_loads(scene) else None)


def _lazy(pred, fn, default):
    """``fn()`` where ``pred`` holds, else ``default``, as a while loop of at most one pass: unlike
    ``lax.cond``, which ``vmap`` turns into a select that runs ``fn`` for every lane, it runs
    ``fn`` only if some lane needs it (for all lanes then, keeping ``default`` where not)."""
    return jax.lax.while_loop(lambda c: c[0], lambda c: (jnp.zeros_like(c[0]), fn()), (pred, default))[1]


# --------------------------------------------------------------------------- solve core
@filter_jit
def _solve_core(static, dA, dB, lam_b, phi0, R0, t, opts, layout=_LAYOUTS["3d"], dense=False):
    """Continuation from scene A to scene B (a homotopy of their leaves), with the branch switch,
    the stability and the IFT attachment. One compiled continuation loop whatever the options: the
    three phases (the path; with ``branch="stable"`` and an unstable end point, the path again
    with an imperfection along the critical mode; the imperfection removed) are a ``lax.scan``.
    ``layout``: the unknowns (:class:`_Layout`); ``dense`` (static): the stability by a dense
    eigendecomposition. The stability (and with ``branch="stable"`` the critical mode) of a phase
    is computed only where it is used (:func:`_lazy`: under ``vmap`` once per solve, not once per
    phase and lane)."""
    residual, scene_of = _make_residual(static, t, layout)
    sg = jax.lax.stop_gradient
    dtype = phi0.dtype
    n1 = phi0.shape[0]
    z6 = jnp.zeros((n1, layout.b), dtype)
    sceneB = eqx.combine(dB, static)
    tol = _tol(opts.tol, sceneB.rod)
    zw = layout.zscale(sceneB.rod, dtype)
    sdA, sdB = sg(dA), sg(dB)
    w = sg(sceneB.rod.node_weights() / sceneB.rod.length)
    free = jnp.asarray(layout.free(sceneB), dtype)
    nan = jnp.full((), jnp.nan, dtype)
    same = jnp.all(jnp.asarray([jnp.all(a == b) for a, b in zip(jax.tree.leaves(sdA), jax.tree.leaves(sdB))]))

    def phase(carry, i):
        base_c, g, need, ok_prev = carry
        pa = _where(i == 0, (sdA, z6), _where(i == 1, (sdA, g), (sdB, g)))
        pb = _where(i == 0, (sdB, z6), _where(i == 1, (sdB, g), (sdB, z6)))
        start = _where(i == 2, base_c, (phi0, R0))
        active = (i == 0) | (need & ok_prev)
        # the imperfection is removed under load control (arc length could turn back at a fold);
        # identical end scenes (a warm start at the same load) need no continuation: start at λ = 1
        lam0 = jnp.where((i == 0) & same, 1.0, 0.0).astype(dtype)
        o = _continuation(residual, start, (pa, pb), lam0, 1.0, tol, opts, zw, symmetric=conservative_loads(sceneB),
                          active=active, arclength=opts.arclength & (i != 2), layout=layout)
        want = active & (opts.stability | (opts.switch & (i == 0)))
        st, v = _lazy(want, lambda: _stability_from_jacobian(scene_of((pa, pb, o["lam"])), o["J"], layout, dense,
                                                             o["index"]), (nan, z6))
        g = jnp.where(i == 0, sg(opts.imperfection * v * w[:, None] * free), g)
        need = jnp.where(i == 0, opts.switch & o["ok"] & (st < 0), need)
        return (o["base"], g, need, o["ok"]), (o, st)

    init = ((phi0, R0), z6, jnp.asarray(False), jnp.asarray(True))
    (_, g, need, _), (outs, stabs) = jax.lax.scan(phase, init, jnp.arange(3))
    pick = lambda k: jax.tree.map(lambda x: x[k], outs)
    o0, o2 = pick(0), pick(2)
    switched = need & o2["ok"]
    out = _where(switched, o2, o0)
    pA = _where(switched, (dB, sg(g)), (dA, z6))
    pB = (dB, z6)
    lam_f = sg(out["lam"])
    lf = jnp.where(switched, lam_b[1], (1 - lam_f) * lam_b[0] + lam_f * lam_b[1])
    stab = jnp.where(opts.stability, jnp.where(switched, stabs[2], stabs[0]), nan)
    args = (pA, pB, lam_f)
    phi, R = _implicit(static, layout, sg(out["base"]), args, sg(out["J"]), sg(t))
    scene = scene_of(args)
    n, m = internal_forces(scene.rod, phi, R)
    state = RodState(phi, R, jnp.zeros_like(phi), jnp.zeros_like(phi))
    crit = (1 - o0["crit"]) * lam_b[0] + o0["crit"] * lam_b[1]
    conv = out["ok"] & (lam_f >= 1)
    return StaticResult(state, n, m, conv, jnp.sum(outs["evals"]), jnp.sum(outs["accepted"]), out["res"], sg(lf),
                        sg(stab), sg(crit), switched)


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
    """The layout of ``model`` ('3d' or 'planar'); for 'planar' the scene is checked to be planar
    (:func:`~jaxbeam.planar.check_planar`, which also refuses constrained scenes)."""
    layout = _layout_of(model)
    if layout.name == "planar":
        if not isinstance(scene, Scene):
            raise ValueError(f"scene must be a jaxbeam.Scene; got {type(scene).__name__}")
        _planar_mod().check_planar(scene)
    return layout


def _planar_start(phi, R, L):
    """An in-plane start ``(φ, R)`` re-embedded exactly in the x–z plane; ``ValueError`` naming
    ``init`` if it is out of plane (concrete values only)."""
    pl = _planar_mod()
    y, Ry = concrete(phi[:, 1]), concrete(R[:, 1, :] - jnp.asarray([0.0, 1.0, 0.0], R.dtype))
    Lc = concrete(L)
    if y is not None and Lc is not None and np.max(np.abs(y)) > 1e-9 * float(Lc):
        raise ValueError(f"init: model='planar' needs an initial configuration in the x–z plane; its y "
                         f"positions reach {np.max(np.abs(y)):.3g}")
    if Ry is not None and np.max(np.abs(Ry)) > 1e-9:
        raise ValueError("init: model='planar' needs an initial configuration in the x–z plane; its rotations "
                         f"are not about y (max |R e_y − e_y| = {np.max(np.abs(Ry)):.3g})")
    return pl.embed_planar(phi[:, (0, 2)], pl.planar_angles(R))


def _start_for(layout, scene, init, t):
    phi0, R0 = start_configuration(scene, init, t)
    if layout.name == "planar":
        phi0, R0 = _planar_start(phi0, R0, scene.rod.length)
    return phi0, R0


def solve_static(scene: Scene, init=None, *, load_factor=1.0, start_factor=None, t=0.0, tol=1e-10,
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

    ``model="planar"``: the planar reduced model (:mod:`jaxbeam.planar`) of an in-plane scene
    (checked by :func:`~jaxbeam.planar.check_planar`, which raises ``ValueError`` for a non-planar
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
    if isinstance(scene, Scene) and getattr(scene, "constraint", None) is not None:
        from .statics_kirchhoff import static_result_kirchhoff

        return static_result_kirchhoff(scene, init, load_factor=load_factor, start_factor=start_factor, t=t, tol=tol,
                                       max_iter=max_iter, max_steps=max_steps, first_step=first_step,
                                       min_step=min_step, continuation=continuation, branch=branch,
                                       stability=on, throw=throw, dense=dense)
    _check_scene(scene, "solve_static")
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
    opts = _opts(dtype, tol=tol, first_step=first_step, min_step=min_step, max_step=max_step, trust=trust_region,
                 imperfection=imperfection, max_iter=max_iter, max_steps=max_steps, ls_steps=ls_steps,
                 continuation=continuation, branch=branch, stability=on)
    res = _solve_core(static, dA, dB, jnp.stack([sf, lf]), phi0, R0, jnp.asarray(t, dtype), opts, layout, dense)
    if throw:
        raise_if_unconverged(res, "solve_static")
    return res


def static_sweep(scenes: Scene, init=None, *, load_factors=None, t=0.0, tol=1e-10, max_iter=15,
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
    layout = _layout_of(model)
    if load_factors is not None:
        _model_layout(scenes, model)
        _check_scene(scenes, "static_sweep")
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
        lfs = jnp.ones((K,), leaves[0].dtype)
        s0 = eqx.combine(jax.tree.map(lambda x: x[0], dyn), static0)
        if layout.name == "planar":
            for k in range(K):
                _model_layout(eqx.combine(jax.tree.map(lambda x: x[k], dyn), static0), model)
        _check_scene(s0, "static_sweep")
        stacked = jax.vmap(lambda d: eqx.partition(scaled_scene(eqx.combine(d, static0), 1.0), eqx.is_inexact_array)[0])(dyn)
        _, static = eqx.partition(scaled_scene(s0, 1.0), eqx.is_inexact_array)
        base_scene = s0
        A0 = eqx.partition(scaled_scene(s0, 0.0 if init is None else 1.0), eqx.is_inexact_array)[0]
        lf0 = jnp.asarray(0.0 if init is None else 1.0, lfs.dtype)
    phi0, R0 = _start_for(layout, base_scene, init, t)
    dtype = base_scene.rod.dtype
    if max_step is None:
        max_step = 0.1 if continuation == "arclength" else 1.0
    opts = _opts(dtype, tol=tol, first_step=first_step, min_step=min_step, max_step=max_step, trust=trust_region,
                 imperfection=imperfection, max_iter=max_iter, max_steps=max_steps, ls_steps=ls_steps,
                 continuation=continuation, branch=branch, stability=on)
    res = _sweep_core(static, A0, lf0, stacked, lfs, phi0, R0, jnp.asarray(t, dtype), opts, layout, dense)
    if throw:
        raise_if_unconverged(res, "static_sweep")
    return res


@filter_jit
def _sweep_core(static, A0, lf0, stacked, lfs, phi0, R0, t, opts, layout=_LAYOUTS["3d"], dense=False):
    def step(carry, xs):
        dA, lfa, phi, R = carry
        dB, lfb = xs
        r = _solve_core(static, dA, dB, jnp.stack([lfa, lfb]), phi, R, t, opts, layout, dense)
        return (dB, lfb, r.state.phi, r.state.R), r

    _, res = jax.lax.scan(step, (A0, lf0, phi0, R0), (stacked, lfs))
    return res


# --------------------------------------------------------------------------- arc-length path
def arclength_path(scene: Scene, init=None, *, load_max=1.0, load_min=-np.inf, max_points=100, first_step=0.05,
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
    _check_scene(scene, "arclength_path")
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
    opts = _opts(dtype, tol=tol, first_step=first_step, min_step=min_step, max_step=max_step, trust=trust_region,
                 imperfection=0.0, max_iter=max_iter, max_steps=4 * K if max_steps is None else max_steps,
                 ls_steps=ls_steps, continuation="arclength")
    return _path_core(static, dA, dB, phi0, R0, jnp.asarray(t, dtype), opts, jnp.asarray(load_min, dtype),
                      jnp.asarray(load_max, dtype), K, layout)


@filter_jit
def _path_core(static, dA, dB, phi0, R0, t, opts, lo, hi, K, layout=_LAYOUTS["3d"]):
    residual, _ = _make_residual(static, t, layout)
    dtype = phi0.dtype
    z6 = jnp.zeros((phi0.shape[0], layout.b), dtype)
    sceneB = eqx.combine(dB, static)
    sg = jax.lax.stop_gradient
    out = _continuation(residual, (phi0, R0), ((sg(dA), z6), (sg(dB), z6)), 0.0, hi, _tol(opts.tol, sceneB.rod),
                        opts, layout.zscale(sceneB.rod, dtype), symmetric=conservative_loads(sceneB), record=K, bounds=(lo, hi),
                        layout=layout)
    P = out["path"]
    n = jnp.minimum(P["count"], K)
    valid = jnp.arange(K) < n
    last = jnp.maximum(n - 1, 0)
    fill = lambda x: jnp.where(valid.reshape((K,) + (1,) * (x.ndim - 1)), x, x[last])
    st = RodState(fill(P["phi"]), fill(P["R"]), jnp.zeros_like(P["phi"]), jnp.zeros_like(P["phi"]))
    lam = P["lam"]
    completed = out["ok"] & ((lam[last] >= hi) | (lam[last] <= lo))
    return StaticPath(fill(lam), st, fill(P["s"]), fill(P["rate"]), fill(P["index"]), jnp.where(valid, P["it"], 0),
                      valid, n, completed, out["failed"])


# --------------------------------------------------------------------------- tangent stiffness
def _stiffness_dense(scene, phi, R, t):
    """Dense tangent stiffness ∂(−f,−τ)/∂(dφ,dθ) (6(N+1) square), node-major, constrained rows
    and columns zeroed."""
    n1 = phi.shape[0]
    d0 = jnp.zeros((n1, 6), phi.dtype)

    def r(delta):
        p, Rr = _retract((phi, R), delta)
        a, b = _raw_residual(scene, p, Rr, t)
        return jnp.concatenate([a, b], -1)

    return assemble_block_tridiagonal(r, d0).to_dense()


def _free_mask(scene):
    return _free6(scene).reshape(-1)


def tangent_stiffness(scene, state_or_phi, R=None, t=0.0):
    """Tangent stiffness on the free dofs: ``(K, free)`` with ``K`` the dense Jacobian of
    ``−(f, τ)`` w.r.t. ``(dφ_j, dθ_j)`` (node-major, 6 per node) restricted to the free dofs
    (boolean mask ``free`` over the 6(N+1) dofs). Not symmetric for follower loads."""
    phi, R = (state_or_phi.phi, state_or_phi.R) if R is None else (state_or_phi, R)
    free = _free_mask(scene)
    K = _stiffness_dense(scene, phi, R, t)
    return K[np.ix_(free, free)], free


# --------------------------------------------------------------------------- modes
class Modes(eqx.Module):
    """Natural angular frequencies ``omega`` (k,) rad/s (negative values: ``−√|ω²|`` of an
    unstable mode), ``frequencies`` in Hz and mode shapes ``shapes`` (k, N+1, 6): ``(dφ, dθ)``
    per node, mass-normalised (xᵀ M x = 1)."""

    omega: jax.Array
    shapes: jax.Array

    @property
    def frequencies(self):
        """Natural frequencies in Hz."""
        return self.omega / (2 * jnp.pi)


def natural_modes(scene: Scene, equilibrium=None, n_modes=6, t=0.0) -> Modes:
    """Small vibrations about an equilibrium (a :class:`StaticResult` or :class:`RodState`;
    default the rest state): the generalised eigenproblem ``K x = ω² M x`` on the free dofs with
    the symmetric part of the tangent stiffness (prestress, field and follower loads included) and
    ``M = diag(m_j, m_j, m_j, J_j)`` (lumped). Dense ``eigh``: N ≲ 200."""
    st = scene.initial_state() if equilibrium is None else (
        equilibrium.state if isinstance(equilibrium, StaticResult) else equilibrium)
    return _modes(scene, st.phi, st.R, jnp.asarray(t, st.phi.dtype), int(n_modes))


@filter_jit
def _modes(scene, phi, R, t, n_modes):
    K, free = tangent_stiffness(scene, phi, R, t)
    rod = scene.rod
    mass = jnp.concatenate([jnp.repeat(rod.node_mass()[:, None], 3, 1), rod.node_inertia()], 1).reshape(-1)[free]
    w = 1 / jnp.sqrt(mass)
    A = 0.5 * (K + K.T) * w[:, None] * w[None, :]
    lam, V = jnp.linalg.eigh(A)
    lam, V = lam[:n_modes], V[:, :n_modes] * w[:, None]
    full = jnp.zeros((free.size, V.shape[1]), V.dtype).at[np.nonzero(free)[0]].set(V)
    shapes = full.T.reshape(V.shape[1], phi.shape[0], 6)
    return Modes(jnp.sign(lam) * jnp.sqrt(jnp.abs(lam)), shapes)
