"""Cost of gradients through rollouts: time of loss-and-gradient over time of the forward rollout,
and compiled peak memory against the number of steps, for each of ``simulate``'s checkpoint strategies,
recorded by their former labels: ``True`` (``RecursiveCheckpoint()``: √-blocks), ``"steps"``
(``StepCheckpoint()``: every step's input stored, each step rematerialised once) and ``False``
(``NoCheckpoint()``: every step's linearisation stored).

    python benchmarks/gradients.py [--quick] [--json PATH] [--n 10,40] [--threads K] [--plot-only]
                                   [--integrators explicit_lgvi,generalized_alpha]

``--quick`` (under 3 minutes: N = 10, explicit 100/400/1600 steps and generalized-α 100 steps
with ``True`` and ``"steps"``, generalized-α 25 steps with ``True``) is a smoke run; the default runs N = 10
and 40, explicit up to 6400 steps and generalized-α up to 400, in all three modes.

Records (integrator, n_elements, n_steps, checkpoint — true, false or "steps" —, forward_s,
grad_s, ratio, peak_memory_bytes) go to ``benchmarks/results/gradients.json`` and a PNG beside it.
The forward and the loss-and-gradient are timed interleaved (best of 5–50 rounds each), so that
drift on a shared machine moves both alike. Peak memory is XLA's compiled temporary-buffer size for the
program (``memory_analysis``), a machine-independent measure of what reverse mode stores. Both
programs are compiled as ``jaxbeam.jit`` compiles them (records carry its ``compiler_options``).

``--threads K`` confines the process to K of its CPU cores before JAX starts (XLA sizes its
thread pool to them; records carry ``cpu_threads``). On a 2-core machine the gradient programs ran
slower with both cores than with one: XLA runs their independent kernels concurrently, and for
kernels this small that costs more than it gains (measured: N = 40, 1600 steps, 94–157 µs of wall
time per step with two cores, 71–81 µs with one; the forward 15 µs either way)."""

import argparse
import json
import sys
from pathlib import Path

from _timing import confine_threads, time_interleaved

CPU_THREADS = confine_threads(sys.argv)

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402

import jaxbeam as jb  # noqa: E402

#: The record's mode label (as in the results files) → the strategy it runs.
CHECKPOINT = {True: jb.checkpointing.RecursiveCheckpoint(), "steps": jb.checkpointing.StepCheckpoint(),
              False: jb.checkpointing.NoCheckpoint()}


def make(n, integ, steps, checkpoint):
    scene0, _ = jb.case_scene("P3", n)

    def loss(B):
        ts = jnp.linspace(0.0, steps * integ.dt, B.shape[0])
        scene = jb.Scene(scene0.rod, gravity=scene0.gravity, field=jb.PiecewiseLinearField(ts, B), drag=scene0.drag)
        sol = jb.simulate(scene, integ, t1=steps * integ.dt, checkpoint=CHECKPOINT[checkpoint], throw=False)
        return jnp.sum(sol.tip[-1] ** 2)

    return loss


def _peak(compiled):
    mem = compiled.memory_analysis()
    return int(getattr(mem, "temp_size_in_bytes", 0)) if mem is not None else -1


def plot(records, path):
    """Memory and ratio against steps: one colour per (integrator, N), one line style per mode."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as e:  # pragma: no cover
        print("no plot:", e)
        return
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    configs = sorted({(x["integrator"], x["n_elements"]) for x in records})
    styles = {True: ("-", "o"), "steps": ("-.", "s"), False: (":", "^")}
    for c, (name, n) in enumerate(configs):
        for ck, (ls, mk) in styles.items():
            r = [x for x in records
                 if (x["integrator"], x["n_elements"]) == (name, n) and str(x["checkpoint"]) == str(ck)]
            if not r:
                continue
            s = [x["n_steps"] for x in r]
            kw = dict(color=f"C{c}", ls=ls, marker=mk, label=f"{name} N={n} checkpoint={ck}")
            ax[0].loglog(s, [x["peak_memory_bytes"] for x in r], **kw)
            ax[1].semilogx(s, [x["ratio"] for x in r], **kw)
    ax[1].axhline(4, color="k", lw=0.8, ls=":")
    threads = sorted({x.get("cpu_threads") for x in records}, key=str)
    ax[0].set_xlabel("steps"); ax[0].set_ylabel("peak temp memory (bytes)"); ax[0].legend(fontsize=6)
    ax[1].set_xlabel("steps"); ax[1].set_ylabel("grad time / forward time")
    ax[1].set_title(f"cpu threads: {', '.join(map(str, threads))}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", default=str(Path(__file__).parent / "results" / "gradients.json"))
    ap.add_argument("--threads", type=int, default=None, help="CPU cores to run on (default: all)")
    ap.add_argument("--plot-only", action="store_true", help="redraw the PNG from the --json records, run nothing")
    ap.add_argument("--n", default=None, help="element counts (explicit Δt = 2e-5·10/N, its stable step); "
                                              "default 10,40 (--quick: 10)")
    ap.add_argument("--integrators", default="explicit_lgvi,generalized_alpha",
                    help="which integrators to run (default both)")
    a = ap.parse_args()
    if a.plot_only:
        plot(json.loads(Path(a.json).read_text()), Path(a.json).with_suffix(".png"))
        return
    a.n = a.n or ("10" if a.quick else "10,40")
    B = jnp.array([[0.0, 0.0, 0.02], [0.01, 0.0, 0.02], [0.0, 0.01, 0.02], [0.0, 0.0, 0.01]])
    configs = [(n, "explicit_lgvi", jb.ExplicitLGVI(dt=2e-5 * 10 / n, check_stability=False)) for n in map(int, a.n.split(","))]
    configs += [(n, "generalized_alpha", jb.GeneralizedAlpha(1e-3, rho_inf=0.8)) for n in map(int, a.n.split(","))]
    wanted = set(a.integrators.split(","))
    unknown = wanted - {name for _, name, _ in configs}
    if unknown:
        ap.error(f"--integrators: unknown {sorted(unknown)}")
    configs = [c for c in configs if c[1] in wanted]
    records = []
    for n, name, integ in configs:
        step_list = ([100, 400, 1600] if name == "explicit_lgvi" else [25, 100]) if a.quick else (
            [100, 400, 1600, 6400] if name == "explicit_lgvi" else [25, 100, 400])
        for steps in step_list:
            quick_modes = (True,) if (name == "generalized_alpha" and steps == 25) else (True, "steps")
            for ckpt in (quick_modes if a.quick else (True, "steps", False)):
                loss = make(n, integ, steps, ckpt)
                (cf, f, cfc), (cg, g, cgc) = time_interleaved((loss, jax.value_and_grad(loss)), B, repeat=5)
                pf, pg = _peak(cfc), _peak(cgc)
                rec = dict(integrator=name, n_elements=n, n_steps=steps, checkpoint=ckpt, forward_s=f, grad_s=g,
                           ratio=g / f, compile_forward_s=cf, compile_grad_s=cg, peak_memory_bytes=pg,
                           forward_peak_memory_bytes=pf, cpu_threads=CPU_THREADS,
                           compiler_options=dict(jb.compiler_options()))
                records.append(rec)
                print(f"{name:18s} N {n:3d} steps {steps:5d} ckpt {ckpt!s:5s}: forward {f:.4f} s, grad {g:.4f} s, "
                      f"ratio {g / f:5.2f}, peak {pg / 1e6:8.2f} MB")
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps(records, indent=1))
    plot(records, Path(a.json).with_suffix(".png"))
    print(f"wrote {a.json}")


if __name__ == "__main__":
    main()
