"""Equilibria of the Kirchhoff rod against the inextensible elastica (numpy RK4 shooting) and the
multiplier as the internal force. (Buckling, the stable branch, IFT derivatives, arc length and the
limit of the full model, checked for every layout: ``test_statics_layouts.py``.)"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import rk4

import jaxbeam as jb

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
