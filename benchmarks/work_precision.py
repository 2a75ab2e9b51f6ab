"""Work–precision of the jaxbeam integrators on cases P1, P2 (and G1).

error = max over the case's output times of |tip − reference| / ℓ, against a reference solution
(P1: generalized-α, ρ∞ = 0.9, on the finest mesh of the grid with a small step; G1: the same on
twice the finest mesh; P2: diffrax Tsit5 at rtol = atol = 1e-10 on twice the finest mesh, because
generalized-α's numerical damping of the undamped rod's stiff modes left its reference 5e-4ℓ off)
whose own error is estimated — time error by rerunning it at twice its step (Richardson:
|ref(Δt) − ref(2Δt)|/3) or at 10× its tolerance, mesh error (G1, P2) by Richardson against N/2 —
and stored in the JSON (records with method "reference"; see :func:`reference`). Mesh error is part of every error (each config is
compared with the finest-mesh reference). Each (method, N) is compiled once with a dynamic step
count and dt, so compile_s (first call − second call) and wall_s (second call) are separate.

The diffrax route (``jaxbeam.simulate_diffrax``: adaptive Tsit5 and Kvaerno5 on the same
semi-discrete equations) runs over a tolerance grid (rtol = atol = tolerance); its ``dt`` is the
mean accepted step. Each (solver, case, N) is compiled once ahead of time with the tolerance as a
traced argument (compile_s on the first tolerance, 0 on the others). A tight-tolerance Tsit5 run
on the reference mesh is an independent check of the reference: records with method
"reference_check" hold ``gap_to_reference`` (max |tip − reference tip| / ℓ) beside the
reference's own Richardson estimate ``reference_error_estimate``.

Every record also carries ``error_vs_diffrax_check`` (its tip error against that diffrax run, on
the reference mesh) where the check exists.

PyElastica (the ``bench`` extra; model in ``benchmarks/pyelastica_peer.py``: its own
discretisation and PositionVerlet, shear entries set to k·G·A, G = E/(2(1+ν)), P2's magnetic
torque as a material-frame forcing) runs in the same process on P1 and P2: per element count a
bisection for its largest stable step (records "pyelastica_stability"), then runs at 1, 1/2 and
1/4 of it (records "pyelastica", errors against the same reference). Without PyElastica a
"pyelastica_skipped" record holds the reason. A "targets" record per case holds the speed ratio
PyElastica/jaxbeam at 1e-3ℓ and 1e-2ℓ (fastest of each reaching the error, or PyElastica's finest
run when none of its runs does), the largest generalized-α step of the grid over PyElastica's
largest stable step, and PyElastica's error against the reference by element count.
``--pyelastica-ns 10,20,40`` sets its element counts, ``--no-pyelastica`` skips it.

``--cases G1 --merge`` reruns one case and replaces only its records in the JSON.

``--quick`` is a smoke run (P1 and G1 at N = 10 only, the reference on the same mesh, so mesh
error is not part of its errors; Kvaerno5 on G1 only; methods compiled once where the cases
share a structure).

    python benchmarks/work_precision.py --quick [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from _timing import compile_and_time, rollout_tips  # noqa: E402

import jaxbeam as jb  # noqa: E402
from jaxbeam.integrators.genalpha import GeneralizedAlpha  # noqa: E402
from jaxbeam.integrators.midpoint import ImplicitMidpoint  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"


def make(method, dt, **kw):
    dt = jnp.asarray(dt)
    if method == "genalpha":
        return GeneralizedAlpha(dt, rho_inf=jnp.asarray(kw.get("rho_inf", 0.8)), jacobian=jb.LaggedJacobian() if kw.get("jacobian") == "lagged" else jb.FreshJacobian())
    if method == "midpoint":
        return ImplicitMidpoint(dt)
    if method == "explicit":
        return jb.ExplicitLGVI(dt, check_stability=False)
    raise ValueError(method)


def run(case, method, n, dt, save_dt, n_saves, horizon_saves=None, warm_steps=None, **kw):
    """One timed rollout (second call; compile_s = first − second). ``warm_steps``: the first
    (compiling) call runs only that many steps per save (the step count is traced), for runs too
    long to do twice."""
    scene, c = jb.case_scene(case, n)
    nps = int(round(save_dt / dt))
    assert abs(nps * dt - save_dt) < 1e-9 * save_dt, (save_dt, dt)
    integ = make(method, dt, **kw)
    ns = n_saves if horizon_saves is None else horizon_saves
    t0 = time.perf_counter()
    tips, ok, it = jax.block_until_ready(rollout_tips(scene, integ, jnp.asarray(warm_steps or nps), ns))
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    tips, ok, it = jax.block_until_ready(rollout_tips(scene, integ, jnp.asarray(nps), ns))
    wall = time.perf_counter() - t0
    if warm_steps:  # the first call was compile + a negligible run: compile_s = t_first
        t_first += wall
    return dict(case=case, method=method, n_elements=n, dt=dt, tolerance=None, wall_s=wall, compile_s=max(t_first - wall, 0.0),
                converged=bool(ok), max_newton_iterations=int(it), tip=np.asarray(tips).tolist(),
                length_m=float(c["length_m"]), **{k: v for k, v in kw.items()})


def grid(quick):
    if quick:
        return {
            "P1": dict(save_dt=0.1, n_saves=5, Ns=[10], ref_N=10, ref_dt=6.25e-5,
                       genalpha=[2e-3, 1e-3], midpoint=[1e-3],
                       diffrax_tsit5=[1e-6, 1e-9], diffrax_kvaerno5=[], check_tol=1e-10,
                       pyelastica={10: [1, 0.5]}),
            "P2": dict(save_dt=0.1, n_saves=5, Ns=[10], ref_N=10, ref_dt=6.25e-5,
                       genalpha=[2e-3, 1e-3], midpoint=[1e-3],
                       diffrax_tsit5=[1e-6, 1e-9], diffrax_kvaerno5=[], check_tol=1e-10),
            "G1": dict(save_dt=0.2, n_saves=5, Ns=[10], ref_N=10, ref_dt=1.25e-3,
                       genalpha=[0.02, 0.01], midpoint=[], diffrax_tsit5=[], diffrax_kvaerno5=[1e-4],
                       check_tol=None),
        }
    return {
        "P1": dict(save_dt=0.1, n_saves=5, Ns=[10, 20, 40], ref_N=80, ref_dt=6.25e-5,
                   genalpha=[4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4], midpoint=[1e-3, 5e-4, 2.5e-4],
                   diffrax_tsit5=[1e-6, 1e-8, 1e-10], diffrax_kvaerno5={10: [1e-3, 1e-4, 1e-5]},  # dense Jacobians: ~1 s/step at N = 20
                   check_tol=1e-10,
                   # PyElastica: {N: fractions of its largest stable step}
                   pyelastica={10: [1, 0.5, 0.25], 20: [1, 0.5, 0.25], 40: [1, 0.5, 0.25], 80: [1, 0.5], 160: [1]}),
        "P2": dict(save_dt=0.1, n_saves=5, Ns=[10, 20, 40], ref_N=80, ref_dt=6.25e-5, ref_method="tsit5", ref_tol=1e-10,
                   genalpha=[4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4], midpoint=[1e-3, 5e-4, 2.5e-4],
                   diffrax_tsit5=[1e-6, 1e-8, 1e-10], diffrax_kvaerno5={10: [1e-3, 1e-4, 1e-5]},  # dense Jacobians: ~1 s/step at N = 20
                   check_tol=1e-10,
                   pyelastica={10: [1, 0.5, 0.25], 20: [1, 0.5, 0.25], 40: [1, 0.5, 0.25], 80: [1, 0.5], 160: [1]}),
        "G1": dict(save_dt=0.2, n_saves=5, Ns=[10, 20, 40], ref_N=80, ref_dt=1.5625e-4,
                   genalpha=[0.05, 0.02, 0.01, 0.005, 0.0025, 0.00125, 6.25e-4], midpoint=[], diffrax_tsit5=[],
                   diffrax_kvaerno5={10: [1e-3, 1e-4, 1e-5], 20: [1e-4]}, check_tol=None,
                   genalpha_lagged=True, explicit_full=True, ref_mesh_estimate=True),
    }


_DX_COMPILED = {}


def run_diffrax(case, solver, n, tol, save_dt, n_saves):
    """One diffrax run (rtol = atol = tol); compiled once per (case structure, solver, N)."""
    scene, c = jb.case_scene(case, n)
    T = save_dt * n_saves
    ts = save_dt * np.arange(1, n_saves + 1)

    def fn(args):
        sc, tl = args
        sol = jb.simulate_diffrax(sc, t1=T, ts=ts, solver=solver, rtol=tl, atol=tl, max_steps=400_000, throw=False)
        return sol.tip, sol.success, sol.num_steps, sol.num_accepted_steps, sol.num_rejected_steps, sol.mean_dt

    key = (scene.field is not None, solver, n, T, n_saves)
    arg = (scene, jnp.asarray(tol))
    if key not in _DX_COMPILED:
        compile_s, wall, out, compiled = compile_and_time(fn, arg, repeat=1)
        _DX_COMPILED[key] = compiled
    else:
        t0 = time.perf_counter()
        out = jax.block_until_ready(_DX_COMPILED[key](arg))
        wall, compile_s = time.perf_counter() - t0, 0.0
    tips, ok, ns, na, nr, mdt = out
    return dict(case=case, method=f"diffrax_{solver}", n_elements=n, dt=float(mdt), tolerance=tol, wall_s=wall,
                compile_s=compile_s, converged=bool(ok), num_steps=int(ns), num_accepted_steps=int(na),
                num_rejected_steps=int(nr), tip=np.asarray(tips).tolist(), length_m=float(c["length_m"]))


def _per_n(spec, n):
    return spec.get(n, []) if isinstance(spec, dict) else spec


def explicit_dt(case, n, save_dt):
    scene, _ = jb.case_scene(case, n)
    lim = float(jb.explicit_stability_limit(scene).dt_max)
    k = math.ceil(save_dt / lim)
    return save_dt / k


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", default=str(RESULTS / "work_precision.json"))
    ap.add_argument("--cases", default=None, help="default: P1,P2,G1 (--quick: P1,G1)")
    ap.add_argument("--no-pyelastica", action="store_true", help="skip the PyElastica peer runs")
    ap.add_argument("--merge", action="store_true",
                    help="replace only the records of --cases in the existing --json file (keep the other cases')")
    ap.add_argument("--pyelastica-ns", default=None,
                    help="PyElastica element counts, e.g. 10,20,40 (default: the grid's; fractions 1, 1/2, 1/4 of its stable step)")
    a = ap.parse_args()
    cases = (a.cases or ("P1,G1" if a.quick else "P1,P2,G1")).split(",")
    G = grid(a.quick)
    if a.pyelastica_ns:
        for g in G.values():
            if "pyelastica" in g:
                g["pyelastica"] = {int(n): [1, 0.5, 0.25] for n in a.pyelastica_ns.split(",")}
    records = []
    t_start = time.perf_counter()
    for case in cases:
        g = G[case]
        refs, tref, ref_err = reference(case, g)
        records += refs
        L = refs[0]["length_m"]
        for n in g["Ns"]:
            todo = [("genalpha", dt, dict(rho_inf=0.8, jacobian="fresh")) for dt in g["genalpha"]]
            if g.get("genalpha_lagged"):
                todo += [("genalpha", dt, dict(rho_inf=0.8, jacobian="lagged")) for dt in g["genalpha"]]
            todo += [("midpoint", dt, {}) for dt in g["midpoint"]]
            todo += [("explicit", explicit_dt(case, n, g["save_dt"]), {})]
            for method, dt, kw in todo:
                hs = None
                if method == "explicit" and case == "G1" and not g.get("explicit_full"):
                    hs = 1  # too many steps: run the first save interval, extrapolate wall time
                    dt = g["save_dt"] / 2000 if a.quick else dt
                ws = 10 if (method == "explicit" and g.get("explicit_full")) else None
                r = run(case, method, n, dt, g["save_dt"], g["n_saves"], horizon_saves=hs, warm_steps=ws, **kw)
                tip = np.asarray(r["tip"])
                r["error"] = float(np.max(np.linalg.norm(tip - tref[: len(tip)], axis=-1)) / L) if r["converged"] else float("nan")
                if hs is not None:
                    r["wall_s"] *= g["n_saves"] / hs
                    r["extrapolated_wall"] = True
                    r["note"] = "explicit on G1: first output interval only, wall time extrapolated; error over that interval"
                r["reference_error_estimate"] = ref_err
                records.append(r)
                print(f"[{case}] {method:9s} {kw.get('jacobian', ''):6s} N={n:3d} dt={dt:.3g} wall={r['wall_s']:.3g}s compile={r['compile_s']:.3g}s "
                      f"err={r['error']:.2e} conv={r['converged']} it={r['max_newton_iterations']}", flush=True)
            for solver in ("tsit5", "kvaerno5"):
                for tol in _per_n(g[f"diffrax_{solver}"], n):
                    r = run_diffrax(case, solver, n, tol, g["save_dt"], g["n_saves"])
                    tip = np.asarray(r["tip"])
                    r["error"] = float(np.max(np.linalg.norm(tip - tref, axis=-1)) / L) if r["converged"] else float("nan")
                    r["reference_error_estimate"] = ref_err
                    records.append(r)
                    print(f"[{case}] {r['method']:16s} N={n:3d} tol={tol:.0e} mean dt={r['dt']:.3g} wall={r['wall_s']:.3g}s "
                          f"compile={r['compile_s']:.3g}s err={r['error']:.2e} steps={r['num_accepted_steps']}+"
                          f"{r['num_rejected_steps']} rejected conv={r['converged']}", flush=True)
    if a.no_pyelastica:
        records.append(dict(case=",".join(cases), method="pyelastica_skipped", n_elements=0, dt=None, wall_s=None,
                            compile_s=None, error=float("nan"), tip=[], reason="--no-pyelastica"))
    else:
        records += pyelastica_records(G, cases, {r["case"]: r for r in records if r["method"] == "reference"})
    for case in cases:  # every method's error against the independent diffrax check as well
        chk = [r for r in records if r["case"] == case and r["method"] == "reference_check" and r["converged"]
               and r.get("tolerance") is not None]  # a diffrax check (not the generalized-α check of a diffrax reference)
        if chk:
            tc = np.asarray(chk[0]["tip"])
            L = chk[0]["length_m"]
            for r in records:
                if r["case"] == case and r["method"] not in _META - {"reference"}:
                    tip = np.asarray(r["tip"])
                    r["error_vs_diffrax_check"] = float(np.max(np.linalg.norm(tip - tc[: len(tip)], axis=-1)) / L)
    records += [targets(records, case) for case in cases if any(r["case"] == case and r["method"] == "pyelastica" for r in records)]
    records += [stiff_target(records, case) for case in cases if case == "G1"]
    print(f"total wall time {time.perf_counter() - t_start:.0f} s")
    if a.merge and Path(a.json).exists():
        ran = set(cases)
        keep = [r for r in json.loads(Path(a.json).read_text()) if not set(str(r["case"]).split(",")) <= ran]
        print(f"merging: kept {len(keep)} records of other cases from {a.json}")
        records = keep + records
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps(records, indent=1))
    summarize(records)
    plot(records, Path(a.json).with_suffix(".png"))


def reference(case, g):
    """The case's reference run and its independent check: ``(records, reference tips, error
    estimate)``. Default: generalized-α (ρ∞ = 0.9) at ``ref_N``/``ref_dt``, time error by Richardson
    against 2·Δt, checked by a diffrax Tsit5 run at ``check_tol``. With ``ref_method="tsit5"``:
    diffrax Tsit5 at rtol = atol = ``ref_tol`` (resolves every mode of the semi-discrete ODE; its
    time error bounded by the gap to a 10× looser run), checked by the generalized-α run. With
    ``ref_mesh_estimate`` (always for Tsit5) the mesh error is estimated too, by Richardson against
    the same reference on N/2."""
    n_ref, sd, ns = g["ref_N"], g["save_dt"], g["n_saves"]
    rkw = dict(rho_inf=0.9, jacobian="lagged" if g.get("genalpha_lagged") else "fresh")
    out = []
    tsit5 = g.get("ref_method") == "tsit5"
    if tsit5:
        one = lambda n, tol: run_diffrax(case, "tsit5", n, tol, sd, ns)
        ref, loose = one(n_ref, g["ref_tol"]), one(n_ref, 10 * g["ref_tol"])
        half = one(n_ref // 2, g["ref_tol"])
        what = (f"diffrax tsit5 at rtol = atol = {g['ref_tol']:g}; time error = gap to the run at 10x the "
                "tolerance (an upper bound)")
    else:
        one = lambda n, dt: run(case, "genalpha", n, dt, sd, ns, **rkw)
        ref, loose = one(n_ref, g["ref_dt"]), one(n_ref, 2 * g["ref_dt"])
        half = one(n_ref // 2, g["ref_dt"]) if g.get("ref_mesh_estimate") else None
        what = "genalpha rho_inf=0.9; time error by Richardson vs 2*dt"
    L = ref["length_m"]
    tref = np.asarray(ref["tip"])
    gap = lambda r: float(np.max(np.linalg.norm(np.asarray(r["tip"]) - tref, axis=-1)) / L)
    t_err = gap(loose) if tsit5 else gap(loose) / 3
    ref.update(method="reference", error=0.0, reference_error_estimate=t_err, note=f"{what}; mesh = finest of grid")
    if half is not None:
        m_err = gap(half) / 3
        ref.update(reference_error_estimate=t_err + m_err, reference_time_error_estimate=t_err,
                   reference_mesh_error_estimate=m_err,
                   note=f"{what}; error estimate = time error + mesh error (Richardson vs N/2); mesh = twice the "
                        "finest of the grid")
    ref_err = ref["reference_error_estimate"]
    out.append(ref)
    print(f"[{case}] reference ({g.get('ref_method', 'genalpha')} N={n_ref}): est. error {ref_err:.2e} ℓ (wall {ref['wall_s']:.3g} s)",
          flush=True)
    if tsit5:
        chk = run(case, "genalpha", n_ref, g["ref_dt"], sd, ns, **rkw)
        what = f"generalized-α rho_inf=0.9 dt={g['ref_dt']:g} on the reference mesh"
    elif g.get("check_tol"):
        chk = run_diffrax(case, "tsit5", n_ref, g["check_tol"], sd, ns)
        what = (f"diffrax Tsit5 on the reference mesh at rtol = atol = {g['check_tol']:g}: independent check of the "
                "reference's time error (same semi-discrete ODE)")
    else:
        return out, tref, ref_err
    cg = gap(chk) if chk["converged"] else float("nan")
    chk.update(method="reference_check", error=cg, gap_to_reference=cg, reference_error_estimate=ref_err, note=what)
    out.append(chk)
    print(f"[{case}] reference check ({what}): |tip − ref|/ℓ = {cg:.2e} (reference's own estimate {ref_err:.2e}); "
          f"wall={chk['wall_s']:.3g}s", flush=True)
    return out, tref, ref_err


_META = {"reference", "reference_check", "pyelastica_stability", "pyelastica_skipped", "targets"}
_JAXBEAM = ("genalpha", "midpoint", "explicit", "diffrax_tsit5", "diffrax_kvaerno5")


def pyelastica_records(G, cases, refs):
    """PyElastica (benchmarks/pyelastica_peer.py) on the cases whose grid has a ``pyelastica`` entry
    {N: fractions of its largest stable step}: per N a bisection for the largest stable step
    (record "pyelastica_stability" with the trials), then runs at the listed fractions of it
    (records "pyelastica", error against the same reference as the jaxbeam records). compile_s of
    every record is the one-off numba warm-up (a tiny run before all timed ones)."""
    try:
        import elastica  # noqa: F401
        import pyelastica_peer as pe
    except ImportError as e:
        print("PyElastica not installed (pip install 'jaxbeam[bench]' / pip install pyelastica): skipping it.")
        return [dict(case=",".join(cases), method="pyelastica_skipped", n_elements=0, dt=None, wall_s=None, compile_s=None,
                     error=float("nan"), tip=[], reason=f"import failed: {e}")]
    out = []
    warm = None
    for case in cases:
        g = G[case]
        spec = g.get("pyelastica")
        if not spec or case not in refs:
            continue
        if warm is None:
            warm = pe.numba_warmup()
            print(f"[pyelastica] numba warm-up (compile / cache load): {warm:.2f} s", flush=True)
        ref = refs[case]
        L = ref["length_m"]
        tref = np.asarray(ref["tip"])
        prev = None
        for n in sorted(spec):
            lo, hi = (prev / 4, prev * 1.5) if prev else (1e-6, 1e-3)
            dt_s, dt_u, trials = pe.largest_stable_dt(case, n, g["save_dt"], g["n_saves"], dt_lo=lo, dt_hi=hi)
            prev = dt_s
            out.append(dict(case=case, method="pyelastica_stability", n_elements=n, dt=dt_s, dt_unstable=dt_u, wall_s=None,
                            compile_s=None, error=float("nan"), tip=[],
                            trials=[dict(dt=t, stable=bool(st), wall_s=w) for t, st, w in trials],
                            note="bisection in log dt over steps dividing the output interval; unstable = non-finite or tip beyond 2ℓ"))
            print(f"[{case}] pyelastica N={n:3d}: largest stable dt {dt_s:.4g} s (unstable at {dt_u:.4g} s; {len(trials)} trials)", flush=True)
            for f in spec[n]:
                dt = dt_s * f
                r = pe.run_case(case, n, dt, g["save_dt"], g["n_saves"])
                tip = np.asarray(r["tip"])
                err = float(np.max(np.linalg.norm(tip - tref, axis=-1)) / L) if r["stable"] else float("nan")
                rec = dict(case=case, method="pyelastica", n_elements=n, dt=r["dt"], tolerance=None, wall_s=r["wall_s"],
                           compile_s=warm, compile_shared=True, setup_s=r["setup_s"], converged=bool(r["stable"]),
                           stable_dt_fraction=f, n_steps=r["n_steps"], error=err, tip=tip.tolist(), length_m=L,
                           reference_error_estimate=ref.get("reference_error_estimate"),
                           stiffness=dict(kGA=r["kGA"], EA=r["EA"], EI=r["EI"], GJ=r["GJ"]),
                           note="PyElastica PositionVerlet, shear entries set to k*G*A, G = E/(2(1+nu)); wall_s = integrate calls")
                out.append(rec)
                print(f"[{case}] pyelastica N={n:3d} dt={r['dt']:.4g} ({f:g}×stable) wall={r['wall_s']:.3g}s "
                      f"err={err:.2e} stable={r['stable']}", flush=True)
    return out


def targets(records, case):
    """Issue targets on ``case`` from the records of this run: speed ratio against PyElastica at
    1e-3ℓ and 1e-2ℓ, step ratio generalized-α / PyElastica, and PyElastica's converged gap."""
    rs = [r for r in records if r["case"] == case and np.isfinite(r.get("error", np.nan))]
    jb_ = [r for r in rs if r["method"] in _JAXBEAM]
    pe_ = [r for r in rs if r["method"] == "pyelastica"]
    t = dict(case=case, method="targets", n_elements=0, dt=None, wall_s=None, compile_s=None, error=float("nan"), tip=[])

    def brief(r):
        return None if r is None else dict(method=r["method"], n_elements=r["n_elements"], dt=r["dt"],
                                           tolerance=r.get("tolerance"), wall_s=r["wall_s"], error=r["error"])

    finest = max(pe_, key=lambda r: (r["n_elements"], -r["dt"])) if pe_ else None
    for tol in (1e-3, 1e-2):
        jb_ok = [r for r in jb_ if r["error"] <= tol]
        pe_ok = [r for r in pe_ if r["error"] <= tol]
        jb_best = min(jb_ok, key=lambda r: r["wall_s"]) if jb_ok else None
        pe_best = min(pe_ok, key=lambda r: r["wall_s"]) if pe_ok else None
        pe_cmp = pe_best or finest
        ratio = pe_cmp["wall_s"] / jb_best["wall_s"] if (jb_best and pe_cmp) else float("nan")
        t[f"speed_at_{tol:g}"] = dict(jaxbeam_fastest=brief(jb_best), pyelastica_fastest=brief(pe_best),
                                      pyelastica_reaches=pe_best is not None, pyelastica_compared=brief(pe_cmp),
                                      wall_ratio_pyelastica_over_jaxbeam=ratio)
        print(f"[{case}] target at {tol:g}ℓ: jaxbeam fastest {brief(jb_best)}; PyElastica "
              + (f"fastest {brief(pe_best)}" if pe_best else f"does not reach it, finest run {brief(finest)}")
              + f" → wall ratio PyElastica/jaxbeam = {ratio:.3g}")
    ga = [r for r in jb_ if r["method"] == "genalpha" and r.get("converged", True)]
    st = [r for r in records if r["case"] == case and r["method"] == "pyelastica_stability"]
    if ga and st:
        ga_dt = max(r["dt"] for r in ga)
        pe_dt = max(r["dt"] for r in st)
        t["step_ratio"] = dict(genalpha_largest_stable_dt_tried=ga_dt, pyelastica_largest_stable_dt=pe_dt,
                               pyelastica_stable_dt_by_n={str(r["n_elements"]): r["dt"] for r in st},
                               ratio=ga_dt / pe_dt,
                               note="genalpha: largest step of the grid that ran (not a bisection, so a lower bound); "
                                    "PyElastica: largest over its element counts")
        print(f"[{case}] step ratio: generalized-α {ga_dt:.3g} s (largest tried, stable) / PyElastica {pe_dt:.3g} s = {ga_dt / pe_dt:.3g}")
    if finest:
        by_n = {}
        for r in pe_:
            if r["n_elements"] not in by_n or r["dt"] < by_n[r["n_elements"]]["dt"]:
                by_n[r["n_elements"]] = r
        t["pyelastica_gap"] = dict(finest=brief(finest), error_by_n_at_smallest_dt={str(n): r["error"] for n, r in sorted(by_n.items())},
                                   note="max over output times of |tip_PyElastica - tip_reference| / ℓ; the reference is "
                                        "jaxbeam's converged generalized-α run")
        print(f"[{case}] PyElastica vs jaxbeam reference, by N at its smallest step: "
              + ", ".join(f"N={n}: {r['error']:.2e}" for n, r in sorted(by_n.items())))
    return t


def stiff_target(records, case):
    """The stiff-case target: wall time of jaxbeam's explicit integrator over that of generalized-α,
    each the fastest run of the grid reaching the error level (whole-horizon runs; only ``--quick``
    runs the explicit integrator over the first output interval and extrapolates its wall time)."""
    rs = [r for r in records if r["case"] == case and np.isfinite(r.get("error", np.nan)) and r.get("converged", True)]
    t = dict(case=case, method="targets", n_elements=0, dt=None, wall_s=None, compile_s=None, error=float("nan"), tip=[])
    for tol in (1e-3, 1e-2):
        ga = [r for r in rs if r["method"] == "genalpha" and r["error"] <= tol]
        ex = [r for r in rs if r["method"] == "explicit" and r["error"] <= tol]
        g = min(ga, key=lambda r: r["wall_s"]) if ga else None
        e = min(ex, key=lambda r: r["wall_s"]) if ex else None
        ratio = e["wall_s"] / g["wall_s"] if (g and e) else float("nan")
        brief = lambda r: None if r is None else dict(n_elements=r["n_elements"], dt=r["dt"], wall_s=r["wall_s"],
                                                      error=r["error"], extrapolated_wall=r.get("extrapolated_wall", False),
                                                      **({"jacobian": r["jacobian"]} if "jacobian" in r else {}))
        t[f"stiff_speed_at_{tol:g}"] = dict(genalpha_fastest=brief(g), explicit_fastest=brief(e),
                                            wall_ratio_explicit_over_genalpha=ratio)
        print(f"[{case}] stiff target at {tol:g}ℓ: generalized-α {brief(g)}; explicit {brief(e)} → "
              f"wall ratio explicit/generalized-α = {ratio:.3g}")
    return t


def summarize(records):
    for case in sorted({r["case"] for r in records}):
        rs = [r for r in records if r["case"] == case and r["method"] not in _META and np.isfinite(r["error"])]
        for tol in (1e-3, 1e-2):
            ok = [r for r in rs if r["error"] <= tol]
            best = {}
            for r in ok:
                if r["method"] not in best or r["wall_s"] < best[r["method"]]["wall_s"]:
                    best[r["method"]] = r
            s = ", ".join(f"{m}: {b['wall_s']:.3g}s (N={b['n_elements']}, dt={b['dt']:.3g}"
                          + (f", tol={b['tolerance']:.0e})" if b.get("tolerance") else ")") for m, b in sorted(best.items()))
            print(f"[{case}] fastest at error ≤ {tol:g}ℓ: {s or 'none'}")
        stable = [r["dt"] for r in rs if r["method"] == "genalpha"]
        if stable:
            print(f"[{case}] largest converged generalized-α step: {max(stable):.3g} s")


def plot(records, path):
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib missing: no plot")
        return
    records = [r for r in records if r["method"] not in _META]
    cases = sorted({r["case"] for r in records})
    fig, axs = plt.subplots(1, len(cases), figsize=(6 * len(cases), 5))
    axs = np.atleast_1d(axs)
    methods = ("genalpha", "genalpha lagged", "midpoint", "explicit", "diffrax_tsit5", "diffrax_kvaerno5", "pyelastica")
    colour = dict(zip(methods, ("C0", "C9", "C1", "C2", "C4", "C5", "C3")))
    marks = "os^vDP*Xh"
    for ax, case in zip(axs, cases):
        ns = sorted({r["n_elements"] for r in records if r["case"] == case})
        for m in methods:  # colour by method, marker by element count
            meth, var = (m.split() + ["fresh"])[:2]
            for i, n in enumerate(ns):
                rs = [r for r in records if r["case"] == case and r["method"] == meth and r["n_elements"] == n
                      and np.isfinite(r["error"]) and r.get("jacobian", "fresh") == var]
                if rs:
                    rs.sort(key=lambda r: r["wall_s"])
                    ax.loglog([r["wall_s"] for r in rs], [max(r["error"], 1e-12) for r in rs],
                              marker=marks[i % len(marks)], ls="--" if m.startswith("diffrax") else "-",
                              color=colour[m], ms=4, lw=1, label=f"{m} N={n}")
        ax.set_title(case); ax.set_xlabel("wall time (s)"); ax.set_ylabel("max tip error / ℓ"); ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6, ncol=2)
    fig.tight_layout(); fig.savefig(path, dpi=120)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
