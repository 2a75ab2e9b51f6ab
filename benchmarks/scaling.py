"""Cost per step against the number of elements N, and batched throughput, for every integrator.

Sweep 1 (cost against N): case P1 with N elements, one rollout of ``steps`` steps from rest,
for ExplicitLGVI and PlanarLGVI (dt = the estimated stability limit of that mesh,
``jb.explicit_stability_limit``) and GeneralizedAlpha (ρ∞ = 0.8) and ImplicitMidpoint
(dt = 1e-4 s, where Newton converges in a few iterations at every N; the iteration count is
recorded, since an implicit step costs iterations × one assembly and block-LU solve). The step
count falls with N so that every run does comparable work. A least-squares fit of
log(per-step time) against log N gives each integrator's exponent, over all N and over
N ≥ 100 (where fixed per-step overheads no longer dominate); O(N) means exponent ≈ 1.

Sweep 2 (throughput): ``vmap`` of a rollout over a batch of P1 scenes at N = 50 (the samples
differ: gravity scaled by 1 + 0.2·i/B), element-steps per second against batch size (batches up
to 1024 for the explicit integrators, up to 256 for the implicit ones: every batch size is a
compilation, and an implicit compilation costs ~20–30 s on 2 cores).

Compile time and run time are separate (``_timing.compile_and_time``: ahead-of-time compile,
then the best of the compiled runs). Writes ``benchmarks/results/scaling.json`` (or PATH) and
``scaling.png`` beside it.

    python benchmarks/scaling.py [--quick] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _timing import compile_and_time  # noqa: E402

import jaxbeam as jb  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
IMPLICIT_DT = 1e-4
INTEGRATORS = ("ExplicitLGVI", "PlanarLGVI", "GeneralizedAlpha", "ImplicitMidpoint")


EXPLICIT = ("ExplicitLGVI", "PlanarLGVI")
_LIMIT = {}


def make(name, scene):
    if name in EXPLICIT:
        n = scene.rod.n_elements
        if n not in _LIMIT:  # P1 meshes: the limit depends on N only
            _LIMIT[n] = float(jb.explicit_stability_limit(scene).dt_max)
        dt = _LIMIT[n]
        cls = jb.ExplicitLGVI if name == "ExplicitLGVI" else jb.PlanarLGVI
        return cls(dt=dt, check_stability=False)
    if name == "GeneralizedAlpha":
        return jb.GeneralizedAlpha(IMPLICIT_DT, rho_inf=0.8)
    if name == "ImplicitMidpoint":
        return jb.ImplicitMidpoint(IMPLICIT_DT)
    raise ValueError(name)


def steps_for(name, n, quick):
    if name in EXPLICIT:
        work = 100_000 if quick else 400_000
        return int(max(100, work // n))
    work = 1_000 if quick else 4_000
    return int(max(4, work // n))


def rollout_fn(integ, steps):
    def fn(scene):
        sol = jb.simulate(scene, integ, t1=steps * integ.dt, checkpoint=jb.checkpointing.NoCheckpoint(), throw=False)
        return sol.tip[-1], sol.iterations[-1], sol.failed_step, sol.unconverged_step

    return fn


def n_sweep(Ns, Ns_implicit, quick, records):
    for name in INTEGRATORS:
        for n in (Ns if name in EXPLICIT else Ns_implicit):
            scene, _ = jb.case_scene("P1", n)
            integ = make(name, scene)
            steps = steps_for(name, n, quick)
            compile_s, wall, out, _ = compile_and_time(rollout_fn(integ, steps), scene, repeat=2 if quick else 3)
            tip, it, bad, unconv = out
            ok = bool(np.all(np.isfinite(np.asarray(tip)))) and int(bad) < 0 and int(unconv) < 0
            rec = dict(sweep="n_elements", integrator=name, n_elements=n, batch=1, steps=steps, dt=float(integ.dt),
                       compile_s=compile_s, wall_s=wall, per_step_s=wall / steps, element_steps_per_s=n * steps / wall,
                       max_newton_iterations=int(it), ok=ok)
            records.append(rec)
            print(f"{name:17s} N={n:5d} steps={steps:6d} dt={integ.dt:.3g} compile={compile_s:6.2f}s "
                  f"run={wall:7.3f}s per step={wall / steps * 1e3:8.4f} ms  it={int(it)} ok={ok}", flush=True)


def fit_exponents(records):
    fits = {}
    for name in INTEGRATORS:
        rs = [r for r in records if r["sweep"] == "n_elements" and r["integrator"] == name and r["ok"]]
        if len(rs) < 2:
            continue
        n = np.array([r["n_elements"] for r in rs], float)
        c = np.array([r["per_step_s"] for r in rs])
        f = {"exponent_all_N": float(np.polyfit(np.log(n), np.log(c), 1)[0]), "N": n.astype(int).tolist()}
        big = n >= 100
        if big.sum() >= 2:
            f["exponent_N_ge_100"] = float(np.polyfit(np.log(n[big]), np.log(c[big]), 1)[0])
        if name not in EXPLICIT:
            it = np.array([max(r["max_newton_iterations"], 1) for r in rs], float)
            f["exponent_per_newton_iteration_all_N"] = float(np.polyfit(np.log(n), np.log(c / it), 1)[0])
        fits[name] = f
    return fits


def batch_sweep(batches, batches_implicit, quick, records, n=50):
    scene, _ = jb.case_scene("P1", n)
    for name in INTEGRATORS:
        integ = make(name, scene)
        steps = (100 if quick else 200) if name in EXPLICIT else 5
        bs = batches if name in EXPLICIT else batches_implicit
        if not bs:
            continue
        one = rollout_fn(integ, steps)

        def fn(scales):
            return jax.vmap(lambda s: one(eqx.tree_at(lambda x: x.gravity, scene, scene.gravity * s)))(scales)

        for B in bs:
            scales = 1.0 + 0.2 * jnp.arange(B, dtype=jnp.float64) / B
            compile_s, wall, out, _ = compile_and_time(fn, scales, repeat=2 if quick or B >= 256 else 3)
            tip, it, bad, unconv = out
            ok = bool(np.all(np.isfinite(np.asarray(tip)))) and bool(np.all(np.asarray(bad) < 0)) and bool(np.all(np.asarray(unconv) < 0))
            rec = dict(sweep="batch", integrator=name, n_elements=n, batch=B, steps=steps, dt=float(integ.dt),
                       compile_s=compile_s, wall_s=wall, per_step_s=wall / steps, element_steps_per_s=B * n * steps / wall,
                       max_newton_iterations=int(np.max(np.asarray(it))), ok=ok)
            records.append(rec)
            print(f"{name:17s} N={n} batch={B:5d} steps={steps:4d} compile={compile_s:6.2f}s run={wall:7.3f}s "
                  f"element-steps/s={rec['element_steps_per_s']:.3g} ok={ok}", flush=True)


def plot(records, fits, path):
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib missing: no plot")
        return
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for name in INTEGRATORS:
        rs = [r for r in records if r["sweep"] == "n_elements" and r["integrator"] == name and r["ok"]]
        if rs:
            n = np.array([r["n_elements"] for r in rs])
            c = np.array([r["per_step_s"] for r in rs])
            e = fits.get(name, {}).get("exponent_N_ge_100", fits.get(name, {}).get("exponent_all_N", float("nan")))
            a1.loglog(n, c, "o-", label=f"{name} (slope {e:.2f} for N ≥ 100)")
        rs = [r for r in records if r["sweep"] == "batch" and r["integrator"] == name and r["ok"]]
        if rs:
            a2.loglog([r["batch"] for r in rs], [r["element_steps_per_s"] for r in rs], "o-", label=name)
    n = np.array([25, 1000])
    ref = [r for r in records if r["sweep"] == "n_elements" and r["integrator"] == "ExplicitLGVI" and r["n_elements"] == 1000]
    if ref:
        a1.loglog(n, ref[0]["per_step_s"] * n / 1000, "k:", label="∝ N")
    a1.set_xlabel("elements N"); a1.set_ylabel("wall time per step (s)"); a1.set_title("P1: cost per step (batch 1)")
    a2.set_xlabel("batch size"); a2.set_ylabel("element-steps / s"); a2.set_title("P1, N = 50: vmap of a rollout")
    for a in (a1, a2):
        a.grid(True, which="both", alpha=0.3); a.legend(fontsize=7)
    fig.tight_layout(); fig.savefig(path, dpi=120)
    print(f"wrote {path}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true",
                    help="N = 25, 100, 400 (implicit: 25, 200); batches 1, 16, 256 (explicit only); short rollouts")
    ap.add_argument("--json", default=str(RESULTS / "scaling.json"))
    a = ap.parse_args()
    Ns = [25, 100, 400] if a.quick else [25, 50, 100, 200, 400, 1000]
    Ns_implicit = [25, 200] if a.quick else Ns
    batches = [1, 16, 256] if a.quick else [1, 4, 16, 64, 256, 1024]
    batches_implicit = [] if a.quick else [1, 16, 256]
    t0 = time.perf_counter()
    load_start = os.getloadavg()
    records = []
    n_sweep(Ns, Ns_implicit, a.quick, records)
    fits = fit_exponents(records)
    for name, f in fits.items():
        print(f"{name:17s} fitted exponent: {f['exponent_all_N']:.3f} (all N)"
              + (f", {f['exponent_N_ge_100']:.3f} (N ≥ 100)" if "exponent_N_ge_100" in f else ""))
    batch_sweep(batches, batches_implicit, a.quick, records)
    total = time.perf_counter() - t0
    out = dict(
        records=records, fits=fits, quick=a.quick, total_wall_s=total,
        machine=dict(platform=platform.platform(), processor=platform.processor(), cpu_count=os.cpu_count(),
                     jax=jax.__version__, backend=jax.default_backend(), dtype="float64",
                     load_average_start=load_start, load_average_end=os.getloadavg()),
        note=("P1 (clamped-free soft rod under gravity) from rest; explicit dt = stability limit of each mesh, "
              f"implicit dt = {IMPLICIT_DT} s; per_step_s = best run / steps; compile time separate."),
    )
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps(out, indent=1))
    print(f"wrote {a.json} (total {total:.0f} s)")
    plot(records, fits, Path(a.json).with_suffix(".png"))


if __name__ == "__main__":
    main()
