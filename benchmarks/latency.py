"""Where users wait: compile time, first-call time, run time and fixed per-step cost of jaxbeam's
programs, for single runs and vmapped batches.

    python benchmarks/latency.py [--quick] [--json PATH] [--n 20,200] [--batch 1,16] [--threads K]

Programs (case P2, a magnetic cantilever, float64, from rest):

* ``explicit``: ``simulate`` with ``ExplicitLGVI`` (dt = 1e-5 s), tip at the end;
* ``genalpha``: ``simulate`` with ``GeneralizedAlpha`` (dt = 1e-3 s), tip at the end;
* ``static``: ``solve_static`` of P2;
* ``grad_explicit`` / ``grad_genalpha`` / ``grad_static``: the tip's squared distance to a target
  and its gradient with respect to the field strength (``jax.value_and_grad``).

Each program is a function of one scalar (a field scale), batched by ``jax.vmap`` over ``batch``
scales. For each: ``compile_s`` (lower + compile, the program traced), ``first_call_s`` (a fresh
``jaxbeam.jit`` called once: what a user's first call costs, tracing and compiling included),
``run_s`` (best of several calls of the compiled program; ``compile_s`` is split into
``trace_s``, ``lower_s`` and ``xla_compile_s``, beside the program's size: ``jaxpr_eqns``, its
equations counted into loop bodies and custom rules, and ``stablehlo_lines``), ``per_step_s`` (``run_s`` over the
steps of one lane; for statics over the Newton iterations of one lane), ``kernels_per_step``
(XLA:CPU kernels the compiled program executes — fusions, library calls and other non-trivial
instructions of the optimised HLO, loops counted by their trip counts — over the steps of one
lane; a Newton loop, whose trip count is not known, is counted as one iteration, so for the
implicit integrators it is per step with one Newton iteration, for statics per iteration). Records (a contract:
``program, n_elements, batch, compile_s, first_call_s, run_s, per_step_s, kernels_per_step``)
are written to ``benchmarks/results/latency.json``. The persistent compilation cache is switched
off for the run, so compile times are the ones a cold cache sees. Where PyElastica is installed
(``--no-pyelastica`` skips it) the explicit records gain PyElastica's per-step cost for the same
rod (``pyelastica_per_step_s``, position Verlet at the same dt, its magnetic torque a Python
force class) and for P1's gravity-only rod (``pyelastica_core_per_step_s``, PyElastica's
compiled kernels alone), measured in the same run.

Besides the grid ``--n`` × ``--batch`` of all programs, ``explicit`` is also timed at the
``--explicit`` points ``N:B`` (default: the fixed cost at N = 10, B = 1 and the batched
throughput at N = 50, B = 1024; N = 800, B = 1 added without ``--quick``), whose records carry
``element_steps_per_s`` (N · steps · B / run_s).
"""

from __future__ import annotations

import os

os.environ.setdefault("JAXBEAM_NO_COMPILATION_CACHE", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import re  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import confine_threads  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TRIVIAL = {"parameter", "get-tuple-element", "tuple", "constant", "bitcast", "copy-start", "copy-done",
           "after-all", "opt-barrier", "partition-id", "replica-id"}


def kernels_executed(hlo_text: str) -> float:
    """XLA:CPU kernels one run of an optimised HLO module executes: every non-trivial instruction
    of the entry computation counts once (a fusion is one kernel, its inside is not descended),
    ``call``/``conditional`` count their callees (a conditional its costliest branch), a
    ``while`` counts body and condition times its known trip count (loops without one, such as
    Newton iterations, are counted once: the figure is then per iteration)."""
    comps, name = {}, None
    for line in hlo_text.splitlines():
        m = re.match(r"^\s*(?:ENTRY\s+)?%([\w.\-]+)\s+\(.*\{\s*$", line)
        if m:
            name = m.group(1)
            comps[name] = []
            if line.lstrip().startswith("ENTRY"):
                comps["__entry__"] = comps[name]
            continue
        if line.strip() == "}":
            name = None
        elif name is not None and " = " in line:
            comps[name].append(line)

    def op(line):
        m = re.search(r"\s([a-z][a-z0-9\-]*)\(", line.split(" = ", 1)[1])
        return m.group(1) if m else ""

    memo = {}

    def cost(c):
        if c in memo:
            return memo[c]
        memo[c] = 0.0  # recursion guard
        total = 0.0
        for line in comps.get(c, []):
            o = op(line)
            if o in TRIVIAL or not o:
                continue
            if o == "while":
                body = re.search(r"body=%([\w.\-]+)", line).group(1)
                cond = re.search(r"condition=%([\w.\-]+)", line).group(1)
                trip = re.search(r'"known_trip_count":\{"n":"(\d+)"', line)
                total += (int(trip.group(1)) if trip else 1) * (cost(body) + cost(cond))
            elif o == "call":
                total += sum(cost(x) for x in re.findall(r"to_apply=%([\w.\-]+)", line))
            elif o == "conditional":
                branches = re.findall(r"%([\w.\-]+)", line.split("branch_computations=")[-1].split("}")[0])
                total += max((cost(b) for b in branches), default=0.0)
            else:
                total += 1.0
        memo[c] = total
        return total

    return cost("__entry__")


def build_programs(n, quick):
    import jax
    import jax.numpy as jnp

    import jaxbeam as jb

    scene, case = jb.case_scene("P2", n)
    t1 = 0.01 if quick else 0.05
    dt_e, dt_g = 1e-5, 1e-3
    explicit = jb.ExplicitLGVI(dt=dt_e, check_stability=False)
    genalpha = jb.GeneralizedAlpha(dt=dt_g)
    b0 = scene.field.b
    target = jnp.asarray([0.6, 0.0, 0.3]) * case["length_m"]

    def scaled(s):
        return jb.Scene(scene.rod, left=scene.left, right=scene.right, gravity=scene.gravity,
                        field=jb.UniformField(b0 * s))

    def tip_explicit(s):
        return jb.simulate(scaled(s), explicit, t1=t1, throw=False).tip[-1]

    def tip_genalpha(s):
        return jb.simulate(scaled(s), genalpha, t1=t1, throw=False).tip[-1]

    def tip_static(s):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            try:
                res = jb.solve_static(scaled(s), throw=False)
            except TypeError:  # a jaxbeam whose statics still spell it raise_on_failure
                res = jb.solve_static(scaled(s), raise_on_failure=False)
        return res.state.phi[-1]

    def loss(f):
        return lambda s: jnp.sum((f(s) - target) ** 2)

    steps_e, steps_g = round(t1 / dt_e), round(t1 / dt_g)
    return {
        "explicit": (tip_explicit, steps_e),
        "genalpha": (tip_genalpha, steps_g),
        "static": (tip_static, None),
        "grad_explicit": (jax.value_and_grad(loss(tip_explicit)), steps_e),
        "grad_genalpha": (jax.value_and_grad(loss(tip_genalpha)), steps_g),
        "grad_static": (jax.value_and_grad(loss(tip_static)), None),
    }


def time_program(fn, batch, repeat, budget_s=1.0):
    import jax
    import jax.numpy as jnp

    import jaxbeam as jb

    arg = jnp.asarray(1.0) if batch == 1 else jnp.linspace(0.9, 1.1, batch)
    f = fn if batch == 1 else jax.vmap(fn)
    t0 = time.perf_counter()
    jax.block_until_ready(jb.jit(f)(arg))  # what a user's first call costs
    first = time.perf_counter() - t0
    jax.clear_caches()
    t0 = time.perf_counter()
    traced = jb.jit(f).trace(arg)
    t1 = time.perf_counter()
    lowered = traced.lower()
    t2 = time.perf_counter()
    compiled = lowered.compile()
    t3 = time.perf_counter()
    compile_s = t3 - t0
    split = dict(trace_s=t1 - t0, lower_s=t2 - t1, xla_compile_s=t3 - t2, jaxpr_eqns=_count_eqns(traced.jaxpr.jaxpr),
                 stablehlo_lines=lowered.as_text().count("\n"))
    best, spent, k = float("inf"), 0.0, 0
    while k < repeat or (spent < budget_s and k < 20):  # more repeats for short programs
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(arg))
        dt = time.perf_counter() - t0
        best, spent, k = min(best, dt), spent + dt, k + 1
    try:
        kernels = kernels_executed(compiled.as_text())
    except Exception:  # noqa: BLE001 - a JAX whose compiled object has no HLO text
        kernels = None
    return compile_s, first, best, kernels, split


def _count_eqns(jaxpr):
    """Equations of a jaxpr, those of its sub-jaxprs (loop bodies, custom rules, calls) included."""
    n = 0
    for e in jaxpr.eqns:
        n += 1
        for p in e.params.values():
            for sub in (p if isinstance(p, (list, tuple)) else [p]):
                if hasattr(sub, "jaxpr") and hasattr(sub.jaxpr, "eqns"):
                    n += _count_eqns(sub.jaxpr)
                elif hasattr(sub, "eqns"):
                    n += _count_eqns(sub)
    return n


def static_iterations(n):
    import jaxbeam as jb

    scene, _ = jb.case_scene("P2", n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        try:
            res = jb.solve_static(scene, throw=False)
        except TypeError:
            res = jb.solve_static(scene, raise_on_failure=False)
    it = getattr(res, "iterations", None)
    return max(int(it), 1) if it is not None else None


def pyelastica_per_step(n, steps=2000):
    """PyElastica's per-step cost (position Verlet, dt = 1e-5 s, ``steps`` steps) for the P2 rod
    — its magnetic torque added by the peer model's ``MagneticTorque`` (Python, per step) — and
    for P1 (gravity only: PyElastica's core kernels alone), as ``(p2, p1)``; ``None`` if
    PyElastica is missing."""
    try:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import pyelastica_peer as peer
    except Exception:  # noqa: BLE001
        return None
    if not peer.available():
        return None
    out = []
    for case in ("P2", "P1"):
        peer.numba_warmup(case)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = peer.run_case(case, n, 1e-5, save_dt=steps * 1e-5, n_saves=1)
        out.append(r["wall_s"] / r["n_steps"])
    return tuple(out)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    confine_threads(argv)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 20 only, batch 1 and 16, short horizons")
    ap.add_argument("--json", default=None, help="output path (default benchmarks/results/latency.json)")
    ap.add_argument("--n", default=None, help="comma-separated element counts (default 20,200)")
    ap.add_argument("--batch", default=None, help="comma-separated batch sizes (default 1,16)")
    ap.add_argument("--programs", default=None, help="comma-separated subset of the programs")
    ap.add_argument("--threads", type=int, default=None, help="confine the process to K cores")
    ap.add_argument("--no-pyelastica", action="store_true", help="do not time PyElastica's explicit step")
    ap.add_argument("--pyelastica", action="store_true", help=argparse.SUPPRESS)  # the former opt-in (now default)
    ap.add_argument("--explicit", default=None,
                    help="extra N:B points of the explicit program (default 10:1,50:1024; 800:1 added without --quick)")
    a = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    ns = [int(x) for x in (a.n or ("20" if a.quick else "20,200")).split(",")]
    batches = [int(x) for x in (a.batch or "1,16").split(",")]
    recs = []
    print(f"{'program':>14} {'N':>4} {'B':>4} {'compile_s':>10} {'first_s':>9} {'run_s':>10} "
          f"{'per_step_s':>11} {'kernels':>7} {'elem-steps/s':>12} {'pyelastica_s':>12}")
    pe_cache = {}

    def pe_step(n):
        if a.no_pyelastica:
            return None
        if n not in pe_cache:
            pe_cache[n] = pyelastica_per_step(n)
        return pe_cache[n]

    def record(name, n, b, fn, steps, its):
        c, first, run, k, split = time_program(fn, b, repeat=3)
        per = run / steps if steps else (run / its if its else None)
        if k is not None:
            k = round(k / (steps or its or 1), 1)
        rec = dict(program=name, n_elements=n, batch=b, compile_s=c, first_call_s=first, run_s=run,
                   per_step_s=per, kernels_per_step=k, steps=steps,
                   newton_iterations=its if steps is None else None, **split)
        pe = None
        if name == "explicit":
            rec["element_steps_per_s"] = n * steps * b / run
            pe = pe_step(n)
            if pe is not None:
                rec["pyelastica_per_step_s"], rec["pyelastica_core_per_step_s"] = pe
                pe = pe[0]
        recs.append(rec)
        eps = rec.get("element_steps_per_s")
        print(f"{name:>14} {n:>4} {b:>4} {c:>10.3f} {first:>9.3f} {run:>10.4g} "
              f"{(per if per is not None else float('nan')):>11.3g} {k if k is not None else '-':>7} "
              f"{(eps if eps else float('nan')):>12.3g} {(pe if pe else float('nan')):>12.3g}", flush=True)
        jax.clear_caches()

    for n in ns:
        progs = build_programs(n, a.quick)
        names = a.programs.split(",") if a.programs else list(progs)
        its = static_iterations(n) if any(p.endswith("static") for p in names) else None
        for name in names:
            fn, steps = progs[name]
            for b in batches:
                record(name, n, b, fn, steps, its)
    extra = a.explicit if a.explicit is not None else ("10:1,50:1024" if a.quick else "10:1,50:1024,800:1")
    for point in filter(None, extra.split(",")):
        n, b = (int(x) for x in point.split(":"))
        fn, steps = build_programs(n, a.quick)["explicit"]
        record("explicit", n, b, fn, steps, None)
    out = Path(a.json) if a.json else ROOT / "benchmarks" / "results" / "latency.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = dict(machine=platform.machine(), processor=platform.processor(), cores=len(os.sched_getaffinity(0)),
                jax=jax.__version__, loadavg=os.getloadavg(), quick=a.quick,
                note="CPU (2 cores, shared with other processes), float64; per_step_s of statics is per Newton iteration; kernels_per_step: kernels "
                     "of the optimised HLO executed per step (Newton loops counted once)")
    out.write_text(json.dumps(dict(meta=meta, records=recs), indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
