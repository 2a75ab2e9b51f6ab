"""Helpers shared by the implicit integrators and the diffrax route (not public API)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.ad_checkpoint import checkpoint_name

from ..lie import exp_so3, log_so3, mtm
from ..scene import RodState
from ..strain_map import strain_geometry, strain_pullback, strain_pushforward

_vexp = jax.vmap(exp_so3)
_vlog = jax.vmap(log_so3)


def free_mask6(scene):
    """(N+1, 6) boolean mask of the free unknowns (position components, then rotation)."""
    pf = jnp.asarray(scene.position_free())[:, None]
    rf = jnp.asarray(scene.rotation_free())[:, None]
    return jnp.concatenate([jnp.broadcast_to(pf, (scene.n_nodes, 3)), jnp.broadcast_to(rf, (scene.n_nodes, 3))], -1)


def retract_linear(base, delta):
    """The Newton unknown is the step increment itself (a vector), so the retraction is ``+``."""
    return base + delta


def configuration(state, dq):
    """``(φ + dφ, R exp(dθ))`` for an increment ``dq`` (N+1, 6)."""
    return state.phi + dq[:, :3], state.R @ _vexp(dq[:, 3:])


def prescribe_increment(scene, state, guess, t1, reference):
    """Overwrite the constrained rows of the increment ``guess`` (N+1, 6) with the increments that
    carry the constrained end nodes of ``state`` to their prescribed pose at ``t1``."""
    phi1, R1 = configuration(state, guess)
    tgt = scene.apply_boundary(RodState(phi1, R1, state.v, state.omega), t1, reference)
    dphi = tgt.phi - state.phi
    dth = _vlog(mtm(state.R, tgt.R))
    pf = jnp.asarray(scene.position_free())[:, None]
    rf = jnp.asarray(scene.rotation_free())[:, None]
    return jnp.concatenate([jnp.where(pf, guess[:, :3], dphi), jnp.where(rf, guess[:, 3:], dth)], -1)


def kv_force(scene, geometry, eps_dot, kap_dot):
    """Kelvin–Voigt force (spatial f, body τ) at the configuration of ``geometry``
    (:func:`jaxbeam.strain_map.strain_geometry`) for given strain rates:
    ``−Σ h (F ε̇·∂ε/∂q + G κ̇·∂κ/∂q)`` (right-trivialised), i.e. the strain-map transpose applied to
    the viscous stresses (closed form, differentiable in the rates, so Newton Jacobians and
    implicit-function derivatives see the velocity dependence)."""
    hh = geometry.h[:, None]
    gp, gt = strain_pullback(geometry, hh * scene.damping.F * eps_dot, hh * scene.damping.G * kap_dot)
    return -gp, -gt


def drag_force(scene, v, omega):
    w = scene.rod.node_weights()
    c = jnp.broadcast_to(scene.drag.c, w.shape) * w
    cr = jnp.broadcast_to(scene.drag.c_rot, w.shape) * w
    return -c[:, None] * v, -cr[:, None] * omega


def rayleigh_forces(scene, phi, R, v, omega, t=0.0):
    """Dissipative forces of the Rayleigh potential (Kelvin–Voigt + drag, contact friction with
    the obstacles at time ``t``, fluid drag) at the state ``(φ, R, v, ω)``, evaluated from the
    instantaneous velocities."""
    f = jnp.zeros_like(phi)
    tau = jnp.zeros_like(phi)
    if scene.damping is not None:  # exact strain rates along (v, ω_body), one strain geometry
        g = strain_geometry(phi, R, scene.rod.h)
        fk, tk = kv_force(scene, g, *strain_pushforward(g, v, omega))
        f, tau = f + fk, tau + tk
    if scene.drag is not None:
        fd, td = drag_force(scene, v, omega)
        f, tau = f + fd, tau + td
    contact = getattr(scene, "contact", None)
    if contact is not None and contact.friction is not None:  # normal force of (φ, R), walls at t
        from ..contact import friction_forces

        ff, tf = friction_forces(contact, scene.rod, phi, R, v, omega, t)
        f, tau = f + ff, tau + tf
    if getattr(scene, "fluid", None) is not None:  # drag relative to the flow at t
        from ..fluid import fluid_drag_forces

        f = f + fluid_drag_forces(scene.fluid, scene.rod, phi, v, t)
    return f, tau


def accelerations(scene, phi, R, v, omega, t):
    """Accelerations ``(v̇, ω̇)`` of the semi-discrete equations of motion (zero on constrained
    rows): ``m v̇ = f``, ``J ω̇ + ω × Jω = τ``."""
    from ..energy import applied_forces

    rod = scene.rod
    m = rod.node_mass()[:, None]
    J = rod.node_inertia()
    f, tau = applied_forces(scene, phi, R, t)
    fd, td = rayleigh_forces(scene, phi, R, v, omega, t)
    vd = (f + fd) / m
    wd = (tau + td - jnp.cross(omega, J * omega)) / J
    return jnp.concatenate([vd, wd], -1) * free_mask6(scene)


def roundoff_scale(rod, bh2):
    """``1 + bh2·ω_e²`` with ω_e² the largest element stiffness/inertia ratio (max C/(ρA h²) and
    K/(ρJ h²)): the factor by which round-off in the elastic forces is amplified in a residual
    scaled like ``bh2·M⁻¹·force``."""
    h2 = rod.h[:, None] ** 2
    w2 = jnp.maximum(jnp.max(rod.C / (rod.rhoA[:, None] * h2)), jnp.max(rod.K / (rod.rhoJ * h2)))
    return 1.0 + bh2 * jax.lax.stop_gradient(w2)


def node_stiffness(rod):
    """Per-node scalar stiffness estimates ``(k_t, k_r)`` (N+1,) of the diagonal of the tangent
    stiffness: translation Σ max(C)/h over the adjacent elements, rotation
    Σ (max(K)/h + max(C_shear)·h/4) (bending/torsion plus the rotary shear coupling)."""
    h = rod.h
    kt_e = jnp.max(rod.C, -1) / h
    kr_e = jnp.max(rod.K, -1) / h + jnp.max(rod.C[:, 1:], -1) * h / 4
    z = jnp.zeros((1,), h.dtype)
    lump = lambda x: jnp.concatenate([x, z]) + jnp.concatenate([z, x])
    return jax.lax.stop_gradient(lump(kt_e)), jax.lax.stop_gradient(lump(kr_e))


# ---------------------------------------------------------------------------------------------
# Newton on the step increment with an increment-based stopping test and a natural-monotonicity
# line search (Deuflhard); derivatives by the implicit function theorem.
# ---------------------------------------------------------------------------------------------

from functools import partial as _partial

import numpy as _np

from ..blocktri import (
    BlockLU,
    assemble_block_tridiagonal,
    block_factor,
    block_substitute,
    block_tridiagonal_solve,
)
from ..newton import NEWTON_SOLUTION, NewtonStats


def wrap_rotations(dq):
    """Map each rotation increment (columns 3:6) to the equivalent rotation vector of norm ≤ π
    (same rotation; the branch with the smaller angular velocity)."""
    th = dq[:, 3:]
    n = jnp.linalg.norm(th, axis=-1, keepdims=True)
    k = jnp.floor((n + jnp.pi) / (2 * jnp.pi))
    scale = jnp.where(k > 0, 1.0 - 2 * jnp.pi * k / jnp.where(n > 0, n, 1.0), 1.0)
    return jnp.concatenate([dq[:, :3], th * scale], -1)


def _wnorm_max(x, w):
    return jnp.max(jnp.abs(x * w))


def _increment_loop(residual, x0s, args, w, rtol, atol, max_iter, ls_steps, lin_rtol, natural, max_step, accept,
                    jac0=None, theta_max=0.2):
    """Newton from ``x0s[0]``; when that attempt ends unconverged (or converged to a solution
    ``accept`` refuses) and a second guess ``x0s[1]`` is given, once more from it — in the same
    loop, so the solver appears once in the compiled program.

    ``jac0`` (``(factors, valid)``, or None for a fresh Jacobian at every iteration): a lagged
    (simplified) Newton that iterates with the given block-LU factors and refactors only when they
    are invalid or a lagged iteration fails — contraction θ = |δ_k|/|δ_{k−1}| above ``theta_max``,
    a breakdown, or a correction beyond the trust region ``max_step``: that update is not taken and
    the next iteration refactors at the same point. A lagged iteration converges linearly, so it
    stops on the estimated remaining error θ/(1−θ)·|δ| ≤ tol (Hairer & Wanner IV.8); a fresh one
    stops on |δ| ≤ tol. ``max_iter`` counts a lagged iteration as ¼."""
    x0 = x0s[0]
    dtype = x0.dtype
    tiny = jnp.finfo(dtype).tiny
    n_att = len(x0s)
    ok_of = (lambda x: jnp.asarray(True)) if accept is None else accept
    lag = jac0 is not None
    inf = jnp.asarray(jnp.inf, dtype)

    def factor_at(x):
        return block_factor(assemble_block_tridiagonal(lambda d: residual(d, args), x), lin_rtol)

    def cond(c):
        x, k, ka, dn, done, lin, att, f, stale, dn_prev = c
        return (~done) & (ka < 4 * max_iter) & lin

    def body(c):
        x, k, ka, _, _, lin, att, f, stale, dn_prev = c
        if lag:
            f, ok_f = jax.lax.cond(stale, lambda: factor_at(x), lambda: (f, jnp.asarray(True)))
            fresh = stale
        else:
            f, ok_f = factor_at(x)
            fresh = jnp.asarray(True)
        r = residual(x, args)
        dx = block_substitute(f, -r)
        ok = ok_f & jnp.all(jnp.isfinite(dx))
        dx = jnp.where(ok, dx, 0.0)
        dn = _wnorm_max(dx, w)
        tol = atol + rtol * _wnorm_max(x + dx, w)
        if lag:
            known = jnp.isfinite(dn_prev) & ~fresh  # θ measured with the same factors
            theta = jnp.where(known, dn / jnp.maximum(dn_prev, tiny), 0.0)
            quad = jnp.where(fresh, dn <= tol, known & (theta < 1) & (theta * dn <= (1 - theta) * tol))
            # stale factors that contract too slowly (θ > θ_max), break down, or ask for a step
            # beyond the trust region (no θ yet on a step's first iteration): the update is not
            # taken, and the next iteration refactors at the same point
            reject = ~fresh & (~ok | (known & (theta > theta_max)) | (dn > max_step))
            lin_fail = fresh & ~ok
        else:
            quad = dn <= tol
            reject = jnp.asarray(False)
            lin_fail = ~ok
        n2 = jnp.sqrt(jnp.sum((dx * w) ** 2)) if natural else jnp.sqrt(jnp.sum(r * r))

        # backtracking, a = 1, ½, ¼, …: residual 2-norm decrease ‖r(x + a·dx)‖₂ < ‖r(x)‖₂, or
        # (natural) Deuflhard's test ‖J⁻¹r(x + a·dx)‖₂ ≤ (1 − a/4)‖dx‖₂
        def ls_cond(s):
            a, acc, i = s
            return (~acc) & (i < ls_steps)

        def ls_body(s):
            a, acc, i = s
            a = jnp.where(i == 0, a, 0.5 * a)
            rb = residual(x + a * dx, args)
            if natural:
                db = block_substitute(f, -rb)
                nb = jnp.sqrt(jnp.sum((db * w) ** 2))
                acc = jnp.isfinite(nb) & (nb <= (1.0 - 0.25 * a) * n2)
            else:
                nb = jnp.sqrt(jnp.sum(rb * rb))
                acc = jnp.isfinite(nb) & (nb < n2)
            return a, acc, i + 1

        one = jnp.ones((), dtype)
        if ls_steps > 0:
            a, _, _ = jax.lax.cond(
                quad, lambda: (one, jnp.asarray(True), 0), lambda: jax.lax.while_loop(ls_cond, ls_body, (one, jnp.asarray(False), 0))
            )
        else:
            a = one
        a = jnp.minimum(a, max_step / jnp.maximum(dn, tiny))  # trust region on max|w·δx|
        x = jnp.where(reject, x, x + a * dx)
        quad = quad & ~reject
        cost = jnp.where(fresh, 4, 1)  # the iteration cap counts a lagged iteration as ¼
        out = (x, k + 1, ka + cost, dn, quad, lin & ~lin_fail, att, f if lag else None, reject,
               jnp.where(reject, inf, dn))
        if n_att == 1:
            return out
        ended = quad | lin_fail | (ka + cost >= 4 * max_iter)  # this attempt stops now ...
        failed = ended & ~(quad & ~lin_fail & jnp.all(jnp.isfinite(x)) & ok_of(x))  # ... without a solution
        restart = failed & (att == 0)
        fresh_att = (x0s[1], k + 1, jnp.asarray(0), inf, jnp.asarray(False), jnp.asarray(True), jnp.asarray(1),
                     f if lag else None, jnp.asarray(True), inf)
        return jax.tree.map(lambda u, v: jnp.where(restart, u, v), fresh_att, out)

    if lag:
        f0, valid0 = jac0
        stale0 = ~jnp.asarray(valid0)
    else:  # every iteration refactors: no factors carried
        f0, stale0 = None, jnp.asarray(True)
    init = (x0, jnp.asarray(0), jnp.asarray(0), inf, jnp.asarray(False), jnp.asarray(True), jnp.asarray(0), f0,
            stale0, inf)
    x, k, _, dn, done, lin, _, f, _, _ = jax.lax.while_loop(cond, body, init)
    conv = done & lin & jnp.all(jnp.isfinite(x)) & ok_of(x)
    rel = dn / jnp.maximum(_wnorm_max(x, w), tiny)
    return x, NewtonStats(k, jnp.where(jnp.isfinite(dn), dn, jnp.inf), conv, lin), rel, f


@_partial(jax.custom_jvp, nondiff_argnums=(0, 5, 6, 7, 8, 9, 10, 11, 12, 13))
def _increment_solve(residual, x0s, args, w, jac0, rtol, atol, max_iter, ls_steps, lin_rtol, natural, max_step,
                     accept, theta_max):
    x, st, _, f = _increment_loop(residual, x0s, args, w, rtol, atol, max_iter, ls_steps, lin_rtol, natural,
                                  max_step, accept, jac0, theta_max)
    return x, st, f


def _zero_tangent(tree):
    return jax.tree.map(lambda v: jnp.zeros_like(v) if jnp.issubdtype(v.dtype, jnp.inexact)
                        else _np.zeros(v.shape, jax.dtypes.float0), tree)


@_increment_solve.defjvp
def _increment_solve_jvp(residual, rtol, atol, max_iter, ls_steps, lin_rtol, natural, max_step, accept, theta_max,
                         primals, tangents):
    x0s, args, w, jac0 = primals
    _, dargs, _, _ = tangents
    x, st, f = _increment_solve(residual, x0s, args, w, jac0, rtol, atol, max_iter, ls_steps, lin_rtol, natural,
                                max_step, accept, theta_max)
    x = checkpoint_name(x, NEWTON_SOLUTION)
    # the exact Jacobian at the solution (the lagged factors only steered the iteration)
    J = assemble_block_tridiagonal(lambda d: residual(d, args), x)
    _, dr = jax.jvp(lambda a: residual(x, a), (args,), (dargs,))
    dx, _ = block_tridiagonal_solve(J, -dr, rtol=lin_rtol)
    return (x, st, f), (dx, _zero_tangent(st), _zero_tangent(f))


def newton_increment(residual, x0, args, weights, *, rtol=1e-10, atol=1e-12, max_iter=25, ls_steps=8, lin_rtol=0.0,
                     natural=False, max_step=float("inf"), fallback=None, accept=None, jacobian=None, theta_max=0.2):
    """Newton's method for ``residual(x, args) = 0`` (x (n, b), nearest-neighbour coupled) that
    stops on the size of the Newton correction, not of the residual:

        max|w·δx| ≤ atol + rtol·max|w·x|   (w = ``weights``, broadcast to x: e.g. 1/ℓ, 1)

    and then accepts ``x + δx`` (whose error is O(|δx|²)). The residual can be scaled in any way
    (the Newton steps are invariant under row scaling; a residual norm is not a usable test for
    stiff rods, where the round-off floor of the stiff rows lies far above any accuracy the soft
    modes need). Damping: backtracking on the 2-norm of the (row-scaled) residual, or with
    ``natural=True`` Deuflhard's natural-monotonicity test on the simplified Newton correction.
    ``fallback``: a second initial guess, tried (in the same compiled loop, with another
    ``max_iter``) when the first attempt fails or ends at a solution that ``accept(x)`` (a
    traceable predicate, e.g. "on the principal branch") refuses; ``iterations`` counts both.
    ``jacobian``: None (a fresh Jacobian at every iteration), or ``(factors, valid)`` from a
    previous solve (e.g. the last time step) for a lagged Newton that refactors only when needed
    (see :func:`_increment_loop`); then the factors it ended with are returned as well.
    Returns ``(x, NewtonStats)`` (or ``(x, NewtonStats, factors)``) with ``residual`` = last
    correction max|w·δx|. Differentiable in ``args`` (IFT, with the exact Jacobian at the solution)."""
    w = jnp.broadcast_to(jnp.asarray(weights, x0.dtype), x0.shape)
    x0s = (x0,) if fallback is None else (x0, fallback)
    jac0 = None if jacobian is None else jax.tree.map(jax.lax.stop_gradient, jacobian)
    x, st, f = _increment_solve(residual, x0s, args, jax.lax.stop_gradient(w), jac0, float(rtol), float(atol),
                                int(max_iter), int(ls_steps), float(lin_rtol), bool(natural), float(max_step), accept,
                                float(theta_max))
    if jacobian is None:
        return x, st
    return x, st, jax.tree.map(jax.lax.stop_gradient, f)


def empty_factors(n, b, dtype):
    """Placeholder block-LU factors (n blocks of size b) marked invalid: ``(factors, False)``."""
    z = jnp.zeros((n, b, b), dtype)
    return BlockLU(z, z, jnp.zeros((n, b), jnp.int32), z), jnp.asarray(False)
