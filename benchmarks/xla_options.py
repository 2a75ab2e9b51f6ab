"""What jaxbeam's compiler options (:mod:`jaxbeam.runtime.xla_options`) buy: the same programs compiled
with a plain ``jax.jit`` (XLA's defaults), with the YNNPACK reductions option alone (jaxbeam's
options before the emitter and copy-insertion ones) and with ``jaxbeam.jit``, timed interleaved in
one process.

    python benchmarks/xla_options.py [--quick] [--json PATH] [--threads K]

Programs (case P3, the field's control points as input, as in ``benchmarks/gradients.py``; explicit
LGVI at its stable step Δt = 2e-5·10/N, generalized-α Δt = 1e-3): single forward rollouts at
N = 40, 160 and 320 elements; batches (``vmap``) of 16 and 64 forward rollouts at N = 20; batches of
16 and 64 loss-and-gradient calls at N = 40 (a multi-start design search); one rod's
loss-and-gradient (√-checkpointed) at N = 40, 1600 steps and N = 10, 6400 steps; generalized-α forward,
one rod at N = 160 and a batch of 16 at N = 40. ``--quick`` (under 3 minutes) runs a subset.

Records (case, integrator, n_elements, batch, n_steps, program, default_s, jaxbeam_s, speedup,
compile_default_s, compile_jaxbeam_s, max_abs_diff, ynn_fusions_default, ynn_fusions_jaxbeam,
compiler_options, cpu_threads, ynn_only_s, compile_ynn_only_s, speedup_over_ynn_only) go to
``benchmarks/results/xla_options.json``. ``speedup`` is default_s / jaxbeam_s, ``speedup_over_ynn_only``
ynn_only_s / jaxbeam_s (best of 5–50 interleaved rounds each); ``ynn_fusions_*`` count the YNNPACK
library calls in each compiled program; ``max_abs_diff`` compares their outputs."""

import argparse
import json
import sys
from pathlib import Path

from _timing import confine_threads, time_interleaved

CPU_THREADS = confine_threads(sys.argv)

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
from gradients import make  # noqa: E402

import jaxbeam as jb  # noqa: E402

B0 = jnp.array([[0.0, 0.0, 0.02], [0.01, 0.0, 0.02], [0.0, 0.01, 0.02], [0.0, 0.0, 0.01]])

#: (integrator, N, batch, steps, program); batch 0: one rod, no vmap
FULL = [
    ("explicit_lgvi", 40, 0, 400, "forward"),
    ("explicit_lgvi", 160, 0, 400, "forward"),
    ("explicit_lgvi", 320, 0, 200, "forward"),
    ("explicit_lgvi", 20, 16, 400, "forward"),
    ("explicit_lgvi", 20, 64, 400, "forward"),
    ("explicit_lgvi", 40, 16, 200, "loss_and_grad"),
    ("explicit_lgvi", 40, 64, 200, "loss_and_grad"),
    ("explicit_lgvi", 40, 0, 1600, "loss_and_grad"),
    ("explicit_lgvi", 10, 0, 6400, "loss_and_grad"),
    ("generalized_alpha", 160, 0, 25, "forward"),
    ("generalized_alpha", 40, 16, 25, "forward"),
]
QUICK = [FULL[0], FULL[1], FULL[3], FULL[5], FULL[10]]
#: jaxbeam's options before the emitter and copy-insertion options were added (the third program
#: timed: what those two add on their own)
YNN_ONLY = {"xla_cpu_experimental_ynn_fusion_type": "LIBRARY_FUSION_TYPE_DOT"}


def program(integrator, n, batch, steps, kind):
    integ = (jb.ExplicitLGVI(dt=2e-5 * 10 / n, check_stability=False) if integrator == "explicit_lgvi"
             else jb.GeneralizedAlpha(1e-3, rho_inf=0.8))
    loss = make(n, integ, steps, True)
    fn = jax.value_and_grad(loss) if kind == "loss_and_grad" else loss
    if not batch:
        return fn, B0
    return jax.vmap(fn), B0[None] * (1.0 + 0.1 * jnp.arange(batch))[:, None, None]  # distinct designs


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", default=str(Path(__file__).parent / "results" / "xla_options.json"))
    ap.add_argument("--threads", type=int, default=None, help="CPU cores to run on (default: all)")
    a = ap.parse_args()
    print(f"jaxbeam compiler options: {jb.compiler_options() or 'none (XLA defaults)'}")
    records = []
    for integrator, n, batch, steps, kind in (QUICK if a.quick else FULL):
        fn, arg = program(integrator, n, batch, steps, kind)
        (cd, td, pd), (cy, ty, py), (cj, tj, pj) = time_interleaved(
            (fn, fn, fn), arg, repeat=5, xla_defaults=(0,), options={1: YNN_ONLY})
        diff = max(float(jnp.max(jnp.abs(x - y))) for x, y in zip(jax.tree.leaves(pd(arg)), jax.tree.leaves(pj(arg))))
        rec = dict(case=f"{integrator} N={n} batch={batch or 1} {kind}", integrator=integrator, n_elements=n,
                   batch=batch or 1, n_steps=steps, program=kind, default_s=td, jaxbeam_s=tj, speedup=td / tj,
                   compile_default_s=cd, compile_jaxbeam_s=cj, max_abs_diff=diff,
                   ynn_only_s=ty, compile_ynn_only_s=cy, speedup_over_ynn_only=ty / tj,
                   ynn_fusions_default=pd.as_text().count('"__ynn_fusion"'),
                   ynn_fusions_jaxbeam=pj.as_text().count('"__ynn_fusion"'),
                   compiler_options=dict(jb.compiler_options()), cpu_threads=CPU_THREADS)
        records.append(rec)
        print(f"{rec['case']:45s} default {td:8.4f} s  YNN only {ty:8.4f} s  jaxbeam {tj:8.4f} s  speedup {td / tj:5.2f}"
              f" ({ty / tj:4.2f} over YNN only; compile {cd:5.1f} / {cy:5.1f} / {cj:5.1f} s)  "
              f"(YNNPACK calls {rec['ynn_fusions_default']} -> {rec['ynn_fusions_jaxbeam']}, max |diff| {diff:.1e})",
              flush=True)
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps(records, indent=1))
    print(f"wrote {a.json}")


if __name__ == "__main__":
    main()
