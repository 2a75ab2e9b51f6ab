"""Rollouts: a scene and an integrator in, states at the requested save times out.

The whole rollout is one ``lax.scan`` (compiled once per scene structure and step count); save
times are step multiples, states are stored only at chunk ends, and with ``checkpoint=True`` each
chunk's steps are rematerialised in reverse mode in √-sized blocks, so gradient memory grows like
√T rather than T (each step is rematerialised inside its block as well: only step inputs and
converged Newton solutions are stored). ``checkpoint="steps"`` stores every step's input and
rematerialises each step once (memory ∝ T × the state, no extra forward rollout). A non-finite
state or an unconverged solve is recorded with its step; by default :func:`simulate` then raises
:class:`SimulationError` naming the step, the time and a remedy.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._checks import concrete
from .integrators.base import AbstractIntegrator, StepStats
from .newton import NEWTON_SOLUTION
from .precision import warn_roundoff
from .scene import RodState, Scene
from .xla_options import filter_jit, jit

__all__ = ["simulate", "Solution", "SimulationError", "save_steps"]

COARSE_TRACE = 1.0 + 2.0 * math.cos(0.9 * math.pi)  # trace of a rotation by 0.9·π


class SimulationError(RuntimeError):
    """A rollout produced a non-finite state or a solve did not converge."""


class Solution(eqx.Module):
    """Result of :func:`simulate`.

    ``ts`` (S,), ``states`` (a :class:`RodState` with a leading save axis S), per-save solver
    statistics over the steps since the previous save (``iterations``: max Newton iterations,
    ``residual``: max relative residual, ``converged``: all steps converged), ``failed_step``
    (first step whose state is not finite, −1 if none), ``unconverged_step`` (first step whose
    solve did not converge, −1 if none) and ``coarse_step`` (first step where the relative rotation
    of two neighbouring sections exceeded 0.9·π: the mesh is too coarse for the curvature)."""

    ts: jax.Array
    states: RodState
    iterations: jax.Array
    residual: jax.Array
    converged: jax.Array
    failed_step: jax.Array
    unconverged_step: jax.Array
    coarse_step: jax.Array
    dt: float = eqx.field(static=True)
    t0: float = eqx.field(static=True)

    @property
    def tip(self):
        """Tip (x = ℓ) positions at the save times, (S, 3)."""
        return self.states.phi[..., -1, :]


def save_steps(dt, t0, ts):
    """Step indices of save times ``ts`` (must lie on the step grid t0 + k·dt)."""
    ts = np.asarray(ts, dtype=float)
    k = np.rint((ts - t0) / dt).astype(int)
    if np.any(k < 0) or np.any(np.diff(k) < 0):
        raise ValueError("save times must be ascending and not before t0")
    err = np.abs(t0 + k * dt - ts)
    if np.any(err > 1e-6 * dt + 1e-12 * np.abs(ts)):
        i = int(np.argmax(err))
        raise ValueError(f"save time {ts[i]} is not a multiple of dt = {dt} from t0 = {t0}")
    return k


def _aggregate(a: StepStats, b: StepStats):
    return StepStats(
        jnp.maximum(a.iterations, b.iterations), jnp.maximum(a.residual, b.residual), a.converged & b.converged
    )


def _block_length(n):
    """Block length for √-checkpointing n steps: the divisor b of n within a factor 2 of √n with
    the least n/b + b (one block scan and no remainder scan: the step is compiled once, not
    twice), else ⌈√n⌉ with a remainder."""
    r = math.sqrt(n)
    divisors = [b for b in range(max(1, int(r / 2)), int(2 * r) + 1) if n % b == 0]
    return min(divisors, key=lambda b: n // b + b) if divisors else int(math.ceil(r))


def _scan_steps(body, carry, n, checkpoint, remat_steps=False, keep=(NEWTON_SOLUTION,)):
    """Run ``body`` n times; how reverse mode stores the steps depends on ``checkpoint``:

    - ``False``: every step's linearisation is stored (memory ∝ n × a step's residuals);
    - ``"steps"``: only every step's input is stored and each step is rematerialised when the
      backward pass reaches it, keeping Newton solutions (memory ∝ n × the state; one extra
      step linearisation per step, no extra Newton iterations);
    - ``True``: √n blocks, each rematerialised in reverse mode (memory ∝ √n; one extra forward
      rollout). ``remat_steps``: each step of a block is rematerialised too, keeping Newton
      solutions (and the values named in ``keep``), so a block's backward pass stores only the
      step inputs and those (explicit step 3.4–4.9×, generalized-α 1.8–3× less memory, no
      slower).

    Both checkpoints sit inside a scan, which already keeps XLA from merging a rematerialised
    step with the forward pass, so they are built with ``prevent_cse=False`` (JAX's advice for
    this case): that lets XLA hoist loop-invariant work, such as the lumped masses, out of the
    recomputed steps (explicit step, √-blocks: 2–4 % faster gradients)."""
    if n == 0:
        return carry
    if checkpoint == "steps" or (checkpoint is True and remat_steps):
        names = (NEWTON_SOLUTION,) if checkpoint == "steps" else keep
        body = jax.checkpoint(body, policy=jax.checkpoint_policies.save_only_these_names(*names), prevent_cse=False)
    run = lambda c, k: jax.lax.scan(lambda c, _: (body(c), None), c, None, length=k)[0]
    if checkpoint is not True or n < 16:
        return run(carry, n)
    b = _block_length(n)
    a, r = divmod(n, b)
    block = jax.checkpoint(lambda c: run(c, b), prevent_cse=False)
    carry = jax.lax.scan(lambda c, _: (block(c), None), carry, None, length=a)[0]
    return run(carry, r) if r else carry


def _stepper(scene, integrator, state0, t0, aux0=None):
    """``(c0, one_step)``: the rollout carry (state, aux, step index, aggregated step report, first
    non-finite / unconverged / too-coarse step) and one step on it. ``aux0``: the integrator's
    carried state at ``state0`` (default: ``integrator.init``)."""
    dtype = state0.phi.dtype
    dt = jnp.asarray(integrator.dt, dtype)
    t0 = jnp.asarray(t0, dtype)
    if aux0 is None:
        aux0 = integrator.init(scene, state0, t0)

    def one_step(c):
        state, aux, k, agg, bad, unconv, coarse = c
        t = t0 + k.astype(dtype) * dt
        state, aux, st = integrator.step(scene, state, aux, t, state0)
        k1 = k + 1
        finite = jnp.all(jnp.isfinite(state.phi)) & jnp.all(jnp.isfinite(state.omega)) & jnp.all(jnp.isfinite(state.R))
        bad = jnp.where((bad < 0) & ~finite, k1, bad)
        unconv = jnp.where((unconv < 0) & ~st.converged, k1, unconv)
        # tr(R_jᵀR_{j+1}) = 1 + 2 cos θ_j: flag θ_j > 0.9π (log near its cut: mesh too coarse)
        tr = jnp.einsum("nij,nij->n", state.R[:-1], state.R[1:])
        too_coarse = jnp.any(tr < COARSE_TRACE)
        coarse = jnp.where((coarse < 0) & too_coarse, k1, coarse)
        return state, aux, k1, _aggregate(agg, st), bad, unconv, coarse

    neg = jnp.asarray(-1, jnp.int32)
    c0 = (state0, aux0, jnp.asarray(0, jnp.int32), StepStats.ok(dtype), neg, neg, neg)
    return c0, one_step


@filter_jit
def _rollout(scene, integrator, state0, t0, chunk, n_chunks, checkpoint):
    c0, one_step = _stepper(scene, integrator, state0, t0)
    dtype = state0.phi.dtype

    def chunk_fn(c, _):
        state, aux, k, _, bad, unconv, coarse = c
        c = (state, aux, k, StepStats.ok(dtype), bad, unconv, coarse)
        c = _scan_steps(one_step, c, chunk, checkpoint, integrator.remat_steps, integrator.remat_keep)
        return c, (c[0], c[3])

    cN, (states, stats) = jax.lax.scan(chunk_fn, c0, None, length=n_chunks)
    return states, stats, cN[4], cN[5], cN[6]


@filter_jit
def _rollout_saves(scene, integrator, state0, aux0, t0, steps, n_saves):
    """Forward-only rollout with a *traced* number of saves: ``steps`` (S,) steps before each save,
    of which the first ``n_saves`` are run (the rest of the (S, …) outputs are zero padding), from
    ``state0`` with the integrator's carried state ``aux0``. One compilation serves any chunk
    length up to S, and chaining chunks with the returned aux reproduces one uninterrupted
    rollout, whatever the chunk lengths. Returns ``(states, stats, failed, unconverged, coarse,
    aux, last state, energies)``; the energies (:func:`jaxbeam.diagnostics.energies`) of the saved
    states are computed in the same program."""
    from .diagnostics import energies

    c0, one_step = _stepper(scene, integrator, state0, t0, aux0)
    dtype = state0.phi.dtype
    dt = jnp.asarray(integrator.dt, dtype)

    def one_save(c, n_steps):
        state, aux, k, _, bad, unconv, coarse = c
        c = (state, aux, k, StepStats.ok(dtype), bad, unconv, coarse)
        return jax.lax.fori_loop(0, n_steps, lambda _, cc: one_step(cc), c)

    # a while loop over the saves actually run, writing into buffers of the full capacity S
    # (padding costs one memset, not one loop iteration per padded save)
    S = steps.shape[0]
    steps = steps.astype(jnp.int32)
    spec = jax.eval_shape(lambda: (c0[0], c0[3], energies(scene, c0[0], t0)))
    bufs0 = jax.tree.map(lambda z: jnp.zeros((S,) + z.shape, z.dtype), spec)

    def body(carry):
        c, bufs, i = carry
        c = one_save(c, steps[i])
        out = (c[0], c[3], energies(scene, c[0], t0 + c[2].astype(dtype) * dt))
        bufs = jax.tree.map(lambda buf, x: jax.lax.dynamic_update_index_in_dim(buf, x, i, 0), bufs, out)
        return c, bufs, i + 1

    cN, (states, stats, es), _ = jax.lax.while_loop(lambda cr: cr[2] < jnp.minimum(n_saves, S), body,
                                                    (c0, bufs0, jnp.asarray(0, jnp.int32)))
    return states, stats, cN[4], cN[5], cN[6], cN[1], cN[0], es


@filter_jit
def _init_aux(scene, integrator, state0, t0):
    return integrator.init(scene, state0, jnp.asarray(t0, state0.phi.dtype))


def simulate(
    scene: Scene,
    integrator: AbstractIntegrator,
    state0: RodState | None = None,
    *,
    t1: float,
    t0: float = 0.0,
    ts=None,
    save_every: int | None = None,
    checkpoint: bool | str = True,
    throw: bool = True,
) -> Solution:
    """Roll out ``scene`` with ``integrator`` from ``state0`` (default: rest) over ``[t0, t1]``.

    Save times: ``ts`` (on the step grid), or every ``save_every`` steps, or only ``t1``. The
    initial state is included when ``t0`` is among the save times. ``throw=False`` returns the
    :class:`Solution` with ``failed_step``/``unconverged_step`` set instead of raising.
    ``checkpoint`` sets what reverse mode stores: ``True`` (√-blocks: memory ∝ √steps, one extra
    forward rollout), ``"steps"`` (every step's input and Newton solution: memory ∝ steps × the
    state, a fraction of ``False``'s, at about its speed: no extra forward rollout) or ``False``
    (every step's linearisation).
    Works under ``jax.jit``/``jax.vmap``/``jax.grad`` (then errors are raised by
    ``eqx.error_if`` with a message that cannot include the step: inspect the Solution)."""
    if isinstance(checkpoint, (bool, np.bool_)):
        checkpoint = bool(checkpoint)
    elif not (isinstance(checkpoint, str) and checkpoint == "steps"):
        raise ValueError(f"checkpoint must be True, False or 'steps'; got {checkpoint!r}")
    if state0 is None:
        state0 = scene.initial_state()
    elif concrete(state0.phi) is not None:
        state0.check("state0")
    dt = float(integrator.dt)
    n_total = int(round((t1 - t0) / dt))
    if n_total < 1 or abs(t0 + n_total * dt - t1) > 1e-6 * dt + 1e-12 * abs(t1):
        raise ValueError(f"t1 - t0 = {t1 - t0} must be a positive multiple of dt = {dt}")
    if ts is not None:
        k = save_steps(dt, t0, ts)
    elif save_every is not None:
        if save_every < 1 or n_total % save_every:
            raise ValueError(f"save_every = {save_every} must divide the number of steps {n_total}")
        k = np.arange(0, n_total + 1, save_every)
    else:
        k = np.array([n_total])
    if k[-1] > n_total:
        raise ValueError(f"save time beyond t1 = {t1}")
    nz = k[k > 0]
    chunk = int(np.gcd.reduce(nz)) if nz.size else n_total
    n_chunks = int(k[-1] // chunk) if nz.size else 0
    if concrete(state0.phi) is not None:
        integrator.check(scene, state0)
    warn_roundoff(scene, integrator, n_total, state0.phi.dtype)  # float32 run long enough for round-off to dominate
    if n_chunks > 0:
        t0_arr = jnp.asarray(t0, state0.phi.dtype)  # traced: chunked runs reuse one compilation
        states, stats, bad, unconv, coarse = _rollout(scene, integrator, state0, t0_arr, chunk, n_chunks, checkpoint)
    else:
        states, stats = None, None
        bad = unconv = coarse = jnp.asarray(-1, jnp.int32)
    # states after chunk c are at step (c+1)·chunk; the initial state is step 0
    picked, picked_stats = _select(state0, states, stats, jnp.asarray(k // chunk))
    sol = Solution(
        ts=jnp.asarray(t0 + k * dt, state0.phi.dtype),
        states=picked,
        iterations=picked_stats.iterations,
        residual=picked_stats.residual,
        converged=picked_stats.converged,
        failed_step=bad,
        unconverged_step=unconv,
        coarse_step=coarse,
        dt=dt,
        t0=float(t0),
    )
    if throw:
        sol = _raise_on_failure(sol, scene, integrator)
    return sol


@jit
def _select(state0, states, stats, idx):
    """The saved states and step reports at chunk indices ``idx`` (0 = the initial state), in one
    compiled call (eager indexing of every leaf cost ~20 ms per call in chunked runs)."""
    all_states = _prepend(state0, states)
    all_stats = _prepend(StepStats.ok(state0.phi.dtype), stats)
    return jax.tree.map(lambda a: a[idx], all_states), jax.tree.map(lambda a: a[idx], all_stats)


def _prepend(first, rest):
    if rest is None:
        return jax.tree.map(lambda a: a[None], first)
    return jax.tree.map(lambda a, b: jnp.concatenate([a[None].astype(b.dtype), b]), first, rest)


def _raise_on_failure(sol, scene, integrator):
    bad, unconv, coarse = concrete(sol.failed_step), concrete(sol.unconverged_step), concrete(sol.coarse_step)
    if bad is None or unconv is None or coarse is None:  # traced: cannot format the step into the message
        states = eqx.error_if(
            sol.states, (sol.failed_step >= 0) | (sol.unconverged_step >= 0) | (sol.coarse_step >= 0),
            "jaxbeam rollout produced a non-finite state, an unconverged solve or a mesh too coarse "
            "for its curvature; rerun with throw=False and read Solution.failed_step / "
            "unconverged_step / coarse_step for the step and time",
        )
        return eqx.tree_at(lambda s: s.states, sol, states)
    dt, t0 = sol.dt, sol.t0
    first = [int(x) for x in (bad, unconv, coarse) if int(x) >= 0]
    if int(coarse) >= 0 and int(coarse) == min(first):
        k = int(coarse)
        raise SimulationError(
            f"mesh too coarse at step {k} (t = {t0 + k * dt:.6g} s): two neighbouring sections turned "
            "by more than 0.9·π relative to each other, where the discrete curvature log(R_jᵀR_{j+1}) "
            "is about to wrap. Remedy: increase n_elements (or reduce the load); throw=False returns "
            "the partial Solution."
        )
    if int(unconv) >= 0 and (int(bad) < 0 or int(unconv) <= int(bad)):
        k = int(unconv)
        if type(integrator).__name__ == "ExplicitLGVI":
            remedy = "reduce dt (the rotation per step must stay below a half turn)"
        else:
            remedy = ("reduce dt, or raise max_iter; in float32 loosen the Newton tolerances "
                      "(e.g. rtol=1e-4, atol=1e-6: the float64 defaults lie below float32 round-off)")
        raise SimulationError(
            f"{type(integrator).__name__}: solve did not converge at step {k} (t = {t0 + k * dt:.6g} s). "
            f"Remedy: {remedy}; throw=False returns the partial Solution."
        )
    if int(bad) >= 0:
        k = int(bad)
        raise SimulationError(
            f"{type(integrator).__name__}: non-finite state (NaN or inf) at step {k} "
            f"(t = {t0 + k * dt:.6g} s) with dt = {dt:.3g} s. Remedy: reduce dt (see "
            "jaxbeam.explicit_stability_limit), add damping, or use an implicit integrator."
        )
    return sol
