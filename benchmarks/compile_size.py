"""Program sizes and compile times of jaxbeam's programs: how large each traced program is and
where its XLA compile time goes (issue 28, item 1), without running it.

    python benchmarks/compile_size.py [--n 20] [--programs genalpha,static,...] [--no-compile]

For each program: ``jaxpr_eqns`` (equations, loop bodies and custom rules counted in),
``stablehlo_lines``, ``trace_s``, ``lower_s``, ``xla_compile_s`` (persistent compilation cache
off), and ``tangent_traces``: how many times the closed-form tangent stiffness
(:func:`jaxbeam.geometry.strain_map.strain_pullback_tangent`) was traced, in tracing and lowering. Programs: those of
``latency.py`` (case P2 at ``--n`` elements: ``explicit``, ``genalpha``, ``static``,
``grad_explicit``, ``grad_genalpha``, ``grad_static``) and those of the catheter-navigation
example (``nav`` forward rollout, ``nav_nocontact`` the same scene without contact and friction,
``nav_grad`` its loss-and-gradient; 300 generalized-α steps at the example's defaults).
``--json PATH`` writes the records.
"""

from __future__ import annotations

import os

os.environ.setdefault("JAXBEAM_NO_COMPILATION_CACHE", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "examples"))


def nav_programs():
    import catheter_navigation as cn
    import jax.numpy as jnp
    import numpy as np

    import jaxbeam as jb

    c1, v1 = cn.load_cases()
    t1, dt = 1.5, 5e-3
    _, scene_of, _ = cn.build(c1, v1, 12, t1)
    integ = jb.GeneralizedAlpha(dt=dt, rho_inf=0.0)
    ts = np.round(np.linspace(0.0, t1, 31) / dt) * dt
    path = cn.route(v1, "left", cn.TIP_X0 + cn.FEED * ts)

    def fwd(angles, contact=True):
        sc = scene_of(angles)
        if not contact:
            sc = jb.Scene(sc.rod, left=sc.left, gravity=sc.gravity, field=sc.field, fluid=sc.fluid, damping=sc.damping)
        return jb.simulate(sc, integ, t1=float(ts[-1]), ts=ts, throw=False).tip

    def loss(angles):
        return jnp.mean(jnp.sum((fwd(angles) - path) ** 2, -1)) / 1e-6

    import jax

    x = jnp.zeros(4)
    return {"nav": (fwd, x), "nav_nocontact": (lambda a: fwd(a, False), x), "nav_grad": (jax.value_and_grad(loss), x)}


def p2_programs(n):
    import jax.numpy as jnp
    import latency

    return {k: (f, jnp.asarray(1.0)) for k, (f, _) in latency.build_programs(n, True).items()}


def measure(fn, arg, compile_=True):
    import jax
    import latency

    import jaxbeam as jb
    import jaxbeam.geometry.strain_map as sm
    import jaxbeam.model.energy as en

    count = [0]
    orig = sm.strain_pullback_tangent

    def counted(*a, **k):
        count[0] += 1
        return orig(*a, **k)

    en.strain_pullback_tangent = counted
    try:
        jax.clear_caches()
        t0 = time.perf_counter()
        traced = jb.jit(fn).trace(arg)
        t1 = time.perf_counter()
        lowered = traced.lower()  # (a primitive traces its rule where it is lowered)
        t2 = time.perf_counter()
    finally:
        en.strain_pullback_tangent = orig
    rec = dict(jaxpr_eqns=latency._count_eqns(traced.jaxpr.jaxpr), stablehlo_lines=lowered.as_text().count("\n"),
               tangent_traces=count[0], trace_s=round(t1 - t0, 2), lower_s=round(t2 - t1, 2))
    if compile_:
        compiled = lowered.compile()
        rec["xla_compile_s"] = round(time.perf_counter() - t2, 2)
        rec["result"] = jax.tree.map(lambda x: x.tolist(), compiled(arg))
    return rec


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--programs", default="explicit,genalpha,static,grad_explicit,grad_genalpha")
    ap.add_argument("--no-compile", default="", help="comma-separated programs to trace and lower only")
    ap.add_argument("--json", default=None)
    ap.add_argument("--tag", default="")
    a = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    names = a.programs.split(",")
    progs = {}
    if any(not n.startswith("nav") for n in names):
        progs.update(p2_programs(a.n))
    if any(n.startswith("nav") for n in names):
        progs.update(nav_programs())
    skip = set(filter(None, a.no_compile.split(",")))
    recs = []
    for name in names:
        fn, arg = progs[name]
        import jaxbeam

        rec = dict(program=name, tag=a.tag, pkg=str(Path(jaxbeam.__file__).parent), **measure(fn, arg, name not in skip))
        recs.append(rec)
        res = rec.pop("result", None)
        print(json.dumps(rec), flush=True)
        rec["result"] = res
    if a.json:
        Path(a.json).write_text(json.dumps(recs, indent=1))


if __name__ == "__main__":
    main()
