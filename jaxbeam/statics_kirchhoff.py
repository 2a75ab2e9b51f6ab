"""Equilibria of the Kirchhoff (inextensible, unshearable) rod: the constrained equations (3.2).

Unknowns per node ``(dφ_j, dθ_j, λ̃)`` (9; the multiplier layout of :mod:`jaxbeam.constraints`),
residual: the nodal force/torque balance with the constraint forces ``f_c(q, λ)`` (rows scaled by
``ℓ²/EI`` and ``ℓ/EI`` as in :mod:`jaxbeam.statics`) and the constraints ``g_e = ε_e − ε₀_e``;
multipliers ``λ = λ̃·EI/ℓ²``. Newton (:func:`jaxbeam.newton.newton_block`: block-tridiagonal
saddle-point Jacobian, O(N) block LU, line search) inside adaptive load continuation
(``lax.while_loop``; steps ×1.5 after easy converged steps, ×½ after failures), then one final
solve at the reached load whose derivatives follow from the implicit function theorem. The
internal force of the result is the multiplier (``StaticResult.n = λ``, material frame).
Stability: the smallest eigenvalue of the tangent stiffness (Hessian of the Lagrangian) projected
onto the constraint tangent space of the free dofs, in O(N) from the inertia of the symmetrised
saddle-point Jacobian (its negative-pivot count less the number of constraints, by Haynsworth's
theorem) and shift-invert subspace iteration with its block LU; ``stability="dense"``: by a dense
SVD null space and eigendecomposition (O(N³)).
Reached through :func:`jaxbeam.solve_static` when ``scene.constraint`` is set.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import constraints as K
from .blocktri import assemble_block_tridiagonal
from .energy import applied_forces, internal_forces
from .lie import exp_so3
from .newton import newton_block
from .scene import RodState
from .xla_options import filter_jit

__all__ = ["solve_static_kirchhoff"]


def _scales(rod):
    sg = jax.lax.stop_gradient
    return sg(rod.length), sg(jnp.max(rod.K[:, 1:]))


def _retract(base, delta):
    phi, R, lt = base
    return phi + delta[:, :3], R @ jax.vmap(exp_so3)(delta[:, 3:6]), lt + delta[:, 6:]


def _make_residual(static, off):
    def scene_of(args):
        dA, dB, lam, _ = args
        dyn = jax.tree.map(lambda a, b: (1 - lam) * a + lam * b, dA, dB)
        return eqx.combine(dyn, static)

    def residual(delta, base, args):
        scene = scene_of(args)
        t = args[3]
        rod = scene.rod
        phi, R, lt = _retract(base, delta)
        L, EI = _scales(rod)
        _, lam = K.unpack(jnp.concatenate([delta[:, :6], lt], -1), off)
        f, tau = applied_forces(scene, phi, R, t)
        fc, tc = K.constraint_forces(rod, phi, R, lam * EI / L**2)
        pf = jnp.asarray(scene.position_free())[:, None]
        rf = jnp.asarray(scene.rotation_free())[:, None]
        rx = jnp.where(pf, -(f + fc) * (L * L / EI), delta[:, :3])
        rt = jnp.where(rf, -(tau + tc) * (L / EI), delta[:, 3:6])
        g = K.constraint_violation(rod, phi, R)
        return K.pack_rows(jnp.concatenate([rx, rt], -1), g, jnp.concatenate([delta[:, :6], lt], -1), off)

    return residual, scene_of


def _dense_scalings(scene, n):
    """Index sets and scalings of the constrained tangent stiffness: free dofs ``qi`` and constraint
    rows ``gi`` of the (N+1)·9 unknowns, the row scaling of the force/torque rows (ℓ²/EI, ℓ/EI) and
    ``D = (√(ℓ³/EI), √(ℓ/EI))`` (the stiffness in the variables ``x̂ = D⁻¹ x`` is ``D K D``)."""
    free6 = np.concatenate([np.repeat(scene.position_free()[:, None], 3, 1),
                            np.repeat(scene.rotation_free()[:, None], 3, 1)], 1)
    q = np.zeros((n, 9), bool)
    q[:, :6] = free6
    off = K.offset(scene)
    g = np.zeros((n, 9), bool)
    g[(slice(1, None) if off else slice(None, -1)), 6:] = True
    L, EI = _scales(scene.rod)
    is_pos9 = np.zeros((n, 9), bool)
    is_pos9[:, :3] = True
    row_s = jnp.where(is_pos9, L * L / EI, L / EI)
    D = jnp.where(is_pos9, jnp.sqrt(L**3 / EI), jnp.sqrt(L / EI))
    return q, g, off, row_s, D


def _stability_dense(residual, base, args, scene):
    """Smallest eigenvalue of the constrained tangent stiffness on the free dofs (dimensionless;
    the smallest real part for non-conservative loads): ``Zᵀ D K D Z`` with ``Z`` an orthonormal
    basis of the null space of ``G D`` (dense Jacobian and SVD, O(N³))."""
    from .statics_base import conservative_loads

    n = base[0].shape[0]
    d0 = jnp.zeros((n, 9), base[0].dtype)
    J = jax.jacfwd(lambda d: residual(d.reshape(n, 9), base, args).reshape(-1))(d0.reshape(-1))
    q, g, _, row_s, D = _dense_scalings(scene, n)
    qi, gi = np.nonzero(q.reshape(-1))[0], np.nonzero(g.reshape(-1))[0]
    row_s, D = row_s.reshape(-1)[qi], D.reshape(-1)[qi]
    # true stiffness (undo the row scaling ℓ²/EI, ℓ/EI), then D K D; the constraint G x = G D x̂
    Kqq = (J[qi][:, qi] / row_s[:, None]) * D[:, None] * D[None, :]
    G = J[gi][:, qi] * D[None, :]
    _, _, Vt = jnp.linalg.svd(G)
    Z = Vt[G.shape[0]:].T  # G has full row rank 3N on the free dofs when one end is free
    Kr = Z.T @ Kqq @ Z
    if conservative_loads(scene):
        return jnp.linalg.eigvalsh(0.5 * (Kr + Kr.T))[0]
    ev = jax.pure_callback(lambda a: np.linalg.eigvals(a).real.min().astype(a.dtype),
                           jax.ShapeDtypeStruct((), Kr.dtype), Kr)
    return ev


def _stability_kkt(residual, base, args, scene):
    """:func:`_stability_dense`'s value in O(N): the saddle-point Jacobian (9×9 blocks) scaled to
    the symmetric ``[D K D, D Gᵀ H c; c H G D, 0]`` (``H = diag(h_e)``, ``c = EI/ℓ²``; clamped dofs
    and the unused multiplier slot decoupled with unit diagonal), whose inertia less the 3N
    constraint rows is that of the reduced stiffness ``Zᵀ D K D Z`` (Haynsworth), and whose
    shifted solves apply the reduced inverse: :func:`jaxbeam.statics.lowest_mode`."""
    from .blocktri import BlockTridiagonal
    from .statics_base import conservative_loads, lowest_mode

    n = base[0].shape[0]
    dtype = base[0].dtype
    J = assemble_block_tridiagonal(lambda d: residual(d, base, args), jnp.zeros((n, 9), dtype))
    q, g, off, row_s, D = _dense_scalings(scene, n)
    L, EI = _scales(scene.rod)
    h = jax.lax.stop_gradient(scene.rod.h)
    hslot = jnp.concatenate([jnp.ones((1,), dtype), h] if off else [h, jnp.ones((1,), dtype)])
    qj, gj = jnp.asarray(q), jnp.asarray(g)
    r = jnp.where(qj, D / row_s, jnp.where(gj, hslot[:, None] * EI / L**2, 1.0))
    keep = jnp.asarray((np.arange(9)[None, :] >= 6) | q, dtype)  # clamped columns dropped (δ = 0 there)
    c = jnp.where(qj, D, 1.0) * keep
    unit = jax.vmap(jnp.diag)(1.0 - keep)  # the clamped rows δ = 0 keep their unit diagonal
    S = BlockTridiagonal(r[1:, :, None] * J.lower * c[:-1, None, :], r[:, :, None] * J.diag * c[:, None, :] + unit,
                         r[:-1, :, None] * J.upper * c[1:, None, :])
    lam, _ = lowest_mode(S, qj, qj, conservative_loads(scene), offset=int(g.sum()))
    return lam


@filter_jit
def _core(static, dA, dB, lam_b, phi0, R0, t, tol, max_iter, max_steps, first_step, min_step, stability, dense=False):
    scene_b = eqx.combine(dB, static)
    off = K.offset(scene_b)
    residual, scene_of = _make_residual(static, off)
    dtype = phi0.dtype
    n = phi0.shape[0]
    d0 = jnp.zeros((n, 9), dtype)
    base0 = (phi0, R0, jnp.zeros((n, 3), dtype))
    sg = jax.lax.stop_gradient
    dA_, dB_ = sg(dA), sg(dB)
    one = jnp.ones((), dtype)

    def newton(base, lam):
        return newton_block(residual, _retract, base, (dA_, dB_, lam, t), d0, rtol=0.0, atol=tol,
                            max_iter=max_iter, ls_steps=8, lin_rtol=0.0)

    def cond(c):
        base, lam, step, k, it, acc, ok = c
        return ok & (lam < 1) & (k < max_steps)

    def body(c):
        base, lam, step, k, it, acc, ok = c
        lam_try = jnp.minimum(lam + step, one)
        new, st = newton(base, lam_try)
        good = st.converged
        base = jax.tree.map(lambda a, b: jnp.where(good, a, b), new, base)
        lam = jnp.where(good, lam_try, lam)
        step = jnp.where(good, step * jnp.where(st.iterations <= 6, 1.5, 1.0), 0.5 * step)
        return base, lam, step, k + 1, it + st.iterations, acc + good, step >= min_step

    init = (base0, 0.0 * one, first_step * one, jnp.asarray(0), jnp.asarray(0), jnp.asarray(0), jnp.asarray(True))
    base, lam, _, _, it, acc, _ = jax.lax.while_loop(cond, body, init)
    lam = sg(lam)
    # final solve at the reached load: implicit-function-theorem derivatives w.r.t. the scene
    base, st = newton_block(residual, _retract, sg(base), (dA, dB, lam, t), d0, rtol=0.0, atol=tol,
                            max_iter=max_iter, ls_steps=8, lin_rtol=0.0)
    scene = scene_of((dA, dB, lam, t))
    phi, R, lt = base
    r = residual(d0, sg(base), (dA, dB, lam, t))
    res = jnp.max(jnp.abs(r))
    conv = (lam >= 1) & (res <= tol)
    L, EI = _scales(scene.rod)
    _, lam_el = K.unpack(jnp.concatenate([d0[:, :6], lt], -1), off)
    n_int = lam_el * EI / L**2
    _, m = internal_forces(scene.rod, phi, R)
    stab_fn = _stability_dense if dense else _stability_kkt
    stab = stab_fn(residual, sg(base), (dA, dB, lam, t), scene) if stability else jnp.full((), jnp.nan, dtype)
    state = RodState(phi, R, jnp.zeros_like(phi), jnp.zeros_like(phi))
    lf = (1 - lam) * lam_b[0] + lam * lam_b[1]
    nan = jnp.full((), jnp.nan, dtype)
    return state, n_int, m, conv, it + st.iterations, acc, res, lf, stab, nan, jnp.asarray(False)


def solve_static_kirchhoff(scene, phi0, R0, *, start_factor, load_factor, t, tol, max_iter, max_steps, first_step,
                           min_step, stability, dense=False):
    """The constrained static solve behind :func:`jaxbeam.solve_static` (see the module
    docstring); returns the fields of :class:`~jaxbeam.StaticResult` as a tuple. ``dense``: the
    stability by a dense eigendecomposition instead of the O(N) inertia and subspace iteration."""
    from .statics_base import scaled_scene

    dtype = scene.rod.dtype
    sf, lf = jnp.asarray(start_factor, dtype), jnp.asarray(load_factor, dtype)
    A, B = scaled_scene(scene, sf), scaled_scene(scene, lf)
    dA, static = eqx.partition(A, eqx.is_inexact_array)
    dB, _ = eqx.partition(B, eqx.is_inexact_array)
    return _core(static, dA, dB, jnp.stack([sf, lf]), phi0, R0, jnp.asarray(t, dtype), float(tol), int(max_iter),
                 int(max_steps), float(first_step), float(min_step), bool(stability), bool(dense))


def static_result_kirchhoff(scene, init, *, load_factor, start_factor, t, tol, max_iter, max_steps, first_step,
                            min_step, continuation, branch, stability, throw, dense=False):
    """:func:`jaxbeam.solve_static` for a constrained scene: load continuation only
    (``continuation="arclength"`` and ``branch="stable"`` are refused with that reason);
    ``throw``: raise :class:`~jaxbeam.StaticSolveError` if it does not converge."""
    from .statics_base import StaticResult, raise_if_unconverged, start_configuration

    if continuation != "load":
        raise ValueError("continuation: the Kirchhoff (constrained) static solve supports only continuation='load'")
    if branch != "path":
        raise ValueError("branch: the Kirchhoff (constrained) static solve supports only branch='path'")
    phi0, R0 = start_configuration(scene, init, t)
    if start_factor is None:
        start_factor = 0.0 if init is None else load_factor
    K.check_constraint(scene, RodState(phi0, R0, jnp.zeros_like(phi0), jnp.zeros_like(phi0)), rtol=1e-6)
    out = solve_static_kirchhoff(scene, phi0, R0, start_factor=start_factor, load_factor=load_factor, t=t, tol=tol,
                                 max_iter=max(int(max_iter), 25), max_steps=max_steps, first_step=first_step,
                                 min_step=min_step, stability=stability, dense=dense)
    res = StaticResult(*out)
    if throw:
        raise_if_unconverged(res, "solve_static")
    return res
