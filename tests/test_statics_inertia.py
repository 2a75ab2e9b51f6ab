"""Inertia from the block factorisation, the O(N) stability analysis, and ``throw=`` in statics.

Known answers: Sylvester's law of inertia (the negative-pivot count of the block factorisation
equals the number of negative eigenvalues of the dense symmetric matrix), Euler buckling of a
clamped–free column under a dead axial end load at P_cr = π²EI/(4ℓ²), and the dense
eigendecomposition of the tangent stiffness (the definition of ``stability``)."""

import warnings

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import LAYOUTS, layout_scene, solve_layout

import jaxbeam as jb
from jaxbeam.solvers.blocktri import BlockTridiagonal, block_inertia
from jaxbeam.statics import StaticSolveError, solve_static, tangent_stiffness

L = 1.0
R_SEC = 0.01
N = 12


def column_rod(n=N):
    I = np.pi * R_SEC**4 / 4
    return jb.Rod.straight(L, n, jb.CircularSection(R_SEC), jb.Material(E=1.0 / I, nu=0.3, rho=1000.0))


def column(rod, P):
    """Clamped–free column along +x under a dead compressive tip load P (the straight rod is an
    equilibrium for every P; a round section buckles in y and z at once)."""
    return jb.Scene(rod, loads=(jb.EndForce(jnp.asarray([-P, 0.0, 0.0], rod.dtype)),))


def dense_with_constraints(scene, state):
    """The dense 6(N+1) tangent stiffness with the constrained dofs' rows and columns set to the
    identity (decoupled, positive), and its free block."""
    Kf, free = tangent_stiffness(scene, state)
    n = free.size
    K = np.eye(n)
    idx = np.nonzero(free)[0]
    K[np.ix_(idx, idx)] = np.asarray(Kf)
    return K, np.asarray(Kf)


def test_block_inertia_of_random_symmetric_block_tridiagonal_matrices():
    """Negative-pivot count = number of negative eigenvalues (dense eigvalsh), for SPD matrices
    shifted into indefiniteness, with and without a positive column scaling."""
    rng = np.random.default_rng(3)
    n, b = 9, 6
    for shift in (0.0, 0.5, 2.0, 6.0):
        G = rng.standard_normal((n * b, n * b))
        band = np.abs(np.subtract.outer(np.arange(n * b) // b, np.arange(n * b) // b)) <= 1
        S = np.where(band, G @ G.T / (n * b), 0.0) + np.where(band, G + G.T, 0.0) * 0.05
        S = 0.5 * (S + S.T) - shift * np.eye(n * b)
        expected = int(np.sum(np.linalg.eigvalsh(S) < 0))
        assert int(block_inertia(BlockTridiagonal.from_dense(jnp.asarray(S), b))) == expected
        # A = S diag(1/c) is not symmetric, A diag(c) = S is: the same count
        c = rng.uniform(0.1, 10.0, b)
        A = S / np.tile(c, n)[None, :]
        assert int(block_inertia(BlockTridiagonal.from_dense(jnp.asarray(A), b), colscale=jnp.asarray(c))) == expected
    assert shift and expected > 0  # the loop reached indefinite matrices


@pytest.mark.slow
def test_inertia_and_stability_of_the_euler_column():
    """Below P_cr the straight column is stable (no negative eigenvalue), above it the bending
    pair is negative (two): the factorisation's count equals the dense count in both states; the
    continuation's index changes at P_cr (``critical_factor``) within 1 % (the O(h²) mesh error at
    N = 12 and the shear/extension correction are ~0.2 %); ``stability`` agrees with the dense
    eigendecomposition to 1e-8."""
    rod = column_rod()
    EI = float(rod.K[0, 1])
    Pcr = np.pi**2 * EI / (4 * L**2)
    below = solve_static(column(rod, 0.8 * Pcr))
    above = solve_static(column(rod, 1.3 * Pcr))
    for res, P, n_neg in ((below, 0.8 * Pcr, 0), (above, 1.3 * Pcr, 2)):
        assert bool(res.converged)
        np.testing.assert_allclose(np.asarray(res.state.phi[:, 1:]), 0.0, atol=1e-12)
        sc = column(rod, P)
        K, Kf = dense_with_constraints(sc, res.state)
        np.testing.assert_allclose(Kf, Kf.T, atol=1e-8 * np.max(np.abs(Kf)))
        assert int(np.sum(np.linalg.eigvalsh(0.5 * (Kf + Kf.T)) < 0)) == n_neg
        assert int(block_inertia(BlockTridiagonal.from_dense(jnp.asarray(K), 6))) == n_neg
    assert float(below.stability) > 0 > float(above.stability), (below.stability, above.stability)
    assert np.isnan(float(below.critical_factor))
    P_c = float(above.critical_factor) * 1.3 * Pcr
    assert abs(P_c / Pcr - 1) < 1e-2, P_c / Pcr
    # the O(N) value is the smallest eigenvalue of the dense per-unit-length stiffness
    dense = solve_static(column(rod, 1.3 * Pcr), stability="dense")
    np.testing.assert_allclose(float(above.stability), float(dense.stability), rtol=1e-8)
    dense_b = solve_static(column(rod, 0.8 * Pcr), stability="dense")
    np.testing.assert_allclose(float(below.stability), float(dense_b.stability), rtol=1e-8)


@pytest.mark.parametrize("layout", [pytest.param(x, marks=() if x == "cosserat" else pytest.mark.slow) for x in LAYOUTS])
def test_stability_of_a_follower_load_matches_dense(layout):
    """A transverse follower end force (non-conservative), in every layout: the O(N) value
    (smallest real part of the Ritz values nearest zero) equals the dense eigenvalues' smallest
    real part."""
    rod = column_rod(8)
    EI = float(rod.K[0, 1])
    sc = layout_scene(layout, rod, F_follower=(0.0, 0.0, -2.0 * EI))
    a, d = solve_layout(layout, sc), solve_layout(layout, sc, stability="dense")
    assert bool(a.converged) and float(a.stability) > 0
    np.testing.assert_allclose(float(a.stability), float(d.stability), rtol=1e-8)


def test_throw_and_the_deprecated_raise_on_failure():
    rod = column_rod(8)
    EI = float(rod.K[0, 1])
    big = jb.Scene(rod, loads=(jb.EndMoment(jnp.asarray([0.0, 0.0, 6 * np.pi * EI], rod.dtype)),))
    with pytest.raises(StaticSolveError, match="throw=False"):
        solve_static(big, max_steps=2, stability=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # throw= does not warn
        part = solve_static(big, max_steps=2, stability=False, throw=False)
    assert not bool(part.converged) and 0.0 <= float(part.load_factor) < 1.0
    with pytest.warns(DeprecationWarning, match="throw="):
        old = solve_static(big, max_steps=2, stability=False, raise_on_failure=False)
    assert not bool(old.converged) and float(old.load_factor) == float(part.load_factor)
    with pytest.warns(DeprecationWarning, match="throw="), pytest.raises(StaticSolveError):
        solve_static(big, max_steps=2, stability=False, raise_on_failure=True)
    with pytest.warns(DeprecationWarning), pytest.raises(ValueError, match="throw"):
        solve_static(big, throw=False, raise_on_failure=True)
    with pytest.warns(DeprecationWarning, match="static_sweep"), pytest.raises(ValueError, match="throw"):
        jb.static_sweep(big, load_factors=[0.1], throw=False, raise_on_failure=True)
    with pytest.raises(ValueError, match="stability"):
        solve_static(big, stability="eig")


@pytest.mark.slow
@pytest.mark.parametrize("layout", LAYOUTS)
def test_stability_changes_sign_at_the_buckling_load(layout):
    """The column of a rod with ℓ ≠ 1 (so the position and rotation scalings differ), in every
    layout (for the Kirchhoff rod the O(N) value is the inertia of the symmetrised saddle-point
    Jacobian less the constraint count, then subspace iteration on the reduced stiffness): it
    equals the dense eigenvalue (the null-space one for Kirchhoff), and its sign changes across
    P_cr = π²EI/(4ℓ²) (±10 %, beyond the O(h²) mesh error at N = 8)."""
    I = np.pi * 0.001**4 / 4
    rod = jb.Rod.straight(0.05, 8, jb.CircularSection(0.001), jb.Material(E=5e6, nu=0.5, rho=2000.0))
    Pcr = np.pi**2 * 5e6 * I / (4 * 0.05**2)
    vals = []
    for f in (0.9, 1.1):
        sc = layout_scene(layout, rod, F=(-f * Pcr, 0.0, 0.0))
        a, d = solve_layout(layout, sc), solve_layout(layout, sc, stability="dense")
        assert bool(a.converged)
        np.testing.assert_allclose(float(a.stability), float(d.stability), rtol=1e-8)
        vals.append(float(a.stability))
    assert vals[0] > 0 > vals[1], vals
