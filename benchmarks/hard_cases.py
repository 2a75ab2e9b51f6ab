"""Hard-case suite: cases that break simulators, each run with the models/integrators that should
handle it, in float64 and float32, with the outcome ("ok", the error raised, or a flag the library
raised no error for), the error against a known answer, and compile and run time.

Cases: two-turn roll-up (static and dynamic), a free rod spinning at 10× its first frequency, 10⁶
undamped steps (10⁵ with ``--quick``), N = 1000, a stiff wire (EAℓ²/EI = 1.6·10⁸, generalized-α),
a soft E = 10 kPa rod hanging under its own weight, Euler buckling (onset from the stability sign,
post-buckled shape against the Reissner elastica), snap-through of a magnetised strip under a
turning field (fold from a static sweep, jump in a damped generalized-α run, both against the
shooting fold), and a mesh too coarse for its curvature (must be detected).

    python benchmarks/hard_cases.py [--quick] [--json PATH] [--only NAME,NAME]

Writes ``benchmarks/results/hard_cases.json`` (or PATH; each record with a ``detail`` dict) and a
Markdown table beside it (``hard_cases.md``). ``--quick`` runs float32 only on the cases of the
float32 table of the manual's performance page."""

import argparse
import json
import time
import traceback
from pathlib import Path

import jax
import jax.monitoring

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxbeam as jb  # noqa: E402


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
    sol = jb.simulate(scene, jb.ExplicitLGVI(dt=dt), t1=steps * dt, save_every=steps // 200, checkpoint=jb.checkpointing.NoCheckpoint())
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



# --------------------------------------------------------------------------- buckling
class Flagged(RuntimeError):
    """A run that finished without raising but whose result the library flags as wrong
    (e.g. ``StaticResult.stability < 0``: the equilibrium reached is unstable)."""


def column(n, dtype):
    """Clamped–free soft column (ℓ = 5 cm, r = 1 mm, ℓ/r = 50, E = 5 MPa, ν = 0.5, k = 1)."""
    return soft_rod(n, dtype)


def reissner_critical_load(EI, EA, kGA, L):
    """Exact critical dead load of the clamped–free extensible, shearable (Reissner) column:
    linearising EI θ″ = −P[(1 − P/EA)θ + (P/kGA)θ] about the compressed straight state gives
    P(1 + P/kGA − P/EA) = π²EI/(4ℓ²) (Euler's value when EA, kGA → ∞)."""
    Pe = np.pi**2 * EI / (4 * L**2)
    a = 1.0 / kGA - 1.0 / EA
    return Pe if a == 0 else (-1 + np.sqrt(1 + 4 * a * Pe)) / (2 * a)


def buckling_onset(n, dtype, quick):
    """Clamped–free column under a dead compressive tip load P: the straight state's stability
    (StaticResult.stability) changes sign at the critical load; ``static_sweep`` over
    P/P_E ∈ [0.97, 1.01] with the crossing interpolated linearly. Error: |P_cr/P_ref − 1| against
    the exact Reissner value (P_E(1 − 7.4e-4 + 2.5e-4) here: shear lowers, stretch raises it);
    the remaining O(h²) difference is the mesh error."""
    rod = column(n, dtype)
    r64 = column(n, jnp.float64)
    EI, EA, kGA, L = (float(x) for x in (r64.K[0, 1], r64.C[0, 0], r64.C[0, 1], r64.length))
    Pe = np.pi**2 * EI / (4 * L**2)
    scene = jb.Scene(rod, loads=(jb.EndForce(jnp.asarray([-Pe, 0.0, 0.0], dtype)),))
    lf = np.linspace(0.97, 1.01, 9)
    res = jb.static_sweep(scene, load_factors=lf)
    st = np.asarray(res.stability, float)
    if not (st[0] > 0 > st[-1]):
        raise Flagged(f"stability did not change sign over P/P_E ∈ [{lf[0]}, {lf[-1]}] "
                      f"({st[0]:.3g} … {st[-1]:.3g}). "
                      "Remedy: widen the load range or refine the mesh")
    i = int(np.nonzero(st < 0)[0][0])
    p = lf[i - 1] + (lf[i] - lf[i - 1]) * st[i - 1] / (st[i - 1] - st[i])
    Pref = reissner_critical_load(EI, EA, kGA, L)
    detail = dict(P_cr_over_P_euler=p, P_ref_over_P_euler=Pref / Pe, error_vs_euler=abs(p - 1),
                  straight=float(np.max(np.abs(np.asarray(res.state.phi[..., 1:], float)))))
    return abs(p * Pe / Pref - 1), detail


def reissner_column_tip(L, EA, kGA, EI, F, steps=400, scan=160):
    """Planar extensible, shearable cantilever (clamped at s = 0 along +x) under a dead tip force
    F = (F_x, F_y), by RK4 shooting on the root moment m(0) (numpy, independent of jaxbeam): the
    internal force is F everywhere, θ′ = m/EI, m′ = −(r′ × F), r′ = (1 + N/EA) d₁ + (V/kGA) d₂.
    The root m(0) of m(ℓ) = 0 on the natural post-buckled branch (deflection along F_y) is the
    largest sign change on (0, 1.2|F|ℓ], refined by bisection. Returns the tip (x, y)."""
    F = np.asarray(F, float)

    def shoot(m0):
        def rhs(y):
            c, s = np.cos(y[2]), np.sin(y[2])
            N, V = F[0] * c + F[1] * s, -F[0] * s + F[1] * c
            e1, e2 = 1 + N / EA, V / kGA
            dx, dy = e1 * c - e2 * s, e1 * s + e2 * c
            return np.array([dx, dy, y[3] / EI, -(dx * F[1] - dy * F[0])])

        y, h = np.array([0.0, 0.0, 0.0, m0]), L / steps
        for _ in range(steps):
            k1 = rhs(y)
            k2 = rhs(y + h / 2 * k1)
            k3 = rhs(y + h / 2 * k2)
            k4 = rhs(y + h * k3)
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return y

    ms = np.linspace(0, 1.2 * np.abs(F).max() * L, scan + 1)[1:]
    rs = np.array([shoot(m)[3] for m in ms])
    i = np.nonzero(np.sign(rs[1:]) != np.sign(rs[:-1]))[0][-1]
    a, b, ra = ms[i], ms[i + 1], rs[i]
    for _ in range(60):
        c = 0.5 * (a + b)
        rc = shoot(c)[3]
        a, b, ra = (c, b, rc) if np.sign(rc) == np.sign(ra) else (a, c, ra)
    return shoot(0.5 * (a + b))[:2]


def postbuckled(n, dtype, quick):
    """The column at P = 1.5 P_E with a lateral imperfection 10⁻³P at the tip, by load continuation
    from rest: tip against the planar Reissner elastica with the same loads (error / ℓ). An
    equilibrium reported unstable (stability < 0) is flagged, not counted as a solution."""
    rod = column(n, dtype)
    r64 = column(n, jnp.float64)
    EI, EA, kGA, L = (float(x) for x in (r64.K[0, 1], r64.C[0, 0], r64.C[0, 1], r64.length))
    Pe = np.pi**2 * EI / (4 * L**2)
    F = np.array([-1.5 * Pe, 0.0, 1.5e-3 * Pe])
    res = jb.solve_static(jb.Scene(rod, loads=(jb.EndForce(jnp.asarray(F, dtype)),)))
    stab = float(res.stability)
    if stab < 0:
        raise Flagged(f"solve_static converged (residual {float(res.residual):.2g}) to an UNSTABLE equilibrium "
                      f"(stability = {stab:.3g} < 0, tip z = {float(res.tip[2]) / L:.3g}·ℓ: the near-straight "
                      "branch). Remedy: float64, or continue with a larger imperfection/init= on the buckled branch")
    ref = reissner_column_tip(L, EA, kGA, EI, F[[0, 2]])
    tip = np.asarray(res.tip, float)
    detail = dict(tip=tip.tolist(), reference=ref.tolist(), stability=stab, newton_iterations=int(res.iterations),
                  load_steps=int(res.steps))
    return float(np.hypot(tip[0] - ref[0], tip[2] - ref[1])) / L, detail


# --------------------------------------------------------------------------- snap-through
SNAP_LAMBDA = 5.0  # μBℓ²/EI: bistable beyond an antiparallel field for μBℓ²/EI > π²/4
_SNAP_CACHE = {}  # fold ψ_f found by the static case, per dtype (reported by the dynamic case)


def magnetic_strip(n, dtype):
    """Clamped–free magnetised strip (ℓ = 5 cm, 4 mm × 1 mm, E = 5 MPa, M = 100 kA/m along the
    axis), bending in the x–z plane about its soft axis (EI_z/EI_y = 16 keeps it in plane: a
    round rod is unstable out of plane as soon as the field turns past antiparallel, ψ > π)."""
    w, t = 4e-3, 1e-3
    return jb.Rod.straight(0.05, n, jb.RectangularSection(w, t), jb.Material(E=5e6, nu=0.5, rho=2000.0),
                           mu=1e5 * w * t, dtype=dtype)


def magnetic_fold_reference(lam, m=400):
    """Fold of the hard-magnetic elastica under a field turned by ψ from the rod's axis (numpy,
    inextensible: a uniform field exerts no force, so the internal force is zero and stretch and
    shear play no role). With u = θ − ψ the tangent's lag behind the field, u″ = Λ sin u on
    s ∈ [0, 1], u′(1) = 0; shooting from the tip u(1) = a gives ψ(a) = −u(0; a) and the fold is
    ψ_f = max ψ(a) (golden-section search on a). Returns ψ_f and the tip lag a_f."""
    def psi(a):
        a = np.atleast_1d(np.asarray(a, float))
        y, h = np.stack([a, 0 * a]), -1.0 / m
        f = lambda y: np.stack([y[1], lam * np.sin(y[0])])
        for _ in range(m):
            k1 = f(y)
            k2 = f(y + h / 2 * k1)
            k3 = f(y + h / 2 * k2)
            k4 = f(y + h * k3)
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return -y[0]

    grid = np.linspace(-np.pi + 1e-3, -1e-3, 200)
    i = int(np.argmax(psi(grid)))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    g = (np.sqrt(5) - 1) / 2
    for _ in range(60):
        c, d = hi - g * (hi - lo), lo + g * (hi - lo)
        if psi(c)[0] > psi(d)[0]:
            hi = d
        else:
            lo = c
    a = 0.5 * (lo + hi)
    return float(psi(a)[0]), float(a)


def snap_field(B, psi, dtype):
    """Uniform field of magnitude ``B`` at angle ψ from the rod's axis in the x–z plane."""
    return (B * jnp.stack([jnp.cos(psi), 0 * psi, jnp.sin(psi)])).astype(dtype)


def snap_magnitude(rod):
    """B = Λ·EI/(μℓ²) (T), Λ = SNAP_LAMBDA."""
    EI, mu, L = float(rod.K[0, 1]), float(rod.mu[0, 0]), float(rod.length)
    return SNAP_LAMBDA * EI / (mu * L**2)


def tip_angle(R):
    """Angle of the tip tangent in the x–z plane (rad, unwrapped along a leading axis)."""
    R = np.asarray(R, float)
    return np.unwrap(np.arctan2(R[..., 2, 0], R[..., 0, 0]))


def snap_fold_static(n, dtype, quick):
    """Field of fixed magnitude (μBℓ²/EI = 5) turned from the rod's axis to past antiparallel:
    quasi-static sweep (warm-started ``static_sweep``) following the wound-up branch. Its
    stability falls like √(ψ_f − ψ) and the branch ends at the fold ψ_f, where the rod must
    snap; ψ_f from a linear fit of stability² on the last three stable points. Error:
    |ψ_f − ψ_f(shooting)| in rad (shooting: 3.7027 rad = π + 0.561)."""
    rod = magnetic_strip(n, dtype)
    psis = np.concatenate([np.linspace(0.0, 3.0, 4), np.linspace(3.3, 3.6, 4), np.linspace(3.625, 3.775, 7)])
    B = snap_magnitude(rod)
    scenes = jax.vmap(lambda p: jb.Scene(rod, field=jb.UniformField(snap_field(B, p, dtype))))(jnp.asarray(psis, dtype))
    res = jb.static_sweep(scenes, throw=False)
    conv, st = np.asarray(res.converged), np.asarray(res.stability, float)
    ta = tip_angle(res.state.R[:, -1])
    on = np.ones(psis.size, bool)  # on the wound-up branch: converged, stable, no jump of the tip
    for k in range(1, psis.size):
        # a jump to the other branch moves the tip by ≈ 3.3 rad
        on[k] = on[k - 1] and conv[k] and st[k] > 0 and abs(ta[k] - ta[k - 1]) < 1.0
    last = int(np.nonzero(on)[0][-1])
    if 2 <= last < psis.size - 1 and st[last] > 0.2 * st[: last + 1].max():
        why = ("did not converge" if not conv[last + 1] else "is unstable" if st[last + 1] <= 0
               else "jumped to another branch")
        raise Flagged(f"static_sweep lost the branch at ψ = {psis[last + 1]:.3f} (the solve {why}) while it was "
                      f"still clearly stable at ψ = {psis[last]:.3f} (stability {st[last]:.3g}): not a fold. "
                      "Remedy: float64, or a looser tol / finer ψ steps")
    if last == psis.size - 1 or last < 2:
        raise Flagged(f"the sweep did not end at a fold within ψ ≤ {psis[-1]:.3f} "
                      f"(last stable point {psis[last]:.3f}). Remedy: extend or refine the ψ grid")
    k = slice(last - 2, last + 1)
    slope, icpt = np.polyfit(psis[k], st[k] ** 2, 1)
    psi_f = -icpt / slope
    ref, lag = magnetic_fold_reference(SNAP_LAMBDA)
    _SNAP_CACHE[jnp.dtype(dtype).name] = psi_f
    detail = dict(psi_fold=psi_f, psi_fold_reference=ref, last_stable_psi=float(psis[last]),
                  stability_at_last=float(st[last]), tip_angle_at_last=float(ta[last]),
                  reference_tip_angle_at_fold=ref + lag)
    return abs(psi_f - ref), detail


def snap_dynamic(n, dtype, quick):
    """Dynamic snap-through: the field (μBℓ²/EI = 5) turns at 2 rad/s to ψ = 3 rad, then at
    0.2 rad/s to 4 rad; GeneralizedAlpha (Δt = 2.5 ms, ρ∞ = 0.8) with drag (≈ 30 % of critical
    on mode 1). The tip angle jumps by ≈ 3.3 rad to the other branch; ψ at the peak snap speed
    is compared with the fold (shooting). Error: ψ_jump − ψ_f in rad, the dynamic delay of a
    slow passage through a fold (≥ 0; shrinks like rate^(2/3)). float32 needs rtol = 1e-4,
    atol = 1e-6 (the default 1e-10 does not converge at step 2)."""
    rod = magnetic_strip(n, dtype)
    r1, p1, r2, p2 = 2.0, 3.0, 0.2, 4.0
    t1 = p1 / r1
    psi = lambda t: jnp.where(t < t1, r1 * t, p1 + r2 * (t - t1))
    B = snap_magnitude(rod)
    field = jb.FunctionField(lambda x, t: snap_field(B, psi(t), dtype))
    scene = jb.Scene(rod, field=field, drag=jb.Drag(c=0.1))
    dt = 2.5e-3
    steps = int(round((t1 + (p2 - p1) / r2) / dt / 4)) * 4
    rtol, atol = (1e-10, 1e-12) if dtype == jnp.float64 else (1e-4, 1e-6)  # default fails in float32
    sol = jb.simulate(scene, jb.GeneralizedAlpha(dt, rho_inf=0.8, rtol=rtol, atol=atol), t1=steps * dt,
                      save_every=4, checkpoint=jb.checkpointing.NoCheckpoint())
    ts = np.asarray(sol.ts, float)
    ta = tip_angle(sol.states.R[:, -1])
    rate = np.gradient(ta, ts)
    i = int(np.argmin(rate))
    jump = float(ta[-1] - ta[:i].max())
    if jump > -2.0:
        raise Flagged(f"no snap-through: the tip angle changed by {jump:.3g} rad only. Remedy: turn the field "
                      "further past the fold, or check the out-of-plane stability of the section")
    psi_jump = float(psi(ts[i]))
    ref, _ = magnetic_fold_reference(SNAP_LAMBDA)
    detail = dict(psi_jump=psi_jump, psi_fold_reference=ref, psi_fold_static=_SNAP_CACHE.get(jnp.dtype(dtype).name),
                  tip_angle_jump=jump, peak_snap_rate=float(rate[i]),
                  max_newton_iterations=int(np.max(np.asarray(sol.iterations))))
    return psi_jump - ref, detail


# name, model, integrator, known answer, fn(dtype, quick), tolerance (float64, float32) or the text
# of the error that must be raised
CASES = [
    ("rollup_2_turns_static", "3D Cosserat", "solve_static", "circle r = ℓ/4π: tip at the clamp",
     lambda d, q: rollup(40, d, False, q), (1e-2, 1e-2)),
    ("rollup_2_turns_dynamic", "3D Cosserat", "ExplicitLGVI+drag", "circle r = ℓ/4π: tip at the clamp",
     lambda d, q: rollup(40, d, True, q), (2e-2, 2e-2)),
    ("spinning_free_rod", "3D Cosserat", "ExplicitLGVI", "angular momentum conserved",
     lambda d, q: spinning(10, d, q), (1e-9, 1e-4)),
    ("undamped_long_run", "3D Cosserat", "ExplicitLGVI", "energy conserved (10⁶ steps; 10⁵ quick)",
     lambda d, q: long_run(8, d, q), (1e-3, 1e-2)),
    ("N_1000", "3D Cosserat", "ExplicitLGVI", "tip vs N = 500",
     lambda d, q: many_elements(1000, d, q), (1e-3, 1e-2)),
    ("stiff_wire_EAl2_EI_1.6e8", "3D Cosserat", "GeneralizedAlpha", "tip vs Δt/4",
     lambda d, q: stiff_wire(20, d, q), (1e-2, 1e-2)),
    ("soft_rod_E10kPa_static", "3D Cosserat", "solve_static", "extensible heavy elastica (FD, numpy)",
     lambda d, q: soft_hanging(20, d, q), (5e-3, 5e-3)),
    ("euler_buckling_onset", "3D Cosserat", "static_sweep (stability)", "P(1+P/kGA−P/EA) = π²EI/4ℓ²",
     lambda d, q: buckling_onset(40, d, q), (1e-3, 1e-2)),
    ("euler_postbuckled_1.5Pcr", "3D Cosserat", "solve_static", "Reissner elastica (shooting, numpy)",
     lambda d, q: postbuckled(40, d, q), (2e-3, 2e-3)),
    ("snap_through_fold_static", "3D Cosserat", "static_sweep (stability)", "fold ψ_f, magnetic elastica (shooting)",
     lambda d, q: snap_fold_static(20, d, q), (1e-2, 5e-2)),
    ("snap_through_ramped_field", "3D Cosserat", "GeneralizedAlpha+drag", "jump at ψ_f (shooting); error = delay",
     lambda d, q: snap_dynamic(20, d, q), (0.15, 0.15)),
    ("mesh_too_coarse", "3D Cosserat", "ExplicitLGVI", "must be detected",
     lambda d, q: coarse(2, d, q), "mesh too coarse"),
]


# --quick (< 5 min on 2 cores, where compilation dominates): float32 only for the cases of the manual's
# float32 table; the full run does float32 on every case
QUICK_FLOAT64_ONLY = {"N_1000", "stiff_wire_EAl2_EI_1.6e8", "soft_rod_E10kPa_static", "euler_buckling_onset",
                      "euler_postbuckled_1.5Pcr", "snap_through_fold_static", "snap_through_ramped_field",
                      "mesh_too_coarse"}


class _CompileClock:
    """Time spent tracing, lowering and compiling (jax.monitoring time spans, nested spans merged)."""

    EVENTS = ("/jax/core/compile/jaxpr_trace_duration", "/jax/core/compile/jaxpr_to_mlir_module_duration",
              "/jax/core/compile/backend_compile_duration")

    def __init__(self):
        self.spans = []
        jax.monitoring.register_event_time_span_listener(self._on)

    def _on(self, event, start, end, **kw):
        if event in self.EVENTS:
            self.spans.append((start, end))

    def seconds_since(self, t0):
        sp = sorted((max(a, t0), b) for a, b in self.spans if b > t0)
        total, cur_a, cur_b = 0.0, None, None
        for a, b in sp:
            if cur_b is None or a > cur_b:
                total += 0.0 if cur_b is None else cur_b - cur_a
                cur_a, cur_b = a, b
            else:
                cur_b = max(cur_b, b)
        return total + (0.0 if cur_b is None else cur_b - cur_a)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", default=str(Path(__file__).parent / "results" / "hard_cases.json"))
    ap.add_argument("--only", default="", help="comma-separated case names")
    a = ap.parse_args()
    only = set(filter(None, a.only.split(",")))
    clock = _CompileClock()
    recs = []
    for name, model, integ, known, fn, tols in CASES:
        if only and name not in only:
            continue
        for dtype in (jnp.float64, jnp.float32):
            if dtype == jnp.float32 and name in QUICK_FLOAT64_ONLY and a.quick:
                continue
            expect = tols if isinstance(tols, str) else None  # an error that must be raised
            tol = None if expect else tols[0 if dtype == jnp.float64 else 1]
            detail = {}
            t0, w0 = time.time(), time.perf_counter()
            try:
                out = fn(dtype, a.quick)
                err, detail = out if isinstance(out, tuple) else (out, {})
                if expect:
                    outcome = f"not detected: expected an error containing {expect!r}"
                else:
                    outcome = "ok" if 0 <= err <= tol else f"inaccurate (outside [0, {tol:g}])"
            except Exception as e:  # the suite records every failure mode as its message
                err = float("nan")
                outcome = f"{type(e).__name__}: {str(e).splitlines()[0][:220]}"
                if expect and expect in str(e):
                    outcome = "ok (detected) " + outcome
                if not isinstance(e, (jb.SimulationError, ValueError, RuntimeError)):
                    traceback.print_exc()
            wall = time.perf_counter() - w0
            comp = min(clock.seconds_since(t0), wall)
            rec = dict(case=name, model=model, integrator=integ, dtype=jnp.dtype(dtype).name, known_answer=known,
                       outcome=outcome, error=err, tolerance=tol, wall_s=wall, compile_s=comp, run_s=wall - comp,
                       quick=a.quick, detail=detail)
            recs.append(rec)
            print(f"{name:26s} {rec['dtype']:8s} {integ:24s} {outcome[:70]:70s} err={err:.3e} "
                  f"{wall:7.1f} s (compile {comp:5.1f} s)", flush=True)
    out = Path(a.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(recs, indent=1, default=float))
    lines = [f"Hard-case suite ({'--quick' if a.quick else 'full'}): `python benchmarks/hard_cases.py"
             f"{' --quick' if a.quick else ''}`. Error units: see each case's docstring (ℓ-normalised tip "
             "errors, relative momentum/energy/load errors, radians for the snap-through); compile = "
             "tracing + XLA compilation (jax.monitoring), run = wall − compile.", "",
             "| case | model | integrator | dtype | known answer | outcome | error | compile (s) | run (s) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in recs:
        lines.append(f"| {r['case']} | {r['model']} | {r['integrator']} | {r['dtype']} | {r['known_answer']} | "
                     f"{r['outcome']} | {r['error']:.2e} | {r['compile_s']:.1f} | {r['run_s']:.1f} |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out} and {out.with_suffix('.md')}")


if __name__ == "__main__":
    main()
