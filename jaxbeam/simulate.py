"""Rollouts: a scene and an integrator in, states at the requested save times out.

The whole rollout is one ``lax.scan`` (compiled once per scene structure and step count); save
times are step multiples, states are stored only at chunk ends, and with
``checkpoint=RecursiveCheckpoint()`` (the default) each chunk's steps are rematerialised in
reverse mode in √-sized blocks, so gradient memory grows like √T rather than T (each step is
rematerialised inside its block as well: only step inputs and converged Newton solutions are
stored). ``StepCheckpoint()`` stores every step's input and rematerialises each step once (memory
∝ T × the state, no extra forward rollout); ``NoCheckpoint()`` stores every step's linearisation
(:mod:`jaxbeam.checkpointing`). A non-finite state or an unconverged solve is recorded with its
step, and ``Solution.result`` is the :class:`~jaxbeam.RESULTS` item of the first failure; by
default :func:`simulate` then raises :class:`SimulationError` naming the step, the time and the
item's remedy.

Save times given as a traced array (``ts`` computed inside ``jax.jit``) are saved by the
rollout itself: the scan carries a buffer of the saved states and a pointer to the next save,
and writes the state into it when the step reaches that save's step (O(state) per step; the
buffer passes through the √-checkpointing unchanged). Save times off the step grid are refused,
saved at the nearest step or interpolated between the two steps around them (``off_grid``).
"""

from __future__ import annotations

import math
import warnings
from fractions import Fraction

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._checks import concrete
from .checkpointing import (
    AbstractCheckpoint,
    NoCheckpoint,
    RecursiveCheckpoint,
    StepCheckpoint,
    as_checkpoint,
    default_block_length,
)
from .geometry.lie import exp_so3, log_so3, mm, mtm
from .integrators.base import AbstractIntegrator, StepStats
from .integrators.outcome import RESULTS, SimulationError, Solution, failure_message, first_failure
from .model.scene import RodState, Scene
from .runtime.precision import warn_roundoff
from .runtime.xla_options import filter_jit, jit
from .solvers.newton import NEWTON_SOLUTION

__all__ = ["SimulationError", "Solution", "save_steps", "simulate"]

COARSE_TRACE = 1.0 + 2.0 * math.cos(0.9 * math.pi)  # trace of a rotation by 0.9·π

#: Default ``max_steps`` of :func:`simulate`: a run with more steps is refused before it starts.
MAX_STEPS = 100_000_000
#: Estimated wall time (s) above which :func:`simulate` warns before a run starts.
LONG_RUN_S = 600.0
#: Rough forward cost of one step on one CPU core, ``a + b·N`` seconds for N elements (the
#: order of magnitude of ``benchmarks/results/scaling.json``): explicit integrators, implicit ones.
_STEP_COST = {"explicit": (5e-6, 1e-6), "implicit": (2e-4, 4e-5)}
OFF_GRID = ("error", "nearest", "interpolate")
#: Default ``checkpoint`` of :func:`simulate`: √-blocks.
DEFAULT_CHECKPOINT = RecursiveCheckpoint()


def _grid_tol(dt, ts, eps=1e-12):
    """How far a save time may sit from its step and still count as on the step grid."""
    return 1e-6 * dt + eps * np.abs(ts)


def save_steps(dt, t0, ts):
    """Step indices of save times ``ts`` (must lie on the step grid t0 + k·dt; the error says
    which is off, by how much, and what to pass instead)."""
    ts = np.atleast_1d(np.asarray(ts, dtype=float))
    if np.any(np.diff(ts) < 0) or np.any(ts < t0 - _grid_tol(dt, t0)):
        raise ValueError("save times must be ascending and not before t0")
    k = np.rint((ts - t0) / dt).astype(np.int64)
    if np.any(np.abs(t0 + k * dt - ts) > _grid_tol(dt, ts)):
        raise ValueError(_off_grid_message(dt, t0, ts, None))
    return np.maximum(k, 0)


def grid_step(dt, t0, times, max_shrink=10.0):
    """The largest step ``≤ dt`` that puts every time of ``times`` on the grid ``t0 + k·step``
    (the times read as decimals with up to 12 significant digits), or ``None`` if it would be
    more than ``max_shrink`` times smaller than ``dt``."""
    vals = [Fraction(float(t) - float(t0)).limit_denominator(10**12) for t in np.atleast_1d(times)]
    vals = [v for v in vals if v > 0]
    if not vals:
        return float(dt)
    den = math.lcm(*(v.denominator for v in vals))
    g = Fraction(math.gcd(*(v.numerator * (den // v.denominator) for v in vals)), den)
    step = g / math.ceil(g / Fraction(float(dt)) - Fraction(1, 10**9))
    step = float(step)
    if step < dt / max_shrink * (1 - 1e-9):
        return None
    x = (np.atleast_1d(np.asarray(times, float)) - t0) / step
    return step if np.all(np.abs(x - np.rint(x)) <= 1e-6) else None


def _off_grid_message(dt, t0, ts, t1):
    """The error of save times off the step grid: which one, by how much, the two ``off_grid``
    options and a step that would put them on the grid."""
    x = (ts - t0) / dt
    k = np.rint(x)
    err = np.abs(t0 + k * dt - ts)
    off = err > _grid_tol(dt, ts)
    i = int(np.argmax(off))
    kf = int(np.floor(x[i]))
    fit = grid_step(dt, t0, np.append(ts, t1) if t1 is not None else ts)
    hint = (f"; or choose dt = {fit:.12g} s, which puts every save time{' and t1' if t1 is not None else ''} on "
            "the step grid." if fit is not None else
            "; no step within a factor 10 of dt puts every save time on one grid.")
    return (
        f"save time ts[{i}] = {ts[i]:.12g} s is not on the step grid t0 + k·dt (t0 = {t0:.12g} s, dt = {dt:.6g} s): "
        f"it lies {x[i] - kf:.3g}·dt after step {kf}, {err[i]:.3g} s from the nearest step "
        f"({int(np.sum(off))} of {ts.size} save times are off the grid). Pass off_grid='nearest' to save at the "
        "nearest step (Solution.ts then holds the times saved) or off_grid='interpolate' to interpolate between the "
        f"two steps around each save time{hint}"
    )


def _save_plan(dt, t0, t1, n_total, ts, off_grid):
    """Concrete save times ``ts`` → ``(kf, kc, w, times)``: each save is the state at step ``kf``
    moved a fraction ``w`` towards step ``kc`` (``kc = kf + 1`` for a time interpolated between
    steps, else ``kc = kf`` and ``w = 0``); ``times`` are the times of what is returned."""
    ts = np.atleast_1d(np.asarray(ts, dtype=float))
    if ts.ndim != 1 or ts.size == 0:
        raise ValueError(f"ts must be a non-empty 1-D array of save times; got shape {ts.shape}")
    if not np.all(np.isfinite(ts)):
        raise ValueError("ts contains NaN or inf")
    if np.any(np.diff(ts) < 0):
        i = int(np.argmax(np.diff(ts) < 0))
        raise ValueError(f"save times must be ascending; ts[{i + 1}] = {ts[i + 1]:.12g} < ts[{i}] = {ts[i]:.12g}")
    tol = _grid_tol(dt, max(abs(t0), abs(t1)))
    if ts[0] < t0 - tol or ts[-1] > t1 + tol:
        raise ValueError(f"save times must lie in [t0, t1] = [{t0:.12g}, {t1:.12g}] s; got {ts[0]:.12g} … {ts[-1]:.12g}")
    x = (ts - t0) / dt
    k = np.clip(np.rint(x), 0, n_total).astype(np.int64)
    off = np.abs(t0 + k * dt - ts) > _grid_tol(dt, ts)
    if not np.any(off) or off_grid == "nearest":
        return k, k, np.zeros(ts.size), t0 + k * dt
    if off_grid == "error":
        raise ValueError(_off_grid_message(dt, t0, ts, t1))
    kf = np.where(off, np.clip(np.floor(x), 0, n_total - 1), k).astype(np.int64)
    kc = np.where(off, kf + 1, kf)
    return kf, kc, np.where(off, x - kf, 0.0), ts


def _traced_save_plan(dt, t0, n_total, ts, off_grid, dtype):
    """:func:`_save_plan` for save times that are tracers (``ts`` computed under ``jit``): the
    same rounding in JAX operations; an off-grid time with ``off_grid="error"`` or a time outside
    ``[t0, t1]`` is raised at run time by ``eqx.error_if`` (returned as a flag)."""
    ts = jnp.asarray(ts)
    if ts.ndim != 1 or ts.shape[0] == 0:
        raise ValueError(f"ts must be a non-empty 1-D array of save times; got shape {ts.shape}")
    dtype = jnp.result_type(ts.dtype, dtype) if jnp.issubdtype(ts.dtype, jnp.floating) else dtype
    ts = ts.astype(dtype)
    eps = max(1e-12, 4 * float(jnp.finfo(dtype).eps))
    x = (ts - t0) / dt
    tol = (1e-6 * dt + eps * jnp.abs(ts)) / dt  # in steps
    k = jnp.round(x)
    on = jnp.abs(x - k) <= tol
    bad = (x < -tol) | (x > n_total + tol) | ~jnp.isfinite(x)
    k = jnp.clip(k, 0, n_total).astype(jnp.int32)
    if off_grid != "interpolate":
        if off_grid == "error":
            bad = bad | ~on
        return k, k, jnp.zeros_like(ts), (t0 + k.astype(dtype) * dt), jnp.any(bad)
    kf = jnp.where(on, k, jnp.clip(jnp.floor(x), 0, n_total - 1).astype(jnp.int32))
    kc = jnp.where(on, kf, kf + 1)
    w = jnp.where(on, 0.0, jnp.clip(x - kf.astype(dtype), 0.0, 1.0)).astype(dtype)
    return kf, kc, w, ts, jnp.any(bad)


def _stability_report(report, integrator):
    if isinstance(report, str):
        return report
    return f"none ({type(integrator).__name__} has no step-size stability check)"


def _static_time(name, x):
    c = concrete(x)
    if c is None or np.ndim(c) != 0:
        raise ValueError(
            f"{name} must be a concrete number: it fixes the number of steps, which the compiled rollout "
            f"needs when it is built; got {'a traced value (under jit/grad/vmap)' if c is None else f'shape {np.shape(c)}'}. "
            f"Pass {name} as a Python float (jax.jit(..., static_argnames=...) for a jitted argument)")
    return float(c)


def _format_duration(s):
    for unit, size in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if s >= size:
            return f"{s / size:.2g} {unit}"
    return f"{s:.2g} s"


def _check_step_count(n, span, dt, scene, integrator, max_steps):
    """Refuse a run of more than ``max_steps`` steps, and warn about one whose rough estimated
    wall time exceeds :data:`LONG_RUN_S`, before anything is compiled."""
    N = int(scene.rod.n_elements)
    explicit = type(integrator).__name__ in ("ExplicitLGVI", "PlanarLGVI")
    a, b = _STEP_COST["explicit" if explicit else "implicit"]
    wall = n * (a + b * N)
    rough = (f"roughly {_format_duration(wall)} of wall time (a rough figure: about {b * 1e6:.2g} µs per element "
             f"and step for {'an explicit' if explicit else 'an implicit'} integrator on one CPU core, N = {N}, "
             "forward only; a gradient costs a few times more)")
    remedy = ("raise dt (jaxbeam.explicit_stability_limit(scene).dt_max is the largest stable explicit step; "
              "GeneralizedAlpha takes steps set by the motion)" if explicit else "raise dt")
    if max_steps is not None and n > max_steps:
        raise ValueError(
            f"t1 - t0 = {span:.6g} s at dt = {dt:.3g} s is {n:.3g} steps, more than max_steps = {max_steps:.3g}: "
            f"{rough}. Remedy: {remedy}, shorten t1, or pass max_steps=None to run anyway.")
    if wall > LONG_RUN_S:
        warnings.warn(f"jaxbeam.simulate: {n:.3g} steps (t1 - t0 = {span:.6g} s at dt = {dt:.3g} s) take {rough}. "
                      f"To shorten it: {remedy} or shorten t1.", stacklevel=3)


def _aggregate(a: StepStats, b: StepStats):
    return StepStats(
        jnp.maximum(a.iterations, b.iterations), jnp.maximum(a.residual, b.residual), a.converged & b.converged
    )


_block_length = default_block_length  # the default √-block length of RecursiveCheckpoint


def _scan_steps(body, carry, n, checkpoint, remat_steps=False, keep=(NEWTON_SOLUTION,), after=None):
    """Run ``body`` n times; how reverse mode stores the steps depends on ``checkpoint`` (a
    :class:`~jaxbeam.checkpointing.AbstractCheckpoint`):

    - :class:`NoCheckpoint`: every step's linearisation is stored (memory ∝ n × a step's residuals);
    - :class:`StepCheckpoint`: only every step's input is stored and each step is rematerialised
      when the backward pass reaches it, keeping Newton solutions (memory ∝ n × the state; one
      extra step linearisation per step, no extra Newton iterations);
    - :class:`RecursiveCheckpoint`: √n blocks (or ``block_length``), each rematerialised in
      reverse mode (memory ∝ √n; one extra forward rollout). ``remat_steps``: each step of a
      block is rematerialised too, keeping Newton
      solutions (and the values named in ``keep``), so a block's backward pass stores only the
      step inputs and those (several times less memory than storing a block's linearisations,
      no slower).

    Both checkpoints sit inside a scan, which already keeps XLA from merging a rematerialised
    step with the forward pass, so they are built with ``prevent_cse=False`` (JAX's advice for
    this case): that lets XLA hoist loop-invariant work, such as the lumped masses, out of the
    recomputed steps.

    ``after(c, extra) -> (c, extra)``: applied after every step outside the step's checkpoint,
    on the carry ``(c, extra)`` (the save buffers of a rollout with traced save steps: linear
    updates, so reverse mode stores only their indices, not the buffers, per step)."""
    if not isinstance(checkpoint, (RecursiveCheckpoint, StepCheckpoint, NoCheckpoint)):
        raise TypeError(f"unknown checkpointing strategy {checkpoint!r}")
    if n == 0:
        return carry
    per_step = isinstance(checkpoint, StepCheckpoint)
    recursive = isinstance(checkpoint, RecursiveCheckpoint)
    if per_step or (recursive and remat_steps):
        names = (NEWTON_SOLUTION,) if per_step else keep
        body = jax.checkpoint(body, policy=jax.checkpoint_policies.save_only_these_names(*names), prevent_cse=False)
    if after is not None:
        step = body
        body = lambda c: after(step(c[0]), c[1])
    run = lambda c, k: jax.lax.scan(lambda c, _: (body(c), None), c, None, length=k)[0]
    b = checkpoint.blocks(n) if recursive else None
    if b is None:
        return run(carry, n)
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
def _rollout_at(scene, integrator, state0, t0, ks, n_steps, checkpoint):
    """Rollout of ``n_steps`` steps saving the states at the steps ``ks`` (M,) (ascending, may
    repeat, may be traced): the scan carries an (M, state) buffer and the index of the next save,
    and writes the state when the step count reaches it. Returns ``(states, stats, failed,
    unconverged, coarse)``, states and step reports (over the steps since the previous save) at
    ``ks``; a repeated step gets the state of its first slot."""
    c0, one_step = _stepper(scene, integrator, state0, t0)
    dtype = state0.phi.dtype
    ks = ks.astype(jnp.int32)
    M = ks.shape[0]
    ok = StepStats.ok(dtype)
    bufs0 = jax.tree.map(lambda a: jnp.broadcast_to(a, (M,) + a.shape), (state0, ok))
    ptr0 = jnp.sum(ks <= 0).astype(jnp.int32)

    def save(c, extra):
        bufs, ptr = extra
        state, aux, k, agg = c[:4]
        j = jnp.minimum(ptr, M - 1)
        hit = (ptr < M) & (ks[j] == k)

        def put(buf, x):
            old = jax.lax.dynamic_index_in_dim(buf, j, 0, keepdims=False)
            return jax.lax.dynamic_update_index_in_dim(buf, jnp.where(hit, x, old), j, 0)

        bufs = jax.tree.map(put, bufs, (state, agg))
        ptr = jnp.where(hit, jnp.sum(ks <= k).astype(jnp.int32), ptr)
        agg = jax.tree.map(lambda a, b: jnp.where(hit, a, b), ok, agg)
        return (state, aux, k, agg) + c[4:], (bufs, ptr)

    cN, (bufs, _) = _scan_steps(one_step, (c0, (bufs0, ptr0)), n_steps, checkpoint, integrator.remat_steps,
                                integrator.remat_keep, after=save)
    first = jnp.searchsorted(ks, ks, side="left")
    states, stats = jax.tree.map(lambda b: b[first], bufs)
    return states, stats, cN[4], cN[5], cN[6]


@jit
def _pick(states, stats, pos_f, pos_c, w):
    """Saves ``i``: the state at slot ``pos_f[i]`` moved a fraction ``w[i]`` towards slot
    ``pos_c[i]`` — positions and velocities linearly, rotations along the geodesic
    ``R_a exp(w log(R_aᵀR_b))`` — and the two slots' step reports combined."""
    a = jax.tree.map(lambda x: x[pos_f], states)
    b = jax.tree.map(lambda x: x[pos_c], states)
    ww = w.astype(a.phi.dtype)[:, None, None]
    lin = lambda x, y: x + ww * (y - x)
    rel = jax.vmap(jax.vmap(log_so3))(mtm(a.R, b.R)) * ww
    R = mm(a.R, jax.vmap(jax.vmap(exp_so3))(rel))
    st = _aggregate(jax.tree.map(lambda x: x[pos_f], stats), jax.tree.map(lambda x: x[pos_c], stats))
    return RodState(lin(a.phi, b.phi), R, lin(a.v, b.v), lin(a.omega, b.omega)), st


@filter_jit
def rollout_saves(scene, integrator, state0, aux0, t0, steps, n_saves):
    """Forward-only rollout with a *traced* number of saves: ``steps`` (S,) steps before each save,
    of which the first ``n_saves`` are run (the rest of the (S, …) outputs are zero padding), from
    ``state0`` with the integrator's carried state ``aux0``. One compilation serves any chunk
    length up to S, and chaining chunks with the returned aux reproduces one uninterrupted
    rollout, whatever the chunk lengths. Returns ``(states, stats, failed, unconverged, coarse,
    aux, last state, energies)``; the energies (:func:`jaxbeam.model.diagnostics.energies`) of the saved
    states are computed in the same program."""
    from .model.diagnostics import energies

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
def init_aux(scene, integrator, state0, t0):
    """The integrator's carried state at ``state0`` and time ``t0`` (compiled once per scene structure)."""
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
    checkpoint: AbstractCheckpoint | bool | str = DEFAULT_CHECKPOINT,
    throw: bool = True,
    off_grid: str = "error",
    max_steps: int | None = MAX_STEPS,
) -> Solution:
    """Roll out ``scene`` with ``integrator`` from ``state0`` (default: rest) over ``[t0, t1]``.

    Save times: ``ts``, or every ``save_every`` steps, or only ``t1``. The initial state is
    included when ``t0`` is among the save times. ``ts`` may be a traced array (computed inside
    ``jax.jit``; its length is static). Save times off the step grid ``t0 + k·dt`` are, by
    ``off_grid``: ``"error"`` (a ``ValueError`` naming the time, the options and a ``dt`` that puts
    the times on the grid), ``"nearest"`` (saved at the nearest step; ``Solution.ts`` holds those
    steps' times) or ``"interpolate"`` (interpolated between the two steps around each time:
    positions and velocities linearly, rotations along the geodesic ``R_a exp(s·log(R_aᵀR_b))``).
    ``throw=False`` returns the :class:`Solution` with ``result`` (a :class:`~jaxbeam.RESULTS`
    item) and ``failed_step``/``unconverged_step``/``coarse_step`` set instead of raising.
    ``checkpoint`` sets what reverse mode stores (:mod:`jaxbeam.checkpointing`):
    :class:`~jaxbeam.RecursiveCheckpoint` ``(block_length=None)`` (√-blocks: memory ∝ √steps, one
    extra forward rollout), :class:`~jaxbeam.StepCheckpoint` (every step's input and Newton
    solution: memory ∝ steps × the state, a fraction of :class:`~jaxbeam.NoCheckpoint`'s, at about
    its speed: no extra forward rollout) or :class:`~jaxbeam.NoCheckpoint` (every step's
    linearisation). The former spellings ``True``, ``"steps"`` and ``False`` still work for one
    release, with a ``DeprecationWarning``.
    ``max_steps``: a run of more steps is refused before it starts, with a rough wall-time
    estimate (``None`` lifts the limit); a run estimated at over ten minutes is warned about.
    Works under ``jax.jit``/``jax.vmap``/``jax.grad``: host-side checks that need concrete values
    (the explicit stability estimate) are skipped when the scene is traced, and
    ``Solution.stability_check`` says so; errors are raised by ``eqx.error_if`` with a message
    that cannot include the step (inspect the Solution). ``t0``, ``t1`` and ``dt`` must be
    concrete: they fix the number of steps."""
    checkpoint = as_checkpoint(checkpoint)
    if off_grid not in OFF_GRID:
        raise ValueError(f"off_grid must be one of {', '.join(map(repr, OFF_GRID))}; got {off_grid!r}")
    if max_steps is not None and not (isinstance(max_steps, (int, np.integer)) and max_steps >= 1):
        raise ValueError(f"max_steps must be a positive integer or None; got {max_steps!r}")
    if state0 is None:
        state0 = scene.initial_state()
    elif concrete(state0.phi) is not None:
        state0.check("state0")
    dt = concrete(integrator.dt)
    if dt is None or np.ndim(dt) != 0:
        raise ValueError("integrator.dt must be a concrete number: it fixes the number of steps")
    dt = float(dt)
    if not dt > 0:
        raise ValueError(f"dt must be positive; got {dt}")
    t0, t1 = _static_time("t0", t0), _static_time("t1", t1)
    n_total = int(round((t1 - t0) / dt))
    _check_step_count(n_total, t1 - t0, dt, scene, integrator, max_steps)
    if n_total < 1 or abs(t0 + n_total * dt - t1) > 1e-6 * dt + 1e-12 * abs(t1):
        fit = grid_step(dt, t0, [t1]) if t1 > t0 else None
        raise ValueError(f"t1 - t0 = {t1 - t0} must be a positive multiple of dt = {dt}"
                         + (f"; dt = {fit:.12g} s would fit" if fit is not None and n_total >= 1 else ""))
    dtype = state0.phi.dtype
    traced_ts = ts is not None and concrete(ts) is None
    if traced_ts:
        kf, kc, w, times, bad_ts = _traced_save_plan(dt, t0, n_total, ts, off_grid, dtype)
    elif ts is not None:
        kf, kc, w, times = _save_plan(dt, t0, t1, n_total, ts, off_grid)
    elif save_every is not None:
        if save_every < 1 or n_total % save_every:
            raise ValueError(f"save_every = {save_every} must divide the number of steps {n_total}")
        kf = kc = np.arange(0, n_total + 1, save_every)
    else:
        kf = kc = np.array([n_total])
    stability = _stability_report(integrator.check(scene, state0), integrator)
    warn_roundoff(scene, integrator, n_total, dtype)  # float32 run long enough for round-off to dominate
    t0_arr = jnp.asarray(t0, dtype)  # traced: chunked runs reuse one compilation
    if traced_ts or np.any(kf != kc):
        # save steps known only at run time, or interpolation between steps: saved by the rollout
        S = kf.shape[0]
        interp = off_grid == "interpolate"
        k_all = jnp.concatenate([kf, kc]) if interp else jnp.asarray(kf)
        order = jnp.argsort(k_all, stable=True)
        pos = jnp.zeros_like(order).at[order].set(jnp.arange(order.shape[0], dtype=order.dtype))
        n_run = n_total if traced_ts else int(np.max(kc))
        states, stats, bad, unconv, coarse = _rollout_at(scene, integrator, state0, t0_arr, k_all[order], n_run,
                                                         checkpoint)
        picked, picked_stats = _pick(states, stats, pos[:S], pos[S:] if interp else pos, jnp.asarray(w))
        if traced_ts:
            msg = ("jaxbeam.simulate: a save time of the traced ts lies outside [t0, t1] or is not finite"
                   + ("" if off_grid != "error" else ", or is off the step grid t0 + k·dt (pass "
                      "off_grid='nearest' or 'interpolate', or choose dt so that every save time is a step)"))
            picked = eqx.error_if(picked, bad_ts, msg)
    else:
        k = kf
        nz = k[k > 0]
        chunk = int(np.gcd.reduce(nz)) if nz.size else n_total
        n_chunks = int(k[-1] // chunk) if nz.size else 0
        if n_chunks > 0:
            states, stats, bad, unconv, coarse = _rollout(scene, integrator, state0, t0_arr, chunk, n_chunks,
                                                          checkpoint)
        else:
            states, stats = None, None
            bad = unconv = coarse = jnp.asarray(-1, jnp.int32)
        # states after chunk c are at step (c+1)·chunk; the initial state is step 0
        picked, picked_stats = _select(state0, states, stats, jnp.asarray(k // chunk))
        times = t0 + k * dt
    sol = Solution(
        ts=jnp.asarray(times, dtype),
        states=picked,
        iterations=picked_stats.iterations,
        residual=picked_stats.residual,
        converged=picked_stats.converged,
        failed_step=bad,
        unconverged_step=unconv,
        coarse_step=coarse,
        dt=dt,
        t0=float(t0),
        stability_check=stability,
        result=first_failure(bad, unconv, coarse, integrator.unconverged_result),
    )
    if throw:
        sol = check_solution(sol, scene, integrator)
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


def _contact_hint(scene, integrator):
    """What to try when a scene with wall contact fails: the penalty is the stiffest term."""
    if scene.contact is None:
        return ""
    k = concrete(scene.contact.stiffness)
    stiff = f" (stiffness {float(np.max(k)):.3g} N/m²)" if k is not None else ""
    rho = getattr(integrator, "rho_inf", None)
    damp = (f"; with contact, GeneralizedAlpha(rho_inf=0.0) damps the unresolved penalty modes an impact excites "
            f"(this run: rho_inf = {rho:g})" if isinstance(rho, (int, float)) and rho > 0 else "")
    return (f", in a scene with wall contact{stiff}: contact may be too stiff for the step{damp}; switch fields "
            "and loads on over a few steps instead of at once, or soften the penalty (Contact.for_rod with a "
            "larger tolerance)")


def check_solution(sol, scene, integrator):
    """Raise :class:`SimulationError` for the earliest failure of ``sol`` (its :class:`RESULTS`
    item's message, with the integrator, step and time put in), or return ``sol``. Traced step
    reports (under ``jit``/``vmap``/``grad``): ``eqx.error_if`` per failure kind, with the item's
    message but without the step."""
    unconverged = integrator.unconverged_result
    result = first_failure(sol.failed_step, sol.unconverged_step, sol.coarse_step, unconverged)
    steps = ((RESULTS.mesh_too_coarse, sol.coarse_step), (RESULTS.nonfinite_state, sol.failed_step),
             (unconverged, sol.unconverged_step))
    if any(concrete(k) is None for _, k in steps):  # traced: cannot format the step into the message
        states = sol.states
        for item, _ in steps:
            states = eqx.error_if(states, result == item, (
                f"jaxbeam rollout ({type(integrator).__name__}): {failure_message(item, partial=False)} "
                "Rerun with throw=False and read Solution.result and failed_step / unconverged_step / "
                "coarse_step for the step and time"))
        return eqx.tree_at(lambda s: s.states, sol, states)
    if bool(result == RESULTS.successful):
        return sol
    item, k = next((it, int(concrete(k))) for it, k in steps if bool(result == it))
    detail = f" with dt = {sol.dt:.3g} s" if item is RESULTS.nonfinite_state else ""
    detail += _contact_hint(scene, integrator) if item is not RESULTS.mesh_too_coarse else ""
    raise SimulationError(failure_message(item, step=k, time=sol.t0 + k * sol.dt, who=type(integrator).__name__,
                                          detail=detail))
