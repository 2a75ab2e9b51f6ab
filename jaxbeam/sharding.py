"""Batches sharded over devices: many rollouts, gradients or equilibria at once.

A *batch* is any pytree whose array leaves share a leading batch axis ``B`` (a scene built with
``jax.vmap`` of its constructor, a dict of parameter arrays, a :class:`RodState` with a leading
axis, ...); non-array leaves (Python numbers, strings, static module fields) are the same for every
sample and are compiled in. :func:`sharded_map` applies a per-sample function to every sample with
``jax.vmap`` inside ``jax.shard_map`` over a 1-D device mesh whose only axis is ``"batch"``: each
device runs the vmapped function on its ``B / n_devices`` samples, with no communication between
devices. When ``B`` is not a multiple of the device count the batch is padded by repeating its
last sample and the padding is sliced off the results, so results equal those of ``jax.vmap``
(each sample is computed by the same code, only on another device).

Convenience wrappers: :func:`batch_simulate` (rollouts of a batch of scenes), :func:`batch_value_and_grad`
(per-sample loss and gradient), :func:`batch_static` (equilibria of a batch of scenes);
:func:`stack` and :func:`broadcast` build batches. :func:`init_distributed` joins several processes
(hosts) into one JAX cluster, after which ``jax.devices()`` — the default mesh — spans all of them;
see ``docs/distributed.md``.

Devices: all visible devices by default (``jax.devices()``: the GPUs, or the CPU devices, of every
process). On a CPU-only machine, XLA exposes one CPU device unless told otherwise; set
``XLA_FLAGS=--xla_force_host_platform_device_count=K`` (or ``jax.config.update("jax_num_cpu_devices",
K)``) before JAX initialises its backend to get ``K`` devices that run in parallel threads.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from .runtime.xla_options import filter_jit

__all__ = [
    "ShardedMap",
    "CompiledShardedMap",
    "sharded_vmap",
    "sharded_map",
    "batch_simulate",
    "batch_value_and_grad",
    "batch_static",
    "batch_mesh",
    "batch_size",
    "stack",
    "broadcast",
    "init_distributed",
]

AXIS = "batch"


# --------------------------------------------------------------------------- batches
def batch_size(batch) -> int:
    """Length of the leading axis shared by every array leaf of ``batch`` (``ValueError`` if the
    leaves disagree or there is none)."""
    leaves = [x for x in jax.tree.leaves(batch) if eqx.is_array(x)]
    if not leaves:
        raise ValueError("batch has no array leaves: nothing to map over")
    sizes = {int(x.shape[0]) for x in leaves if x.ndim}
    if len(sizes) != 1 or any(x.ndim == 0 for x in leaves):
        shapes = sorted({tuple(x.shape) for x in leaves})[:4]
        raise ValueError(f"every array leaf of the batch needs the same leading batch axis; got shapes {shapes}")
    return sizes.pop()


def stack(trees):
    """One batch from a sequence of pytrees of equal structure (array leaves stacked on a new
    leading axis; non-array leaves must be equal and are kept once)."""
    trees = list(trees)
    if not trees:
        raise ValueError("stack needs at least one tree")
    return jax.tree.map(lambda *xs: jnp.stack(xs) if eqx.is_array(xs[0]) else xs[0], *trees)


def broadcast(tree, n: int):
    """A batch of ``n`` copies of ``tree`` (array leaves broadcast to a leading axis ``n``)."""
    return jax.tree.map(lambda a: jnp.broadcast_to(a, (n,) + a.shape) if eqx.is_array(a) else a, tree)


def batch_mesh(devices=None) -> Mesh:
    """The 1-D mesh ``Mesh(devices, ("batch",))``; ``devices`` default ``jax.devices()`` (global:
    every process's devices after :func:`init_distributed`)."""
    devices = jax.devices() if devices is None else list(devices)
    return Mesh(np.array(devices, dtype=object), (AXIS,))


def _pad_rows(x, n_pad):
    if n_pad == 0:
        return x
    xp = np if isinstance(x, np.ndarray) else jnp
    return xp.concatenate([x, xp.repeat(x[-1:], n_pad, axis=0)], axis=0)


def _is_traced(tree):
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(tree))


# --------------------------------------------------------------------------- the sharded map
class ShardedMap:
    """``fn`` mapped over a batch, sharded over a 1-D ``"batch"`` device mesh.

    ``ShardedMap(fn, devices=None, pad=True)(batch)`` equals ``eqx.filter_vmap(fn)(batch)``:
    array leaves of ``batch`` are split along their leading axis over the devices, each device
    runs ``vmap(fn)`` on its share (``jax.shard_map``, no collectives), and the per-sample outputs
    come back with a leading batch axis (non-array outputs once, unbatched). ``pad=True`` pads a
    batch whose size is not a multiple of the device count by repeating its last sample and slices
    the padding off; ``pad=False`` raises ``ValueError`` instead.

    The compiled function is cached per batch structure (shapes, dtypes, static leaves), so keep
    one ``ShardedMap`` per ``fn`` for repeated calls. Callable eagerly or under ``jax.jit`` /
    ``jax.grad`` (then the batch is resharded by the compiler).

    Several processes (:func:`init_distributed`): every process calls with the *same full batch*
    (same values); each process uploads only its devices' rows and the results are gathered on
    every process (``multihost_utils.process_allgather``) as NumPy arrays, unless
    ``gather=False``, which returns the global, process-spanning ``jax.Array`` padded to a
    multiple of the device count.
    """

    def __init__(self, fn, *, devices=None, pad: bool = True, gather: bool = True):
        self.fn = fn
        self.mesh = batch_mesh(devices)
        self.n_devices = int(self.mesh.devices.size)
        self.sharding = NamedSharding(self.mesh, P(AXIS))
        self.pad = bool(pad)
        self.gather = bool(gather)
        self._run = filter_jit(self._mapped)

    def __repr__(self):
        return f"ShardedMap({getattr(self.fn, '__name__', self.fn)!r}, n_devices={self.n_devices})"

    # traced body: shard_map of the vmapped function over the padded batch
    def _mapped(self, batch):
        dyn, static = eqx.partition(batch, eqx.is_array)
        out_static = []

        def local(d):
            out = eqx.filter_vmap(lambda x: self.fn(eqx.combine(x, static)))(d)
            arrays, rest = eqx.partition(out, eqx.is_array)
            out_static.append(rest)
            return arrays

        arrays = jax.shard_map(local, mesh=self.mesh, in_specs=P(AXIS), out_specs=P(AXIS), check_vma=False)(dyn)
        return eqx.combine(arrays, out_static[-1])

    def padded_size(self, b: int) -> int:
        """Batch size after padding ``b`` samples to a multiple of the device count."""
        return -(-b // self.n_devices) * self.n_devices

    def prepare(self, batch):
        """``(padded batch placed on the mesh, B)``: the input :meth:`__call__` compiles for."""
        b = batch_size(batch)
        bp = self.padded_size(b)
        if bp != b and not self.pad:
            raise ValueError(f"batch size {b} is not a multiple of the {self.n_devices} devices (pad=False)")
        dyn, static = eqx.partition(batch, eqx.is_array)
        if _is_traced(dyn):
            dyn = jax.tree.map(lambda x: _pad_rows(x, bp - b), dyn)
        elif jax.process_count() == 1:
            dyn = jax.device_put(jax.tree.map(lambda x: _pad_rows(x, bp - b), dyn), self.sharding)
        else:  # several processes: each one uploads only the rows of its own devices
            def glob(x):
                host = _pad_rows(np.asarray(x), bp - b)
                return jax.make_array_from_callback(host.shape, self.sharding, lambda idx: host[idx])

            dyn = jax.tree.map(glob, dyn)
        return eqx.combine(dyn, static), b

    def lower(self, batch):
        """Lowered sharded computation for ``batch`` (after padding; an ``equinox`` ``Lowered``
        whose ``.lowered`` is the ``jax.stages.Lowered``)."""
        padded, _ = self.prepare(batch)
        return self._run.lower(padded)

    def compile(self, batch) -> CompiledShardedMap:
        """Compile ahead of time for batches shaped like ``batch``: the result is called like the
        ``ShardedMap`` and has ``memory_analysis()`` / ``cost_analysis()`` of the executable
        (on CPU and GPU, figures per device: each device holds ``padded_size(B) / n_devices``
        samples)."""
        return CompiledShardedMap(self, self.lower(batch).compile())

    def __call__(self, batch):
        return self._finish(self._run, batch)

    def _finish(self, run, batch):
        padded, b = self.prepare(batch)
        out = run(padded)
        arrays, static = eqx.partition(out, eqx.is_array)
        if _is_traced(arrays):
            return eqx.combine(jax.tree.map(lambda x: x[:b], arrays), static)
        if not all(x.is_fully_addressable for x in jax.tree.leaves(arrays)):
            if not self.gather:
                return out
            from jax.experimental import multihost_utils

            arrays = multihost_utils.process_allgather(arrays, tiled=True)
        if b != self.padded_size(b) or isinstance(jax.tree.leaves(arrays)[0], np.ndarray):
            arrays = jax.tree.map(lambda x: x[:b], arrays)
        return eqx.combine(arrays, static)


class CompiledShardedMap:
    """A :class:`ShardedMap` compiled for one batch structure (:meth:`ShardedMap.compile`)."""

    def __init__(self, smap: ShardedMap, compiled):
        self.smap, self._compiled = smap, compiled

    def __call__(self, batch):
        return self.smap._finish(self._compiled, batch)

    def memory_analysis(self):
        """XLA's memory figures (``temp_size_in_bytes``, ``argument_size_in_bytes``, ...)."""
        return self._compiled.compiled.memory_analysis()

    def cost_analysis(self):
        return self._compiled.compiled.cost_analysis()


def sharded_vmap(fn, *, devices=None, pad: bool = True, gather: bool = True) -> ShardedMap:
    """``fn`` (one sample → pytree) as a function of a batch, sharded over ``devices`` (default
    all); see :class:`ShardedMap`. Reuse the returned object to reuse its compilation."""
    return ShardedMap(fn, devices=devices, pad=pad, gather=gather)


def sharded_map(fn, batch, *, devices=None, pad: bool = True, gather: bool = True):
    """Apply the per-sample function ``fn`` to every sample of ``batch`` (a pytree whose array
    leaves have a leading batch axis), sharded over a 1-D ``"batch"`` mesh of ``devices``
    (default ``jax.devices()``). Equal to ``eqx.filter_vmap(fn)(batch)``; batch sizes that do not
    divide the device count are padded by repeating the last sample and the padding is removed
    (``pad=False``: ``ValueError``). Compiles on every call for a new ``fn``: for repeated calls
    keep a :func:`sharded_vmap`. Example::

        scenes = jax.vmap(lambda g: jb.Scene(rod, gravity=g))(gravities)      # batch of 1000
        tips = jb.sharded_map(lambda s: jb.simulate(s, integ, t1=0.1).tip[-1], scenes)
    """
    return _cached_map(fn, devices, pad, gather)(batch)


def _cached_map(fn, devices, pad, gather):
    try:
        return _map_cache(fn, None if devices is None else tuple(devices), pad, gather, jax.device_count())
    except TypeError:  # unhashable fn
        return ShardedMap(fn, devices=devices, pad=pad, gather=gather)


@functools.lru_cache(maxsize=64)
def _map_cache(fn, devices, pad, gather, _n_global):
    return ShardedMap(fn, devices=devices, pad=pad, gather=gather)


# --------------------------------------------------------------------------- wrappers
def _hashable(x):
    if isinstance(x, (list, tuple)):
        return tuple(_hashable(v) for v in x)
    if isinstance(x, (np.ndarray, jax.Array)):
        return tuple(np.asarray(x).ravel().tolist())
    return x


class _Rollout(eqx.Module):
    integrator: object
    kwargs: tuple
    with_state: bool

    def __call__(self, sample):
        scene, state0 = sample if self.with_state else (sample, None)
        from .simulate import simulate

        return simulate(scene, self.integrator, state0, throw=False, **dict(self.kwargs))


def batch_simulate(scenes, integrator, states0=None, *, devices=None, pad: bool = True, throw: bool = True,
                   check: bool = True, **simulate_kwargs):
    """Rollouts of a batch of scenes, sharded over the devices.

    ``scenes``: a :class:`~jaxbeam.Scene` whose array leaves carry a leading batch axis ``B``
    (``jax.vmap`` of a scene constructor, :func:`stack` of scenes or :func:`broadcast` of one);
    ``states0``: ``None`` (each scene's rest state) or a :class:`~jaxbeam.RodState` with the same
    leading axis. ``simulate_kwargs`` (``t1``, ``t0``, ``ts``, ``save_every``, ``checkpoint``) are
    passed to :func:`jaxbeam.simulate` and shared by all samples. Returns one
    :class:`~jaxbeam.Solution` with a leading axis ``B`` on every array (``sol.tip``: (B, S, 3)).

    ``check``: run the integrator's checks (the explicit stability estimate) on the first sample
    before compiling. ``throw``: raise :class:`~jaxbeam.SimulationError` naming the failed samples
    if any rollout went non-finite, did not converge or met a too-coarse mesh (otherwise read
    ``failed_step`` / ``unconverged_step`` / ``coarse_step``, (B,), −1 where fine).
    """
    if check and not _is_traced(scenes):
        first = jax.tree.map(lambda a: a[0] if eqx.is_array(a) else a, scenes)
        s0 = first.initial_state() if states0 is None else jax.tree.map(lambda a: a[0], states0)
        integrator.check(first, s0)
    kw = tuple(sorted((k, _hashable(v)) for k, v in simulate_kwargs.items()))
    fn = _Rollout(integrator, kw, states0 is not None)
    batch = scenes if states0 is None else (scenes, states0)
    sol = _cached_map(fn, devices, pad, True)(batch)
    if throw and not _is_traced(sol.failed_step):
        bad = [(name, np.flatnonzero(np.asarray(getattr(sol, name)) >= 0))
               for name in ("failed_step", "unconverged_step", "coarse_step")]
        bad = [(n, i) for n, i in bad if i.size]
        if bad:
            from .integrators.outcome import SimulationError

            what = "; ".join(f"{n} ≥ 0 for samples {i[:10].tolist()}{' …' if i.size > 10 else ''}" for n, i in bad)
            raise SimulationError(
                f"batch_simulate: {what}. Rerun with throw=False and read the Solution's "
                "failed_step / unconverged_step / coarse_step (per sample step, −1 where fine).")
    return sol


def batch_value_and_grad(loss, params, *, has_aux: bool = False, devices=None, pad: bool = True):
    """Per-sample ``jax.value_and_grad(loss)`` over a batch of parameters, sharded over the
    devices. ``params``: a pytree whose array leaves have a leading batch axis ``B`` (one design
    per row); ``loss(p)`` maps one sample to a scalar (with ``has_aux``: ``(scalar, aux)``).
    Returns ``(values (B,), grads)`` with ``grads`` shaped like ``params`` (with ``has_aux``:
    ``((values, aux), grads)``), equal to ``jax.vmap(jax.value_and_grad(loss))(params)``."""
    fn = _ValueAndGrad(loss, has_aux)
    return _cached_map(fn, devices, pad, True)(params)


class _ValueAndGrad(eqx.Module):
    loss: object
    has_aux: bool

    def __call__(self, p):
        return jax.value_and_grad(self.loss, has_aux=self.has_aux)(p)


class _Static(eqx.Module):
    kwargs: tuple

    def __call__(self, scene):
        from .statics import solve_static

        return solve_static(scene, throw=False, **dict(self.kwargs))


def batch_static(scenes, *, devices=None, pad: bool = True, throw: bool = True, raise_on_failure: bool | None = None,
                 **solve_kwargs):
    """Independent equilibria (:func:`jaxbeam.solve_static`, each by its own load continuation
    from rest) of a batch of scenes (array leaves with a leading axis ``B``), sharded over the
    devices; ``solve_kwargs`` (``load_factor``, ``tol``, ``max_iter``, ``max_steps``, ...) are
    shared. Returns a :class:`~jaxbeam.StaticResult` with a leading axis ``B``; raises
    :class:`~jaxbeam.StaticSolveError` naming the unconverged samples unless ``throw=False``
    (the old spelling ``raise_on_failure=`` works for one release and warns). (For warm-started
    sequences use :func:`jaxbeam.static_sweep`.)"""
    if raise_on_failure is not None:
        import warnings

        warnings.warn("batch_static(raise_on_failure=...) is deprecated; pass throw=...", DeprecationWarning,
                      stacklevel=2)
        throw = bool(raise_on_failure)
    kw = tuple(sorted((k, _hashable(v)) for k, v in solve_kwargs.items()))
    res = _cached_map(_Static(kw), devices, pad, True)(scenes)
    if throw and not _is_traced(res.converged):
        bad = np.flatnonzero(~np.asarray(res.converged))
        if bad.size:
            from .statics import StaticSolveError

            raise StaticSolveError(
                f"batch_static: samples {bad[:10].tolist()}{' …' if bad.size > 10 else ''} did not converge "
                "(pass throw=False and read converged / load_factor / residual)")
    return res


# --------------------------------------------------------------------------- several processes
def init_distributed(coordinator: str | None = None, num_processes: int | None = None,
                     process_id: int | None = None, *, local_device_ids=None, cpu_devices: int | None = None,
                     cpu_collectives: str | None = "gloo", initialization_timeout: int = 300) -> dict:
    """Join this process to a JAX cluster of ``num_processes`` processes (one or more per host).

    Call it in every process, first thing, before any JAX computation (and before anything that
    asks for devices). ``coordinator``: ``"host:port"`` of process 0 (it listens there; the other
    processes connect to it); ``process_id``: this process's rank ``0 … num_processes−1``.
    ``coordinator=None`` and friends: detected from the environment (Slurm, Open MPI, Cloud TPU;
    see ``jax.distributed.initialize``). ``local_device_ids``: the local GPUs this process owns
    (one process per GPU: ``local_device_ids=[local_rank]``). On CPU, ``cpu_devices`` sets the
    number of CPU devices of this process (``jax_num_cpu_devices``; the same as
    ``XLA_FLAGS=--xla_force_host_platform_device_count``) and ``cpu_collectives`` the CPU
    collectives library (``"gloo"``: needed for computations and gathers that span processes on
    CPU; ``None`` leaves JAX's setting).

    Afterwards ``jax.devices()`` lists the devices of every process, so :func:`sharded_map` and the
    ``batch_*`` wrappers shard a batch over the whole cluster (each process must call them with the
    same batch, in the same order). Returns ``{"process_index", "process_count",
    "local_device_count", "device_count"}``."""
    if cpu_devices is not None:
        jax.config.update("jax_num_cpu_devices", int(cpu_devices))
    if cpu_collectives is not None:
        jax.config.update("jax_cpu_collectives_implementation", cpu_collectives)
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes,
                               process_id=process_id, local_device_ids=local_device_ids,
                               initialization_timeout=initialization_timeout)
    return {"process_index": jax.process_index(), "process_count": jax.process_count(),
            "local_device_count": jax.local_device_count(), "device_count": jax.device_count()}
