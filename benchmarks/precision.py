"""float32 against float64: the tip error of explicit rollouts from round-off alone.

For cases P1, P2 (also at N = 200 and with Δt halved there) and G1, the same rollout (same N, Δt,
steps) runs in float64 and in float32 (JAX's default: each dtype in its own process, float32 with
``jax_enable_x64`` off), the latter with the plain explicit step (``compensated=False``) and the
compensated one (the float32 default). The error is max over the save times of
|tip₃₂ − tip₆₄| / ℓ. G1 runs over a short span (its stable step is ~1e-7 s: a full second is
~10⁷ steps). ``--diagnose`` adds the attribution on P2 (N = 200): a float64 rollout in which
one part of the step is rounded to float32 at a time (tip error at the end; position, momentum, angular momentum,
the Cayley matrix, the rotation product, both, both re-orthonormalised, the force evaluation,
the Cayley tolerance).

    python benchmarks/precision.py [--quick] [--diagnose] [--json PATH]

Writes ``benchmarks/results/precision.json`` (or PATH): records with ``case, n_elements, dt,
steps, dtype, method, tip_error_over_length, wall_s, compile_s`` (float64 rows are the
reference: error null; ``kind = "float32_vs_float64"``) and, with ``--diagnose``,
``kind = "diagnosis"`` rows (``wall_s`` there includes the compilation).
"""

import argparse
import json
import os
import subprocess
import sys
import time
import warnings
from pathlib import Path

HERE = Path(__file__).resolve().parent


def configs(quick):
    """(case, N, dt, t_end, saves) of each rollout."""
    if quick:
        return [("P1", 20, 2.5e-5, 0.5, 5), ("P2", 20, 2.5e-5, 0.5, 5), ("P2", 200, 4e-6, 0.1, 5),
                ("P2", 200, 2e-6, 0.1, 5), ("G1", 10, 1e-7, 0.002, 5)]
    return [("P1", 50, 1.6e-5, 0.5, 5), ("P2", 50, 1.6e-5, 0.5, 5), ("P2", 200, 4e-6, 0.5, 5),
            ("P2", 200, 2e-6, 0.5, 5), ("G1", 20, 1e-7, 0.01, 5)]


def worker(dtype, methods, cfgs):
    """Run every configuration in this process's dtype; print one JSON record per line."""
    import jax

    if dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np
    from _timing import compile_and_time

    import jaxbeam as jb

    for case, n, dt, t_end, saves in cfgs:
        scene, c = jb.case_scene(case, n)
        assert scene.rod.h.dtype == jnp.dtype(dtype), (scene.rod.h.dtype, dtype)
        steps = int(round(t_end / dt))
        for method in methods:
            integ = jb.ExplicitLGVI(dt=dt, check_stability=False, compensated=method == "compensated")
            run = lambda s, integ=integ: jb.simulate(s, integ, t1=steps * dt, save_every=steps // saves,
                                                     checkpoint=False, throw=False).tip
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the round-off warning of a long float32 run
                compile_s, wall_s, tip, _ = compile_and_time(run, scene, repeat=1)
            print(json.dumps(dict(case=case, n_elements=n, dt=dt, steps=steps, t_end=t_end, dtype=dtype,
                                  method=method, length=c["length_m"], wall_s=wall_s, compile_s=compile_s,
                                  tip=np.asarray(tip, float).tolist())), flush=True)


def run_worker(dtype, methods, cfgs):
    env = dict(os.environ, JAX_ENABLE_X64="1" if dtype == "float64" else "0")
    cmd = [sys.executable, __file__, "--worker", dtype, "--methods", ",".join(methods), "--configs", json.dumps(cfgs)]
    out = subprocess.run(cmd, env=env, cwd=HERE, capture_output=True, text=True)
    if out.returncode:
        sys.stderr.write(out.stderr)
        raise SystemExit(f"{dtype} worker failed")
    return [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]


# --------------------------------------------------------------------------------------------
# Attribution: float64 explicit step with one part rounded to float32
# --------------------------------------------------------------------------------------------

DIAG_PARTS = {
    "position": "φ stored in float32",
    "momentum": "p (and v) stored in float32",
    "angular_momentum": "Π (and ω) stored in float32",
    "rotation_cayley_matrix": "F = cay(f) formed in float32 (entries ~1 carrying an increment ~|ω|Δt)",
    "rotation_product": "R ← R·F stored in float32 (F exact)",
    "rotation": "F and R ← R·F in float32 (as a float32 step does)",
    "rotation_orthonormalised": "F and R in float32, R re-orthonormalised every step",
    "forces": "forces evaluated in float32 (strain map of float32 φ, R)",
    "cayley_tolerance": "Cayley solve to float32's tolerance (rtol = 1e-6)",
}


def diagnose(n, dt, t_end, parts):
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    import jaxbeam as jb
    from jaxbeam.geometry.lie import cayley, mm, mtm, mtv
    from jaxbeam.integrators.explicit import solve_cayley
    from jaxbeam.model.energy import applied_forces
    from jaxbeam.model.scene import RodState

    r32 = lambda x: x.astype(jnp.float32).astype(jnp.float64)
    to32 = lambda t: jax.tree.map(lambda a: a.astype(jnp.float32) if isinstance(a, jax.Array) and a.dtype == jnp.float64 else a, t)
    scene, c = jb.case_scene("P2", n)
    scene32, _ = jb.case_scene("P2", n, dtype=jnp.float32)
    ref = scene.initial_state()
    steps = int(round(t_end / dt))
    rfree = jnp.asarray(scene.rotation_free())[:, None]

    def forces(phi, R, t, part):
        if part == "forces":
            f, tau = applied_forces(scene32, to32(phi), to32(R), jnp.float32(t))
            return f.astype(jnp.float64), tau.astype(jnp.float64)
        return applied_forces(scene, phi, R, t)

    def rollout(part):
        rnd = lambda x, p: r32(x) if part == p else x

        def step(c, k):
            s, (f, tau) = c
            t = k * dt
            m, J = scene.rod.node_mass()[:, None], scene.rod.node_inertia()
            p_half = rnd(m * s.v + 0.5 * dt * f, "momentum")
            phi1 = rnd(s.phi + dt * p_half / m, "position")
            Pi_half = rnd(J * s.omega + 0.5 * dt * tau, "angular_momentum")
            rt = 1e-6 if part == "cayley_tolerance" else None
            fc = jax.vmap(lambda a, J_: solve_cayley(a, J_, rt)[0])(jnp.where(rfree, dt * Pi_half, 0.0), J)
            F = jax.vmap(cayley)(fc)
            if part in ("rotation_cayley_matrix", "rotation", "rotation_orthonormalised"):
                F = r32(F)
            R1 = mm(s.R, F)
            if part in ("rotation_product", "rotation", "rotation_orthonormalised"):
                R1 = r32(R1)
            if part == "rotation_orthonormalised":  # one Newton–Schulz step to the polar factor
                R1 = r32(0.5 * mm(R1, 3 * jnp.eye(3) - mtm(R1, R1)))
            q1 = scene.apply_boundary(RodState(phi1, R1, s.v, s.omega), t + dt, ref)
            f1, tau1 = forces(q1.phi, q1.R, t + dt, part)
            p1 = rnd(p_half + 0.5 * dt * f1, "momentum")
            Pi1 = rnd(mtv(F, Pi_half) + 0.5 * dt * tau1, "angular_momentum")
            s1 = scene.apply_boundary(RodState(q1.phi, q1.R, p1 / m, Pi1 / J), t + dt, ref)
            return (s1, (f1, tau1)), None

        @jax.jit
        def go():
            aux = applied_forces(scene, ref.phi, ref.R, 0.0)
            (s, _), _ = jax.lax.scan(step, (ref, aux), jnp.arange(steps, dtype=jnp.float64))
            return s.phi[-1]

        t0 = time.perf_counter()
        tip = np.asarray(go())
        return tip, time.perf_counter() - t0

    base, _ = rollout(None)
    L = c["length_m"]
    recs = []
    for part in parts:
        tip, wall = rollout(part)
        e = float(np.linalg.norm(tip - base)) / L
        recs.append(dict(kind="diagnosis", case="P2", n_elements=n, dt=dt, steps=steps, dtype="float64",
                         method=f"float32 {part}", about=DIAG_PARTS[part], tip_error_over_length=e, wall_s=wall,
                         compile_s=None))  # (wall_s includes the compilation)
        print(f"  {part:26s} {e:10.3e}   {DIAG_PARTS[part]}", flush=True)
    return recs


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--diagnose", action="store_true")
    ap.add_argument("--json", default=str(HERE / "results" / "precision.json"))
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--methods", help=argparse.SUPPRESS)
    ap.add_argument("--configs", help=argparse.SUPPRESS)
    ap.add_argument("--diagnose-worker", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.worker:
        worker(a.worker, a.methods.split(","), [tuple(x) for x in json.loads(a.configs)])
        return
    cfgs = configs(a.quick)
    t0 = time.perf_counter()
    ref = {(r["case"], r["n_elements"], r["dt"]): r for r in run_worker("float64", ["plain"], cfgs)}
    f32 = run_worker("float32", ["plain", "compensated"], cfgs)
    import numpy as np

    keys = ("case", "n_elements", "dt", "steps", "t_end", "dtype", "method", "wall_s", "compile_s")
    records = []
    print(f"{'case':>4} {'N':>4} {'dt':>8} {'steps':>7} {'dtype':>8} {'method':>12} {'tip err/l':>10} {'run s':>7} "
          f"{'compile s':>9}")
    for key, r64 in ref.items():
        for r in [r64] + [r for r in f32 if (r["case"], r["n_elements"], r["dt"]) == key]:
            e = None
            if r is not r64:
                e = float(np.max(np.linalg.norm(np.asarray(r["tip"]) - np.asarray(r64["tip"]), axis=-1))) / r["length"]
            records.append(dict(kind="float32_vs_float64") | {k: r[k] for k in keys} | dict(tip_error_over_length=e))
            print(f"{r['case']:>4} {r['n_elements']:4d} {r['dt']:8.1e} {r['steps']:7d} {r['dtype']:>8} {r['method']:>12} "
                  f"{'(ref)' if e is None else f'{e:.2e}':>10} {r['wall_s']:7.2f} {r['compile_s']:9.2f}")
    if a.diagnose:
        n, dt, t_end = (200, 4e-6, 0.1) if a.quick else (200, 4e-6, 0.5)
        print(f"attribution on P2, N = {n}, dt = {dt}, t = {t_end} s (float64 step, one part in float32):")
        cmd = [sys.executable, __file__, "--diagnose-worker", "--configs", json.dumps([n, dt, t_end])]
        out = subprocess.run(cmd, cwd=HERE, capture_output=True, text=True,
                             env=dict(os.environ, JAX_ENABLE_X64="1"))
        if out.returncode:
            sys.stderr.write(out.stderr)
            raise SystemExit("diagnosis failed")
        sys.stdout.write("".join(line + "\n" for line in out.stdout.splitlines() if not line.startswith("{")))
        records += [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps(dict(quick=a.quick, total_s=time.perf_counter() - t0, records=records), indent=1))
    print(f"wrote {a.json}")


if __name__ == "__main__":
    if "--diagnose-worker" in sys.argv:
        sys.path.insert(0, str(HERE))
        cfg = json.loads(sys.argv[sys.argv.index("--configs") + 1])
        for rec in diagnose(*cfg, list(DIAG_PARTS)):
            print(json.dumps(rec))
    else:
        main()
