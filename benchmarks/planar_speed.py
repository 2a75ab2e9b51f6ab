"""Planar reduced model against the full 3D model on the same in-plane scene (P2).

Dynamics: run time of the compiled rollout (``PlanarLGVI`` against ``ExplicitLGVI``), compile
time, and the difference of the results. Statics: wall time of ``solve_static(scene,
model="planar")`` (3 unknowns per node, 3×3 blocks) against the 3D solve (6 per node, 6×6 blocks)
at N = 16, 64, 256, with the default stability analysis (a dense eigendecomposition of the tangent
stiffness on the free dofs) and without it (``stability=False``: the continuation and Newton
iterations alone); compile and run reported separately.

    python benchmarks/planar_speed.py [--quick] [--part all|dynamics|statics] [--json PATH]

``--quick`` shortens the dynamics part only (2000 steps, N = 20, 50). BLAS runs single-threaded
(``OPENBLAS_NUM_THREADS=1`` unless set, as in ``benchmarks/statics.py``). Writes
``benchmarks/results/planar_speed.json`` and ``planar_speed.png`` (speed-ups against N).
"""

import os

# one BLAS thread, set before numpy/jax load it (a multithreaded LAPACK eigh of the stability
# check oversubscribes a small shared machine); override by setting the variables yourself
for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
import numpy as np  # noqa: E402
from _timing import compile_and_time  # noqa: E402

import jaxbeam as jb  # noqa: E402
from jaxbeam.integrators.planar import PlanarLGVI  # noqa: E402

STATIC_N = (16, 64, 256)


def run(scene, integ, steps):
    x0 = scene.initial_state()
    f = lambda s: jb.simulate(s, integ, x0, t1=steps * integ.dt, checkpoint=jb.checkpointing.NoCheckpoint(), throw=False).tip[-1]
    comp, best, tip, _ = compile_and_time(f, scene)
    return comp, best, np.asarray(tip)


def run_static(scene, model, stability):
    def f(s):
        r = jb.solve_static(s, model=model, stability=stability, throw=False)
        return r.state.phi, r.iterations, r.converged

    comp, best, (phi, it, conv), _ = compile_and_time(f, scene)
    return comp, best, np.asarray(phi), int(it), bool(conv)


def dynamics(quick):
    steps = 2000 if quick else 10000
    recs = []
    for n in (20, 50) if quick else (20, 50, 200):
        scene, _ = jb.case_scene("P2", n)
        c3, r3, t3 = run(scene, jb.ExplicitLGVI(dt=1e-5, check_stability=False), steps)
        c2, r2, t2 = run(scene, PlanarLGVI(dt=1e-5, check_stability=False), steps)
        rec = dict(problem="dynamics", case="P2", n_elements=n, steps=steps, wall_3d_s=r3, wall_planar_s=r2,
                   compile_3d_s=c3, compile_planar_s=c2, speedup=r3 / r2,
                   tip_difference_over_l=float(np.linalg.norm(t3 - t2)) / 0.05)
        recs.append(rec)
        print(f"dynamics N = {n:4d}: 3D {r3:.3f} s, planar {r2:.3f} s -> speed-up {r3 / r2:.2f}x; "
              f"compile {c3:.1f} / {c2:.1f} s; |tip diff|/l = {rec['tip_difference_over_l']:.1e}")
    return recs


def statics():
    recs = []
    for n in STATIC_N:
        scene, c = jb.case_scene("P2", n)
        for stability in (True, False):
            c3, r3, p3, i3, ok3 = run_static(scene, "3d", stability)
            c2, r2, p2, i2, ok2 = run_static(scene, "planar", stability)
            rec = dict(problem="statics", case="P2", n_elements=n, stability=stability, wall_3d_s=r3,
                       wall_planar_s=r2, compile_3d_s=c3, compile_planar_s=c2, speedup=r3 / r2,
                       iterations_3d=i3, iterations_planar=i2, converged_3d=ok3, converged_planar=ok2,
                       max_node_difference_over_l=float(np.max(np.abs(p3 - p2))) / c["length_m"])
            recs.append(rec)
            print(f"statics  N = {n:4d} (stability={stability!s:5}): 3D {r3:.4f} s, planar {r2:.4f} s -> "
                  f"speed-up {r3 / r2:.2f}x; compile {c3:.1f} / {c2:.1f} s; iterations {i3} / {i2}; "
                  f"max|Δφ|/l = {rec['max_node_difference_over_l']:.1e}")
    return recs


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="short dynamics part (2000 steps, N = 20, 50)")
    ap.add_argument("--part", choices=("all", "dynamics", "statics"), default="all")
    ap.add_argument("--json", default=str(Path(__file__).parent / "results" / "planar_speed.json"))
    a = ap.parse_args()
    recs = []
    if a.part in ("all", "dynamics"):
        recs += dynamics(a.quick)
    if a.part in ("all", "statics"):
        recs += statics()
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps(recs, indent=1))
    print(f"wrote {a.json}")
    plot(recs, Path(a.json).with_suffix(".png"))


def plot(recs, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2))
    series = (("dynamics", None, "dynamics (PlanarLGVI vs ExplicitLGVI)"),
              ("statics", True, "solve_static, with stability"), ("statics", False, "solve_static, stability=False"))
    for prob, stab, label in series:
        rs = [r for r in recs if r["problem"] == prob and (stab is None or r["stability"] == stab)]
        if rs:
            ax.plot([r["n_elements"] for r in rs], [r["speedup"] for r in rs], "o-", label=label)
    ax.set_xscale("log")
    ns = sorted({r["n_elements"] for r in recs})
    ax.set_xticks(ns, [str(n) for n in ns])
    ax.minorticks_off()
    ax.set_xlabel("elements N (case P2)")
    ax.set_ylabel("run-time speed-up, planar over 3D")
    ax.axhline(1.0, color="k", lw=0.5)
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
