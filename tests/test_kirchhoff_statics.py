"""Equilibria of the Kirchhoff rod against the inextensible elastica (numpy RK4 shooting), the
multiplier as the internal force, the limit of the full model, Euler buckling, IFT derivatives."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from helpers import rk4

L, RSEC = 1.0, 0.01
I_SEC = np.pi * RSEC**4 / 4


def rod(n):
    return jb.Rod.straight(L, n, jb.CircularSection(RSEC), jb.Material(E=1.0 / I_SEC, nu=0.3, rho=1000.0))


def elastica_tip(alpha, steps=4000):
    """Inextensible cantilever, dead transverse tip load P (α = PL²/EI): θ' = m, m' = −α cos θ
    (load along −z, θ measured from +x towards −z), m(L) = 0: shooting on m(0) with RK4."""

    def shoot(m0):
        y = np.array([0.0, 0.0, 0.0, m0])  # x, z, θ, m

        def f(y):
            x, z, th, m = y
            return np.array([np.cos(th), -np.sin(th), m, -alpha * np.cos(th)])

        return rk4(f, y, L / steps, steps)

    m0 = alpha * 0.5
    for _ in range(40):
        y = shoot(m0)
        d = (shoot(m0 + 1e-7)[3] - shoot(m0 - 1e-7)[3]) / 2e-7
        step = y[3] / d
        m0 -= step
        if abs(step) < 1e-13:
            break
    y = shoot(m0)
    return np.array([y[0], 0.0, y[1]])


def loaded(n, alpha, **kw):
    r = rod(n)
    EI = float(r.K[0, 1])
    return jb.Scene(r, loads=(jb.EndForce(jnp.array([0.0, 0.0, -alpha * EI / L**2])),), constraint=jb.Inextensible(), **kw)


@pytest.mark.slow
def test_tip_load_matches_inextensible_elastica_second_order():
    """PL²/EI = 10: tip against the inextensible elastica, order 2 in h; the length (3.24) is
    exact; the multiplier is the internal force (R n = −P e_z... the tip load, in every element).
    (Two meshes: each N is a compilation of the constrained solver, ≈ 15 s.)"""
    ref = elastica_tip(10.0)
    errs = []
    for n in (8, 16):
        sc = loaded(n, 10.0)
        res = jb.solve_static(sc, stability=n == 8)
        assert bool(res.converged)
        assert n != 8 or float(res.stability) > 0, res.stability
        errs.append(float(jnp.linalg.norm(res.tip - ref)) / L)
        assert abs(float(jb.deformed_length(res.state)) - L) < 1e-9 * L, jb.deformed_length(res.state)
        if n == 16:
            R = res.state.R
            Rm = R[:-1] @ jax.vmap(jb.lie.exp_so3)(0.5 * jax.vmap(jb.lie.log_so3)(jnp.einsum("nji,njk->nik", R[:-1], R[1:])))
            n_space = jnp.einsum("nij,nj->ni", Rm, res.n)
            P = 10.0 * float(sc.rod.K[0, 1]) / L**2
            np.testing.assert_allclose(np.asarray(n_space), np.broadcast_to([0.0, 0.0, -P], n_space.shape), atol=1e-9 * P)
    order = np.log2(errs[0] / errs[1])
    assert errs[-1] < 8e-3, errs
    assert abs(order - 2) < 0.2, (errs, order)


def test_full_model_approaches_kirchhoff_like_one_over_EA():
    sk = jb.solve_static(loaded(8, 5.0))
    gaps = []
    for s in (1e1, 1e2):  # (larger s: the full model's own round-off floor ~1e-7 dominates)
        sc = loaded(8, 5.0)
        full = jb.Scene(sc.rod.with_(C=sc.rod.C * s), loads=sc.loads)
        gaps.append(float(jnp.max(jnp.abs(jb.solve_static(full).state.phi - sk.state.phi))))
    assert gaps[1] < 1e-5 and 7 < gaps[0] / gaps[1] < 13, gaps


def test_euler_buckling_of_the_constrained_column():
    """Clamped–free column under a dead axial tip load: the straight equilibrium of the Kirchhoff
    rod loses stability at P_cr = π²EI/(4ℓ²) (within the O(h²) mesh error)."""
    r = rod(8)  # the mesh of the other tests (one compilation); P_cr's O(h²) error ≈ 0.3 % here
    EI = float(r.K[0, 1])
    Pcr = np.pi**2 * EI / (4 * L**2)
    mk = lambda f: jb.Scene(r, loads=(jb.EndForce(jnp.array([-f * Pcr, 0.0, 0.0])),), constraint=jb.Inextensible())
    below, above = jb.solve_static(mk(0.98)), jb.solve_static(mk(1.02))
    for s in (below, above):
        np.testing.assert_allclose(np.asarray(s.state.phi[:, 1:]), 0.0, atol=1e-12)
    assert float(below.stability) > 0 > float(above.stability), (below.stability, above.stability)


@pytest.mark.slow
def test_ift_derivative_of_constrained_equilibrium():
    """d(tip z)/d(EI scale) by the implicit function theorem against central differences."""
    sc = loaded(8, 5.0)

    def tipz(s):
        return jb.solve_static(jb.Scene(sc.rod.with_(K=sc.rod.K * s), loads=sc.loads, constraint=jb.Inextensible()),
                               stability=False, throw=False).tip[2]

    g = float(jax.grad(tipz)(1.0))
    e = 1e-5
    fd = (float(tipz(1.0 + e)) - float(tipz(1.0 - e))) / (2 * e)
    assert abs(g - fd) <= 1e-6 * abs(fd), (g, fd)


@pytest.mark.slow
def test_constrained_column_switches_branch_and_follows_arc_length():
    """The Kirchhoff rod is a layout of the same continuation: beyond P_cr the straight column is
    unstable, ``branch="stable"`` leaves it along the critical mode to a stable buckled
    equilibrium (length kept), and arc-length continuation reaches the load solution's tip."""
    r = rod(8)
    EI = float(r.K[0, 1])
    Pcr = np.pi**2 * EI / (4 * L**2)
    sc = jb.Scene(r, loads=(jb.EndForce(jnp.array([-1.2 * Pcr, 0.0, 0.0])),), constraint=jb.Inextensible())
    res = jb.solve_static(sc, branch="stable")
    assert bool(res.converged) and bool(res.switched), res
    assert float(res.stability) > 0, res.stability
    assert float(jnp.max(jnp.abs(res.state.phi[:, 1:]))) > 0.1 * L  # buckled
    assert abs(float(jb.deformed_length(res.state)) - L) < 1e-8 * L
    tip = loaded(8, 5.0)
    a, b = jb.solve_static(tip, continuation="arclength"), jb.solve_static(tip)
    np.testing.assert_allclose(np.asarray(a.tip), np.asarray(b.tip), atol=1e-8)
