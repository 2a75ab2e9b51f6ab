"""Batches against loops: a ``jax.vmap`` of B Newton-based solves against a Python loop of B calls
of the same jitted single solve, per lane.

    python benchmarks/batches.py [--quick] [--json PATH] [--threads K]

Programs (float64, from rest; each a function of one scalar, batched over B values of it):

* ``static_P1`` / ``static_P2``: :func:`jaxbeam.solve_static` of the cantilevers P1 (own weight) and
  P2 (own weight and a field) of ``jaxbeam.case_scene`` at N = 16, a load sweep: lane i solves at
  load factor ``0.25 + 0.75·i/(B−1)`` by its own continuation from rest (B = 16, 64);
* ``genalpha``: a generalized-α rollout of P2 (N = 20, dt = 1 ms, 20 steps; 10 with
  ``--quick``), the field scaled by ``0.9 … 1.1`` across the lanes (B = 16, 64);
* ``genalpha_lagged``: the same rollout with ``jacobian=LaggedJacobian()`` (B = 16, 64);
* ``grad_genalpha``: the tip's squared distance to a target after that rollout and its gradient
  with respect to the field scale (``jax.value_and_grad``; B = 16).

Modes: ``vmap`` (one compiled program of the batch) and ``loop`` (one compiled program of a single
lane, called B times from Python; its dispatches overlap, as a user's loop would). Records
``program, n_elements, batch, mode, compile_s, run_s, per_lane_s`` (``run_s`` best of several
runs of the whole batch, ``per_lane_s = run_s / B``), plus the Newton work of the lanes:
``iterations_mean`` / ``iterations_max`` per lane (statics: Jacobian evaluations of a solve;
generalized-α: the most Newton iterations of a step) and, for the vmapped programs,
``iterations_batched`` (what the batched loop runs: the slowest lane's), ``converged`` (every
lane) and ``max_diff_to_loop`` (largest difference of a lane's result from the loop's). Results go to ``benchmarks/results/batches.json``.
"""

from __future__ import annotations

import os

os.environ.setdefault("JAXBEAM_NO_COMPILATION_CACHE", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import confine_threads  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"


def build_programs(quick):
    """``{name: (fn(s) -> (value, iterations, converged), N, args(B))}``."""
    import jax
    import jax.numpy as jnp

    import jaxbeam as jb

    progs = {}
    for case in ("P1", "P2"):
        scene, _ = jb.case_scene(case, 16)

        def static(s, scene=scene):
            r = jb.solve_static(scene, load_factor=s, throw=False)
            return r.state.phi[-1], r.iterations, r.converged

        progs[f"static_{case}"] = (static, 16, lambda B: jnp.linspace(0.25, 1.0, B))

    scene, c = jb.case_scene("P2", 20)
    dt = 1e-3
    t1 = (10 if quick else 20) * dt
    integ = jb.GeneralizedAlpha(dt=dt)
    b0 = scene.field.b
    target = jnp.asarray([0.6, 0.0, 0.3]) * c["length_m"]

    def scaled(s):
        return jb.Scene(scene.rod, left=scene.left, right=scene.right, gravity=scene.gravity,
                        field=jb.UniformField(b0 * s))

    def rollout(s):
        sol = jb.simulate(scaled(s), integ, t1=t1, throw=False)
        return sol.tip[-1], sol.iterations, sol.failed_step < 0

    def loss(s):
        tip, it, ok = rollout(s)
        return jnp.sum((tip - target) ** 2), (it, ok)

    vg = jax.value_and_grad(loss, has_aux=True)

    def grad(s):
        (v, (it, ok)), g = vg(s)
        return (v, g), it, ok

    scales = lambda B: jnp.linspace(0.9, 1.1, B)
    lagged = jb.GeneralizedAlpha(dt=dt, jacobian=jb.LaggedJacobian())

    def rollout_lagged(s):
        sol = jb.simulate(scaled(s), lagged, t1=t1, throw=False)
        return sol.tip[-1], sol.iterations, sol.failed_step < 0

    progs["genalpha"] = (rollout, 20, scales)
    progs["genalpha_lagged"] = (rollout_lagged, 20, scales)
    progs["grad_genalpha"] = (grad, 20, scales)
    return progs


def _best(call, repeat, budget_s):
    import jax

    best, spent, k, out = float("inf"), 0.0, 0, None
    while k < repeat or (spent < budget_s and k < 10):
        t0 = time.perf_counter()
        out = jax.block_until_ready(call())
        dt = time.perf_counter() - t0
        best, spent, k = min(best, dt), spent + dt, k + 1
    return best, out


_SINGLE = {}


def time_modes(fn, args, repeat, budget_s=3.0):
    """``{mode: (compile_s, run_s, outputs stacked over lanes)}`` for ``vmap`` and ``loop`` (the
    single-lane program is compiled once per ``fn`` and reused for every B)."""
    import jax
    import jax.numpy as jnp

    import jaxbeam as jb

    out = {}
    t0 = time.perf_counter()
    batched = jb.jit(jax.vmap(fn)).lower(args).compile()
    c_v = time.perf_counter() - t0
    jax.block_until_ready(batched(args))  # warm
    if fn not in _SINGLE:
        t0 = time.perf_counter()
        _SINGLE[fn] = (jb.jit(fn).lower(args[0]).compile(), time.perf_counter() - t0)
    single, c_l = _SINGLE[fn]
    lanes = [args[i] for i in range(args.shape[0])]
    jax.block_until_ready(single(lanes[0]))
    # interleaved, so that drift on a shared machine moves both modes alike
    best_v = best_l = float("inf")
    res_v = res_l = None
    spent, k = 0.0, 0
    while k < repeat or (spent < budget_s and k < 6):
        t0 = time.perf_counter()
        res_v = jax.block_until_ready(batched(args))
        t1 = time.perf_counter()
        res_l = jax.block_until_ready([single(a) for a in lanes])
        t2 = time.perf_counter()
        best_v, best_l = min(best_v, t1 - t0), min(best_l, t2 - t1)
        spent, k = spent + t2 - t0, k + 1
    out["vmap"] = (c_v, best_v, res_v)
    out["loop"] = (c_l, best_l, jax.tree.map(lambda *x: jnp.stack(x), *res_l))
    return out


def lane_work(name, it):
    """``(mean, max, batched)`` Newton work per lane from the ``iterations`` output (B, …)."""
    import numpy as np

    it = np.asarray(it)
    if it.ndim == 1:  # statics: Jacobian evaluations per solve
        return float(it.mean()), int(it.max()), int(it.max())
    per_lane = it.reshape(it.shape[0], -1).sum(-1)
    return float(per_lane.mean()), int(per_lane.max()), int(it.reshape(it.shape[0], -1).max(0).sum())


def main(argv=None):
    cores = confine_threads(argv)
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="B = 16 only, 10 rollout steps, fewer repeats")
    p.add_argument("--json", default=str(RESULTS / "batches.json"))
    p.add_argument("--only", default=None, help="comma-separated program names")
    p.add_argument("--threads", type=int, default=None, help="CPU cores to use (affinity)")
    a = p.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    progs = build_programs(a.quick)
    plan = {"static_P1": (16, 64), "static_P2": (16, 64), "genalpha": (16, 64), "genalpha_lagged": (16, 64),
            "grad_genalpha": (16,)}
    if a.quick:
        plan = {k: (16,) for k in plan}
    if a.only:
        plan = {k: v for k, v in plan.items() if k in a.only.split(",")}
    records = []
    for name, batches in plan.items():
        fn, n, args_of = progs[name]
        for B in batches:
            modes = time_modes(fn, args_of(B), repeat=2 if a.quick else 3)
            ref = modes["loop"][2]
            for mode, (compile_s, run_s, res) in modes.items():
                value, it, ok = res
                mean, mx, batched = lane_work(name, it)
                same = jax.tree.map(lambda u, v: float(np.max(np.abs(np.asarray(u) - np.asarray(v)))), value, ref[0])
                rec = dict(program=name, n_elements=n, batch=B, mode=mode, compile_s=compile_s, run_s=run_s,
                           per_lane_s=run_s / B, iterations_mean=mean, iterations_max=mx,
                           converged=bool(np.all(np.asarray(ok))),
                           max_diff_to_loop=max(jax.tree.leaves(same)))
                if mode == "vmap":
                    rec["iterations_batched"] = batched
                records.append(rec)
                print(f"{name:14s} N={n:3d} B={B:3d} {mode:4s} compile={compile_s:6.2f}s run={run_s:7.3f}s "
                      f"per lane={run_s / B * 1e3:8.2f} ms  it mean={mean:6.1f} max={mx:4d}"
                      + (f" batched={batched:4d}" if mode == "vmap" else "")
                      + f" ok={rec['converged']} diff={rec['max_diff_to_loop']:.1e}", flush=True)
    meta = dict(machine=platform.machine(), processor=platform.processor(), cores=cores, jax=jax.__version__,
                quick=a.quick, note="shared 2-core machine: other processes ran during the timings")
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps(dict(meta=meta, records=records), indent=1))
    print(f"wrote {a.json}")


if __name__ == "__main__":
    main()
