"""Iteration counts and results of the Newton solves (implicit integrators, statics layouts), as
JSON: run before and after a change of the solvers and compare (``--compare A.json B.json``).

    python tools/newton_probe.py --out probe.json
    python tools/newton_probe.py --compare before.json after.json
"""

import argparse
import json
import sys

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxbeam as jb  # noqa: E402


def _rod(n):
    return jb.Rod.straight(1.0, n, jb.CircularSection(0.01), jb.Material(E=1e6, nu=0.3, rho=1000.0))


def dynamics():
    out = {}
    g = jnp.array([0.0, 0.0, -9.81])
    sc = jb.Scene(_rod(6), gravity=g)
    sck = jb.Scene(_rod(6), gravity=g, constraint=jb.Inextensible())
    for name, integ, scene in [
        ("ga_fresh", jb.GeneralizedAlpha(2e-3), sc),
        ("ga_lagged", jb.GeneralizedAlpha(2e-3, jacobian=jb.LaggedJacobian()), sc),
        ("ga_natural_ls", jb.GeneralizedAlpha(2e-3, ls_steps=4), sc),
        ("ga_residual_ls", jb.GeneralizedAlpha(2e-3, ls_steps=4, line_search="residual"), sc),
        ("ga_constrained", jb.GeneralizedAlpha(2e-3), sck),
        ("mid_fresh", jb.ImplicitMidpoint(5e-4), sc),
        ("mid_lagged", jb.ImplicitMidpoint(5e-4, jacobian=jb.LaggedJacobian()), sc),
        ("mid_constrained", jb.ImplicitMidpoint(5e-4), sck),
    ]:
        sol = jb.simulate(scene, integ, t1=20 * float(integ.dt), throw=False)
        out[name] = dict(iterations=np.asarray(sol.iterations).tolist(), tip=np.asarray(sol.tip[-1]).tolist(),
                         converged=bool(np.all(np.asarray(sol.converged))))
    return out


def statics():
    out = {}
    r = _rod(8)
    EI = float(r.K[0, 1])
    tip = jb.Scene(r, loads=(jb.EndForce(jnp.array([0.0, 0.0, -5.0 * EI])),))
    col = jb.Scene(r, loads=(jb.EndForce(jnp.array([-1.2 * np.pi**2 / 4 * EI, 0.0, 0.0])),))
    kir = jb.Scene(r, loads=(jb.EndForce(jnp.array([0.0, 0.0, -5.0 * EI])),), constraint=jb.Inextensible())
    cases = [
        ("load", lambda: jb.solve_static(tip)),
        ("arclength", lambda: jb.solve_static(tip, continuation="arclength")),
        ("planar", lambda: jb.solve_static(tip, model="planar")),
        ("stable_branch", lambda: jb.solve_static(col, branch="stable")),
        ("kirchhoff", lambda: jb.solve_static(kir)),
    ]
    for name, f in cases:
        res = f()
        out[name] = dict(iterations=int(res.iterations), steps=int(res.steps), tip=np.asarray(res.tip).tolist(),
                         stability=float(res.stability), converged=bool(res.converged))
    sw = jb.static_sweep(tip, load_factors=jnp.array([0.5, 1.0]))
    out["sweep"] = dict(iterations=np.asarray(sw.iterations).tolist(), tip=np.asarray(sw.tip).tolist())
    p = jb.arclength_path(tip, max_points=6, load_max=1.0)
    out["path"] = dict(iterations=np.asarray(p.iterations).tolist(), lam=np.asarray(p.load_factor).tolist(),
                       index=np.asarray(p.index).tolist())
    return out


def compare(a, b, path=""):
    bad = 0
    if isinstance(a, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                print(f"{path}.{k}: only in one file")
                continue
            bad += compare(a[k], b[k], f"{path}.{k}")
        return bad
    x, y = np.asarray(a, float), np.asarray(b, float)
    if x.shape != y.shape or not np.allclose(x, y, rtol=1e-9, atol=1e-12, equal_nan=True):
        err = np.max(np.abs(x - y)) if x.shape == y.shape else "shape"
        print(f"{path}: differs (max |Δ| {err}): {a} vs {b}" if x.size < 30 else f"{path}: differs (max |Δ| {err})")
        return 1
    return 0


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--out")
    ap.add_argument("--compare", nargs=2)
    a = ap.parse_args()
    if a.compare:
        A, B = (json.load(open(p)) for p in a.compare)
        n = compare(A, B)
        print("same" if n == 0 else f"{n} differences")
        sys.exit(1 if n else 0)
    res = dict(dynamics=dynamics(), statics=statics())
    json.dump(res, open(a.out, "w"), indent=1)
    print("wrote", a.out)
