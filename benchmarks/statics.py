"""Time to equilibrium: the static solver against damped-dynamics relaxation (jaxbeam and
PyElastica), and Newton iterations against the load level.

Cases (clamped–free cantilevers):

* ``P1_gravity``, ``P2_field``: the benchmark cases P1 (own weight) and P2 (own weight and a 20 mT
  field across the rod) from ``jaxbeam.case_scene``; reference: the planar Reissner (extensible,
  shearable) elastica with the same stiffnesses by RK4 shooting (numpy);
* ``magnetic_l40``: the hard-magnetic elastica of the tests (ℓ = 1, EI = 1, round section of radius
  ℓ/100) at λ = μBℓ²/EI = 40 with the field at 150° to the rod; reference: the elliptic-integral
  solution (a uniform field exerts no force, so the inextensible solution is exact);
* ``rollup_1turn``: the same rod rolled into one circle by an end moment M = 2πEI/ℓ; the tip
  returns to the clamp exactly.

Methods:

* ``solve_static``: load continuation from rest; ``solve_static_arclength``: pseudo-arc-length
  continuation (both one compiled solver per scene structure: the options are traced; the P1, P2
  and magnetic scenes all carry gravity and a field, zero where unused, so they share it);
* ``damped_genalpha`` (GeneralizedAlpha, ρ∞ = 0.5, Δt = 0.05/ω₁) and ``damped_explicit``
  (ExplicitLGVI at 0.9× its stability limit): the scene run from rest with viscous drag that
  critically damps the first bending mode (force −2ω₁ρA·v and torque −2ω₁ρI·ω: every underdamped
  mode then decays like e^{−ω₁t}, the fastest uniform relaxation), until the tip stays within
  ``TOL`` = 1e-6·ℓ of the static solution on the same mesh. ``wall_s`` is the measured cost per step
  × the number of steps to that time (each rollout is compiled once with a dynamic step count;
  compile time separate); ``iterations`` is the number of time steps;
* ``pyelastica``: PyElastica (``import elastica``; P1 and P2, built like
  ``benchmarks/pyelastica_peer.py``: same rod, k·G·A shear, clamp, gravity, the axial-magnet torque)
  with ``AnalyticalLinearDamper`` at the same decay rate 2ω₁ on translations and rotations,
  position Verlet at half the jaxbeam explicit stability limit, run to 40/ω₁; settled when its tip
  stays within TOL·ℓ of its own final tip; its ``error`` is against the reference. Recorded as
  skipped, with the reason, when it cannot be imported.

``error``: tip error / ℓ against the reference (for the damped jaxbeam runs: the tolerance reached
against the same-mesh static tip). Records with method ``solve_static_levels`` give Newton
iterations (Jacobian evaluations) and continuation steps against the load level ``load_factor``,
each solved from rest.

    python benchmarks/statics.py [--quick] [--json PATH]

BLAS runs single-threaded (``OPENBLAS_NUM_THREADS=1`` unless set). Writes ``benchmarks/results/statics.json`` and ``statics.png``.
"""

from __future__ import annotations

import os

# One BLAS thread (set before numpy/jax load it): on a shared 2-core machine a multithreaded LAPACK
# call such as the dense eigh of the stability check runs ~100× slower from oversubscription
# (measured 78 ms → 0.8 ms for a 96×96 eigh). Override by setting the variables yourself.
for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

jax.config.update("jax_enable_x64", True)

from _timing import rollout_tips  # noqa: E402

import jaxbeam as jb  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
TOL = 1e-6  # relaxation tolerance on the tip, in rod lengths


# --------------------------------------------------------------------------- references
def tanh_sinh(f, T, level=6):
    h = 2.0**-level
    k = np.arange(-int(4 / h), int(4 / h) + 1)
    u = 0.5 * np.pi * np.sinh(k * h)
    w = 0.5 * np.pi * np.cosh(k * h) / np.cosh(u) ** 2
    return 0.5 * T * h * np.sum(w * f(T / (1 + np.exp(-2 * u)), T / (1 + np.exp(2 * u))))


def magnetic_elastica(lam, alpha):
    """Tip (x, y)/ℓ of θ'' = −λ sin(α − θ), θ(0) = 0, θ'(ℓ) = 0 (monotone branch) by quadrature of
    the first integral (see tests/test_statics_validation.py)."""
    sa, ca = np.sin(alpha / 2), np.cos(alpha / 2)

    def parts(k):
        T = np.arccosh(sa / k)
        return T, lambda da, db: 1 / np.sqrt(ca * ca + k * k * np.sinh(db) * np.sinh(2 * T - db))

    lo, hi = np.log(1e-200), np.log(sa)
    for _ in range(120):
        mid = 0.5 * (lo + hi)
        T, f = parts(np.exp(mid))
        lo, hi = (mid, hi) if tanh_sinh(f, T) > np.sqrt(lam) else (lo, mid)
    k = np.exp(0.5 * (lo + hi))
    T, f = parts(k)
    th = lambda da: alpha - 2 * np.arcsin(np.minimum(k * np.cosh(da), 1.0))
    return np.array([tanh_sinh(lambda a, b: np.cos(th(a)) * f(a, b), T),
                     tanh_sinh(lambda a, b: np.sin(th(a)) * f(a, b), T)]) / np.sqrt(lam)


def reissner_cantilever(L, EA, GA, EI, q, muB, alpha, steps=800, levels=20):
    """Planar Reissner cantilever clamped at s = 0 along +x, distributed force (0, −q) and the
    magnet torque μB sin(α − θ) per length, by RK4 shooting on m(0) (Newton, continued in the load
    over ``levels`` levels). Returns the tip (x, y)."""

    def tip_and_m(m0, a):
        def rhs(s, y):
            x, yy, th, m = y
            nx, ny = 0.0, -a * q * (L - s)
            c, sn = np.cos(th), np.sin(th)
            N, V = nx * c + ny * sn, -nx * sn + ny * c
            dx = (1 + N / EA) * c - V / GA * sn
            dy = (1 + N / EA) * sn + V / GA * c
            return np.array([dx, dy, m / EI, -(dx * ny - dy * nx) - a * muB * np.sin(alpha - th)])

        y, h = np.array([0.0, 0.0, 0.0, m0]), L / steps
        for i in range(steps):
            s = i * h
            k1 = rhs(s, y)
            k2 = rhs(s + h / 2, y + h / 2 * k1)
            k3 = rhs(s + h / 2, y + h / 2 * k2)
            k4 = rhs(s + h, y + h * k3)
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return y

    m0 = 0.0
    for a in np.linspace(1.0 / levels, 1.0, levels):
        for _ in range(30):
            r = tip_and_m(m0, a)[3]
            e = 1e-7 * max(1.0, abs(m0))
            d = (tip_and_m(m0 + e, a)[3] - tip_and_m(m0 - e, a)[3]) / (2 * e)
            m0 -= r / d
            if abs(r) < 1e-14 * max(EI / L, 1.0):
                break
    return tip_and_m(m0, 1.0)[:2]


# --------------------------------------------------------------------------- cases
def unit_rod(n):
    r = 0.01
    I = np.pi * r**4 / 4
    return jb.Rod.straight(1.0, n, jb.CircularSection(r), jb.Material(E=1.0 / I, nu=0.3, rho=1000.0), mu=1.0)


def case(name, n):
    """``(scene, reference tip (3,) or None, ω₁)`` of a benchmark case with N elements."""
    z3 = jnp.zeros(3)
    if name in ("P1_gravity", "P2_field"):
        scene, c = jb.case_scene("P1" if name == "P1_gravity" else "P2", n)
        rod = scene.rod
        b = scene.field.b if scene.field is not None else z3
        scene = jb.Scene(rod, gravity=scene.gravity, field=jb.UniformField(b))
        EI, EA, GA = float(rod.K[0, 1]), float(rod.C[0, 0]), float(rod.C[0, 1])
        q = float(rod.rhoA[0]) * 9.81
        muB = float(rod.mu[0, 0]) * float(b[2])
        xy = reissner_cantilever(float(rod.length), EA, GA, EI, q, muB, np.pi / 2)
        ref = np.array([xy[0], 0.0, xy[1]])  # the case bends in the x–z plane
    elif name == "magnetic_l40":
        rod = unit_rod(n)
        a = np.deg2rad(150.0)
        scene = jb.Scene(rod, gravity=z3, field=jb.UniformField(jnp.array([np.cos(a), np.sin(a), 0.0]) * 40.0))
        ref = np.append(magnetic_elastica(40.0, a), 0.0)
    elif name == "rollup_1turn":
        rod = unit_rod(n)
        scene = jb.Scene(rod, loads=(jb.EndMoment(jnp.array([0.0, 0.0, 2 * np.pi])),))
        ref = np.zeros(3)  # a full circle: the tip returns to the clamp
    else:
        raise ValueError(name)
    rod = scene.rod
    EI, rhoA, ell = float(rod.K[0, 1]), float(rod.rhoA[0]), float(rod.length)
    w1 = 1.8751**2 * np.sqrt(EI / (rhoA * ell**4))
    return scene, ref, w1


def damped(scene, w1):
    """The scene with drag decaying every underdamped mode like e^{−ω₁t}."""
    rod = scene.rod
    drag = jb.Drag(c=2 * w1 * float(rod.rhoA[0]), c_rot=2 * w1 * float(rod.rhoJ[0, 1]))
    return jb.Scene(rod, left=scene.left, right=scene.right, gravity=scene.gravity, field=scene.field,
                    loads=scene.loads, drag=drag)


def settle(tips, target, ell, n_total, n_saves):
    """Steps until the tip stays within TOL·ℓ of ``target`` (None if it never does) and the error."""
    err = np.linalg.norm(np.asarray(tips) - target, axis=-1) / ell
    inside = err < TOL
    k = next((i for i in range(n_saves) if inside[i:].all()), None)
    return (None if k is None else (k + 1) * (n_total // n_saves)), float(err[k] if k is not None else err[-1])


def relax(scene, integ, t_max, n_saves, tip_static, ell):
    """Damped jaxbeam run: per-step cost × steps for the tip to stay within TOL·ℓ of the static tip."""
    n_total = int(np.ceil(t_max / float(integ.dt) / n_saves)) * n_saves
    per = jnp.asarray(n_total // n_saves)
    t0 = time.perf_counter()
    jax.block_until_ready(rollout_tips(scene, integ, per, n_saves))
    first = time.perf_counter() - t0
    best = np.inf
    for _ in range(2):
        t0 = time.perf_counter()
        tips, ok, _ = jax.block_until_ready(rollout_tips(scene, integ, per, n_saves))
        best = min(best, time.perf_counter() - t0)
    steps, err = settle(tips, tip_static, ell, n_total, n_saves)
    return dict(compile_s=max(first - best, 0.0), run_s_full=best, steps_full=n_total,
                converged=bool(ok) and steps is not None, iterations=steps,
                wall_s=None if steps is None else best * steps / n_total, error=err,
                t_settle=None if steps is None else steps * float(integ.dt))


def timed_static(scene, repeat=5, **kw):
    """``(compile_s, best wall_s, result)`` of ``solve_static`` calls (the first call compiles)."""
    t0 = time.perf_counter()
    res = jax.block_until_ready(jb.solve_static(scene, throw=False, **kw))
    first = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = jax.block_until_ready(jb.solve_static(scene, throw=False, **kw))
        best = min(best, time.perf_counter() - t0)
    return max(first - best, 0.0), best, res


# --------------------------------------------------------------------------- PyElastica
def pyelastica_relax(name, n, w1, dt, t_max, n_saves, ref):
    """PyElastica damped relaxation of case P1/P2 (see the module docstring)."""
    import elastica as ea
    import pyelastica_peer as pp

    c = jb.load_case("P1" if name == "P1_gravity" else "P2")
    L, r, E, nu, rho = (float(c[k]) for k in ("length_m", "radius_m", "youngs_modulus_Pa", "poisson_ratio", "density_kg_m3"))
    G, A = E / (2 * (1 + nu)), np.pi * r**2

    class Sim(ea.BaseSystemCollection, ea.Constraints, ea.Forcing, ea.Damping):
        pass

    t0 = time.perf_counter()
    sim = Sim()
    rod = ea.CosseratRod.straight_rod(n, np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]),
                                      L, r, rho, youngs_modulus=E, shear_modulus=G)
    rod.shear_matrix[0, 0, :] = float(c.get("shear_correction", 1.0)) * G * A
    rod.shear_matrix[1, 1, :] = float(c.get("shear_correction", 1.0)) * G * A
    sim.append(rod)
    sim.constrain(rod).using(ea.OneEndFixedBC, constrained_position_idx=(0,), constrained_director_idx=(0,))
    sim.add_forcing_to(rod).using(ea.GravityForces, acc_gravity=np.asarray(c["gravity_m_s2"], float))
    if "field_T" in c:
        sim.add_forcing_to(rod).using(pp.MagneticTorque, magnetisation=float(c["magnetisation_A_m"]),
                                      field=np.asarray(c["field_T"], float), area=A)
    sim.dampen(rod).using(ea.AnalyticalLinearDamper, uniform_damping_constant=2 * w1, time_step=dt)
    sim.finalize()
    setup_s = time.perf_counter() - t0
    n_total = int(np.ceil(t_max / dt / n_saves)) * n_saves
    per = n_total // n_saves
    stepper, tips, t, wall = ea.PositionVerlet(), [], 0.0, 0.0
    for _ in range(n_saves):
        t1 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()), np.errstate(all="ignore"):
            t = ea.integrate(stepper, sim, per * dt, per, restart_time=t, progress_bar=False)
        wall += time.perf_counter() - t1
        tips.append(rod.position_collection[:, -1].copy())
        if not np.all(np.isfinite(tips[-1])):
            return dict(wall_s=None, iterations=None, error=None, converged=False, setup_s=setup_s,
                        note=f"unstable at dt = {dt:.3g} s")
    tips = np.array(tips)
    steps, _ = settle(tips, tips[-1], L, n_total, n_saves)
    return dict(wall_s=None if steps is None else wall * steps / n_total, iterations=steps,
                error=float(np.linalg.norm(tips[-1] - ref) / L), converged=steps is not None, setup_s=setup_s,
                run_s_full=wall, steps_full=n_total, dt=dt, damping_constant=2 * w1,
                t_settle=None if steps is None else steps * dt)


def pyelastica_status():
    try:
        import elastica  # noqa: F401
    except Exception as e:  # pragma: no cover - depends on the machine
        return f"import elastica failed ({type(e).__name__}: {e})"
    try:
        import pyelastica_peer  # noqa: F401
    except Exception as e:  # pragma: no cover
        return f"benchmarks/pyelastica_peer.py not importable ({type(e).__name__}: {e})"
    return None


# --------------------------------------------------------------------------- main
def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="N = 16 only, three load levels (< 3 min)")
    ap.add_argument("--json", default=str(RESULTS / "statics.json"), help="output JSON path")
    a = ap.parse_args()
    quick = a.quick
    cases = ("P1_gravity", "P2_field", "magnetic_l40", "rollup_1turn")
    sizes = (16,) if quick else (16, 32)
    levels = (0.25, 1.0, 4.0) if quick else (0.125, 0.25, 0.5, 1.0, 2.0, 4.0)
    peer_problem = pyelastica_status()
    records = []
    t_start = time.perf_counter()
    if peer_problem is None:
        import pyelastica_peer

        t0 = time.perf_counter()
        pyelastica_peer.numba_warmup()
        print(f"PyElastica numba warm-up {time.perf_counter() - t0:.1f} s")
    for n in sizes:
        for name in cases:
            scene, ref, w1 = case(name, n)
            ell = float(scene.rod.length)
            out = []
            for method, kw in (("solve_static", {}), ("solve_static_arclength", dict(continuation="arclength"))):
                compile_s, wall, res = timed_static(scene, **kw)
                rec = dict(case=name, method=method, n_elements=n, wall_s=wall, compile_s=compile_s,
                           iterations=int(res.iterations), steps=int(res.steps), converged=bool(res.converged),
                           error=float(np.linalg.norm(np.asarray(res.tip) - ref) / ell),
                           stability=float(res.stability))
                out.append(rec)
                print(f"{name:13s} N={n:3d} {method:23s} {wall * 1e3:9.1f} ms (compile {compile_s:5.1f} s) "
                      f"{rec['iterations']:4d} its  error {rec['error']:.2e}", flush=True)
            records += out
            static_wall, tip = out[0]["wall_s"], np.asarray(res.tip)
            sd = damped(scene, w1)
            t_max = 40.0 / w1
            lim = jb.explicit_stability_limit(sd)
            dyn = [("damped_genalpha", jb.GeneralizedAlpha(jnp.asarray(0.05 / w1), rho_inf=jnp.asarray(0.5))),
                   ("damped_explicit", jb.ExplicitLGVI(jnp.asarray(0.9 * lim.dt_max), check_stability=False))]
            for method, integ in dyn:
                r = relax(sd, integ, t_max, 80, tip, ell)
                rec = dict(case=name, method=method, n_elements=n, dt=float(integ.dt), tolerance=TOL,
                           drag=float(sd.drag.c), drag_rot=float(sd.drag.c_rot), **r)
                records.append(rec)
                ws = rec["wall_s"]
                print(f"{name:13s} N={n:3d} {method:23s} "
                      + (f"{ws * 1e3:9.1f} ms" if ws is not None else "  (not settled)")
                      + f" (compile {r['compile_s']:5.1f} s) {r['iterations']} steps"
                      + (f"  = {ws / static_wall:.1f}× solve_static" if ws is not None else ""), flush=True)
            if name in ("P1_gravity", "P2_field") and peer_problem is None:
                r = pyelastica_relax(name, n, w1, 0.5 * lim.dt_max, t_max, 80, ref)
                rec = dict(case=name, method="pyelastica", n_elements=n, compile_s=None, tolerance=TOL, **r)
                records.append(rec)
                ws = rec["wall_s"]
                print(f"{name:13s} N={n:3d} {'pyelastica':23s} "
                      + (f"{ws * 1e3:9.1f} ms" if ws is not None else "  (not settled)")
                      + f" {r['iterations']} steps, its equilibrium's error {r['error']}"
                      + (f"  = {ws / static_wall:.0f}× solve_static" if ws is not None else ""), flush=True)
            else:
                why = peer_problem or "the PyElastica route is set up for the case files P1 and P2 only"
                records.append(dict(case=name, method="pyelastica", n_elements=n, wall_s=None, compile_s=None,
                                    iterations=None, error=None, skipped=why))
    for name in cases:  # Newton iterations against the load level (largest mesh)
        scene, ref, w1 = case(name, sizes[-1])
        its = []
        for lf in levels:
            t0 = time.perf_counter()
            res = jax.block_until_ready(jb.solve_static(scene, load_factor=lf, throw=False))
            records.append(dict(case=name, method="solve_static_levels", n_elements=sizes[-1], load_factor=lf,
                                iterations=int(res.iterations), steps=int(res.steps), converged=bool(res.converged),
                                wall_s=time.perf_counter() - t0, compile_s=None, error=None,
                                stability=float(res.stability)))
            its.append(int(res.iterations))
        print(f"{name:13s} Newton iterations at load levels {levels}: {its}")
    if peer_problem:
        print(f"PyElastica: skipped ({peer_problem})")
    print(f"total {time.perf_counter() - t_start:.0f} s")
    out = Path(a.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(records, indent=1))
    print(f"wrote {out}")
    plot(records, out.with_suffix(".png"))


def plot(records, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(12, 4.4))
    methods = ("solve_static", "solve_static_arclength", "damped_genalpha", "damped_explicit", "pyelastica")
    keys = sorted({(r["case"], r["n_elements"]) for r in records if r["method"] in methods})
    x = np.arange(len(keys))
    wd = 0.16
    for j, m in enumerate(methods):
        v = [next((r["wall_s"] for r in records if (r["case"], r["n_elements"]) == k and r["method"] == m
                   and r.get("wall_s") is not None), np.nan) for k in keys]
        ax[0].bar(x + (j - 2) * wd, v, wd, label=m)
    ax[0].set_yscale("log")
    ax[0].set_xticks(x, [f"{c.replace('_', chr(10))}\nN={n}" for c, n in keys], fontsize=7)
    ax[0].set_ylabel(f"wall time to equilibrium (s), tip within {TOL:g}ℓ")
    ax[0].legend(fontsize=7)
    ax[0].grid(True, axis="y", which="both", alpha=0.3)
    for c in sorted({r["case"] for r in records}):
        lv = [r for r in records if r["case"] == c and r["method"] == "solve_static_levels"]
        ax[1].plot([r["load_factor"] for r in lv], [r["iterations"] for r in lv], "o-", label=c)
    ax[1].set_xscale("log")
    lvl = sorted({r["load_factor"] for r in records if r["method"] == "solve_static_levels"})
    ax[1].set_xticks(lvl, [f"{v:g}" for v in lvl])
    ax[1].minorticks_off()
    ax[1].set_xlabel("load factor (× the case's load)")
    ax[1].set_ylabel("Newton iterations from rest")
    ax[1].legend(fontsize=7)
    ax[1].grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
