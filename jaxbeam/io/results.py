"""Results files: trajectories, energies, solver statistics and metadata of a run.

HDF5 (``h5py``, the ``hdf5`` extra) with a ``.npz`` fallback. :func:`run_to_file` rolls a scene out
in chunks of save times (one compiled rollout whose save count is traced, each chunk starting
from the last saved state with the integrator's carried data — forces, algorithmic accelerations
— passed on) and appends each chunk to the file before computing the next, so a crash loses at
most the chunk in progress; ``resume=True`` continues a partial file from its last state and the
carried data written with it (``aux/*``), so a resumed run equals an uninterrupted one. Files
without ``aux`` (or whose ``aux_n`` is not ``n_saved``) resume with the data re-initialised from
the state (exact for ``ExplicitLGVI``, whose carried forces are a function of the state).

Layout (HDF5 datasets; the ``.npz`` file uses the same names with ``/`` → ``__``)::

    ts (S,) s | phi (S,N+1,3) m | R (S,N+1,3,3) | v (S,N+1,3) m/s | omega (S,N+1,3) rad/s (body)
    energy/{kinetic,elastic,gravity,magnetic,total} (S,) J
    stats/{iterations,residual,converged} (S,)   (over the steps since the previous save)
    attrs: format, version, scene_text (normalised TOML), scene_source, versions (JSON),
           units (JSON), dt, t0, t_end, n_planned, n_saved, complete, failed_step, integrator,
           aux_n (the save whose carried integrator data aux/0, aux/1, … holds)
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["run_to_file", "load_results", "static_results", "write_results", "Results", "RunInfo", "has_h5py", "UNITS"]

UNITS = {"ts": "s", "phi": "m", "R": "1", "v": "m/s", "omega": "rad/s (body frame)", "energy": "J",
         "stats/residual": "1 (relative)", "stats/iterations": "count"}
_TRAJ = ("phi", "R", "v", "omega")
_ENERGY = ("kinetic", "elastic", "gravity", "magnetic", "total")
_STATS = ("iterations", "residual", "converged")


def has_h5py() -> bool:
    try:
        import h5py  # noqa: F401

        return True
    except ImportError:
        return False


def _versions():
    import importlib.metadata as md

    out = {"python": sys.version.split()[0]}
    for p in ("jaxbeam", "jax", "jaxlib", "equinox", "numpy", "h5py"):
        try:
            out[p] = md.version(p)
        except md.PackageNotFoundError:
            pass
    return out


# ------------------------------------------------------------------------------------ writers
class _H5:
    def __init__(self, path):
        self.path = path

    def exists(self):
        return self.path.exists()

    def create(self, attrs, first):
        import h5py

        with h5py.File(self.path, "w") as f:
            for k, v in attrs.items():
                f.attrs[k] = v
            for k, a in first.items():
                f.create_dataset(k, data=a, maxshape=(None,) + a.shape[1:], chunks=(max(1, min(64, 2**20 // max(1, a[0].nbytes))),) + a.shape[1:])
            f.attrs["n_saved"] = len(first["ts"])

    def append(self, rows, attrs, aux=None):
        import h5py

        with h5py.File(self.path, "a") as f:
            n = int(f.attrs["n_saved"])
            for k, a in rows.items():
                d = f[k]
                d.resize(n + len(a), axis=0)
                d[n:] = a
            if aux is not None:  # the integrator's carried state at the last save (exact resume)
                if "aux" in f:
                    del f["aux"]
                for k, a in aux.items():
                    f.create_dataset(k, data=a)
                f.attrs["aux_n"] = n + len(rows["ts"])
            f.flush()
            for k, v in attrs.items():
                f.attrs[k] = v
            f.attrs["n_saved"] = n + len(rows["ts"])  # last: rows beyond n_saved are ignored on resume

    def read(self):
        import h5py

        with h5py.File(self.path, "r") as f:
            n = int(f.attrs["n_saved"])
            data = {}
            f.visititems(lambda k, o: data.__setitem__(k, o[()] if k.startswith("aux/") else o[:n])
                         if isinstance(o, h5py.Dataset) else None)
            attrs = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in f.attrs.items()}
        return data, attrs


class _Npz:
    """Whole-file rewrite per chunk, atomically (``os.replace``): slow for long runs, crash safe."""

    def __init__(self, path):
        self.path = path

    def exists(self):
        return self.path.exists()

    def _write(self, data, attrs):
        tmp = self.path.with_name(self.path.name + ".tmp.npz")
        arrs = {k.replace("/", "__"): v for k, v in data.items()}
        np.savez(tmp, __attrs__=np.asarray(json.dumps(attrs)), **arrs)
        os.replace(tmp, self.path)

    def create(self, attrs, first):
        self._write(first, {**attrs, "n_saved": len(first["ts"])})

    def append(self, rows, attrs, aux=None):
        data, old = self.read()
        data = {k: np.concatenate([data[k], rows[k]]) for k in data if not k.startswith("aux/")}
        extra = {}
        if aux is not None:
            data.update(aux)
            extra["aux_n"] = len(data["ts"])
        self._write(data, {**old, **attrs, **extra, "n_saved": len(data["ts"])})

    def read(self):
        with np.load(self.path) as z:
            attrs = json.loads(str(z["__attrs__"]))
            data = {k.replace("__", "/"): z[k] for k in z.files if k != "__attrs__"}
        return data, attrs


def _writer(path, fmt=None):
    path = Path(path)
    fmt = fmt or ("npz" if path.suffix == ".npz" or not has_h5py() else "h5")
    if fmt == "npz" and path.suffix != ".npz":
        path = path.with_suffix(".npz")
    return (_Npz if fmt == "npz" else _H5)(path)


# ------------------------------------------------------------------------------------ reading
@dataclasses.dataclass
class Results:
    """Contents of a results file (arrays as NumPy) and its attributes."""

    data: dict
    attrs: dict
    path: Path

    def __getitem__(self, k):
        return self.data[k]

    @property
    def ts(self):
        return self.data["ts"]

    @property
    def complete(self) -> bool:
        return bool(self.attrs.get("complete", False))

    def state(self, i=-1):
        """:class:`jaxbeam.RodState` at save ``i``."""
        import jax.numpy as jnp

        from ..model.scene import RodState

        return RodState(*(jnp.asarray(self.data[k][i]) for k in _TRAJ))

    def spec(self):
        """The :class:`jaxbeam.io.scenefile.SceneSpec` the run used."""
        from .scenefile import loads_scene

        return loads_scene(self.attrs["scene_text"], "toml", source=f"{self.path}:scene_text")


def load_results(path) -> Results:
    """Read a results file (``.h5`` or ``.npz``); only the completely written saves are returned."""
    path = Path(path)
    if not path.exists() and path.with_suffix(".npz").exists():
        path = path.with_suffix(".npz")
    w = _writer(path, "npz" if path.suffix == ".npz" else "h5")
    data, attrs = w.read()
    return Results(data, attrs, w.path)


def static_results(spec, result, scene=None, t=0.0) -> Results:
    """A one-save :class:`Results` of a static equilibrium ``result`` (a
    :class:`jaxbeam.StaticResult`) of ``spec``: the same layout as a run's file (so ``jaxbeam plot``
    reads it), ``stats/*`` the Newton iterations, residual and convergence, and attributes
    ``kind = "static"``, ``load_factor``, ``stability``, ``critical_factor``, ``steps``."""
    import jax.numpy as jnp

    from ..model.diagnostics import energies

    scene = spec.build_scene() if scene is None else scene
    state = result.state
    dtype = np.asarray(state.phi).dtype
    data = {"ts": np.asarray([t], dtype)}
    data.update({k: np.asarray(getattr(state, k))[None] for k in _TRAJ})
    e = energies(scene, state, jnp.asarray(t, dtype))
    for k in _ENERGY[:-1]:
        data[f"energy/{k}"] = np.asarray(getattr(e, k))[None]
    data["energy/total"] = np.asarray(e.total)[None]
    data["stats/iterations"] = np.asarray([int(result.iterations)], np.int32)
    data["stats/residual"] = np.asarray([float(result.residual)], dtype)
    data["stats/converged"] = np.asarray([bool(result.converged)])
    text = spec.text("toml")
    attrs = {"format": "jaxbeam-results", "version": 1, "kind": "static", "scene_text": text,
             "scene_source": spec.source_text or text, "versions": json.dumps(_versions()),
             "units": json.dumps(UNITS), "t0": t, "t_end": t, "n_planned": 1, "n_saved": 1, "complete": True,
             "failed_step": -1, "load_factor": float(result.load_factor), "stability": float(result.stability),
             "critical_factor": float(result.critical_factor), "steps": int(result.steps)}
    return Results(data, attrs, Path("static"))


def write_results(results: Results, path, fmt=None) -> Path:
    """Write ``results`` (e.g. from :func:`static_results`) to ``path`` (``.h5``, or ``.npz``);
    returns the path written."""
    w = _writer(path, fmt)
    w.create({k: v for k, v in results.attrs.items() if k != "n_saved"}, results.data)
    return w.path


# ------------------------------------------------------------------------------------ running
@dataclasses.dataclass
class RunInfo:
    """Timing of :func:`run_to_file` (s): ``wall`` total, ``build`` reading the scene, building it
    and its initial energies (JAX's first use included), ``compute`` inside the compiled rollout
    (compilation included) plus ``setup`` (the checks of state and step, e.g. the explicit
    stability estimate, and the carried-data initialisation, their compilation included), ``io``
    writing, ``diagnostics`` copying each chunk's rows (states, energies, statistics) to the host,
    ``progress`` the bar. ``first_chunk`` is the first chunk's compute time (it compiles the
    rollout) for its ``first_steps`` steps; ``n_steps`` steps were computed in all."""

    path: Path
    n_saved: int
    n_chunks: int
    wall: float = 0.0
    compute: float = 0.0
    diagnostics: float = 0.0
    io: float = 0.0
    progress: float = 0.0
    resumed_from: int = 0
    complete: bool = False
    chunk_saves: int = 0
    build: float = 0.0
    setup: float = 0.0
    first_chunk: float = 0.0
    first_steps: int = 0
    n_steps: int = 0

    @property
    def overhead(self) -> float:
        """Fraction of wall time not spent in the rollout (I/O, diagnostics, progress, Python)."""
        return 1.0 - self.compute / self.wall if self.wall > 0 else 0.0

    @property
    def steps_per_second(self) -> float | None:
        """Steps per second of the compiled rollout after the first chunk (None: one chunk only)."""
        later = self.compute - self.setup - self.first_chunk
        steps = self.n_steps - self.first_steps
        return steps / later if steps > 0 and later > 0 else None

    @property
    def compile_seconds(self) -> float | None:
        """Estimated compilation time of the rollout: the first chunk's time less its steps at
        the later chunks' rate (None: one chunk only)."""
        rate = self.steps_per_second
        return None if rate is None else max(0.0, self.first_chunk - self.first_steps / rate)

    def summary(self) -> str:
        """What the run wrote and where its wall time went, in words (``jaxbeam run`` prints it)."""
        rollout = self.compute - self.setup
        chunks = f"{self.n_chunks} chunk{'s' if self.n_chunks != 1 else ''}"
        head = (f"wrote {self.path}: {self.n_saved} saves in {chunks}, {self.n_steps} steps"
                + (f" (resumed at save {self.resumed_from})" if self.resumed_from else "")
                + ("" if self.complete else " [incomplete]") + ".")
        comp, rate = self.compile_seconds, self.steps_per_second
        if comp is None or rate is None:  # (both or neither: one chunk only)
            roll = f"{rollout:.3g} s rollout (compilation included; a run of several chunks separates it)"
        else:
            roll = (f"{rollout:.3g} s rollout (≈{comp:.3g} s compiling + {rollout - comp:.3g} s stepping at "
                    f"{rate:.3g} steps/s, {1e6 / rate:.3g} µs/step)")
        per_chunk = self.diagnostics + self.io + self.progress
        other = max(self.wall - self.build - self.compute - per_chunk, 0.0)
        return (f"{head} Wall time {self.wall:.3g} s = {self.build:.3g} s building the scene (JAX start-up, initial "
                f"energies) + {self.setup:.3g} s checks (stability estimate, compilation included) + {roll} + "
                f"{self.diagnostics:.3g} s copying results to the host + {self.io:.3g} s writing the file + "
                f"{1e3 * self.progress:.3g} ms progress bar + {other:.3g} s other; writing in chunks (copying, "
                f"writing, progress, other) costs {100 * (per_chunk + other) / max(self.wall, 1e-300):.2g} % "
                "of the wall time.")


def _chunk_rows(out, ts, n):
    """Host rows of a chunk from :func:`jaxbeam.simulate.rollout_saves`'s padded output (cut to
    the ``n`` saves) and the step flags (failed, unconverged, too coarse) as ints."""
    states, stats, bad, unconv, coarse, _, _, e = out
    rows = {"ts": np.asarray(ts, dtype=np.asarray(states.phi).dtype)}
    rows.update({k: np.asarray(getattr(states, k))[:n] for k in _TRAJ})
    for k in _ENERGY[:-1]:
        rows[f"energy/{k}"] = np.asarray(getattr(e, k))[:n]
    rows["energy/total"] = np.asarray(e.total)[:n]
    rows["stats/iterations"] = np.asarray(stats.iterations)[:n]
    rows["stats/residual"] = np.asarray(stats.residual)[:n]
    rows["stats/converged"] = np.asarray(stats.converged)[:n]
    return rows, (int(bad), int(unconv), int(coarse))


def run_to_file(spec, path, *, resume=False, chunk_saves=None, progress=None, fmt=None, throw=True, pause=0.0,
                min_chunk_seconds=1.0) -> RunInfo:
    """Simulate ``spec`` (a :class:`~jaxbeam.io.scenefile.SceneSpec` or scene-file path) into ``path``.

    ``chunk_saves`` (default ``spec.output.chunk_saves``) save times are computed per chunk and
    appended to the file, with one progress update per chunk. The rollout is compiled once for
    any chunk length up to a capacity (the save count is traced), so after the first two chunks
    the chunk length is set from the measured compute time to about ``min_chunk_seconds``
    (never below ``chunk_saves``; ``None``/0 keeps ``chunk_saves``): the fixed cost per chunk
    (call, file append, energies, transfers; ~5–20 ms) is then about a per cent of the run, and a
    crash loses at most the current chunk (≈ ``min_chunk_seconds`` of computing).
    ``RunInfo.chunk_saves`` reports the last chunk length. ``resume=True`` continues a partial file written for the same scene (a complete
    file is left as is). ``progress``: a callable ``(t, t0, t_end)`` (e.g.
    :class:`jaxbeam.runtime.progress.ProgressBar`). ``pause`` sleeps that long after each chunk (demos
    and crash tests; chunks then keep ``chunk_saves``). Raises :class:`jaxbeam.SimulationError` on a failed step after writing the
    chunks before it (``throw=False``: the failing chunk is written, the run stops)."""
    import jax
    import jax.numpy as jnp

    from ..integrators.outcome import Solution
    from ..simulate import check_solution, init_aux, rollout_saves
    from .scenefile import SceneSpec, dumps_scene, load_scene, loads_scene

    t_start = time.perf_counter()
    if not isinstance(spec, SceneSpec):
        spec = load_scene(spec)
    scene, integrator, rs = spec.build()
    K = int(chunk_saves or rs.chunk_saves)
    w = _writer(path, fmt)
    ts_all = rs.save_times
    text = dumps_scene(spec, "toml")
    info = RunInfo(w.path, 0, 0)
    saved_aux = None
    if resume and w.exists():
        data, attrs = w.read()
        old = loads_scene(attrs["scene_text"], "toml", f"{w.path}:scene_text")
        if old != spec:
            raise ValueError(f"{w.path} was written for a different scene; cannot resume (run without --resume to overwrite)")
        n = int(attrs["n_saved"])
        if attrs.get("complete"):
            info.n_saved, info.complete, info.resumed_from = n, True, n
            return info
        dtype = data["phi"].dtype
        from ..model.scene import RodState

        state = RodState(*(jnp.asarray(data[k][n - 1], dtype) for k in _TRAJ))
        info.resumed_from = n
        if int(attrs.get("aux_n", -1)) == n:
            saved_aux = {int(k.split("/")[1]): v for k, v in data.items() if k.startswith("aux/")}
        if isinstance(w, _H5):  # drop rows written after the last committed n_saved
            w.append({k: v[:0] for k, v in data.items() if not k.startswith("aux/")}, {})
    else:
        state = scene.initial_state()
        z = jax.tree.map(lambda a: a[None], state)
        from ..model.diagnostics import energies

        e = energies(scene, state, jnp.asarray(rs.t0, state.phi.dtype))
        first = {"ts": np.asarray([rs.t0], dtype=np.asarray(state.phi).dtype)}
        first.update({k: np.asarray(getattr(z, k)) for k in _TRAJ})
        for k in _ENERGY[:-1]:
            first[f"energy/{k}"] = np.asarray(getattr(e, k))[None]
        first["energy/total"] = np.asarray(e.total)[None]
        first["stats/iterations"] = np.zeros(1, np.int32)
        first["stats/residual"] = np.zeros(1, first["ts"].dtype)
        first["stats/converged"] = np.ones(1, bool)
        attrs = {"format": "jaxbeam-results", "version": 1, "scene_text": text,
                 "scene_source": spec.source_text or text, "versions": json.dumps(_versions()),
                 "units": json.dumps(UNITS), "dt": rs.dt, "t0": rs.t0, "t_end": rs.t_end,
                 "n_planned": len(ts_all), "complete": len(ts_all) == 1, "failed_step": -1,
                 "integrator": repr(integrator)}
        n = 1
    info.build = time.perf_counter() - t_start - info.io
    t = time.perf_counter()  # state and settings checked once, before a file is written (chunks run the compiled rollout directly)
    state.check("initial state" if not info.resumed_from else f"{w.path}: last saved state")
    integrator.check(scene, state)
    aux = init_aux(scene, integrator, state, float(ts_all[n - 1]))
    info.setup = time.perf_counter() - t
    if not info.resumed_from:
        t = time.perf_counter()
        w.create(attrs, first)
        info.io += time.perf_counter() - t
    if progress is not None:
        t = time.perf_counter()
        progress(float(ts_all[n - 1]), rs.t0, rs.t_end)
        info.progress += time.perf_counter() - t
    t = time.perf_counter()
    if info.resumed_from and saved_aux is not None:  # the carried state written with the last chunk
        leaves, tree = jax.tree.flatten(aux)
        if len(saved_aux) == len(leaves) and all(saved_aux[i].shape == x.shape for i, x in enumerate(leaves)):
            aux = jax.tree.unflatten(tree, [jnp.asarray(saved_aux[i], x.dtype) for i, x in enumerate(leaves)])
    info.setup += time.perf_counter() - t
    info.compute += info.setup
    slept = 0.0
    # one compiled rollout for any chunk length up to `cap` saves (a traced save count): chunks
    # are sized from the measured compute time without recompiling
    per_save_bytes = state.phi.shape[0] * 18 * np.dtype(state.phi.dtype).itemsize
    adaptive = bool(min_chunk_seconds) and not pause
    cap = int(max(K, min(1024, (64 << 20) // per_save_bytes))) if adaptive else K
    k_all = np.rint((np.asarray(ts_all) - rs.t0) / rs.dt).astype(np.int64)
    size = K
    while n < len(ts_all):
        m = min(n + size, len(ts_all))
        t_a = float(ts_all[n - 1])
        steps = np.zeros(cap, np.int32)
        steps[: m - n] = np.diff(k_all[n - 1:m])
        t = time.perf_counter()
        out = rollout_saves(scene, integrator, state, aux, jnp.asarray(t_a, state.phi.dtype), jnp.asarray(steps),
                             jnp.asarray(m - n, jnp.int32))
        jax.block_until_ready(out)
        aux, state = out[5], out[6]
        dt_chunk = time.perf_counter() - t
        info.compute += dt_chunk
        info.n_steps += int(np.sum(steps))
        if info.n_chunks == 0:
            info.first_chunk, info.first_steps = dt_chunk, int(np.sum(steps))
        t = time.perf_counter()
        rows, flags = _chunk_rows(out, ts_all[n:m], m - n)
        info.diagnostics += time.perf_counter() - t
        bad, unconv, coarse = flags
        failed = bad >= 0 or unconv >= 0 or coarse >= 0
        if failed and throw:  # the chunks before it are written; the error names the step and time
            states, stats = jax.tree.map(lambda a: a[: m - n], (out[0], out[1]))  # the chunk's saves
            sol = Solution(ts=jnp.asarray(ts_all[n:m]), states=states, iterations=stats.iterations,
                           residual=stats.residual, converged=stats.converged, failed_step=jnp.asarray(bad),
                           unconverged_step=jnp.asarray(unconv), coarse_step=jnp.asarray(coarse), dt=rs.dt, t0=t_a)
            check_solution(sol, scene, integrator)
        t = time.perf_counter()
        w.append(rows, {"complete": m == len(ts_all) and not failed,
                        "failed_step": bad + int(round((t_a - rs.t0) / rs.dt)) if bad >= 0 else -1},
                 aux={f"aux/{i}": np.asarray(x) for i, x in enumerate(jax.tree.leaves(aux))})
        info.io += time.perf_counter() - t
        n = m
        info.n_chunks += 1
        if progress is not None:
            t = time.perf_counter()
            progress(float(ts_all[n - 1]), rs.t0, rs.t_end)
            info.progress += time.perf_counter() - t
        if failed:
            break
        if adaptive and info.n_chunks >= 2:  # (the first chunk compiled)
            per_save = dt_chunk / len(rows["ts"])
            size = int(min(max(K, np.ceil(min_chunk_seconds / max(per_save, 1e-12))), cap))
        if pause:
            time.sleep(pause)
            slept += pause
    info.n_saved, info.complete, info.chunk_saves = n, n == len(ts_all), size
    info.wall = time.perf_counter() - t_start - slept
    return info
