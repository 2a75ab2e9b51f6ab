"""Cost of the stability analysis of ``jaxbeam.solve_static``: the same solves with
``stability=True`` (the default) and ``stability=False``.

Cases:

* ``P1``: case P1 (soft cantilever under its own weight), N = 16, one solve;
* ``P2_sweep``: case P2 (P1 plus a 20 mT field), N = 16, ``jax.vmap`` of ``solve_static`` over 13
  field directions in the x–z plane (0° to 180° from the rod axis), one compiled batched call;
* ``follower``: the P1 rod at N = 200 under its own weight and a transverse follower end force
  (``EndForce(follower=True)`` of 2 EI/ℓ², a non-conservative load), one solve;
* ``kirchhoff``: the P1 rod as an inextensible (Kirchhoff) rod, ``constraint=Inextensible()``,
  N = 50, under its own weight, one solve.

Each record's first call runs from a cleared compilation cache: ``compile_s`` is its time less
``run_s``, the best of later calls (the "second call" a user sees), timed interleaved with the
other setting of the pair so that load drift on a shared machine cancels in their ratio. The
records also carry the reached ``stability`` value, convergence and Newton iterations, so that
versions of the code can be compared on the same answers; ``--label`` tags the records (e.g.
``before`` / ``after`` a change) and replaces earlier records with the same label and case in the
JSON file, keeping the others; ``--cases`` picks cases. BLAS threads are left as the user's
environment sets them; jaxbeam's persistent compilation cache is turned off (compile times are
measured).

    python benchmarks/statics_stability.py [--quick] [--json PATH] [--label NAME] [--cases P1,...]
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import json
import os
import platform
import time
from pathlib import Path

# compile times are measured: no persistent compilation cache (jaxbeam's is on by default)
os.environ.setdefault("JAXBEAM_NO_COMPILATION_CACHE", "1")

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

import jaxbeam as jb

RESULTS = Path(__file__).resolve().parent / "results"
CASES = ("P1", "P2_sweep", "follower", "kirchhoff")
# the failure keyword of this version of the code (older versions spell it raise_on_failure)
_NOTHROW = ({"throw": False} if "throw" in inspect.signature(jb.solve_static).parameters
            else {"raise_on_failure": False})


def _time_pair(fns, repeat):
    """``[(compile_s, run_s, out), ...]`` for the programs ``fns`` (the same solve with and without
    stability): each first call from a cleared cache (``compile_s`` = that call less the best
    run), then the calls interleaved — f, g, f, g, … — keeping each one's best (``run_s``), so that
    load drift on a shared machine moves both alike and their ratio holds. A first call over 5 s
    gets one timed call."""
    firsts = []
    for fn in fns:
        jax.clear_caches()
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        firsts.append(time.perf_counter() - t0)
    for fn in fns:  # compile again whatever the cleared cache dropped
        jax.block_until_ready(fn())
    best, outs = [np.inf] * len(fns), [None] * len(fns)
    for _ in range(repeat if max(firsts) < 5.0 else 1):
        for k, fn in enumerate(fns):
            t0 = time.perf_counter()
            outs[k] = jax.block_until_ready(fn())
            best[k] = min(best[k], time.perf_counter() - t0)
    return [(max(f - b, 0.0), b, o) for f, b, o in zip(firsts, best, outs)]


def p1_scene(n):
    return jb.case_scene("P1_soft_cantilever", n)[0]


def p2_sweep_scenes(n, k=13):
    scene = jb.case_scene("P2_magnetic_cantilever", n)[0]
    B = 0.02
    ang = jnp.deg2rad(jnp.linspace(0.0, 180.0, k))
    fields = jnp.stack([B * jnp.cos(ang), jnp.zeros_like(ang), B * jnp.sin(ang)], -1)
    return scene, fields


def follower_scene(n):
    scene = p1_scene(n)
    rod = scene.rod
    F = 2.0 * float(jnp.max(rod.K[:, 1:])) / float(rod.length) ** 2
    return dataclasses.replace(scene, loads=(jb.EndForce(jnp.asarray([0.0, 0.0, -F]), follower=True),))


def record(case, n, batch, stability, compile_s, run_s, res):
    stab = np.asarray(res.stability)
    return {"case": case, "n_elements": n, "batch": batch, "stability": bool(stability),
            "compile_s": round(compile_s, 4), "run_s": round(run_s, 5),
            "converged": int(np.sum(np.asarray(res.converged))), "iterations": int(np.max(np.asarray(res.iterations))),
            "stability_value": [None if np.isnan(v) else float(v) for v in np.atleast_1d(stab)]}


def run(quick, cases):
    repeat = 3 if quick else 7
    recs = []

    def pair(case, n, batch, make, rep=repeat):
        for stab, (c, r, res) in zip((True, False), _time_pair([make(True), make(False)], rep)):
            recs.append(record(case, n, batch, stab, c, r, res))
            print(recs[-1], flush=True)

    if "P1" in cases:
        sc = p1_scene(16)
        pair("P1", 16, 1, lambda stab: lambda: jb.solve_static(sc, stability=stab, **_NOTHROW))
    if "P2_sweep" in cases:
        scene, fields = p2_sweep_scenes(16)

        def make(stab):
            @jax.jit
            def sweep(fields):
                return jax.vmap(lambda b: jb.solve_static(dataclasses.replace(scene, field=jb.UniformField(b)),
                                                          stability=stab, **_NOTHROW))(fields)

            return lambda: sweep(fields)

        pair("P2_sweep", 16, int(fields.shape[0]), make)
    if "follower" in cases:
        sc_f = follower_scene(200)
        pair("follower", 200, 1, lambda stab: lambda: jb.solve_static(sc_f, stability=stab, **_NOTHROW),
             2 if quick else 3)
    if "kirchhoff" in cases:
        sc_k = dataclasses.replace(p1_scene(50), constraint=jb.Inextensible())
        pair("kirchhoff", 50, 1, lambda stab: lambda: jb.solve_static(sc_k, stability=stab, **_NOTHROW),
             2 if quick else 3)
    return recs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    ap.add_argument("--json", default=str(RESULTS / "statics_stability.json"))
    ap.add_argument("--label", default="current", help="tag of this run's records (replaces earlier ones)")
    ap.add_argument("--cases", default=",".join(CASES), help="comma-separated subset of " + ",".join(CASES))
    a = ap.parse_args(argv)
    cases = a.cases.split(",")
    if not set(cases) <= set(CASES):
        raise SystemExit(f"--cases: unknown case(s) {sorted(set(cases) - set(CASES))}; choose from {CASES}")
    recs = run(a.quick, cases)
    for r in recs:
        r.update(label=a.label, quick=bool(a.quick), jax=jax.__version__, backend=jax.default_backend(),
                 machine=platform.machine())
    path = Path(a.json)
    old = json.loads(path.read_text()) if path.exists() else []
    out = [r for r in old if (r.get("label"), r.get("case")) not in {(a.label, c) for c in cases}] + recs
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1))
    print(f"wrote {path}")
    by = {(r["case"], r["stability"]): r["run_s"] for r in recs}
    for case in CASES:
        if (case, True) in by and (case, False) in by:
            print(f"{case}: stability on/off run time {by[(case, True)] / by[(case, False)]:.2f}x")


if __name__ == "__main__":
    main()
