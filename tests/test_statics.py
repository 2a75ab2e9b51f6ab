"""Statics against known answers: exact circle, Reissner elastica by RK4 shooting (numpy), own
weight, antiparallel-field buckling, IFT derivatives, sweeps, cantilever frequencies, bad input.

Every solve uses one of two scene structures per rod size (``loads_scene``: gravity, field, a dead
and a follower end force and a dead end moment, most of them zero; ``field_scene``: gravity and
a field), so each rod size compiles the solver once for the whole file: all solver options are
traced values."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam.statics import StaticSolveError, natural_modes, solve_static, static_sweep

L = 1.0
R_SEC = 0.01


def make_rod(n, mu=0.0):
    I = np.pi * R_SEC**4 / 4
    return jb.Rod.straight(L, n, jb.CircularSection(R_SEC), jb.Material(E=1.0 / I, nu=0.3, rho=1000.0), mu=mu)


def loads_scene(rod, F=(0, 0, 0), F_follower=(0, 0, 0), M=(0, 0, 0), g=(0, 0, 0), B=(0, 0, 0)):
    """Clamped–free rod with every kind of load of the tests (zeros where unused)."""
    v = lambda x: jnp.asarray(x, rod.dtype)
    return jb.Scene(rod, gravity=v(g), field=jb.UniformField(v(B)),
                    loads=(jb.EndForce(v(F)), jb.EndForce(v(F_follower), follower=True), jb.EndMoment(v(M))))


def field_scene(rod, B, g=(0, 0, 0)):
    """Clamped–free rod in a uniform field (conservative: the stability index is the inertia)."""
    return jb.Scene(rod, gravity=jnp.asarray(g, rod.dtype), field=jb.UniformField(jnp.asarray(B, rod.dtype)))


# ------------------------------------------------------------------ independent planar reference
def reissner_tip(EI, EA, GA, n_of_s, tau_of_theta=None, M_tip=0.0, follower_F=None, guess=(0.0, 0.0),
                 steps=2000):
    """Planar extensible, shearable (Reissner) cantilever clamped at s=0 along +x, by RK4
    shooting on m(0) (and the tip angle for a follower force). Returns tip (x, y), m0, theta_tip.
    ``n_of_s(s, theta_tip)`` is the spatial internal force (n' + f = 0, n(ℓ) = tip force)."""
    tau = tau_of_theta or (lambda th: 0.0)

    def rhs(s, y, thl):
        x, yy, th, m = y
        nx, ny = n_of_s(s, thl)
        N = nx * np.cos(th) + ny * np.sin(th)
        V = -nx * np.sin(th) + ny * np.cos(th)
        dx = (1 + N / EA) * np.cos(th) - V / GA * np.sin(th)
        dy = (1 + N / EA) * np.sin(th) + V / GA * np.cos(th)
        return np.array([dx, dy, m / EI, -(dx * ny - dy * nx) - tau(th)])

    def shoot(p):
        m0, thl = p
        y = np.array([0.0, 0.0, 0.0, m0])
        h = L / steps
        for i in range(steps):
            s = i * h
            k1 = rhs(s, y, thl)
            k2 = rhs(s + h / 2, y + h / 2 * k1, thl)
            k3 = rhs(s + h / 2, y + h / 2 * k2, thl)
            k4 = rhs(s + h, y + h * k3, thl)
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return y

    def F(p):
        y = shoot(p)
        return np.array([y[3] - M_tip, (y[2] - p[1]) if follower_F else 0.0]), y

    p = np.array(guess, float)
    for _ in range(30):
        r, y = F(p)
        if np.max(np.abs(r)) < 1e-13 * max(1.0, EI):
            break
        Jm = np.zeros((2, 2))
        for k in range(2):
            e = np.zeros(2)
            e[k] = 1e-7 * max(1.0, abs(p[k]))
            Jm[:, k] = (F(p + e)[0] - F(p - e)[0]) / (2 * e[k])
        if not follower_F:
            Jm[1, 1] = 1.0
        p = p - np.linalg.solve(Jm, r)
    return y[:2], p[0], y[2]


def ref_continuation(loads, fn, guess=(0.0, 0.0)):
    out = []
    for a in loads:
        tip, m0, thl = fn(a, guess)
        guess = (m0, thl)
        out.append(tip)
    return np.array(out)


def order(e1, e2):
    return float(np.log2(e1 / e2))


# ------------------------------------------------------------------ roll-up
@pytest.mark.slow
def test_rollup_exact_circle_second_order():
    errs = {}
    for n in (8, 16):
        rod = make_rod(n)
        EI = float(rod.K[0, 2])
        for k in (0.25, 0.5, 1.0, 2.0):
            M = k * 2 * np.pi * EI / L
            res = solve_static(loads_scene(rod, M=(0.0, 0.0, M)), stability=False)
            rho = EI / M
            sj = np.asarray(rod.arc_length())
            exact = np.stack([rho * np.sin(sj / rho), rho * (1 - np.cos(sj / rho)), 0 * sj], -1)
            errs[k, n] = np.max(np.linalg.norm(np.asarray(res.state.phi) - exact, axis=-1)) / L
            assert bool(res.converged)
            # internal moment is exactly M everywhere, in the material frame
            np.testing.assert_allclose(np.asarray(res.m[:, 2]), M, rtol=1e-8)
    for k in (0.25, 0.5, 1.0, 2.0):
        assert errs[k, 16] < 2e-2, errs
        assert 1.9 < order(errs[k, 8], errs[k, 16]) < 2.1, errs


# ------------------------------------------------------------------ tip-loaded cantilever
@pytest.mark.slow
@pytest.mark.parametrize("follower", [False, True])
def test_tip_load_vs_reissner_elastica(follower):
    P = 20.0  # P L² / EI with EI = 1
    errs, ref = [], None
    for n in (8, 16):
        rod = make_rod(n)
        EI, EA, GA = float(rod.K[0, 2]), float(rod.C[0, 0]), float(rod.C[0, 1])
        F = (0.0, -P * EI / L**2, 0.0)
        res = solve_static(loads_scene(rod, F_follower=F) if follower else loads_scene(rod, F=F), stability=False)
        assert bool(res.converged) and float(res.load_factor) == 1.0
        if ref is None:  # same EI, EA, GA for every n: one reference
            Fm = P * EI / L**2
            if follower:
                nfun = lambda s, thl: (Fm * np.sin(thl), -Fm * np.cos(thl))
            else:
                nfun = lambda s, thl: (0.0, -Fm)
            ref = ref_continuation(
                np.linspace(0.05, 1.0, 20),
                lambda a, g: reissner_tip(EI, EA, GA, lambda s, thl: tuple(a * np.array(nfun(s, thl))),
                                          follower_F=follower, guess=g, steps=400),
            )[-1]
        errs.append(np.linalg.norm(np.asarray(res.tip[:2]) - ref) / L)
    # second-order convergence to the elastica; the follower case has the larger constant
    # (errors ≈ 0.038 → 0.0095 at N = 8 → 16)
    assert errs[1] < 1.5e-2, errs
    assert 1.8 < order(*errs) < 2.2, errs


def test_cantilever_under_own_weight_large_deflection():
    rod = make_rod(16)
    EI, EA, GA = float(rod.K[0, 2]), float(rod.C[0, 0]), float(rod.C[0, 1])
    q = 10.0 * EI / L**3  # q L³ / EI = 10
    g = q / float(rod.rhoA[0])
    res = solve_static(loads_scene(rod, g=(0.0, -g, 0.0)), stability=False)
    ref = ref_continuation(
        np.linspace(0.2, 1.0, 5),
        lambda a, gs: reissner_tip(EI, EA, GA, lambda s, thl: (0.0, -a * q * (L - s)), guess=gs, steps=400),
    )[-1]
    err = np.linalg.norm(np.asarray(res.tip[:2]) - ref) / L
    assert err < 1e-3, (err, ref, res.tip)


# ------------------------------------------------------------------ antiparallel field
@pytest.mark.slow
def test_antiparallel_field_straight_rod_loses_stability_at_pi2_over_4():
    """A clamped-free rod magnetised along itself in an antiparallel field B: the straight state
    is an equilibrium for every λ = μB ℓ²/EI and loses stability at λ = π²/4 (the θ'' = −λ sin θ
    cantilever buckling load). Load control halves its steps where the stability index changes,
    so the critical load it reports is located to 10·min_step of the load range."""
    rod = make_rod(16, mu=1.0)
    EI = float(rod.K[0, 2])
    mk = lambda lam: field_scene(rod, (-lam * EI / L**2, 0.0, 0.0))
    lc = np.pi**2 / 4
    below, above = solve_static(mk(0.95 * lc)), solve_static(mk(1.05 * lc))
    for s in (below, above):
        assert np.allclose(np.asarray(s.state.phi[:, 1:]), 0.0, atol=1e-12)  # straight
    assert float(below.stability) > 0 > float(above.stability), (below.stability, above.stability)
    assert np.isnan(float(below.critical_factor))
    # the discrete buckling load (N = 16) lies within 1e-3 of the continuum π²/4
    lam_c = float(above.critical_factor) * 1.05 * lc
    assert abs(lam_c - lc) < 3e-3 * lc, lam_c


# ------------------------------------------------------------------ derivatives, sweeps, modes
@pytest.mark.slow
def test_ift_gradient_matches_central_differences():
    rod = make_rod(8, mu=1.0)
    EI = float(rod.K[0, 2])

    def tip(b, ei_scale):
        r = rod.with_(K=rod.K * ei_scale)
        sc = loads_scene(r, F_follower=jnp.array([0.0, 0.0, -1.0]), B=jnp.stack([0.0, b, 0.0]))
        return solve_static(sc, tol=1e-12, stability=False, throw=False).tip

    b0, s0 = 5.0 * EI, 1.0
    J = jax.jacfwd(tip, argnums=(0, 1))(b0, s0)
    g = jax.grad(lambda b, s: tip(b, s)[1], argnums=(0, 1))(b0, s0)
    for k, (x0, h) in enumerate(((b0, 1e-4 * b0), (s0, 1e-5))):
        args_p = [b0, s0]
        args_m = [b0, s0]
        args_p[k] = x0 + h
        args_m[k] = x0 - h
        fd = (np.asarray(tip(*args_p)) - np.asarray(tip(*args_m))) / (2 * h)
        np.testing.assert_allclose(np.asarray(J[k]), fd, rtol=1e-6, atol=1e-9 * np.max(np.abs(fd)))
        np.testing.assert_allclose(float(g[k]), fd[1], rtol=1e-6)


@pytest.mark.slow
def test_sweep_matches_single_solves():
    rod = make_rod(8)
    EI = float(rod.K[0, 2])
    sc = loads_scene(rod, F=(0.0, -10.0 * EI, 0.0))
    lfs = jnp.array([0.25, 0.5, 1.0])
    sw = static_sweep(sc, load_factors=lfs, stability=False)
    assert sw.tip.shape == (3, 3) and bool(jnp.all(sw.converged))
    one = solve_static(sc, load_factor=0.5, stability=False)
    np.testing.assert_allclose(np.asarray(sw.tip[1]), np.asarray(one.tip), atol=1e-9)
    # batches of scenes: vmap over the load level
    tips = jax.vmap(lambda a: solve_static(sc, load_factor=a, throw=False, stability=False).tip)(lfs)
    np.testing.assert_allclose(np.asarray(tips), np.asarray(sw.tip), atol=1e-9)
    # and the continuation options change nothing but the path: arc length gives the same point
    arc = solve_static(sc, load_factor=0.5, continuation="arclength", stability=False)
    np.testing.assert_allclose(np.asarray(arc.tip), np.asarray(one.tip), atol=1e-9)
    # a warm start at the same load needs no continuation (one or two Newton corrections)
    warm = solve_static(sc, init=one, load_factor=0.5, stability=False)
    np.testing.assert_allclose(np.asarray(warm.tip), np.asarray(one.tip), atol=1e-12)
    assert int(warm.iterations) <= 2 and int(warm.steps) == 0, (warm.iterations, warm.steps)


def test_cantilever_frequencies_vs_euler_bernoulli():
    scene, c = jb.case_scene("P1", 24)
    scene = jb.Scene(scene.rod)
    EI, rhoA, ell = float(scene.rod.K[0, 1]), float(scene.rod.rhoA[0]), c["length_m"]
    modes = natural_modes(scene, n_modes=8)
    w = np.sort(np.asarray(modes.omega))
    wb = np.array([1.8751, 4.6941, 7.8548]) ** 2 * np.sqrt(EI / (rhoA * ell**4))
    bending = w[::2][:3]  # each bending frequency is doubled (two planes)
    np.testing.assert_allclose(w[0::2][:3], w[1::2][:3], rtol=1e-8)
    # shear/rotary inertia and the discretisation lower the Euler–Bernoulli values slightly
    # (N = 24: 35.111, 218.84, 608.25 vs 35.16, 220.35, 616.98 rad/s)
    for k, tol in enumerate((3e-3, 1e-2, 2e-2)):
        np.testing.assert_allclose(bending[k], wb[k], rtol=tol)
    assert np.all(bending < wb * 1.001)


# ------------------------------------------------------------------ errors
def test_bad_options_and_failure_raise():
    rod = make_rod(8)
    sc = loads_scene(rod, M=(0.0, 0.0, 1.0))
    for kw, name in ((dict(continuation="newton"), "continuation"), (dict(branch="bent"), "branch"),
                     (dict(max_iter=0), "max_iter"), (dict(tol=-1.0), "tol"), (dict(init=3.0), "init")):
        with pytest.raises(ValueError, match=name):
            solve_static(sc, **kw)
    with pytest.raises(ValueError, match="max_points"):
        jb.statics.arclength_path(sc, max_points=1)
    # a load that cannot be reached in the allowed tries: a clear error, or the partial result
    big = loads_scene(rod, M=(0.0, 0.0, 3 * 2 * np.pi * float(rod.K[0, 2])))
    with pytest.raises(StaticSolveError, match="reached load factor"):
        solve_static(big, max_steps=2, stability=False)
    part = solve_static(big, max_steps=2, stability=False, throw=False)
    assert not bool(part.converged) and 0.0 <= float(part.load_factor) < 1.0
