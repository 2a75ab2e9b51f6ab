"""The XLA:CPU kernels one explicit step executes, each named by the JAX operation it came from:
where a step's fixed cost goes (issue: fixed per-step costs).

    python benchmarks/step_kernels.py [--n 10] [--batch 1] [--steps 200] [--case P2] [--profile]

Compiles the rollout of ``benchmarks/latency.py``'s ``explicit`` program (``ExplicitLGVI``,
dt = 1e-5 s, float64, ``NoCheckpoint``), finds the loop over the steps in the optimised HLO and
prints every non-trivial instruction of its body (a fusion is one kernel) with its shape and
the ``op_name`` of its root, then those of the loops nested in it (the per-node Cayley Newton
iterations), and the kernels executed per step (loops counted by their trip counts, a loop
without one once). ``--profile`` also runs it under ``jax.profiler`` and prints the kernels'
summed wall times (XLA:CPU's thunk trace), the costliest first.
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import os
import re
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("JAXBEAM_NO_COMPILATION_CACHE", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

TRIVIAL = {"parameter", "get-tuple-element", "tuple", "constant", "bitcast", "copy-start", "copy-done",
           "after-all", "opt-barrier"}


def computations(hlo):
    comps, name = {}, None
    for line in hlo.splitlines():
        m = re.match(r"^\s*(?:ENTRY\s+)?%([\w.\-]+)\s+\(.*\{\s*$", line)
        if m:
            name = m.group(1)
            comps[name] = []
            continue
        if line.strip() == "}":
            name = None
        elif name is not None and " = " in line:
            comps[name].append(line)
    return comps


def kernels(lines):
    out = []
    for line in lines:
        rhs = line.split(" = ", 1)[1]
        m = re.search(r"\s([a-z][a-z0-9\-]*)\(", rhs)
        op = m.group(1) if m else ""
        if op in TRIVIAL or not op:
            continue
        name = re.search(r'op_name="([^"]*)"', line)
        name = re.sub(r"^.*?/while/body/(closed_call/)?", "", name.group(1)) if name else ""
        body = re.search(r"body=%([\w.\-]+)", line) if op == "while" else None
        trip = re.search(r'"known_trip_count":\{"n":"(\d+)"', line)
        out.append((op, rhs.split(" ")[0], name, body.group(1) if body else None, int(trip.group(1)) if trip else None))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10)
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--case", default="P2")
    ap.add_argument("--profile", action="store_true")
    a = ap.parse_args(argv)
    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", True)
    from latency import kernels_executed

    import jaxbeam as jb

    scene, _ = jb.case_scene(a.case, a.n)
    integ = jb.ExplicitLGVI(dt=1e-5, check_stability=False)

    def tip(s):
        sc = jb.Scene(scene.rod, left=scene.left, right=scene.right, gravity=scene.gravity * s,
                      field=None if scene.field is None else jb.UniformField(scene.field.b * s))
        return jb.simulate(sc, integ, t1=a.steps * 1e-5, checkpoint=jb.NoCheckpoint(), throw=False).tip[-1]

    f = tip if a.batch == 1 else jax.vmap(tip)
    arg = jnp.asarray(1.0) if a.batch == 1 else jnp.linspace(0.9, 1.1, a.batch)
    compiled = jb.jit(f).lower(arg).compile()
    jax.block_until_ready(compiled(arg))
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(arg))
    wall = time.perf_counter() - t0
    hlo = compiled.as_text()
    comps = computations(hlo)
    loop = next(k for c in comps.values() for k in kernels(c) if k[0] == "while" and k[4] == a.steps)
    print(f"{a.case}, N = {a.n}, batch {a.batch}: {kernels_executed(hlo) / a.steps:.1f} kernels per step, "
          f"{wall / a.steps * 1e6:.2f} µs per step (this run; a shared machine scatters it)")
    todo = [("step", loop[3])]
    while todo:
        title, body = todo.pop(0)
        ks = kernels(comps[body])
        print(f"\n{title} ({body}): {len(ks)} kernels")
        for op, shape, name, sub, trip in ks:
            print(f"  {op:22s} {shape[:26]:28s} {name[:96]}")
            if sub is not None:
                todo.append((f"nested loop ({name or op}, trip count {trip or 'unknown'})", sub))
    if a.profile:
        with tempfile.TemporaryDirectory() as d:
            with jax.profiler.trace(d):
                jax.block_until_ready(compiled(arg))
            ev = json.load(gzip.open(glob.glob(f"{d}/**/*.trace.json.gz", recursive=True)[0]))["traceEvents"]
        tot, cnt = collections.Counter(), collections.Counter()
        for e in ev:
            if e.get("ph") == "X" and not e["name"].startswith(("$", "ThunkExecutor", "while")):
                tot[e["name"]] += e["dur"]
                cnt[e["name"]] += 1
        print("\nprofile: summed wall time per kernel over the run (µs per step)")
        for k, v in tot.most_common(20):
            print(f"  {v / a.steps:10.2f}  x{cnt[k] / a.steps:.1f}/step  {k}")


if __name__ == "__main__":
    main()
