"""Path following for static equilibria: load control and pseudo-arc-length continuation in
one ``lax.while_loop`` (:func:`continuation`), the solve core of :func:`~jaxbeam.solve_static`
(continuation, branch switching, stability, implicit-function derivatives), the sweep and the
recorded path. Generic in the layout (:mod:`jaxbeam.statics.layouts`); the method is described in
:mod:`jaxbeam.statics`; the corrector's Newton policies (trust region, natural-monotonicity
damping, stopping tests) are :mod:`jaxbeam.solvers.newton`'s.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..model.scene import RodState
from ..runtime.xla_options import filter_jit
from ..solvers.blocktri import BlockTridiagonal, block_factor, block_substitute, block_tridiagonal_solve
from ..solvers.newton import CorrectionNorm, NaturalMonotonicity, ResidualNorm, iterate, lazy, trust_region
from .homotopy import conservative_loads, make_homotopy, residual_tolerance
from .layouts import LAYOUTS
from .results import StaticPath, StaticResult

__all__ = ["ContinuationState", "Options", "continuation", "implicit", "jacobian_with_parameter", "make_options",
           "path_core", "positions_only", "solve_core", "sweep_core"]

COSSERAT = LAYOUTS["3d"]


def jacobian_with_parameter(fn, x, lam):
    """``(r, J, r_λ)`` of ``fn(x, lam)`` (x (n, b), nearest-neighbour coupled) from one
    linearisation: the block-tridiagonal ``J = ∂r/∂x`` by ``min(n, 3)·b`` coloured JVPs (as
    :func:`~jaxbeam.solvers.blocktri.assemble_block_tridiagonal`) and ``∂r/∂λ`` by one more seed."""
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


def positions_only(J, npos=3):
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


class Options(eqx.Module):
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


def make_options(dtype, *, tol, first_step, min_step, max_step, trust, imperfection, max_iter, max_steps, ls_steps,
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
    return Options(f(tol), f(first_step), f(min_step), f(max_step), f(trust), f(imperfection), i(max_iter),
                   i(max_steps), i(ls_steps), b(continuation == "arclength"), b(branch == "stable"), b(stability))


class ContinuationState(eqx.Module):
    """The state of :func:`continuation`'s loop. The current iterate: ``base``, ``lam``, its
    increment from the step start ``xacc`` and the predictor part of it ``pred``. The last accepted
    point: ``start``, ``lam_s``, tangent ``b_s`` (du/dλ), orientation ``tdir``, ``tnorm`` = |(b, 1)|,
    Jacobian ``J_s``, residual ``res_s``, stability index ``index_s``. Step control: ``step``,
    ``flip_step`` (the size to resume after a halving that located an index change), ``fixed`` (λ
    prescribed: load control or the final solve), ``goal``, ``relax`` (next pass relaxes the
    positions). The corrector's damping memory (:class:`~jaxbeam.solvers.newton.NaturalMonotonicity`
    across passes): the last Newton point ``prev_base``, ``prev_lam``, ``prev_xacc``, its correction
    ``prev_dx``, ``prev_dl``, its norm ``prev_n`` and residual ``prev_res``, ``has_prev``, the step
    length ``a``, the halvings ``ls`` and corrections ``k`` of this step. Counters and reports:
    ``evals`` (Jacobian evaluations), ``evals_s`` (at the last accepted point), ``accepted``,
    ``tries``, ``sarc`` (arc length), ``done``, ``failed``, ``index0`` (first index), ``crit`` (the
    first λ past which the index changed) and the recorded ``path`` (a dict of (K, …) arrays)."""

    base: Any
    lam: Any
    xacc: Any
    pred: Any
    start: Any
    lam_s: Any
    b_s: Any
    tdir: Any
    tnorm: Any
    J_s: Any
    res_s: Any
    index_s: Any
    step: Any
    flip_step: Any
    fixed: Any
    goal: Any
    relax: Any
    prev_base: Any
    prev_lam: Any
    prev_xacc: Any
    prev_dx: Any
    prev_dl: Any
    prev_n: Any
    prev_res: Any
    has_prev: Any
    a: Any
    ls: Any
    k: Any
    evals: Any
    evals_s: Any
    accepted: Any
    tries: Any
    sarc: Any
    done: Any
    failed: Any
    index0: Any
    crit: Any
    path: Any


def _set(c, **kw):
    return dataclasses.replace(c, **kw)


def _where(c, a, b):
    return jax.tree.map(lambda x, y: jnp.where(c, x, y), a, b)


def continuation(residual, base0, args0, lam0, target, tol, opts, zw, *, symmetric, record=1,
                 bounds=(-np.inf, np.inf), active=True, arclength=None, layout=COSSERAT, scaling=None):
    """Path following in the homotopy ``residual(delta, base, (pA, pB, lam))`` from ``base0``, an
    equilibrium (or a guess, corrected first) at ``lam0``. One ``lax.while_loop``; every pass
    evaluates ``(r, J, ∂r/∂λ)`` once and solves ``J [a b] = −[r ∂r/∂λ]`` with one block LU.

    Load control (``opts.arclength`` False): steps in ``λ`` to ``target``. Arc-length: steps
    ``Δs`` along the path; with ``record == 1`` until ``λ`` crosses ``target``, then a
    load-controlled solve at ``target``; with ``record = K > 1`` (arc-length only), K recorded
    points or until ``λ`` leaves ``bounds``. ``arclength`` (traced bool) overrides the option.
    ``symmetric``: the problem is conservative (the stability index is then the inertia).
    ``layout``: the unknowns (``b`` per node; ``zw`` (b,) their weights); ``scaling``: ``(rowscale,
    colscale)`` that make the Jacobian symmetric for the inertia count (default: the layout's of
    the columns only, ``1/zw``). The corrector is Newton's method with the policies of
    :mod:`jaxbeam.solvers.newton`: a trust region on ``max|z|``, natural-monotonicity damping across
    passes, a residual-norm test. Returns a dict: ``base``,
    ``lam``, ``J`` and its stability ``index`` (at ``base``),
    ``res``, ``ok``, counters, ``crit`` and the recorded ``path``; on failure the last accepted
    point."""
    pA, pB = args0
    phi0, R0 = layout.configuration(base0)
    dtype = phi0.dtype
    n1 = phi0.shape[0]
    nb = layout.b
    retract = layout.retract
    d0 = jnp.zeros((n1, nb), dtype)
    one = jnp.ones((), dtype)
    zw = jnp.broadcast_to(zw, (n1, nb))
    # J's rows and columns times these: a symmetric matrix for conservative loads (the
    # dimensionless stiffness ∂r/∂z, or the symmetrised saddle point of a constrained layout)
    rowscale, colscale = (None, 1.0 / zw[0]) if scaling is None else scaling
    relax0 = jnp.asarray(layout.relax)
    damping = NaturalMonotonicity()
    final_test = CorrectionNorm(rtol=0.0, atol=float(np.sqrt(np.finfo(dtype).eps)))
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
    c0 = ContinuationState(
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
        s = trust_region(one, zmax(dxp), opts.trust)
        dxp = dxp * s
        dlp = jnp.where(fixed, dlp, dlp * s)
        step = jnp.where(fixed, step, step * s)
        return _set(c, start=base_p, lam_s=lam_p, b_s=b, tdir=tdir, tnorm=tnorm, step=step, fixed=fixed, goal=goal, base=retract(base_p, dxp), lam=lam_p + dlp, xacc=dxp, pred=dxp, relax=relax0, has_prev=F, k=i0, ls=i0, a=one)

    def toward(lam_p, step):
        return jnp.where(target >= lam_p, jnp.minimum(lam_p + step, target), jnp.maximum(lam_p - step, target))

    def body(c):
        base, lam = c.base, c.lam
        r, J, rl = jacobian_with_parameter(lambda d, l: residual(d, base, (pA, pB, l)), d0, lam)
        M = _where(c.relax, positions_only(J, layout.npos), J)
        f, lin_ok, index = block_factor(M, 0.0, index="inertia" if symmetric else "det_sign", colscale=colscale,
                                     rowscale=rowscale)
        sol = block_substitute(f, jnp.stack([jnp.where(c.relax, -r * posmask, -r), -rl], -1))
        a_, b_ = sol[..., 0], sol[..., 1]
        finite = jnp.all(jnp.isfinite(sol)) & jnp.all(jnp.isfinite(r)) & lin_ok
        res = jnp.max(jnp.abs(r))
        # bordering with the arc-length constraint g = ⟨t_z, x⟩ + t_λ (λ − λ_s) − Δs = 0
        tz, tl = c.tdir * c.b_s / c.tnorm, c.tdir / c.tnorm
        g = inner(tz, c.xacc) + tl * (lam - c.lam_s) - c.step
        dl = jnp.where(c.fixed, 0.0, -(g + inner(tz, a_)) / (inner(tz, b_) + tl))
        dx = a_ + dl * b_
        nrm = jnp.sqrt(inner(dx, dx) + dl * dl)
        # converged: residual within tolerance after at least one Newton correction from the
        # predictor (a predictor can pass a round-off-limited tolerance, e.g. in float32, while the
        # soft modes are still off), and at the final load a last correction below √eps (ℓ, rad)
        final = c.fixed & (lam == target) & (K == 1)
        small = final_test.met(zmax(c.a * c.prev_dx), final_test.tolerance(0.0))
        conv = finite & ResidualNorm().met(res, tol) & ~c.relax & (c.k >= 1) & (~final | small)
        c = _set(c, evals=c.evals + 1)

        def do_relax(c):  # positions relaxed at fixed rotations after a predictor
            return _set(c, base=retract(base, a_ * posmask), xacc=c.xacc + a_ * posmask, relax=F)

        def do_backtrack(c):  # the last correction did not shrink the next one: halve it
            a = 0.5 * c.a
            return _set(c, base=retract(c.prev_base, a * c.prev_dx), lam=c.prev_lam + a * c.prev_dl, xacc=c.prev_xacc + a * c.prev_dx, a=a, ls=c.ls + 1)

        def do_newton(c):  # full step within the trust region
            a = trust_region(one, zmax(dx), opts.trust)
            return _set(c, prev_base=base, prev_lam=lam, prev_xacc=c.xacc, prev_dx=dx, prev_dl=dl, prev_n=nrm, prev_res=res, has_prev=T, a=a, ls=i0, k=c.k + 1, base=retract(base, a * dx), lam=lam + a * dl, xacc=c.xacc + a * dx)

        def do_fail(c):  # halve the step and predict again from the last accepted point
            load = c.fixed & ~arc  # a failed target solve of an arc-length run steps on by arc length
            tried = jnp.where(load, jnp.abs(c.goal - c.lam_s), c.step)
            step = 0.5 * jnp.minimum(c.step, tried)
            dead = (c.accepted < 0) | (step < opts.min_step) | (c.tries + 1 >= opts.max_steps)
            cn = predict(c, c.start, c.lam_s, c.b_s, c.tdir, c.tnorm, step, load,
                         toward(c.lam_s, step))
            # a step halved only to locate a change of the stability index resumes its size after
            cn = _set(cn, tries=c.tries + 1, flip_step=jnp.where(flip & conv, jnp.maximum(c.flip_step, c.step), c.flip_step))
            return _where(dead, _set(c, done=T, failed=T), cn)

        def do_accept(c):
            first = c.accepted < 0
            index0 = jnp.where(first, index, c.index0)
            crit = jnp.where(jnp.isnan(c.crit) & (index != index0), lam, c.crit)
            bn = jnp.sqrt(inner(b_, b_) + 1.0)
            # orientation: keep the direction of travel (first step: towards the target)
            dot = (inner(b_, c.b_s) + 1.0) * c.tdir / (bn * c.tnorm)
            tdir = jnp.where(first, jnp.where(target >= lam0, one, -one), jnp.where(dot >= 0, one, -one))
            ds = jnp.sqrt(inner(c.xacc, c.xacc) + (lam - c.lam_s) ** 2)
            sarc = c.sarc + jnp.where(first, 0.0, ds)
            P = c.path
            cfg = layout.configuration(base)
            i = jnp.minimum(P["count"], K - 1)
            P = dict(lam=P["lam"].at[i].set(lam), phi=P["phi"].at[i].set(cfg[0]), R=P["R"].at[i].set(cfg[1]),
                     s=P["s"].at[i].set(sarc), rate=P["rate"].at[i].set(tdir / bn), index=P["index"].at[i].set(index),
                     it=P["it"].at[i].set(c.evals - c.evals_s), count=P["count"] + 1)
            grow = jnp.where(c.k <= 4, 1.5, jnp.where(c.k <= 7, 1.0, 0.7))
            step = jnp.where(first, c.step, jnp.where(c.flip_step > 0, c.flip_step, c.step * grow))
            tries = c.tries + jnp.where(first, 0, 1)
            upd = {"accepted": c.accepted + 1, "index0": index0, "crit": crit, "sarc": sarc, "path": P,
                   "tries": tries, "flip_step": 0 * one}
            here = {"J_s": J, "res_s": res, "index_s": index, "evals_s": c.evals}
            # load control: the next λ towards the target
            step_l = jnp.minimum(step, opts.max_step)
            nxt_l = predict(c, base, lam, b_, tdir, bn, step_l, T, toward(lam, step_l))
            fin_l = lam == target
            # arc length (the first step: Δs such that Δλ = first_step)
            step_a = jnp.minimum(jnp.where(first, opts.first_step * bn, step), opts.max_step)
            nxt_a = predict(c, base, lam, b_, tdir, bn, step_a, F, lam)
            if K > 1:
                fin_a = (~first & ((lam >= hi) | (lam <= lo))) | (P["count"] >= K)
                nxt_a = _set(nxt_a, **upd, **here)
            else:
                fin_a = (c.fixed & ~first) | (first & (lam0 == target))
                crossed = ~first & ~c.fixed & ((lam - target) * (c.lam_s - target) <= 0)
                # λ crossed the target: solve there, from the secant of the last step (the point
                # beyond is not kept)
                frac = (target - c.lam_s) / jnp.where(lam != c.lam_s, lam - c.lam_s, one)
                cross = _set(c, **upd, fixed=T, goal=target, base=retract(c.start, frac * c.xacc), lam=target, xacc=frac * c.xacc, pred=frac * c.xacc, relax=relax0, has_prev=F, k=i0, ls=i0, a=one)
                nxt_a = _where(crossed, cross, _set(nxt_a, **upd, **here))
            nxt = _where(arc, nxt_a, _set(nxt_l, **upd, **here))
            finish = jnp.where(arc, fin_a, fin_l)
            # out of tries: stop (failed) at the accepted point
            spent = ~finish & (tries >= opts.max_steps)
            stop = _set(c, **upd, **here, done=T, failed=spent, start=base, lam_s=lam)
            return _where(finish | spent, stop, nxt)

        # a converged point further from its predictor than the predictor step: a branch jump
        far = (c.accepted >= 0) & (zmax(c.xacc - c.pred) > jnp.maximum(zmax(c.pred), 0.25))
        # a step across which the stability index changed is halved until it is below
        # 10·min_step (so a critical point is located to that accuracy, and a step that jumped
        # past an imperfect bifurcation onto the unstable branch is redone)
        size = jnp.where(c.fixed, jnp.abs(lam - c.lam_s), c.step)
        flip = (c.accepted >= 0) & (index != c.index_s) & (size > 10 * opts.min_step)
        far = far | flip
        # a trial point is kept if the next correction is smaller (natural monotonicity) or if the
        # residual fell tenfold (singular directions, e.g. a symmetry orbit, inflate corrections)
        bad_trial = c.has_prev & ~conv & ~(finite & (damping.accepts(nrm, c.prev_n, c.a) | (res <= 0.1 * c.prev_res)))
        give_up = ~finite | (c.k >= opts.max_iter) | (bad_trial & (c.ls >= opts.ls_steps)) | (conv & far)
        kind = jnp.where(c.relax & finite, 0,
                         jnp.where(conv & ~far, 4, jnp.where(give_up, 3, jnp.where(bad_trial, 1, 2))))
        return jax.lax.switch(kind, [do_relax, do_backtrack, do_newton, do_fail, do_accept], c)

    c = iterate(body, lambda c: c.done | (c.evals >= max_evals), c0)
    ok = c.done & ~c.failed & (c.accepted >= 0) & jnp.asarray(active)
    return dict(base=c.start, lam=c.lam_s, J=c.J_s, index=c.index_s, res=c.res_s, ok=ok,
                evals=c.evals, accepted=jnp.maximum(c.accepted, 0), crit=c.crit, path=c.path,
                failed=c.failed)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0, 1, 2))
def implicit(static, layout, shared, base, args, J, t):
    """Identity on a converged ``base`` whose tangent w.r.t. the homotopy ``args`` is the IFT solve
    ``dδ = −J⁻¹ ∂r/∂args · dargs`` (``J`` the Jacobian at the solution, held constant). Every traced
    value is an argument (the residual is rebuilt from the non-array ``static`` inside the rule), so
    the rule captures nothing of an enclosing ``jit``; reverse mode transposes the tangent (a JVP of
    the residual and a block solve by ``custom_linear_solve``). Nothing is computed unless the
    result is differentiated. ``layout``: the unknowns; ``shared``: the scene leaves A and B share
    (:func:`~jaxbeam.statics.homotopy.shared_leaves`)."""
    return base


@implicit.defjvp
def _implicit_jvp(static, layout, shared, primals, tangents):
    base, args, J, t = primals
    dargs = tangents[1]
    residual, _ = make_homotopy(static, t, layout, shared)
    d0 = jnp.zeros(base[0].shape[:-1] + (layout.b,), base[0].dtype)
    _, dr = jax.jvp(lambda a: residual(d0, base, a), (args,), (dargs,))
    dd, _ = block_tridiagonal_solve(J, -dr, rtol=0.0)
    _, dbase = jax.jvp(lambda d: layout.retract(base, d), (d0,), (dd,))
    return base, dbase


@filter_jit
def solve_core(static, dA, dB, lam_b, phi0, R0, t, opts, layout=COSSERAT, dense=False, shared=None):
    """Continuation from scene A to scene B (a homotopy of their leaves), with the branch switch,
    the stability and the IFT attachment: a :class:`~jaxbeam.statics.results.StaticResult`. One
    compiled continuation loop whatever the options: the three phases (the path; with
    ``branch="stable"`` and an unstable end point, the path again with an imperfection along the
    critical mode; the imperfection removed) are a ``lax.scan``. ``layout``: the unknowns;
    ``dense`` (static): the stability by a dense eigendecomposition. The stability (and with
    ``branch="stable"`` the critical mode) of a phase is computed only where it is used
    (:func:`~jaxbeam.solvers.newton.lazy`: under ``vmap`` once per solve, not once per phase and lane). ``shared``
    (static): the leaves of ``dA`` and ``dB`` that are one array
    (:func:`~jaxbeam.statics.homotopy.shared_leaves`), not interpolated."""
    residual, scene_of = make_homotopy(static, t, layout, shared)
    sg = jax.lax.stop_gradient
    dtype = phi0.dtype
    n1 = phi0.shape[0]
    z6 = jnp.zeros((n1, layout.b), dtype)
    sceneB = eqx.combine(dB, static)
    tol = residual_tolerance(opts.tol, sceneB.rod)
    zw = layout.weights(sceneB.rod, dtype)
    scaling = layout.index_scaling(sceneB, dtype)
    sdA, sdB = sg(dA), sg(dB)
    w = sg(sceneB.rod.node_weights() / sceneB.rod.length)
    force = jnp.asarray(layout.force_rows(sceneB), dtype)
    nan = jnp.full((), jnp.nan, dtype)
    same = jnp.all(jnp.asarray([jnp.all(a == b) for a, b in zip(jax.tree.leaves(sdA), jax.tree.leaves(sdB))]))
    base0 = layout.base(phi0, R0)

    def phase(carry, i):
        base_c, g, need, ok_prev = carry
        pa = _where(i == 0, (sdA, z6), _where(i == 1, (sdA, g), (sdB, g)))
        pb = _where(i == 0, (sdB, z6), _where(i == 1, (sdB, g), (sdB, z6)))
        start = _where(i == 2, base_c, base0)
        active = (i == 0) | (need & ok_prev)
        # the imperfection is removed under load control (arc length could turn back at a fold);
        # identical end scenes (a warm start at the same load) need no continuation: start at λ = 1
        lam0 = jnp.where((i == 0) & same, 1.0, 0.0).astype(dtype)
        o = continuation(residual, start, (pa, pb), lam0, 1.0, tol, opts, zw, symmetric=conservative_loads(sceneB),
                         active=active, arclength=opts.arclength & (i != 2), layout=layout, scaling=scaling)
        want = active & (opts.stability | (opts.switch & (i == 0)))
        st, v = lazy(want, lambda: layout.stability(scene_of((pa, pb, o["lam"])), o["J"], dense, o["index"]),
                      (nan, z6))
        g = jnp.where(i == 0, sg(opts.imperfection * v * w[:, None] * force), g)
        need = jnp.where(i == 0, opts.switch & o["ok"] & (st < 0), need)
        return (o["base"], g, need, o["ok"]), (o, st)

    init = (base0, z6, jnp.asarray(False), jnp.asarray(True))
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
    base = implicit(static, layout, shared, sg(out["base"]), args, sg(out["J"]), sg(t))
    scene = scene_of(args)
    phi, R = layout.configuration(base)
    n, m = layout.forces(scene, base)
    state = RodState(phi, R, jnp.zeros_like(phi), jnp.zeros_like(phi))
    crit = (1 - o0["crit"]) * lam_b[0] + o0["crit"] * lam_b[1]
    conv = out["ok"] & (lam_f >= 1)
    return StaticResult(state, n, m, conv, jnp.sum(outs["evals"]), jnp.sum(outs["accepted"]), out["res"], sg(lf),
                        sg(stab), sg(crit), switched)


@filter_jit
def sweep_core(static, A0, lf0, stacked, lfs, phi0, R0, t, opts, layout=COSSERAT, dense=False):
    """:func:`solve_core` over a sequence of scenes in one ``lax.scan``, each from the last."""

    def step(carry, xs):
        dA, lfa, phi, R = carry
        dB, lfb = xs
        r = solve_core(static, dA, dB, jnp.stack([lfa, lfb]), phi, R, t, opts, layout, dense)
        return (dB, lfb, r.state.phi, r.state.R), r

    _, res = jax.lax.scan(step, (A0, lf0, phi0, R0), (stacked, lfs))
    return res


@filter_jit
def path_core(static, dA, dB, phi0, R0, t, opts, lo, hi, K, layout=COSSERAT, shared=None):
    """The arc-length path from scene A (λ = 0) towards scene B (λ = 1), ``K`` recorded points:
    a :class:`~jaxbeam.statics.results.StaticPath`. ``shared``: as :func:`solve_core`."""
    residual, _ = make_homotopy(static, t, layout, shared)
    dtype = phi0.dtype
    z6 = jnp.zeros((phi0.shape[0], layout.b), dtype)
    sceneB = eqx.combine(dB, static)
    sg = jax.lax.stop_gradient
    symmetric = conservative_loads(sceneB)
    out = continuation(residual, layout.base(phi0, R0), ((sg(dA), z6), (sg(dB), z6)), 0.0, hi,
                       residual_tolerance(opts.tol, sceneB.rod), opts, layout.weights(sceneB.rod, dtype),
                       symmetric=symmetric, record=K, bounds=(lo, hi), layout=layout,
                       scaling=layout.index_scaling(sceneB, dtype))
    P = out["path"]
    n = jnp.minimum(P["count"], K)
    valid = jnp.arange(K) < n
    last = jnp.maximum(n - 1, 0)
    fill = lambda x: jnp.where(valid.reshape((K,) + (1,) * (x.ndim - 1)), x, x[last])
    st = RodState(fill(P["phi"]), fill(P["R"]), jnp.zeros_like(P["phi"]), jnp.zeros_like(P["phi"]))
    lam = P["lam"]
    completed = out["ok"] & ((lam[last] >= hi) | (lam[last] <= lo))
    index = P["index"] - (layout.index_offset(sceneB) if symmetric else 0)
    return StaticPath(fill(lam), st, fill(P["s"]), fill(P["rate"]), fill(index), jnp.where(valid, P["it"], 0),
                      valid, n, completed, out["failed"])
