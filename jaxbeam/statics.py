"""Static equilibria: Newton on (R³ × SO(3))^(N+1) with load continuation, stability and modes.

The unknowns are increments ``(dφ_j, dθ_j)`` (N+1, 6) about a configuration, retracted as
``φ + dφ``, ``R exp(hat(dθ))``. The residual is the negative nodal force/torque balance of
:func:`jaxbeam.applied_forces` (elastic, gravity, field, every load — follower loads and 3D end
moments included, so it is a residual, not a minimisation and its Jacobian is not symmetric);
constrained rows are the increments themselves. Force rows are scaled by ``ℓ²/EI`` and torque rows
by ``ℓ/EI`` (``EI`` the largest bending stiffness), so the tolerance is dimensionless.

Large loads use a homotopy: the scene's external loads (gravity, field, every load) are multiplied
by a load factor, or, in a sweep, every floating-point leaf of the scene is interpolated between
two scenes. The step in the homotopy parameter grows ×1.5 after a converged step and shrinks ×0.5
after a failed one (``lax.while_loop``, so it works under ``jit``/``vmap``), with a tangent
predictor. The last solve at the reached parameter is a :func:`newton_block` whose derivatives with
respect to the scene follow from the implicit function theorem (never through the iterations).

A dead end moment's body torque ``R_Nᵀ M`` is exact for any rotation; continuation carries the
configuration through turns beyond π so the unwrapped rotation Σ log λ_j is the one reached.
Stability and modes use a dense eigendecomposition of the symmetric part of the tangent stiffness
on the free dofs (fine for N ≲ 200).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .blocktri import assemble_block_tridiagonal, block_tridiagonal_solve
from .boundary import AbstractLoad
from .energy import applied_forces, internal_forces
from .fields import AbstractField
from .lie import exp_so3
from .scene import RodState, Scene

__all__ = [
    "StaticResult",
    "StaticSolveError",
    "solve_static",
    "static_sweep",
    "tangent_stiffness",
    "Modes",
    "natural_modes",
]


class StaticSolveError(RuntimeError):
    """A static solve did not reach the requested load."""


class StaticResult(eqx.Module):
    """Equilibrium ``state`` (velocities zero), internal force ``n`` and moment ``m`` per element
    (N, 3, material frame), ``converged``, ``iterations`` (Newton iterations over all load
    steps), ``steps`` (accepted load steps), ``residual`` (final scaled max-norm), ``load_factor``
    reached (1 = the full scene) and ``stability``: the smallest eigenvalue of the symmetric part
    of the tangent stiffness on the free dofs, made dimensionless by ``ℓ³/EI`` (positions) and
    ``ℓ/EI`` (rotations); negative means unstable (NaN when not computed)."""

    state: RodState
    n: jax.Array
    m: jax.Array
    converged: jax.Array
    iterations: jax.Array
    steps: jax.Array
    residual: jax.Array
    load_factor: jax.Array
    stability: jax.Array

    @property
    def tip(self):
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
    """The scene with gravity, field and every load multiplied by ``s`` (no damping/drag)."""
    s = jnp.asarray(s, scene.rod.dtype)
    return Scene(
        scene.rod,
        left=scene.left,
        right=scene.right,
        gravity=None if scene.gravity is None else s * jnp.asarray(scene.gravity, scene.rod.dtype),
        field=None if scene.field is None else _ScaledField(scene.field, s),
        loads=tuple(_ScaledLoad(l, s) for l in scene.loads),
    )


# --------------------------------------------------------------------------- residual
def _retract(base, delta):
    phi, R = base
    return phi + delta[:, :3], R @ jax.vmap(exp_so3)(delta[:, 3:])


def _scales(rod):
    L = jax.lax.stop_gradient(rod.length)
    EI = jax.lax.stop_gradient(jnp.max(rod.K[:, 1:]))
    return L, EI


def _raw_residual(scene, phi, R, t):
    """Unscaled (−f, −τ) with constrained rows zeroed."""
    f, tau = applied_forces(scene, phi, R, t)
    pf = jnp.asarray(scene.position_free())[:, None]
    rf = jnp.asarray(scene.rotation_free())[:, None]
    return jnp.where(pf, -f, 0.0), jnp.where(rf, -tau, 0.0)


def _make_residual(static, t):
    def scene_of(args):
        dA, dB, lam = args
        dyn = jax.tree.map(lambda a, b: (1 - lam) * a + lam * b, dA, dB)
        return eqx.combine(dyn, static)

    def residual(delta, base, args):
        scene = scene_of(args)
        phi, R = _retract(base, delta)
        L, EI = _scales(scene.rod)
        f, tau = applied_forces(scene, phi, R, t)
        pf = jnp.asarray(scene.position_free())[:, None]
        rf = jnp.asarray(scene.rotation_free())[:, None]
        rx = jnp.where(pf, -f * (L * L / EI), delta[:, :3])
        rt = jnp.where(rf, -tau * (L / EI), delta[:, 3:])
        return jnp.concatenate([rx, rt], -1)

    return residual, scene_of


# --------------------------------------------------------------------------- core solver
def _homotopy(static, dA, dB, phi0, R0, t, tol, max_iter, max_steps, first_step, min_step, ls_steps):
    """Continuation from the equilibrium guess (phi0, R0) of scene A (λ=0) to scene B (λ=1)."""
    residual, scene_of = _make_residual(static, t)
    dtype = phi0.dtype
    d0 = jnp.zeros(phi0.shape[:-1] + (6,), dtype)
    one = jnp.ones((), dtype)
    sg = jax.lax.stop_gradient
    dA, dB = sg(dA), sg(dB)

    def newton(base, lam):
        return _newton(residual, base, (dA, dB, lam), d0, tol, max_iter, ls_steps)

    def tangent(base, lam):
        J = assemble_block_tridiagonal(lambda d: residual(d, base, (dA, dB, lam)), d0)
        _, dr = jax.jvp(lambda l: residual(d0, base, (dA, dB, l)), (lam,), (one,))
        x, ok = block_tridiagonal_solve(J, -dr, rtol=0.0)
        return jnp.where(ok & jnp.all(jnp.isfinite(x)), x, 0.0)

    base = (phi0, R0)

    def cond(c):
        base, lam, step, k, it, acc, ok = c
        return ok & (lam < 1) & (k < max_steps)

    def body(c):
        base, lam, step, k, it, acc, ok = c
        lam_try = jnp.minimum(lam + step, one)
        dl = lam_try - lam
        pred = _retract(base, dl * tangent(base, lam))
        new, st = newton(pred, lam_try)
        good = st.converged
        base = jax.tree.map(lambda a, b: jnp.where(good, a, b), new, base)
        lam = jnp.where(good, lam_try, lam)
        grow = jnp.where(st.iterations <= 6, 1.5, 1.0)
        step = jnp.where(good, step * grow, 0.5 * step)
        return base, lam, step, k + 1, it + st.iterations, acc + good, step >= min_step

    init = (base, 0.0 * one, first_step * one, jnp.asarray(0), jnp.asarray(0), jnp.asarray(0), jnp.asarray(True))
    base, lam, step, k, it, acc, ok = jax.lax.while_loop(cond, body, init)
    return base, lam, it, acc


def _tol(tol, rod):
    """Tolerance on the scaled residual, never below its round-off floor ~ eps·(EA ℓ²/EI)·(ℓ/h).
    Computed in the graph (from stop-gradient rod values), so it also holds when the rod's
    stiffnesses are traced (differentiating with respect to them)."""
    sg = jax.lax.stop_gradient
    L, EA, EI, h = (sg(jnp.asarray(x)) for x in (rod.length, rod.C, rod.K[:, 1:], rod.h))
    floor = 10 * jnp.finfo(h.dtype).eps * jnp.max(EA) * L**2 / jnp.max(EI) * L / jnp.min(h)
    return jnp.maximum(jnp.asarray(tol, h.dtype), floor)


class _Stats(eqx.Module):
    iterations: jax.Array
    residual: jax.Array
    converged: jax.Array


def _newton(residual, base0, args, d0, tol, max_iter, ls_steps):
    """Newton on increments: block-tridiagonal Jacobian (coloured JVPs), O(N) block LU (only
    exact zero pivots count as breakdown: the rod Jacobians are badly scaled, not singular),
    backtracking on the residual 2-norm; stops early when the residual explodes."""
    r0 = residual(d0, base0, args)
    n0 = jnp.linalg.norm(r0)

    def cond(c):
        base, r, k, ok = c
        return (jnp.max(jnp.abs(r)) > tol) & (k < max_iter) & ok

    def body(c):
        base, r, k, ok = c
        J = assemble_block_tridiagonal(lambda d: residual(d, base, args), d0)
        dx, lin = block_tridiagonal_solve(J, -r, rtol=0.0)
        dx = jnp.where(lin, dx, 0.0)
        nr = jnp.linalg.norm(r)

        def ls_cond(s):
            a, rn, i = s
            return ~(jnp.linalg.norm(rn) < nr) & (i < ls_steps)

        def ls_body(s):
            a, rn, i = s
            a = 0.5 * a
            return a, residual(a * dx, base, args), i + 1

        one = jnp.ones((), r.dtype)
        a, rn, _ = jax.lax.while_loop(ls_cond, ls_body, (one, residual(dx, base, args), 0))
        new = _retract(base, a * dx)
        rnew = residual(d0, new, args)
        fine = lin & jnp.all(jnp.isfinite(rnew)) & (jnp.linalg.norm(rnew) < 1e6 * (n0 + tol))
        return new, rnew, k + 1, ok & fine

    base, r, k, ok = jax.lax.while_loop(cond, body, (base0, r0, jnp.asarray(0), jnp.asarray(True)))
    res = jnp.max(jnp.abs(r))
    return base, _Stats(k, res, (res <= tol) & ok & jnp.all(jnp.isfinite(r)))


def _implicit(residual, base, args):
    """Identity on a converged ``base`` whose tangent w.r.t. ``args`` is the IFT solve
    ``dδ = −J⁻¹ ∂r/∂args · dargs`` (J at the solution, held constant). Written without
    ``custom_jvp`` so no traced value of an enclosing ``jit`` is captured by a rule: the increment
    ``δ − stop_gradient(δ)`` is exactly zero in value and carries the IFT tangent (forward and
    reverse mode, through the scan-based block solve)."""
    sg = jax.lax.stop_gradient
    base = sg(base)
    d0 = jnp.zeros(base[0].shape[:-1] + (6,), base[0].dtype)
    J = jax.tree.map(sg, assemble_block_tridiagonal(lambda d: residual(d, base, sg(args)), d0))
    r = residual(d0, base, args)
    dd, ok = block_tridiagonal_solve(J, -r, rtol=0.0)
    dd = jnp.where(ok, dd, 0.0)
    return _retract(base, dd - sg(dd))


def _stiffness_dense(scene, phi, R, t):
    """Dense tangent stiffness ∂(−f,−τ)/∂(dφ,dθ) (6(N+1) square), node-major, constrained rows
    and columns zeroed."""
    n1 = phi.shape[0]
    d0 = jnp.zeros((n1, 6), phi.dtype)

    def r(delta):
        p, Rr = _retract((phi, R), delta)
        a, b = _raw_residual(scene, p, Rr, t)
        return jnp.concatenate([a, b], -1)

    Jb = assemble_block_tridiagonal(r, d0)
    K = jnp.zeros((n1, 6, n1, 6), phi.dtype)
    i = jnp.arange(n1)
    K = K.at[i, :, i, :].set(Jb.diag)
    K = K.at[i[1:], :, i[:-1], :].set(Jb.lower)
    K = K.at[i[:-1], :, i[1:], :].set(Jb.upper)
    return K.reshape(6 * n1, 6 * n1)


def _free_mask(scene):
    pf, rf = scene.position_free(), scene.rotation_free()
    return np.concatenate([np.repeat(pf[:, None], 3, 1), np.repeat(rf[:, None], 3, 1)], 1).reshape(-1)


def tangent_stiffness(scene, state_or_phi, R=None, t=0.0):
    """Tangent stiffness on the free dofs: ``(K, free)`` with ``K`` the dense Jacobian of
    ``−(f, τ)`` w.r.t. ``(dφ_j, dθ_j)`` (node-major, 6 per node) restricted to the free dofs
    (boolean mask ``free`` over the 6(N+1) dofs). Not symmetric for follower loads."""
    phi, R = (state_or_phi.phi, state_or_phi.R) if R is None else (state_or_phi, R)
    free = _free_mask(scene)
    K = _stiffness_dense(scene, phi, R, t)
    return K[np.ix_(free, free)], free


def _stability(scene, phi, R, t):
    L, EI = _scales(scene.rod)
    K, free = tangent_stiffness(scene, phi, R, t)
    s = np.tile(np.array([1, 1, 1, 0, 0, 0], bool), phi.shape[0])[free]
    d = jnp.where(s, L * jnp.sqrt(L / EI), jnp.sqrt(L / EI))
    Ks = K * d[:, None] * d[None, :]
    if _conservative(scene):
        return jnp.linalg.eigvalsh(0.5 * (Ks + Ks.T))[0]
    # follower loads / 3D end moments: the tangent is not symmetric; its symmetric part says
    # nothing about stability, so use the smallest real part of the eigenvalues (CPU eig)
    ev = jax.pure_callback(lambda a: np.linalg.eigvals(a).real.min().astype(a.dtype),
                           jax.ShapeDtypeStruct((), Ks.dtype), Ks)
    return ev


def _conservative(scene):
    from .boundary import DistributedForce, EndForce
    return all(isinstance(l, (EndForce, DistributedForce)) and not l.follower for l in scene.loads)


@eqx.filter_jit
def _solve_core(static, dA, dB, lam_b, phi0, R0, t, opts):
    tol, max_iter, max_steps, first_step, min_step, ls_steps, stability, t = opts
    tol = _tol(tol, eqx.combine(dB, static).rod)
    base, lam, it, acc = _homotopy(static, dA, dB, phi0, R0, t, tol, max_iter, max_steps,
                                   first_step, min_step, ls_steps)
    # attach IFT derivatives w.r.t. the scenes' leaves at the reached parameter
    residual, scene_of = _make_residual(static, t)
    d0 = jnp.zeros(phi0.shape[:-1] + (6,), phi0.dtype)
    lam = jax.lax.stop_gradient(lam)
    base = _implicit(residual, jax.lax.stop_gradient(base), (dA, dB, lam))
    scene = scene_of((dA, dB, lam))
    phi, R = base
    r = residual(d0, jax.lax.stop_gradient(base), (dA, dB, lam))
    res = jnp.max(jnp.abs(r))
    conv = (lam >= 1) & (res <= tol)
    n, m = internal_forces(scene.rod, phi, R)
    stab = _stability(scene, phi, R, t) if stability else jnp.full((), jnp.nan, phi.dtype)
    state = RodState(phi, R, jnp.zeros_like(phi), jnp.zeros_like(phi))
    # map the homotopy parameter to the load factor
    lf = (1 - lam) * lam_b[0] + lam * lam_b[1]
    return StaticResult(state, n, m, conv, it, acc, res, lf, stab)


def _start(scene, init, t):
    if init is None:
        st = scene.initial_state()
    elif isinstance(init, StaticResult):
        st = init.state
    else:
        st = init
    st = scene.apply_boundary(st, jnp.asarray(t, scene.rod.dtype), st)
    return st.phi, st.R


def _raise(res, what):
    c = np.asarray(res.converged) if not isinstance(res.converged, jax.core.Tracer) else None
    if c is not None and not np.all(c):
        lf = np.asarray(res.load_factor).ravel()
        raise StaticSolveError(
            f"{what} did not converge: reached load factor {lf.min():.4g} of the requested level "
            f"(residual {float(np.max(np.asarray(res.residual))):.3g}, {int(np.max(np.asarray(res.iterations)))} "
            "Newton iterations). Try a better initial guess (init=), a smaller first_step, more "
            "max_steps, or a finer mesh; pass raise_on_failure=False to get the partial result.")


def solve_static(scene: Scene, init=None, *, load_factor=1.0, start_factor=None, t=0.0, tol=1e-10,
                 max_iter=12, max_steps=200, first_step=0.25, min_step=1e-4, ls_steps=12,
                 stability=True, raise_on_failure=True) -> StaticResult:
    """Equilibrium of ``scene`` with its external loads (gravity, field, loads) scaled by
    ``load_factor``, by load continuation from ``start_factor`` (default 0, or ``load_factor``
    when ``init`` is given: a warm start) at time ``t`` (for loads with ``scale(t)``).

    ``init``: an initial configuration (:class:`RodState` or a previous :class:`StaticResult`),
    default the rest shape. ``tol``: max-norm of the scaled residual. The continuation tries
    ``first_step`` (fraction of the load range) first, grows steps ×1.5 after easy converged steps
    and halves them after failures, giving up below ``min_step`` or after ``max_steps`` tries.
    Damping and drag are ignored. Differentiable (IFT) w.r.t. every floating-point leaf of
    ``scene`` and ``load_factor``. Jittable and vmappable with ``raise_on_failure=False``."""
    phi0, R0 = _start(scene, init, t)
    if start_factor is None:
        start_factor = 0.0 if init is None else load_factor
    dtype = scene.rod.dtype
    lf = jnp.asarray(load_factor, dtype)
    sf = jnp.asarray(start_factor, dtype)
    A, B = scaled_scene(scene, sf), scaled_scene(scene, lf)
    dA, static = eqx.partition(A, eqx.is_inexact_array)
    dB, _ = eqx.partition(B, eqx.is_inexact_array)
    opts = (float(tol), int(max_iter), int(max_steps), float(first_step), float(min_step), int(ls_steps), bool(stability), float(t))
    res = _solve_core(static, dA, dB, jnp.stack([sf, lf]), phi0, R0, None, opts)
    if raise_on_failure:
        _raise(res, "solve_static")
    return res


def static_sweep(scenes: Scene, init=None, *, load_factors=None, t=0.0, tol=1e-10, max_iter=12,
                 max_steps=100, first_step=1.0, min_step=1e-4, ls_steps=12, stability=True,
                 raise_on_failure=True) -> StaticResult:
    """Quasi-static sweep in one compiled ``lax.scan``: warm-started equilibria of a sequence.

    Either ``scenes`` is one scene and ``load_factors`` (K,) the load levels, or ``scenes`` is a
    scene whose floating-point leaves carry a leading axis K (e.g. ``jax.vmap`` of a scene
    constructor over field values). Each equilibrium continues from the previous one (a homotopy
    that interpolates the scenes' leaves). Returns a :class:`StaticResult` with a leading axis K."""
    if load_factors is not None:
        lfs = jnp.asarray(load_factors, scenes.rod.dtype)
        base_scene = scenes
        stacked = jax.vmap(lambda s: eqx.partition(scaled_scene(base_scene, s), eqx.is_inexact_array)[0])(lfs)
        _, static = eqx.partition(scaled_scene(base_scene, 0.0), eqx.is_inexact_array)
        first = base_scene if init is None else None
        A0 = eqx.partition(scaled_scene(base_scene, 0.0 if init is None else lfs[0]), eqx.is_inexact_array)[0]
        lf0 = jnp.asarray(0.0 if init is None else lfs[0], lfs.dtype)
    else:
        dyn, static0 = eqx.partition(scenes, eqx.is_inexact_array)
        K = jax.tree.leaves(dyn)[0].shape[0]
        lfs = jnp.ones((K,), scenes.rod.dtype) if True else None
        one = lambda k: eqx.combine(jax.tree.map(lambda x: x[k], dyn), static0)
        s0 = one(0)
        stacked = jax.vmap(lambda d: eqx.partition(scaled_scene(eqx.combine(d, static0), 1.0), eqx.is_inexact_array)[0])(dyn)
        _, static = eqx.partition(scaled_scene(s0, 1.0), eqx.is_inexact_array)
        base_scene = s0
        # start: the first scene's loads from zero (or from init)
        A0 = eqx.partition(scaled_scene(s0, 0.0 if init is None else 1.0), eqx.is_inexact_array)[0]
        lf0 = jnp.asarray(0.0 if init is None else 1.0, lfs.dtype)
    phi0, R0 = _start(base_scene, init, t)
    dtype = base_scene.rod.dtype
    opts = (float(tol), int(max_iter), int(max_steps), float(first_step), float(min_step), int(ls_steps), bool(stability), float(t))
    res = _sweep_core(static, A0, lf0, stacked, lfs, phi0, R0, None, opts)
    if raise_on_failure:
        _raise(res, "static_sweep")
    return res


@eqx.filter_jit
def _sweep_core(static, A0, lf0, stacked, lfs, phi0, R0, t, opts):
    def step(carry, xs):
        dA, lfa, phi, R = carry
        dB, lfb = xs
        r = _solve_core(static, dA, dB, jnp.stack([lfa, lfb]), phi, R, t, opts)
        return (dB, lfb, r.state.phi, r.state.R), r

    _, res = jax.lax.scan(step, (A0, lf0, phi0, R0), (stacked, lfs))
    return res


# --------------------------------------------------------------------------- modes
class Modes(eqx.Module):
    """Natural angular frequencies ``omega`` (k,) rad/s (negative values: ``−√|ω²|`` of an
    unstable mode), ``frequencies`` in Hz and mode shapes ``shapes`` (k, N+1, 6): ``(dφ, dθ)``
    per node, mass-normalised (xᵀ M x = 1)."""

    omega: jax.Array
    shapes: jax.Array

    @property
    def frequencies(self):
        return self.omega / (2 * jnp.pi)


def natural_modes(scene: Scene, equilibrium=None, n_modes=6, t=0.0) -> Modes:
    """Small vibrations about an equilibrium (a :class:`StaticResult` or :class:`RodState`;
    default the rest state): the generalised eigenproblem ``K x = ω² M x`` on the free dofs with
    the symmetric part of the tangent stiffness (prestress, field and follower loads included) and
    ``M = diag(m_j, m_j, m_j, J_j)`` (lumped). Dense ``eigh``: N ≲ 200."""
    st = scene.initial_state() if equilibrium is None else (
        equilibrium.state if isinstance(equilibrium, StaticResult) else equilibrium)
    return _modes(scene, st.phi, st.R, jnp.asarray(t, st.phi.dtype), int(n_modes))


@eqx.filter_jit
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
