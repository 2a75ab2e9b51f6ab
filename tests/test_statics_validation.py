"""Statics against classic benchmarks with independent references (numpy only).

* hard-magnetic elastica (Wang, Kim & Zhao 2020) to λ = μBℓ²/EI = 40 at field angles 30°…179.5°,
  by load continuation from zero field, against the elliptic-integral solution of
  θ'' = −λ sin(α − θ) (tanh-sinh quadrature) cross-checked by a bracketing RK4 shooting;
* the antiparallel field: the bent (post-buckled) branch found by ``branch="stable"``;
* arc-length continuation through the limit point of the deep clamped–hinged circular arch
  (DaDeppo & Schmidt 1975) against a numpy RK4 shooting of the Reissner arch;
* the Bathe–Bolourchi 45° bend under an out-of-plane tip load against the published tip positions;
* the static solution equals the long-time limit of damped generalized-α dynamics.

Rod sizes and scene structures are shared so that each compiles once.
"""

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import convergence_order as order
from helpers import field_scene, loads_scene, rk4, unit_rod

import jaxbeam as jb
from jaxbeam.statics import StaticSolveError, arclength_path, solve_static

L = 1.0


def make_rod(n, mu=1.0):
    return unit_rod(n, mu=mu, length=L)


# ------------------------------------------------------------------ magnetic elastica reference
def tanh_sinh(f, T, level=6):
    """∫_0^T f(t, T − t) dt by tanh-sinh quadrature (endpoint singularities allowed; the integrand
    gets both distances to the ends, computed without cancellation)."""
    h = 2.0**-level
    k = np.arange(-int(4 / h), int(4 / h) + 1)
    u = 0.5 * np.pi * np.sinh(k * h)
    w = 0.5 * np.pi * np.cosh(k * h) / np.cosh(u) ** 2
    da = T / (1 + np.exp(-2 * u))  # t
    db = T / (1 + np.exp(2 * u))  # T − t
    return 0.5 * T * h * np.sum(w * f(da, db))


def magnetic_elastica(lam, alpha):
    """Tip (x, y)/ℓ and tip angle of the inextensible cantilever θ'' = −λ sin(α − θ), θ(0) = 0,
    θ'(ℓ) = 0 on its monotone branch (θ' ≥ 0: the branch connected to zero field). With
    u = α − θ and k = sin(u_ℓ/2), the first integral θ'² = 4λ(sin²(u/2) − k²) and the substitution
    sin(u/2) = k cosh t give ds = dt / (√λ cos(u/2)) on t ∈ [0, arccosh(sin(α/2)/k)], so
    √λ = ∫ dt / cos(u/2) fixes k (bisection) and x + iy = ∫ e^{iθ} ds."""
    sa, ca = np.sin(alpha / 2), np.cos(alpha / 2)

    def integrand(k):
        T = np.arccosh(sa / k)
        # cos²(u/2) = 1 − k² cosh² t = cos²(α/2) + k² sinh(T − t) sinh(T + t)
        f = lambda da, db: 1 / np.sqrt(ca * ca + k * k * np.sinh(db) * np.sinh(2 * T - db))
        return T, f

    lo, hi = np.log(1e-200), np.log(sa)
    for _ in range(120):  # √λ(k) decreases with k
        mid = 0.5 * (lo + hi)
        T, f = integrand(np.exp(mid))
        lo, hi = (mid, hi) if tanh_sinh(f, T) > np.sqrt(lam) else (lo, mid)
    k = np.exp(0.5 * (lo + hi))
    T, f = integrand(k)
    th = lambda da: alpha - 2 * np.arcsin(np.minimum(k * np.cosh(da), 1.0))
    x = tanh_sinh(lambda da, db: np.cos(th(da)) * f(da, db), T) / np.sqrt(lam)
    y = tanh_sinh(lambda da, db: np.sin(th(da)) * f(da, db), T) / np.sqrt(lam)
    return np.array([x, y]), alpha - 2 * np.arcsin(k)


def magnetic_shooting(lam, alpha, steps=2000, rounds=7, grid=48):
    """The same problem by RK4 shooting on θ'(0), bracketing instead of Newton: on the monotone
    branch, a too small θ'(0) makes θ' vanish before the tip, a too large one keeps it positive
    through the tip. Vectorised over a grid of trial slopes, refined ``rounds`` times."""
    a, b = 0.0, np.sqrt(2 * lam * (1 - np.cos(alpha))) * (1 + 1e-12)
    h = L / steps

    def rhs(y):
        x, yy, th, m = y
        return np.array([np.cos(th), np.sin(th), m, -lam * np.sin(alpha - th)])

    for _ in range(rounds):
        m0 = np.linspace(a, b, grid)
        y = np.array([np.zeros(grid), np.zeros(grid), np.zeros(grid), m0])
        turned = np.zeros(grid, bool)
        y = rk4(rhs, y, h, steps, each=lambda y: np.logical_or(turned, y[3] <= 0, out=turned))
        i = int(np.argmax(~turned))  # first slope whose θ' stays positive
        a, b = m0[max(i - 1, 0)], m0[i]
    m0 = np.array([0.5 * (a + b)])
    y = rk4(rhs, np.array([np.zeros(1), np.zeros(1), np.zeros(1), m0]), h, steps)
    return y[:2, 0]


def test_magnetic_references_agree():
    """The two independent references (quadrature and bracketing shooting) agree at λ = 40."""
    for ang in (150.0, 179.5):
        a = np.deg2rad(ang)
        q, _ = magnetic_elastica(40.0, a)
        s = magnetic_shooting(40.0, a)
        assert np.linalg.norm(q - s) < 1e-8, (ang, q, s)


ANGLES = (30.0, 90.0, 150.0, 179.5)


@pytest.mark.slow
def test_magnetic_elastica_to_lambda_40():
    """Hard-magnetic cantilever (Wang, Kim & Zhao 2020), λ = μBℓ²/EI = 10 and 40 at field angles
    30°…179.5°, each by load continuation from zero field, against the inextensible elastica (a
    uniform field exerts no force, so the internal force vanishes and stretch/shear play no role).
    The equilibria are stable, within 5e-3ℓ at N = 16, and converge at second order.
    (An undamped Newton shooting continued in 20 load steps — the earlier reference — jumps to
    other equilibria above λ ≈ 16, e.g. with the tip turned by −300°: that, not the solver, was the
    λ = 40 discrepancy.)"""
    errs = {}
    for n in (16, 32):
        rod = make_rod(n)
        EI = float(rod.K[0, 2])
        for lam in (10.0, 40.0):
            for ang in ANGLES:
                a = np.deg2rad(ang)
                res = solve_static(field_scene(rod, np.array([np.cos(a), np.sin(a), 0.0]) * lam * EI / L**2))
                assert bool(res.converged) and float(res.stability) > 0, (n, lam, ang, res.stability)
                ref, th_tip = magnetic_elastica(lam, a)
                tip = np.asarray(res.tip)
                assert abs(tip[2]) < 1e-12
                errs[lam, ang, n] = np.linalg.norm(tip[:2] - ref) / L
    for lam in (10.0, 40.0):
        for ang in ANGLES:
            assert errs[lam, ang, 16] < 5e-3, errs
            assert 1.9 < order(errs[lam, ang, 16], errs[lam, ang, 32]) < 2.1, errs


def test_magnetic_arclength_matches_load_control():
    """Arc-length continuation (through the sharp turn of the nearly antiparallel case) reaches
    the same equilibrium as load control."""
    rod = make_rod(16)
    a = np.deg2rad(179.5)
    sc = field_scene(rod, np.array([np.cos(a), np.sin(a), 0.0]) * 40.0 * float(rod.K[0, 2]))
    r_load = solve_static(sc)
    r_arc = solve_static(sc, continuation="arclength")
    np.testing.assert_allclose(np.asarray(r_arc.tip), np.asarray(r_load.tip), atol=1e-9)
    assert int(r_arc.iterations) < int(r_load.iterations)


# ------------------------------------------------------------------ antiparallel field: bent branch
def test_antiparallel_field_bent_branch():
    """Exactly antiparallel field: continuation alone stays on the straight (unstable) state;
    ``branch="stable"`` leaves it along the critical mode and lands on the bent elastica
    θ'' = −λ sin θ. The rod bends more easily about z (EI_y = 2 EI_z), so the bent plane is x–y and
    the bent state is strictly stable."""
    errs = {}
    for n in (16, 32):
        base = make_rod(n)
        rod = base.with_(K=base.K.at[:, 1].multiply(2.0))
        EI = float(rod.K[0, 2])
        for lam in (3.0, 5.0):
            sc = field_scene(rod, (-lam * EI / L**2, 0.0, 0.0))
            plain = solve_static(sc)
            assert float(plain.stability) < 0 and np.allclose(np.asarray(plain.state.phi[:, 1:]), 0.0, atol=1e-12)
            res = solve_static(sc, branch="stable")
            assert bool(res.converged) and bool(res.switched), res
            assert float(res.stability) > 0, res.stability
            ref, _ = magnetic_elastica(lam, np.pi)
            tip = np.asarray(res.tip)
            assert abs(tip[2]) < 1e-10
            errs[lam, n] = np.hypot(tip[0] - ref[0], abs(tip[1]) - ref[1]) / L
            # the first buckling load, located during the continuation
            assert abs(float(res.critical_factor) * lam - np.pi**2 / 4) < 5e-3, res.critical_factor
        if n == 16:  # arc-length continuation switches to the same branch
            arc = solve_static(sc, branch="stable", continuation="arclength")
            assert bool(arc.switched) and abs(abs(float(arc.tip[1])) - abs(tip[1])) < 1e-9
    for lam in (3.0, 5.0):
        assert errs[lam, 16] < 2e-3, errs
        assert 1.9 < order(errs[lam, 16], errs[lam, 32]) < 2.1, errs


# ------------------------------------------------------------------ deep arch: limit point
ARCH_OPENING = np.deg2rad(215.0)
ARCH_EA = 1e5  # EA R²/EI (EI = R = 1)


def arch_shoot(p, steps=50):
    """Planar Reissner arch (R = EI = 1, EA, GA = EA/2.6), clamped at the left end, load P at the
    crown: RK4 from the clamp with the unknowns p = (n_x, n_y, m, P) (internal force and moment at
    the clamp, load). Returns the right end (x, y, m) and the crown height. Vectorised over p."""
    EA, GA = ARCH_EA, ARCH_EA / 2.6
    a0 = np.pi / 2 + ARCH_OPENING / 2
    p = np.atleast_2d(p)
    nx, ny0, m0, P = p.T
    Y = np.array([np.cos(a0) + 0 * nx, np.sin(a0) + 0 * nx, a0 - np.pi / 2 + 0 * nx, m0])
    h = ARCH_OPENING / 2 / steps

    def rhs(Y, ny):
        x, y, th, m = Y
        c, s = np.cos(th), np.sin(th)
        N, V = nx * c + ny * s, -nx * s + ny * c
        dx = (1 + N / EA) * c - V / GA * s
        dy = (1 + N / EA) * s + V / GA * c
        return np.array([dx, dy, -1.0 + m, -(dx * ny - dy * nx)])

    for half, ny in enumerate((ny0, ny0 + P)):  # the crown load makes n jump by (0, P)
        Y = rk4(lambda y: rhs(y, ny), Y, h, steps)
        if half == 0:
            crown = Y[1].copy()
    return Y[0], Y[1], Y[3], crown


def arch_limit_load():
    """Limit load of the arch by displacement control of the crown (P an unknown), steps refined
    by 4 when P stops growing, and a parabola through the last three points."""
    a1 = np.pi / 2 - ARCH_OPENING / 2
    xe, ye = np.cos(a1), np.sin(a1)

    def F(p, v):
        X, Y, M, C = arch_shoot(p)
        return np.stack([X - xe, Y - ye, M, C - (1 - v)], -1)

    def solve(v, p):
        for _ in range(25):
            r = F(p, v)[0]
            if np.max(np.abs(r)) < 1e-12:
                return p, True
            e = 1e-6 * np.maximum(1.0, np.abs(p))
            rr = F(np.concatenate([p[None] + np.diag(e), p[None] - np.diag(e)]), v)
            p = p + np.linalg.solve(((rr[:4] - rr[4:]) / (2 * e)[:, None]).T, -r)
        return p, False

    hist, dv = [(0.0, np.zeros(4))], 0.1
    while dv > 2e-4:
        v0, p0 = hist[-1]
        guess = p0 if len(hist) < 2 else p0 + (p0 - hist[-2][1]) * dv / (v0 - hist[-2][0])
        p, ok = solve(v0 + dv, guess)
        if ok and (len(hist) < 2 or p[3] >= p0[3]):
            hist.append((v0 + dv, p))
        else:
            if len(hist) > 2:
                hist.pop()
            dv /= 4
    vs = np.array([x[0] for x in hist[-3:]])
    c = np.polyfit(vs - vs[-1], [x[1][3] for x in hist[-3:]], 2)
    return float(np.polyval(c, -c[1] / (2 * c[0])))


def arch_scene(n, P_ref=10.0):
    """The 215° circular arch of radius 1: clamped left end, pinned right end, vertical load
    P_ref·λ at the crown node; in-plane EI = 1, out-of-plane EI and GJ = 100 (planar problem)."""
    a = np.pi / 2 + ARCH_OPENING / 2 - np.linspace(0, ARCH_OPENING, n + 1)
    phi = np.stack([np.cos(a), np.sin(a), 0 * a], -1)
    t, nrm = np.stack([np.sin(a), -np.cos(a), 0 * a], -1), np.stack([np.cos(a), np.sin(a), 0 * a], -1)
    frames = np.stack([t, nrm, np.broadcast_to([0.0, 0.0, 1.0], t.shape)], -1)
    rod = jb.Rod.from_rest_shape(phi, frames, EA=ARCH_EA, GA=ARCH_EA / 2.6, GJ=100.0, EI=100.0, EI_z=1.0,
                                 rhoA=1.0, rhoJ=1.0)
    f = np.zeros((n + 1, 3))
    f[n // 2, 1] = -P_ref / float(rod.node_weights()[n // 2])
    return jb.Scene(rod, left=jb.Clamped(), right=jb.Pinned(), loads=(jb.DistributedForce(jnp.asarray(f)),))


@pytest.mark.slow
def test_arclength_through_limit_point_of_deep_arch():
    """Pseudo-arc-length continuation follows the clamped–hinged 215° arch under a crown load
    through its limit point; the limit load (P R²/EI = 8.970 for EA R²/EI = 1e5 by shooting;
    DaDeppo & Schmidt 1975: 8.97, inextensible) is matched at second order in h, the load rate
    dλ/ds and the stability index change sign there, and load control past it fails."""
    P_ref = arch_limit_load()
    assert abs(P_ref - 8.97) < 5e-3  # the published (inextensible) value
    errs = []
    for n in (16, 32):
        path = arclength_path(arch_scene(n), max_points=60, first_step=0.1, max_step=0.1)
        lam = np.asarray(path.load_factor)
        k = int(np.argmax(lam))
        assert bool(path.valid[k + 3]) and not bool(path.failed)
        last = int(path.n_points) - 1
        assert last > k + 3 and lam[last] < lam[k] - 0.05, lam  # past the limit point the load falls
        rate, index = np.asarray(path.load_rate), np.asarray(path.index)
        assert rate[k - 2] > 0 > rate[k + 2] and index[k - 2] == 0 and index[k + 2] == 1
        errs.append(abs(10.0 * lam[k] - P_ref) / P_ref)
    assert errs[1] < 2e-2, errs
    assert 1.8 < order(*errs) < 2.2, errs
    # load control cannot go past the limit point: it stalls just below it
    with pytest.raises(StaticSolveError) as e:
        solve_static(arch_scene(16), load_factor=0.97, stability=False)
    assert "reached load factor 0.9" in str(e.value)


# ------------------------------------------------------------------ Bathe–Bolourchi 45° bend
def bend_rod(n):
    """45° arc of radius 100 in the x–y plane from the origin along +x, 1×1 square section,
    E = 1e7, ν = 0: EA = 1e7, kGA = 5/6·5e6, EI = 1e7/12, GJ = G(I_y + I_z) = 5e6/6 (the values of
    the BeamDyn/GXBeam versions of the benchmark)."""
    R0 = 100.0
    a = np.linspace(0, np.pi / 4, n + 1)
    phi = np.stack([R0 * np.sin(a), R0 * (1 - np.cos(a)), 0 * a], -1)
    c, s, z = np.cos(a), np.sin(a), 0 * a
    frames = np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, 1 + z], -1)], -2)
    return jb.Rod.from_rest_shape(phi, frames, EA=1e7, GA=5e6 * 5 / 6, GJ=5e6 / 6, EI=1e7 / 12, rhoA=1.0, rhoJ=1 / 6)


@pytest.mark.slow
def test_bathe_bolourchi_45_degree_bend():
    """Out-of-plane dead tip load 600 on the 45° bend: the tip position against Bathe & Bolourchi
    (1979) (47.2, 15.9, 53.4) and Simo & Vu-Quoc (1986) (47.23, 15.79, 53.37); second-order
    convergence in h (Richardson from N = 8, 16, 32)."""
    tips = {}
    for n in (8, 16, 32):
        res = solve_static(loads_scene(bend_rod(n), F=(0.0, 0.0, 600.0)), stability=False)
        assert bool(res.converged)
        tips[n] = np.asarray(res.tip)
    for ref in ((47.2, 15.9, 53.4), (47.23, 15.79, 53.37)):
        assert np.linalg.norm(tips[32] - np.array(ref)) < 0.25, (tips, ref)
    p = order(np.linalg.norm(tips[8] - tips[16]), np.linalg.norm(tips[16] - tips[32]))
    assert 1.8 < p < 2.3, (p, tips)


# ------------------------------------------------------------------ statics = limit of dynamics
def test_static_equals_long_time_limit_of_damped_dynamics():
    """A P3-like magnetic cantilever (N = 16, gravity, an oblique 22 mT field, drag 10× P3's so the
    first mode is critically damped) run from rest with generalized-α until it settles: the tip
    converges (exponentially) to the static solution, to round-off."""
    scene, c = jb.case_scene("P3", 16)
    ell = c["length_m"]
    scene = jb.Scene(scene.rod, gravity=scene.gravity, field=jb.UniformField(jnp.array([0.0, 0.01, 0.02])),
                     drag=jb.Drag(c=10 * c["drag_N_s_per_m2"]))
    st = solve_static(scene)
    assert bool(st.converged) and float(st.stability) > 0
    sol = jb.simulate(scene, jb.GeneralizedAlpha(5e-3, rho_inf=0.5), t1=1.0, ts=[0.25, 0.5, 1.0])
    err = np.linalg.norm(np.asarray(sol.tip) - np.asarray(st.tip), axis=-1) / ell
    assert err[0] > 1e3 * err[2] and err[1] > 10 * err[2], err  # still settling at 0.25 s, 0.5 s
    assert err[2] < 1e-9, err
    np.testing.assert_allclose(np.asarray(sol.states.R[-1]), np.asarray(st.state.R), atol=1e-8)
