"""Implicit integrators (generalized-α, variational midpoint): order, momentum, numerical damping,
energy, non-convergence."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import soft_rod

import jaxbeam as jb
from jaxbeam.integrators.genalpha import GeneralizedAlpha, genalpha_parameters
from jaxbeam.integrators.midpoint import ImplicitMidpoint


@eqx.filter_jit
def _run(scene, integ, n):
    """n steps (dynamic) from rest; returns final state, max |H − H₀|, all converged."""
    s0 = scene.initial_state()
    aux = integ.init(scene, s0, 0.0)
    H0 = jb.energies(scene, s0, 0.0).total

    def body(k, c):
        s, a, err, ok = c
        t = k * integ.dt
        s, a, st = integ.step(scene, s, a, t, s0)
        err = jnp.maximum(err, jnp.abs(jb.energies(scene, s, t + integ.dt).total - H0))
        return s, a, err, ok & st.converged

    s, a, err, ok = jax.lax.fori_loop(0, n, body, (s0, aux, jnp.zeros(()), jnp.asarray(True)))
    return s, err, ok


def _p1_small(n=6):
    return jb.Scene(soft_rod(n), gravity=jnp.array([0.0, 0.0, -9.81]))


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["genalpha", "midpoint"])
def test_second_order_convergence(kind):
    scene = _p1_small()
    T = 0.01
    mk = (lambda dt: GeneralizedAlpha(jnp.asarray(dt), rho_inf=jnp.asarray(0.9))) if kind == "genalpha" else (
        lambda dt: ImplicitMidpoint(jnp.asarray(dt)))
    tips = []
    for dt in [1e-4, 5e-5, 2.5e-5, 1.25e-5]:
        s, _, ok = _run(scene, mk(dt), jnp.asarray(int(round(T / dt))))
        assert bool(ok)
        tips.append(np.asarray(s.phi[-1]))
    d = [np.linalg.norm(tips[i] - tips[i + 1]) for i in range(3)]
    orders = np.log2(np.array(d[:-1]) / np.array(d[1:]))
    assert np.all(np.abs(orders - 2) < 0.2), (d, orders)
    assert d[-1] < 1e-5 * 0.05


@pytest.mark.slow
def test_midpoint_conserves_momenta_on_free_rod():
    rod = soft_rod(8)
    scene = jb.Scene(rod, left=jb.Free(), right=jb.Free())
    s = rod.arc_length()
    phi = jnp.stack([s, 0.004 * jnp.sin(40 * s), 0.002 * s], -1)
    rng = np.random.default_rng(0)
    v = jnp.asarray(0.5 * rng.standard_normal(phi.shape))
    w = jnp.asarray(20.0 * rng.standard_normal(phi.shape))
    x0 = scene.initial_state(phi=phi, v=v, omega=w)
    integ = ImplicitMidpoint(2e-4, rtol=1e-12, atol=1e-14)
    n = 100
    sol = jb.simulate(scene, integ, x0, t1=n * 2e-4, save_every=10)
    P = jax.vmap(lambda st: jb.linear_momentum(scene, st))(sol.states)
    L = jax.vmap(lambda st: jb.angular_momentum(scene, st))(sol.states)
    sp, sl = jb.momentum_scales(scene, x0)
    tol = 1e-12 * n * 10  # Newton tolerance × steps (with a round-off factor of 10)
    assert float(jnp.max(jnp.abs(P - P[0]))) / float(sp) < tol
    assert float(jnp.max(jnp.abs(L - L[0]))) / float(sl) < tol
    assert float(jnp.max(jnp.abs(sol.states.phi[-1] - x0.phi))) > 1e-4  # it did move


@jax.jit
def _one_step_matrix(rho):
    # one element, clamped–free, no loads: a linear 6-DOF system about rest whose modes all have
    # h·ω ≥ ~1e4 at this step; the one-step map linearised about rest has spectral radius ρ∞.
    rod = soft_rod(1, length=0.01)
    scene = jb.Scene(rod)
    integ = GeneralizedAlpha(1.0, rho_inf=rho, rtol=1e-13)
    s0 = scene.initial_state()

    def step(z):  # z = (dφ, dθ, v, ω, a, v̇) of node 1, 24 numbers
        z = z.reshape(4, 6)
        phi = s0.phi.at[1].add(z[0, :3])
        R = s0.R.at[1].set(s0.R[1] @ jb.lie.exp_so3(z[0, 3:]))
        st = jb.RodState(phi, R, s0.v.at[1].set(z[1, :3]), s0.omega.at[1].set(z[1, 3:]))
        a = jnp.zeros((2, 6)).at[1].set(z[2])
        vd = jnp.zeros((2, 6)).at[1].set(z[3])
        new, (a1, vd1), _ = integ.step(scene, st, (a, vd), 0.0, s0)
        dth = jb.lie.log_so3(s0.R[1].T @ new.R[1])
        return jnp.concatenate([new.phi[1] - s0.phi[1], dth, new.v[1], new.omega[1], a1[1], vd1[1]])

    return jax.jacfwd(step)(jnp.zeros(24))


def test_genalpha_spectral_radius_of_stiff_modes():
    for rho in [0.0, 0.5, 0.9]:
        A = _one_step_matrix(jnp.asarray(rho))
        radius = np.max(np.abs(np.linalg.eigvals(np.asarray(A))))
        assert abs(radius - rho) < 0.02, (radius, rho)


def _rho1_energy_errors(init):
    scene = _p1_small()
    T = 0.01
    errs = []
    for dt in [1e-4, 5e-5, 2.5e-5]:
        integ = GeneralizedAlpha(jnp.asarray(dt), rho_inf=jnp.asarray(1.0), initial_acceleration=init)
        _, err, ok = _run(scene, integ, jnp.asarray(int(round(T / dt))))
        assert bool(ok)
        errs.append(float(err))
    return scene, np.array(errs)


def test_genalpha_rho1_energy_error_second_order():
    # consistent start a₀ = V̇₀: the energy error is second order
    scene, errs = _rho1_energy_errors("consistent")
    scale = float(jnp.sum(scene.rod.node_mass())) * 9.81 * 0.05
    orders = np.log2(errs[:-1] / errs[1:])
    assert errs[-1] / scale < 1e-3
    assert np.all(np.abs(orders - 2) < 0.25), (errs, orders)
    # filtered start (default): a₀ differs from V̇₀ by O(h²ω²), the energy error stays tiny
    # (measured 1.5e-13 … 3e-15 J ≈ 1e-9 … 2e-11 of m g ℓ) and converges at order ≈ 2.7–3
    _, errs_f = _rho1_energy_errors("filtered")
    assert errs_f[0] / scale < 1e-6, errs_f
    assert np.all(np.log2(errs_f[:-1] / errs_f[1:]) > 1.75), errs_f


def test_genalpha_parameters():
    am, af, g, b = genalpha_parameters(1.0)
    np.testing.assert_allclose([am, af, g, b], [0.5, 0.5, 0.5, 0.25])
    am, af, g, b = genalpha_parameters(0.0)
    np.testing.assert_allclose([am, af, g, b], [-1.0, 0.0, 1.5, 1.0])


def test_impossible_step_raises_nonconvergence():
    cls = GeneralizedAlpha
    rod = soft_rod(6)
    scene = jb.Scene(rod, loads=(jb.EndForce(jnp.array([0.0, 0.0, 1e3])),))
    with pytest.raises(jb.SimulationError, match=r"did not converge at step 1 \(t = 0.01 s\)"):
        jb.simulate(scene, cls(1e-2, max_iter=1), t1=0.02)
    sol = jb.simulate(scene, cls(1e-2, max_iter=1), t1=0.02, throw=False)
    assert int(sol.unconverged_step) == 1 and not bool(sol.converged[-1])


@pytest.mark.slow
def test_genalpha_large_steps_on_stiff_guidewire():
    """G1-like nitinol wire (N = 6): generalized-α at a step set by the bending physics, ≥ 1000×
    the explicit stability limit, converges every step and its tip at t_end agrees with a
    fine-step generalized-α reference."""
    scene, _ = jb.case_scene("G1", 6)
    T, dt, dt_ref = 0.5, 0.01, 0.00125
    lim = float(jb.explicit_stability_limit(scene).dt_max)
    assert dt >= 1000 * lim, (dt, lim)
    sol = jb.simulate(scene, GeneralizedAlpha(dt, rho_inf=0.8), t1=T, save_every=1)  # raises if a step fails
    assert bool(jnp.all(sol.converged))
    ref = jb.simulate(scene, GeneralizedAlpha(dt_ref, rho_inf=0.8), t1=T)
    err = float(jnp.linalg.norm(sol.tip[-1] - ref.tip[-1])) / 0.2
    print("G1 N=6 tip error at 0.5 s:", err, "explicit limit", lim, "max iterations", int(jnp.max(sol.iterations)))
    assert err < 5e-3, err  # measured 1.1e-3 ℓ (dt = 9.4e4 × the explicit limit)
    assert float(jnp.min(sol.tip[:, 2])) < -0.01  # it did bend under gravity
    # LaggedJacobian() (block-LU factors kept across iterations and steps, refactored on slow
    # contraction) gives the same trajectory to the Newton tolerance, here where the Jacobian
    # changes most from step to step (stiff wire, large step)
    lag = jb.simulate(scene, GeneralizedAlpha(dt, rho_inf=0.8, jacobian=jb.LaggedJacobian()), t1=T,
                      save_every=1)
    gap = float(jnp.max(jnp.abs(lag.tip - sol.tip))) / 0.2
    print("lagged vs fresh Jacobian, max tip gap / ℓ:", gap)
    assert gap < 1e-7, gap  # measured 1–2e-8 ℓ on G1 at N = 20
    with pytest.raises(ValueError, match="jacobian"):
        jb.simulate(scene, GeneralizedAlpha(dt, jacobian="stale"), t1=dt)
    with pytest.raises(ValueError, match="theta_max"):
        jb.simulate(scene, GeneralizedAlpha(dt, jacobian="lagged", theta_max=1.5), t1=dt)
