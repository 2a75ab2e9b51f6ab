"""Kirchhoff (inextensible, unshearable) rod against the full Simo–Reissner model on the stiff
nitinol guidewire G1, with generalized-α at equal steps: accuracy, Newton iterations, wall time.

error = max over the case's output times of |tip − reference| / ℓ against one reference (the
full model, generalized-α ρ∞ = 0.8, finest mesh, small step) for both models; the physical gap
between the models (O(EI/(EAℓ²)) = O(1e-6) here) is measured at the reference resolution and
stored as the record with method "model_gap". Each (model, N) compiles once (dynamic step count).

    python benchmarks/kirchhoff.py [--quick] [--json PATH]

Writes ``benchmarks/results/kirchhoff.json`` and ``kirchhoff.png``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from work_precision import _rollout  # noqa: E402  (same compiled rollout as the work-precision runs)

import jaxbeam as jb  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"


def scene_of(model, n):
    scene, c = jb.case_scene("G1", n)
    if model == "kirchhoff":
        scene = eqx.tree_at(lambda s: s.constraint, scene, jb.Inextensible(), is_leaf=lambda x: x is None)
    return scene, c


def run(model, n, dt, save_dt=0.2, n_saves=5, repeat=2):
    import time

    scene, c = scene_of(model, n)
    integ = jb.GeneralizedAlpha(jnp.asarray(dt), rho_inf=jnp.asarray(0.8))
    nps = jnp.asarray(int(round(save_dt / dt)))
    t0 = time.perf_counter()
    out = jax.block_until_ready(_rollout(scene, integ, nps, n_saves))
    first = time.perf_counter() - t0
    wall = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = jax.block_until_ready(_rollout(scene, integ, nps, n_saves))
        wall = min(wall, time.perf_counter() - t0)
    tips, ok, it = out
    return dict(case="G1", model=model, method="genalpha", n_elements=n, dt=dt, wall_s=wall,
                compile_s=max(first - wall, 0.0), converged=bool(ok), max_newton_iterations=int(it),
                steps=int(nps) * n_saves, tip=np.asarray(tips).tolist(), length_m=float(c["length_m"]))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="reduced grid (< 3 min)")
    ap.add_argument("--json", default=None, help="write the records here instead of benchmarks/results/kirchhoff.json")
    a = ap.parse_args()
    Ns = [10] if a.quick else [10, 20, 40]
    dts = [0.04, 0.02, 0.01] if a.quick else [0.04, 0.02, 0.01, 0.005, 0.0025]
    ref_N, ref_dt = (20, 2.5e-3) if a.quick else (80, 6.25e-4)
    ref = run("full", ref_N, ref_dt, repeat=1)
    ref_k = run("kirchhoff", ref_N, ref_dt, repeat=1)
    L = ref["length_m"]
    rt = np.asarray(ref["tip"])
    gap = float(np.max(np.linalg.norm(np.asarray(ref_k["tip"]) - rt, axis=-1)) / L)
    recs = [dict(ref, method="reference", error=0.0),
            dict(ref_k, method="model_gap", error=gap,
                 note="Kirchhoff vs full model at the reference resolution: the physical O(EI/(EA ℓ²)) gap plus both references' errors")]
    print(f"reference: full model N={ref_N} dt={ref_dt}; Kirchhoff–full gap there {gap:.2e} ℓ")
    print(f"{'model':>10} {'N':>4} {'dt':>8} {'error/ℓ':>10} {'newton':>6} {'wall_s':>8} {'compile_s':>9}")
    for n in Ns:
        for model in ("full", "kirchhoff"):
            for dt in dts:
                r = run(model, n, dt)
                r["error"] = float(np.max(np.linalg.norm(np.asarray(r["tip"]) - rt, axis=-1)) / L) if r["converged"] else None
                recs.append(r)
                err = "failed" if r["error"] is None else f"{r['error']:.2e}"
                print(f"{model:>10} {n:>4} {dt:>8.4g} {err:>10} {r['max_newton_iterations']:>6} {r['wall_s']:>8.3f} {r['compile_s']:>9.2f}")
    out = Path(a.json) if a.json else RESULTS / "kirchhoff.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(recs, indent=1))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(1, 2, figsize=(10, 4))
        for model, mk in (("full", "o-"), ("kirchhoff", "s--")):
            for n in Ns:
                rs = [r for r in recs if r.get("model") == model and r["n_elements"] == n and r["method"] == "genalpha" and r["error"]]
                ax[0].loglog([r["wall_s"] for r in rs], [r["error"] for r in rs], mk, label=f"{model} N={n}")
                ax[1].semilogx([r["dt"] for r in rs], [r["max_newton_iterations"] for r in rs], mk, label=f"{model} N={n}")
        ax[0].set_xlabel("wall time of the rollout (s)")
        ax[0].set_ylabel("max tip error / ℓ")
        ax[1].set_xlabel("Δt (s)")
        ax[1].set_ylabel("max Newton iterations per step")
        ax[0].set_title("G1 nitinol guidewire, generalized-α")
        ax[0].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out.with_suffix(".png"), dpi=120)
    except ImportError:
        pass
    print("wrote", out)


if __name__ == "__main__":
    main()
