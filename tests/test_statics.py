"""Statics of the 3D Cosserat rod against known answers: exact circle, Reissner elastica by RK4
shooting (numpy), own weight, sweeps, cantilever frequencies, bad input. (The checks every layout
passes — buckling, the stable branch, IFT derivatives, arc length — are in
``test_statics_layouts.py``.)

Every solve uses one scene structure per rod size (``helpers.loads_scene``: gravity, field, a dead
and a follower end force and a dead end moment, most of them zero), so each rod size compiles the
solver once for the whole file: all solver options are traced values."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import convergence_order as order
from helpers import loads_scene, unit_rod

import jaxbeam as jb
from jaxbeam.statics import StaticSolveError, natural_modes, solve_static, static_sweep

L = 1.0
make_rod = unit_rod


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


# ------------------------------------------------------------------ derivatives, sweeps, modes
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


def test_sweep_refuses_ends_that_move_along_it():
    """A held end that changes along a sweep of stacked scenes is refused by name (the sweep
    holds the ends where the first scene puts them), not silently ignored."""
    rod = jb.Rod.straight(0.1, 4, jb.CircularSection(1e-3), jb.Material(E=1e6, rho=1e3, nu=0.5))
    scenes = jax.vmap(lambda z: jb.Scene(rod, left=jb.Clamped(position=jnp.array([0.0, 0.0, z]))))(
        jnp.array([0.0, 1e-3, 2e-3]))
    with pytest.raises(ValueError, match=r"scenes\.left\.position changes along the sweep"):
        jb.static_sweep(scenes)
