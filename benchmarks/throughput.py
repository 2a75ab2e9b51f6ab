"""Batched-rollout throughput with the sharded map (jaxbeam.sharding): element-steps/s and
rollouts/s against batch size and device count, float32 and float64, memory per rollout, and the
float32-vs-float64 tip difference (P1, and G1 with the explicit integrator over a short horizon).

    python benchmarks/throughput.py [--quick] [--json PATH] [--devices 1,2,4] [--batches 1,10,...]

Each (device count, batch size) configuration runs in its own subprocess with
``XLA_FLAGS=--xla_force_host_platform_device_count=K`` (virtual CPU devices: threads of this
machine's cores, so more devices than cores cannot help) and its own ``--timeout``: a configuration
that does not finish is killed, named in the JSON's ``errors`` (with the Python stack the worker
dumped shortly before the deadline) and the others still run. The float32-vs-float64 runs (G1 and
a long P1 horizon) run on one device, one subprocess per batch size. The load average
(``os.getloadavg``) before and after the run is recorded, since other processes may share the CPU.
Rollouts: case P1 at N = 20 elements, explicit LGVI, dt = 2e-5 s, one tip saved at the end;
the samples of a batch differ (gravity scaled by 1 + 0.2·i/B) so nothing is shared. Timings are
the best of up to 3 runs of the compiled program (compile time recorded separately); memory per
rollout is the compiled executable's temp bytes (per device) divided by the rollouts per device.
Writes ``benchmarks/results/throughput.json`` (or PATH) and ``throughput.png`` beside it.

Reference: the published PyElastica-JAX figure (≈7×10⁵ rod-steps/s for 20-element rods) was
measured on a GH200 GPU; the figures here are CPU figures and not comparable to it.
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

NOTE = ("CPU run (virtual XLA CPU devices sharing this machine's cores); the published "
        "PyElastica-JAX figure (~7e5 rod-steps/s for 20-element rods) is a GPU (GH200) figure "
        "and is not comparable.")
N_ELEM, DT = 20, 2e-5


# --------------------------------------------------------------------------- worker (one device count)
def worker(args):
    import jax

    jax.config.update("jax_enable_x64", True)
    import equinox as eqx
    import jax.numpy as jnp
    import numpy as np

    import jaxbeam as jb
    from jaxbeam import sharding as sh

    K = jax.device_count()
    out = {"devices": K, "records": [], "tips": {}}

    def scenes_of(name, dtype, B):
        scene, case = jb.case_scene(name, N_ELEM, dtype=dtype)
        scale = 1.0 + 0.2 * jnp.arange(B, dtype=dtype) / max(B, 1)
        batch = jax.vmap(lambda s: eqx.tree_at(lambda x: x.gravity, scene, scene.gravity * s))(scale)
        return batch, case["length_m"]

    def run(name, dtype, B, steps, dt, timed):
        scenes, length = scenes_of(name, dtype, B)
        integ = jb.ExplicitLGVI(dt=dt, check_stability=False)
        fn = lambda s: jb.simulate(s, integ, t1=steps * dt, checkpoint=jb.checkpointing.NoCheckpoint(), throw=False).tip[-1]
        smap = sh.ShardedMap(fn)
        t0 = time.perf_counter()
        comp = smap.compile(scenes)
        compile_s = time.perf_counter() - t0
        tip = np.asarray(jax.block_until_ready(comp(scenes)))  # first run (warm-up)
        best, total, reps = np.inf, 0.0, 0
        while timed and reps < 3 and total < 2.0:
            t0 = time.perf_counter()
            jax.block_until_ready(comp(scenes))
            dtt = time.perf_counter() - t0
            best, total, reps = min(best, dtt), total + dtt, reps + 1
        mem = comp.memory_analysis()
        per_dev = smap.padded_size(B) // K
        rec = {"case": name, "dtype": np.dtype(dtype).name, "devices": K, "batch": B, "steps": steps, "dt": dt,
               "n_elements": N_ELEM, "compile_s": compile_s,
               "temp_bytes_per_device": int(mem.temp_size_in_bytes),
               "memory_per_rollout_bytes": float(mem.temp_size_in_bytes) / per_dev}
        if timed:
            rec.update(wall_s=best, rollouts_per_s=B / best, element_steps_per_s=B * N_ELEM * steps / best)
        return rec, np.asarray(tip, np.float64) / length

    B = args.batch
    if args.job == "p1":  # timed throughput at this batch size
        for dtype in (jnp.float32, jnp.float64):
            rec, tip = run("P1", dtype, B, args.steps, DT, True)
            out["records"].append(rec)
            out["tips"][f"P1/{B}/{rec['dtype']}"] = tip.tolist()
            Path(args.out).write_text(json.dumps(out))  # partial results survive a hang
            print(json.dumps({k: rec[k] for k in ("devices", "batch", "dtype", "element_steps_per_s", "compile_s")}),
                  file=sys.stderr, flush=True)
    elif args.job == "g1":  # G1, explicit, short horizon (precision only, untimed)
        g1, _ = jb.case_scene("G1", N_ELEM)
        dt_g1 = 0.9 * float(jb.explicit_stability_limit(g1).dt_max)
        for dtype in (jnp.float32, jnp.float64):
            rec, tip = run("G1", dtype, B, args.steps, dt_g1, False)
            out["records"].append(rec)
            out["tips"][f"G1/{B}/{rec['dtype']}"] = tip.tolist()
    elif args.job == "p1_long":  # one longer P1 horizon where float32 round-off has time to accumulate
        for dtype in (jnp.float32, jnp.float64):
            rec, tip = run("P1", dtype, B, args.steps, DT, False)
            rec["case"] = "P1_long"
            out["records"].append(rec)
            out["tips"][f"P1_long/{B}/{rec['dtype']}"] = tip.tolist()
    else:
        raise ValueError(f"job must be p1, g1 or p1_long, got {args.job!r}")
    Path(args.out).write_text(json.dumps(out))


# --------------------------------------------------------------------------- driver
def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="reduced batch list and horizon (< 3 min)")
    ap.add_argument("--json", default=None, help="output JSON (default benchmarks/results/throughput.json)")
    ap.add_argument("--devices", default="1,2,4", help="virtual CPU device counts")
    ap.add_argument("--batches", default=None, help="comma-separated batch sizes")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--g1-steps", type=int, default=None)
    ap.add_argument("--long-steps", type=int, default=None)
    ap.add_argument("--job", default="p1", help=argparse.SUPPRESS)
    ap.add_argument("--batch", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--timeout", type=float, default=900, help="seconds per (device count, batch) subprocess")
    args = ap.parse_args()
    if args.worker:
        import faulthandler

        # a worker that hangs prints where (Python stack of every thread) shortly before it is killed
        faulthandler.dump_traceback_later(max(args.timeout - 10.0, 0.5 * args.timeout), exit=False)
        return worker(args)

    batches = args.batches or ("1,16,256" if args.quick else "1,10,100,1000,10000")
    steps = args.steps or (100 if args.quick else 200)
    g1_steps = args.g1_steps or (100 if args.quick else 200)
    long_steps = args.long_steps or (1000 if args.quick else 5000)
    path = Path(args.json) if args.json else Path(__file__).parent / "results" / "throughput.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    print(NOTE)
    t_start = time.perf_counter()
    load_before = list(os.getloadavg())
    print(f"load average (1, 5, 15 min) before: {load_before}", flush=True)
    device_counts = [int(d) for d in args.devices.split(",")]
    batch_list = [int(b) for b in batches.split(",")]
    jobs = [("p1", k, b, steps) for k in device_counts for b in batch_list]
    jobs += [("g1", device_counts[0], b, g1_steps) for b in batch_list]
    jobs.append(("p1_long", device_counts[0], batch_list[min(1, len(batch_list) - 1)], long_steps))
    runs, errors, job_log = {}, [], []
    for job, k, b, n_steps in jobs:
        env = dict(os.environ)
        env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={k}").strip()
        env.setdefault("JAX_PLATFORMS", "cpu")
        tmp = path.with_suffix(f".{job}.dev{k}.b{b}.tmp.json")
        cmd = [sys.executable, __file__, "--worker", "--out", str(tmp), "--job", job, "--batch", str(b),
               "--steps", str(n_steps), "--timeout", str(args.timeout)]
        tag = f"{job} devices={k} batch={b} steps={n_steps}"
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(cmd, env=env, timeout=args.timeout, stderr=subprocess.PIPE, text=True)
            sys.stderr.write(proc.stderr)
            if proc.returncode != 0:
                errors.append(f"{tag}: worker exited with {proc.returncode}: {proc.stderr.strip()[-2000:]}")
        except subprocess.TimeoutExpired as exc:  # seen once: an XLA CPU multi-device run that never finished
            err = exc.stderr.decode() if isinstance(exc.stderr, bytes) else (exc.stderr or "")
            sys.stderr.write(err)
            print(f"{tag}: worker timed out after {args.timeout} s and was killed; keeping its partial results")
            errors.append(f"{tag}: timed out after {args.timeout} s, killed (partial results kept); "
                          f"load average {list(os.getloadavg())}; worker stderr tail: {err.strip()[-3000:]}")
        job_log.append({"job": job, "devices": k, "batch": b, "steps": n_steps,
                        "subprocess_wall_s": time.perf_counter() - t0, "load_average_after": list(os.getloadavg())})
        print(f"{tag}: {job_log[-1]['subprocess_wall_s']:.0f} s, load {job_log[-1]['load_average_after']}", flush=True)
        if tmp.exists():
            part = json.loads(tmp.read_text())
            tmp.unlink()
            r = runs.setdefault(k, {"devices": k, "records": [], "tips": {}})
            r["records"] += part["records"]
            r["tips"].update(part["tips"])
    runs = [runs[k] for k in device_counts if k in runs]
    load_after = list(os.getloadavg())

    import numpy as np

    records = [r for run in runs for r in run["records"]]
    precision = []
    tips = runs[0]["tips"] if runs else {}
    for key in sorted({k.rsplit("/", 1)[0] for k in tips if k.rsplit("/", 1)[0] + "/float64" in tips and k.rsplit("/", 1)[0] + "/float32" in tips}, key=lambda s: (s.split("/")[0], int(s.split("/")[1]))):
        a, b = np.asarray(tips[key + "/float32"]), np.asarray(tips[key + "/float64"])
        rec = next(r for r in records if r["devices"] == runs[0]["devices"] and f"{r['case']}/{r['batch']}" == key)
        precision.append({"case": key.split("/")[0], "batch": int(key.split("/")[1]), "steps": rec["steps"],
                          "dt": rec["dt"], "horizon_s": rec["steps"] * rec["dt"],
                          "max_tip_diff_over_length": float(np.max(np.linalg.norm(a - b, axis=-1))),
                          "max_tip_deflection_over_length": float(np.max(np.abs(b[:, 2])))})
    # sharded results equal the one-device results (same float64 tips for every device count)
    same = all(np.allclose(np.asarray(r["tips"][k]), np.asarray(runs[0]["tips"][k]), rtol=1e-12, atol=0)
               for r in runs[1:] for k in r["tips"] if k.endswith("float64") and k in runs[0]["tips"])
    result = {"benchmark": "throughput", "note": NOTE, "machine": platform.processor() or platform.machine(),
              "cpu_count": os.cpu_count(), "quick": args.quick, "n_elements": N_ELEM, "dt": DT,
              "wall_s": time.perf_counter() - t_start,
              "steps": steps, "g1_steps": g1_steps, "long_steps": long_steps, "timeout_s_per_config": args.timeout,
              "command": " ".join(["python", "benchmarks/throughput.py"] + sys.argv[1:]),
              "load_average_1_5_15_min": {"before": load_before, "after": load_after,
                                          "note": "os.getloadavg() on a machine shared with other processes"},
              "errors": errors, "jobs": job_log, "sharded_equals_single_device_float64": bool(same),
              "records": records, "float32_vs_float64": precision}
    path.write_text(json.dumps(result, indent=1))

    print(f"{'dev':>3} {'batch':>6} {'dtype':>8} {'elem-steps/s':>13} {'rollouts/s':>11} {'B/rollout':>10} {'compile s':>9}")
    for r in records:
        if "wall_s" in r:
            print(f"{r['devices']:>3} {r['batch']:>6} {r['dtype']:>8} {r['element_steps_per_s']:>13.3e} "
                  f"{r['rollouts_per_s']:>11.3g} {r['memory_per_rollout_bytes']:>10.0f} {r['compile_s']:>9.1f}")
    print("float32 vs float64, max |tip32 - tip64| / length:")
    for p in precision:
        print(f"  {p['case']:>8} B={p['batch']:<6} {p['steps']} steps ({p['horizon_s']:.3g} s): "
              f"{p['max_tip_diff_over_length']:.2e} (deflection/length {p['max_tip_deflection_over_length']:.2e})")
    print(f"sharded float64 tips equal single-device tips (rtol 1e-12): {same}")
    print(f"load average before {load_before}, after {load_after}")
    for e in errors:
        print("ERROR:", e.splitlines()[0])
    print(NOTE)
    _plot(result, path.with_suffix(".png"))
    print(f"wrote {path} and {path.with_suffix('.png')} in {result['wall_s']:.0f} s")


def _plot(result, png):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    recs = [r for r in result["records"] if "wall_s" in r]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for dtype, ls in (("float64", "-"), ("float32", "--")):
        for k in sorted({r["devices"] for r in recs}):
            rs = sorted((r for r in recs if r["devices"] == k and r["dtype"] == dtype), key=lambda r: r["batch"])
            axes[0].loglog([r["batch"] for r in rs], [r["element_steps_per_s"] for r in rs], ls, marker="o",
                           label=f"{k} dev, {dtype}")
            axes[1].loglog([r["batch"] for r in rs], [r["memory_per_rollout_bytes"] for r in rs], ls, marker="o",
                           label=f"{k} dev, {dtype}")
    axes[0].set(xlabel="batch size (rollouts)", ylabel="element-steps / s", title=f"P1, N = {N_ELEM}, explicit (CPU)")
    axes[1].set(xlabel="batch size (rollouts)", ylabel="temp bytes per rollout", title="compiled memory per rollout")
    axes[0].legend(fontsize=7)
    fig.text(0.5, 0.005, result["note"], ha="center", fontsize=7)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    fig.savefig(png, dpi=120)


if __name__ == "__main__":
    main()
