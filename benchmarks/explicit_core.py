"""Core explicit-integrator figures for case P1: convergence in N and Δt, the largest stable Δt at
N = 50 (found by running, compared with the estimate), and element-steps per second of the
jitted rollout (compile and run timed separately).

    python benchmarks/explicit_core.py [--quick] [--json PATH]

Writes ``benchmarks/results/explicit_core.json`` (or PATH) and prints a table.
"""

import argparse
import json
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _timing import compile_and_time  # noqa: E402

import jaxbeam as jb  # noqa: E402


def tip_at(n, dt, t_end):
    scene, _ = jb.case_scene("P1", n)
    sol = jb.simulate(scene, jb.ExplicitLGVI(dt=dt, check_stability=False), t1=t_end, throw=False)
    return np.asarray(sol.tip[-1]), sol


def timed(n, dt, steps, batch=None):
    scene, _ = jb.case_scene("P1", n)
    integ = jb.ExplicitLGVI(dt=dt, check_stability=False)
    x0 = scene.initial_state()
    run = lambda s: jb.simulate(s, integ, x0, t1=steps * dt, checkpoint=jb.checkpointing.NoCheckpoint(), throw=False).tip
    if batch:
        scenes = jax.tree.map(lambda a: jnp.broadcast_to(a, (batch,) + a.shape) if isinstance(a, jax.Array) else a, scene)
        run = jax.vmap(run)
        arg = scenes
    else:
        arg = scene
    compile_s, best, _, _ = compile_and_time(run, arg)
    return compile_s, best


def stable(n, dt, t_end=0.05):
    scene, case = jb.case_scene("P1", n)
    every = max(1, round(t_end / dt) // 10)
    sol = jb.simulate(scene, jb.ExplicitLGVI(dt=dt, check_stability=False), t1=10 * every * dt,
                      save_every=every, throw=False)
    if int(sol.failed_step) >= 0 or int(sol.unconverged_step) >= 0:
        return False
    H = jax.vmap(lambda s: jb.energies(scene, s).total)(sol.states)
    mgl = float(jnp.sum(scene.rod.node_mass())) * 9.81 * case["length_m"]
    return bool(np.all(np.isfinite(H))) and float(jnp.max(jnp.abs(H - H[0]))) / mgl < 0.1


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", default=str(Path(__file__).parent / "results" / "explicit_core.json"))
    a = ap.parse_args()
    L = 0.05
    t_end = 0.02 if a.quick else 0.1
    records = []
    # convergence in N (dt small), and in dt (N fixed), against fine references
    dt_fine = 2.5e-6
    Ns = [10, 20, 40] if a.quick else [10, 20, 40, 80]
    ref_n, _ = tip_at(2 * Ns[-1], dt_fine, t_end)
    print(f"P1 tip at t = {t_end} s; reference N = {2 * Ns[-1]}, dt = {dt_fine}")
    print(f"{'N':>5} {'dt':>9} {'tip error / l':>14}")
    for n in Ns:
        tip, _ = tip_at(n, dt_fine, t_end)
        e = float(np.linalg.norm(tip - ref_n)) / L
        records.append(dict(kind="convergence_h", case="P1", n_elements=n, dt=dt_fine, t=t_end, error=e))
        print(f"{n:5d} {dt_fine:9.2e} {e:14.3e}")
    ref_dt, _ = tip_at(20, dt_fine / 4, t_end)
    for dt in [2e-5, 1e-5, 5e-6, 2.5e-6]:
        tip, _ = tip_at(20, dt, t_end)
        e = float(np.linalg.norm(tip - ref_dt)) / L
        records.append(dict(kind="convergence_dt", case="P1", n_elements=20, dt=dt, t=t_end, error=e))
        print(f"{20:5d} {dt:9.2e} {e:14.3e}")
    # largest stable step at N = 50 by bisection over actual runs
    scene50, _ = jb.case_scene("P1", 50)
    est = jb.explicit_stability_limit(scene50)
    lo, hi = 0.5 * est.dt_max, 2.0 * est.dt_max
    for _ in range(5 if a.quick else 8):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(50, mid) else (lo, mid)
    records.append(dict(kind="stability", case="P1", n_elements=50, dt_stable=lo, dt_unstable=hi,
                        dt_estimate=est.dt_max, dt_formula=est.dt_formula, omega_max=est.omega_max))
    print(f"N = 50: largest stable dt found {lo:.3e} s (unstable at {hi:.3e}); estimate {est.dt_max:.3e} s, "
          f"formula {est.dt_formula:.3e} s")
    # throughput
    steps = 2000 if a.quick else 10000
    for n in (20, 50):
        for batch in (None, 16):
            c, r = timed(n, 1e-5, steps, batch)
            b = batch or 1
            rate = n * steps * b / r
            records.append(dict(kind="throughput", case="P1", method="explicit_lgvi", n_elements=n, batch=b,
                                steps=steps, compile_s=c, wall_s=r, element_steps_per_s=rate))
            print(f"N = {n:3d} batch {b:3d}: compile {c:.2f} s, run {r:.3f} s -> {rate:.3e} element-steps/s")
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps(records, indent=1))
    print(f"wrote {a.json}")


if __name__ == "__main__":
    main()
