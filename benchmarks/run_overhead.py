"""Overhead of chunked runs to a results file with a progress bar, against one uncut rollout.

Case P1 from its scene file (N = 50, Δt = 1e-5 s, a save every 1 ms). Measured warm (every
rollout compiled before timing): one ``simulate`` call with all save times, and ``run_to_file``
(HDF5 file, progress bar). Fixed chunks (``min_chunk_seconds=0``, best of two) of ``chunk_saves``
saves show the cost per chunk; the long run (``--long-seconds`` of simulated time, ≈ 30 s of
computing on this machine; ``--long-reps`` single/chunked pairs interleaved, the median pair
reported, with ``host_fraction`` = the part of the chunked wall time outside the rollout) uses the
defaults of ``jaxbeam run``: chunks sized to ≈ 1 s of computing by the measured speed, with no
recompilation (the save count of the compiled rollout is traced). overhead = wall /
wall(single) − 1; host_per_chunk_ms = the time per chunk outside the rollout (file append,
energies, progress, Python).

    python benchmarks/run_overhead.py [--quick] [--long-seconds T] [--json PATH]
"""

from __future__ import annotations

import argparse
import io
import json
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

from jaxbeam.io.results import run_to_file  # noqa: E402
from jaxbeam.io.scenefile import load_scene  # noqa: E402
from jaxbeam.runtime.progress import ProgressBar  # noqa: E402
from jaxbeam.simulate import simulate  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter run (< 1 min), no long run")
    ap.add_argument("--long-seconds", type=float, default=8.0, help="simulated time of the long run (0: skip)")
    ap.add_argument("--long-reps", type=int, default=3, help="interleaved single/chunked pairs of the long run")
    ap.add_argument("--json", default=None, help="write the records here instead of benchmarks/results/run_overhead.json")
    a = ap.parse_args()
    t_end = 0.05 if a.quick else 0.3
    spec = load_scene(ROOT / "examples" / "scenes" / "P1.toml").replace(
        **{"output.t_end": t_end, "output.save_interval": 1e-3, "output.chunk_saves": 10})
    scene, integ, rs = spec.build()
    recs = []

    def single():
        sol = simulate(scene, integ, t1=rs.t_end, ts=rs.save_times)
        jax.block_until_ready(sol.states.phi)

    single()
    base = float("inf")
    for _ in range(2):
        t0 = time.perf_counter()
        single()
        base = min(base, time.perf_counter() - t0)
    recs.append(dict(method="single_simulate", wall_s=base, overhead=0.0, n_chunks=1))
    sizes = (5, 25, 100) if a.quick else (10, 30, 100, 300)
    with tempfile.TemporaryDirectory() as d:
        for K in sizes:
            best = None
            for rep in range(3):  # the first pass compiles the chunk size
                bar = ProgressBar(stream=io.StringIO())
                info = run_to_file(spec, Path(d) / f"k{K}_{rep}.h5", chunk_saves=K, progress=bar, min_chunk_seconds=0.0)
                if rep and (best is None or info.wall < best.wall):
                    best = info
            info = best
            recs.append(dict(method="run_to_file", chunk_saves=K, wall_s=info.wall, overhead=info.wall / base - 1,
                             n_chunks=info.n_chunks, chunk_compute_s=info.compute / info.n_chunks, io_s=info.io,
                             diagnostics_s=info.diagnostics, progress_s=info.progress, rollout_s=info.compute,
                             host_per_chunk_ms=1e3 * (info.wall - info.compute) / info.n_chunks))
    if not a.quick and a.long_seconds > 0:
        lspec = spec.replace(**{"output.t_end": a.long_seconds})
        lscene, linteg, lrs = lspec.build()

        def single_long():
            t0 = time.perf_counter()
            sol = simulate(lscene, linteg, t1=lrs.t_end, ts=lrs.save_times)
            jax.block_until_ready(sol.states.phi)
            return time.perf_counter() - t0

        with tempfile.TemporaryDirectory() as d:
            run_to_file(spec, Path(d) / "warm.h5", progress=ProgressBar(stream=io.StringIO()))  # compiles the chunk
            single_long()  # compiles the long single rollout
            walls, infos = [], []
            for rep in range(a.long_reps):  # interleaved pairs: the machine's speed drifts by ±25 %
                walls.append(single_long())
                infos.append(run_to_file(lspec, Path(d) / f"long{rep}.h5", progress=ProgressBar(stream=io.StringIO())))
            ratios = [i.wall / w for i, w in zip(infos, walls)]
            k = int(np.argsort(ratios)[len(ratios) // 2])  # the median pair
            info, base_l = infos[k], walls[k]
            host = [(i.wall - i.compute) / i.wall for i in infos]
            recs.append(dict(method="single_simulate_long", wall_s=base_l, overhead=0.0, n_chunks=1,
                             t_end=a.long_seconds, walls_s=walls))
            recs.append(dict(method="run_to_file_long", chunk_saves=info.chunk_saves, wall_s=info.wall,
                             overhead=float(np.median(ratios)) - 1, overhead_pairs=[r - 1 for r in ratios],
                             host_fraction=float(np.median(host)), n_chunks=info.n_chunks,
                             chunk_compute_s=info.compute / info.n_chunks, io_s=info.io,
                             diagnostics_s=info.diagnostics, progress_s=info.progress, rollout_s=info.compute,
                             host_per_chunk_ms=1e3 * (info.wall - info.compute) / info.n_chunks,
                             t_end=a.long_seconds, walls_s=[i.wall for i in infos], min_chunk_seconds=1.0))

    for r in recs:
        extra = f", {r['chunk_compute_s']:.3f} s/chunk, host {r['host_per_chunk_ms']:.1f} ms/chunk" if "chunk_saves" in r else ""
        print(f"{r['method']:>16} K={r.get('chunk_saves', '-')}: wall {r['wall_s']:.3f} s, {r['n_chunks']} chunks, "
              f"overhead {100 * r['overhead']:+.1f}%{extra}")
    out = Path(a.json) if a.json else ROOT / "benchmarks" / "results" / "run_overhead.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(dict(case="P1", n_elements=scene.rod.n_elements, dt=rs.dt, t_end=t_end,
                                   saves=len(rs.save_times), records=recs), indent=1))
    print("wrote", out)


if __name__ == "__main__":
    main()
