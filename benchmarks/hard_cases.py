"""Hard-case suite: cases that break simulators, each run with the models/integrators that should
handle it, in float64 and float32, with the outcome ("ok" or the error raised), the error against a
known answer and the wall time.

    python benchmarks/hard_cases.py [--quick] [--json PATH]

Writes ``benchmarks/results/hard_cases.json`` and ``hard_cases.md`` (a Markdown table)."""

import argparse
import json
import time
import traceback
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxbeam as jb  # noqa: E402
from jaxbeam import lie  # noqa: E402


def soft_rod(n, dtype, E=5e6, length=0.05, radius=1e-3):
    return jb.Rod.straight(length, n, jb.CircularSection(radius), jb.Material(E=E, nu=0.5, rho=2000.0), dtype=dtype)


def rollup(n, dtype, dynamic, quick):
    """Two full turns under an end moment M = 4πEI/ℓ: the exact shape is a circle of radius
    ℓ/(4π) traversed twice, so the tip returns to the clamp. Error = |tip − clamp| / ℓ."""
    rod = soft_rod(n, dtype)
    EI, L = float(rod.K[0, 1]), float(rod.length)
    M = jnp.asarray([0.0, -4 * np.pi * EI / L, 0.0], dtype)
    if not dynamic:
        scene = jb.Scene(rod, loads=(jb.EndMoment(M, follower=True),))
        res = jb.solve_static(scene)
        tip = res.tip
    else:
        T = 0.3 if quick else 0.6
        ramp = lambda t: jnp.clip(t / (0.5 * T), 0.0, 1.0)
        scene = jb.Scene(rod, loads=(jb.EndMoment(M, follower=True, scale=ramp),), drag=jb.Drag(c=0.2))
        sol = jb.simulate(scene, jb.ExplicitLGVI(dt=2e-5), t1=T)
        tip = sol.tip[-1]
    return float(jnp.linalg.norm(tip - rod.rest_phi[0])) / L


def spinning(n, dtype, quick):
    """Free slender rod (ℓ/r = 200) spinning end over end at 10× its first free–free bending
    frequency (centrifugal stretch ≈ 4 %): angular momentum error relative to Σ(|φ×p| + |π|)."""
    rod = soft_rod(n, dtype, radius=2.5e-4)
    scene = jb.Scene(rod, left=jb.Free(), right=jb.Free())
    w1 = 22.37 * np.sqrt(float(rod.K[0, 1]) / (float(rod.rhoA[0]) * float(rod.length) ** 4))  # free-free
    W = jnp.asarray([0.0, 0.0, 10 * w1], dtype)
    c = rod.rest_phi.mean(0)
    x0 = jb.RodState(rod.rest_phi, rod.rest_R, jnp.cross(W, rod.rest_phi - c),
                     jnp.einsum("nji,j->ni", rod.rest_R, W) + jnp.asarray([50.0, 0, 0], dtype))
    dt = 4e-6
    steps = 2500 if quick else 25000  # ≈ 4 or 40 revolutions
    sol = jb.simulate(scene, jb.ExplicitLGVI(dt=dt), x0, t1=steps * dt)
    L0, L1 = jb.angular_momentum(scene, x0), jb.angular_momentum(scene, jax.tree.map(lambda a: a[-1], sol.states))
    return float(jnp.linalg.norm(L1 - L0) / jb.momentum_scales(scene, x0)[1])


def long_run(n, dtype, quick):
    """P1-like cantilever under gravity, undamped, 10⁶ steps (10⁵ quick): max energy error / mgℓ."""
    scene, case = jb.case_scene("P1", n, dtype=dtype)
    steps = 100_000 if quick else 1_000_000
    dt = 2.5e-5
    sol = jb.simulate(scene, jb.ExplicitLGVI(dt=dt), t1=steps * dt, save_every=steps // 200, checkpoint=False)
    H = jax.vmap(lambda s: jb.energies(scene, s).total)(sol.states)
    mgl = float(jnp.sum(scene.rod.node_mass())) * 9.81 * case["length_m"]
    return float(jnp.max(jnp.abs(H - H[0]))) / mgl


def many_elements(n, dtype, quick):
    """P1 with N = 1000 elements over 2 ms: tip against N = 500 (error / ℓ)."""
    tips = []
    for m in (n // 2, n):
        scene, _ = jb.case_scene("P1", m, dtype=dtype)
        est = jb.explicit_stability_limit(scene)
        dt = 0.5 * est.dt_max
        steps = int(np.ceil(2e-3 / dt))
        dt = 2e-3 / steps
        tips.append(np.asarray(jb.simulate(scene, jb.ExplicitLGVI(dt=dt), t1=2e-3).tip[-1], float))
    return float(np.linalg.norm(tips[1] - tips[0])) / 0.05


def coarse(n, dtype, quick):
    """A full roll-up on 2 elements: must be reported as a mesh too coarse, not silently wrong."""
    rod = soft_rod(2, dtype)
    EI, L = float(rod.K[0, 1]), float(rod.length)
    scene = jb.Scene(rod, loads=(jb.EndMoment(jnp.asarray([0.0, -2 * np.pi * EI / L, 0.0], dtype)),), drag=jb.Drag(c=0.05))
    jb.simulate(scene, jb.ExplicitLGVI(dt=2e-5), t1=0.2)
    return float("nan")


def stiff_wire(n, dtype, quick):
    """Thin stiff wire EAℓ²/EI = 1.6·10⁸ (ℓ/r = 6325): clamped, released under gravity, generalized-α
    at Δt = 1 ms; error of the tip at t = 0.1 s against the same integrator at Δt/4."""
    L, r = 0.2, 0.2 / 6325
    rod = jb.Rod.straight(L, n, jb.CircularSection(r), jb.Material(E=5e10, nu=0.33, rho=6450.0), dtype=dtype)
    scene = jb.Scene(rod, gravity=jnp.asarray([0.0, 0.0, -9.81], dtype))
    tips = [jb.simulate(scene, jb.GeneralizedAlpha(dt, rho_inf=0.8), t1=0.1).tip[-1] for dt in (1e-3, 2.5e-4)]
    return float(jnp.linalg.norm(tips[0] - tips[1])) / L


def heavy_elastica_reference(L, EA, kGA, EI, q, n=800, steps=15):
    """Planar extensible, shearable heavy cantilever (Reissner), independent of jaxbeam.

    With the spatial internal force known in closed form, N(s) = (0, −q(ℓ−s)), the section angle
    a(s) solves the BVP EI a'' = −d(a, s) × N(s), a(0) = 0, a'(ℓ) = 0, with the centreline tangent
    d = R(a)(e₁ + C⁻¹R(a)ᵀN). Second-order finite differences on n intervals, Newton with a
    numerically exact Jacobian, continuation in q (shooting from the clamp is hopeless here: the
    hanging state amplifies errors like exp(ℓ√(T/EI)) ≈ e³⁰). Returns the tip (x, z)."""
    s = np.linspace(0.0, L, n + 1)
    h = L / n
    Cinv = np.array([1.0 / EA, 1.0 / kGA])

    def tangent(a, qq):
        Nz = -qq * (L - s)
        c, sn = np.cos(a), np.sin(a)
        nm = np.stack([sn * Nz, c * Nz])  # Rᵀ N for N = (0, Nz)
        e = np.stack([1.0 + Cinv[0] * nm[0], Cinv[1] * nm[1]])
        return np.stack([c * e[0] - sn * e[1], sn * e[0] + c * e[1]]), Nz

    def residual(a, qq):
        d, Nz = tangent(a, qq)
        src = -(d[0] * Nz)  # −(d × N), N = (0, Nz)
        r = np.empty(n + 1)
        r[0] = a[0]
        r[1:-1] = EI * (a[2:] - 2 * a[1:-1] + a[:-2]) / h**2 - src[1:-1]
        r[-1] = EI * 2 * (a[-2] - a[-1]) / h**2 - src[-1]  # ghost node: a'(ℓ) = 0
        return r

    a = np.zeros(n + 1)
    for qq in q * np.linspace(0, 1, steps + 1)[1:]:
        for _ in range(30):
            r = residual(a, qq)
            eps = 1e-7
            # the Jacobian is tridiagonal: three coloured finite-difference columns give it exactly
            Jt = np.zeros((3, n + 1))
            for c in range(3):
                da = np.zeros(n + 1)
                da[c::3] = eps
                col = (residual(a + da, qq) - residual(a - da, qq)) / (2 * eps)
                Jt[c] = col
            J = np.zeros((n + 1, n + 1))
            cols = np.arange(n + 1)
            for off in (-1, 0, 1):
                rows = cols + off
                ok = (rows >= 0) & (rows <= n)
                J[rows[ok], cols[ok]] = Jt[cols[ok] % 3, rows[ok]]
            da = np.linalg.solve(J, -r)
            a = a + da
            if np.max(np.abs(da)) < 1e-13:
                break
    d, _ = tangent(a, q)
    trap = lambda y: float(np.sum(0.5 * (y[1:] + y[:-1])) * h)
    return np.array([trap(d[0]), trap(d[1])])


def soft_hanging(n, dtype, quick):
    """P1-sized rod with E = 10 kPa hanging under its own weight (≈10 % stretch at the clamp):
    static tip against the extensible heavy elastica (error / ℓ)."""
    rod = soft_rod(n, dtype, E=1e4)
    scene = jb.Scene(rod, gravity=jnp.asarray([0.0, 0.0, -9.81], dtype))
    res = jb.solve_static(scene)
    r64 = soft_rod(n, jnp.float64, E=1e4)  # the reference always uses float64 parameters
    EA, kGA, EI, q = (float(r64.C[0, 0]), float(r64.C[0, 2]), float(r64.K[0, 1]), float(r64.rhoA[0]) * 9.81)
    ref = heavy_elastica_reference(float(r64.length), EA, kGA, EI, q)
    tip = np.asarray(res.tip, float)
    return float(np.hypot(tip[0] - ref[0], tip[2] - ref[1])) / float(rod.length)


CASES = [
    ("rollup_2_turns_static", "3D Cosserat", "solve_static", lambda d, q: rollup(40, d, False, q), (1e-2, 1e-2)),
    ("rollup_2_turns_dynamic", "3D Cosserat", "ExplicitLGVI+drag", lambda d, q: rollup(40, d, True, q), (2e-2, 2e-2)),
    ("spinning_free_rod", "3D Cosserat", "ExplicitLGVI", lambda d, q: spinning(10, d, q), (1e-9, 1e-4)),
    ("undamped_long_run", "3D Cosserat", "ExplicitLGVI", lambda d, q: long_run(8, d, q), (1e-3, 1e-2)),
    ("N_1000", "3D Cosserat", "ExplicitLGVI", lambda d, q: many_elements(1000, d, q), (1e-3, 1e-2)),
    ("stiff_wire_EAl2_EI_1.6e8", "3D Cosserat", "GeneralizedAlpha", lambda d, q: stiff_wire(20, d, q), (1e-2, 1e-2)),
    ("soft_rod_E10kPa_static", "3D Cosserat", "solve_static", lambda d, q: soft_hanging(20, d, q), (5e-3, 5e-3)),
    ("mesh_too_coarse", "3D Cosserat", "ExplicitLGVI", lambda d, q: coarse(2, d, q), "mesh too coarse"),
]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", default=str(Path(__file__).parent / "results" / "hard_cases.json"))
    ap.add_argument("--only", default="", help="comma-separated case names")
    a = ap.parse_args()
    only = set(filter(None, a.only.split(",")))
    recs = []
    for name, model, integ, fn, tols in CASES:
        if only and name not in only:
            continue
        for dtype in (jnp.float64, jnp.float32):
            if dtype == jnp.float32 and name in ("N_1000",) and a.quick:
                continue
            expect = tols if isinstance(tols, str) else None  # an error that must be raised
            tol = None if expect else tols[0 if dtype == jnp.float64 else 1]
            t0 = time.perf_counter()
            try:
                err = fn(dtype, a.quick)
                if expect:
                    outcome = f"not detected: expected an error containing {expect!r}"
                else:
                    outcome = "ok" if err <= tol else f"inaccurate (> {tol:g})"
            except Exception as e:  # the suite records every failure mode as its message
                err = float("nan")
                outcome = f"{type(e).__name__}: {str(e).splitlines()[0][:160]}"
                if expect and expect in str(e):
                    outcome = "ok (detected) " + outcome
                if not isinstance(e, (jb.SimulationError, ValueError, RuntimeError)):
                    traceback.print_exc()
            wall = time.perf_counter() - t0
            rec = dict(case=name, model=model, integrator=integ, dtype=jnp.dtype(dtype).name, outcome=outcome,
                       error=err, tolerance=tol, wall_s=wall)
            recs.append(rec)
            print(f"{name:26s} {rec['dtype']:8s} {integ:18s} {outcome[:70]:70s} err={err:.3e} {wall:7.1f} s", flush=True)
    out = Path(a.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(recs, indent=1))
    lines = ["| case | model | integrator | dtype | outcome | error | wall (s) |", "|---|---|---|---|---|---|---|"]
    for r in recs:
        lines.append(f"| {r['case']} | {r['model']} | {r['integrator']} | {r['dtype']} | {r['outcome']} | "
                     f"{r['error']:.2e} | {r['wall_s']:.1f} |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out} and {out.with_suffix('.md')}")


if __name__ == "__main__":
    main()
