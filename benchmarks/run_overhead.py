"""Overhead of chunked runs to a results file with a progress bar, against one uncut rollout.

Case P1 from its scene file (N = 50, Δt = 1e-5 s, a save every 1 ms). Measured warm (every
rollout compiled before timing): (a) one ``simulate`` call with all save times, (b)
``run_to_file`` with fixed chunks of ``chunk_saves`` saves (``min_chunk_seconds=0``), (c)
``run_to_file`` as ``jaxbeam run`` does it (chunks lengthened to ≥ 1 s of computing), both (b)
and (c) writing HDF5 and drawing the progress bar. overhead = wall / wall(a) − 1.

    python benchmarks/run_overhead.py [--quick] [--json PATH]
"""

from __future__ import annotations

import argparse
import io
import json
import tempfile
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

from jaxbeam.progress import ProgressBar  # noqa: E402
from jaxbeam.results import run_to_file  # noqa: E402
from jaxbeam.scenefile import load_scene  # noqa: E402
from jaxbeam.simulate import simulate  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter run (< 1 min)")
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
    t0 = time.perf_counter()
    single()
    base = time.perf_counter() - t0
    recs.append(dict(method="single_simulate", wall_s=base, overhead=0.0, n_chunks=1))
    with tempfile.TemporaryDirectory() as d:
        for label, mcs in (("fixed_chunks", 0.0), ("adaptive_chunks", 1.0)):
            for rep in range(2):  # the first pass compiles every chunk size used
                bar = ProgressBar(stream=io.StringIO())
                info = run_to_file(spec, Path(d) / f"{label}{rep}.h5", progress=bar, min_chunk_seconds=mcs)
            recs.append(dict(method=label, wall_s=info.wall, overhead=info.wall / base - 1, n_chunks=info.n_chunks,
                             final_chunk_saves=info.chunk_saves, io_s=info.io, diagnostics_s=info.diagnostics,
                             progress_s=info.progress, rollout_s=info.compute,
                             per_chunk_overhead_ms=1e3 * (info.wall - base) / max(info.n_chunks, 1)))
    for r in recs:
        print(f"{r['method']:>16}: wall {r['wall_s']:.3f} s, {r['n_chunks']} chunks, overhead {100 * r['overhead']:+.1f}%")
    out = Path(a.json) if a.json else ROOT / "benchmarks" / "results" / "run_overhead.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(dict(case="P1", n_elements=scene.rod.n_elements, dt=rs.dt, t_end=t_end,
                                   saves=len(rs.save_times), records=recs), indent=1))
    print("wrote", out)


if __name__ == "__main__":
    main()
