"""Explicit LGVI dynamics against known answers: invariants, orders, frequencies, statics."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import soft_rod

import jaxbeam as jb
from jaxbeam.geometry import lie


def p1(n, dtype=None):
    return jb.case_scene("P1", n, dtype=dtype)


def energy_series(scene, sol):
    return jax.vmap(lambda s, t: jb.energies(scene, s, t).total)(sol.states, sol.ts)


@pytest.mark.slow
def test_energy_error_second_order_and_bounded():
    scene, c = p1(10)
    mgl = float(jnp.sum(scene.rod.node_mass())) * 9.81 * c["length_m"]
    errs = []
    for dt in (3e-5, 1.5e-5, 7.5e-6):
        n = int(round(0.18 / dt))
        sol = jb.simulate(scene, jb.ExplicitLGVI(dt=dt), t1=n * dt, save_every=n // 40)
        H = energy_series(scene, sol)
        errs.append(float(jnp.max(jnp.abs(H - H[0]))) / mgl)
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert errs[0] < 1e-3
    assert np.all(np.abs(orders - 2) < 0.2), (errs, orders)


@pytest.mark.slow
def test_no_secular_energy_drift_over_1e5_steps():
    scene, c = p1(8)
    mgl = float(jnp.sum(scene.rod.node_mass())) * 9.81 * c["length_m"]
    dt = 2.5e-5
    sol = jb.simulate(scene, jb.ExplicitLGVI(dt=dt), t1=100_000 * dt, save_every=500)
    err = np.abs(np.asarray(energy_series(scene, sol)) - float(energy_series(scene, sol)[0])) / mgl
    q = len(err) // 4
    assert err.max() < 2e-3
    # bounded: the error of the last quarter is no larger than that of the first quarter (+10%)
    assert err[-q:].max() <= 1.1 * err[:q].max() + 1e-6, (err[:q].max(), err[-q:].max())


def bent_spinning_state(scene):
    rod = scene.rod
    s = rod.arc_length()
    L = float(rod.length)
    ang = 1.2 * (s / L - 0.5)  # bent into an arc
    Rk = 0.5 * L / 1.2 * 2
    phi = jnp.stack([Rk * jnp.sin(ang), Rk * (1 - jnp.cos(ang)), 0 * s], -1)
    R = jax.vmap(lambda a: lie.exp_so3(jnp.array([0.0, 0.0, 1.0]) * a))(ang)
    W = jnp.array([3.0, -20.0, 40.0])  # spin (rad/s), far from the bending plane
    v = jnp.cross(W, phi - phi.mean(0)) + jnp.array([0.1, 0.0, -0.2])
    omega = jnp.einsum("nji,j->ni", R, W) + jnp.array([5.0, 0.0, 0.0])
    return jb.RodState(phi, R, v, omega)


@pytest.mark.slow
def test_free_rod_conserves_momenta():
    rod = soft_rod(12)
    scene = jb.Scene(rod, left=jb.Free(), right=jb.Free())
    x0 = bent_spinning_state(scene)
    sol = jb.simulate(scene, jb.ExplicitLGVI(dt=1e-5), x0, t1=0.02, save_every=200)
    P = jax.vmap(lambda s: jb.linear_momentum(scene, s))(sol.states)
    L = jax.vmap(lambda s: jb.angular_momentum(scene, s))(sol.states)
    sp, sl = jb.momentum_scales(scene, x0)
    assert float(jnp.max(jnp.abs(P - P[0]))) / float(sp) < 1e-10
    assert float(jnp.max(jnp.abs(L - L[0]))) / float(sl) < 1e-10
    # and it actually moved and deformed
    assert float(jnp.max(jnp.abs(sol.states.phi[-1] - x0.phi))) > 1e-3


@pytest.mark.slow
def test_time_varying_field_power_balance():
    rod = soft_rod(8, mu=1e5 * np.pi * 1e-6)
    Om = 40.0
    field = jb.FunctionField(lambda x, t: 0.02 * jnp.array([0.0, jnp.sin(Om * t), jnp.cos(Om * t)]))
    scene = jb.Scene(rod, field=field)
    mismatch = []
    for dt in (2e-5, 1e-5):
        n = int(round(0.02 / dt))
        sol = jb.simulate(scene, jb.ExplicitLGVI(dt=dt), t1=n * dt, save_every=1, checkpoint=jb.checkpointing.NoCheckpoint())
        H = energy_series(scene, sol)
        P = jax.vmap(lambda s, t: jb.field_power(scene, s, t))(sol.states, sol.ts)
        work = jnp.concatenate([jnp.zeros(1), jnp.cumsum(0.5 * (P[1:] + P[:-1]) * dt)])
        scale = float(jnp.max(jnp.abs(work)))
        assert scale > 1e-7
        mismatch.append(float(jnp.max(jnp.abs(H - H[0] - work))) / scale)
    assert mismatch[0] < 1e-2
    assert 3.0 < mismatch[0] / mismatch[1] < 5.0, mismatch


@pytest.mark.slow
def test_order_two_in_dt_and_h():
    # dt: tip of P1 (N = 10) at t = 0.01 s; Richardson ratios of successive differences (steps
    # small against the highest excited mode, ω_max·dt ≤ 0.6, to be in the asymptotic range)
    scene, _ = p1(10)
    tips = [jb.simulate(scene, jb.ExplicitLGVI(dt=dt), t1=0.01).tip[-1] for dt in (1e-5, 5e-6, 2.5e-6)]
    p_dt = np.log2(float(jnp.linalg.norm(tips[0] - tips[1])) / float(jnp.linalg.norm(tips[1] - tips[2])))
    # h: N = 8, 16, 32 at a step small enough for the time error to be negligible
    tips = [jb.simulate(p1(n)[0], jb.ExplicitLGVI(dt=2.5e-6), t1=0.02).tip[-1] for n in (8, 16, 32)]
    p_h = np.log2(float(jnp.linalg.norm(tips[0] - tips[1])) / float(jnp.linalg.norm(tips[1] - tips[2])))
    assert abs(p_dt - 2) < 0.2 and abs(p_h - 2) < 0.2, (p_dt, p_h)


def timoshenko_cantilever_omega1(L, EI, kGA, rhoA, rhoI, n=40):
    """First frequency of the linear clamped-free Timoshenko beam by Chebyshev collocation."""
    x = np.cos(np.pi * np.arange(n + 1) / n)  # [-1, 1]
    c = np.ones(n + 1); c[0] = c[-1] = 2; c *= (-1) ** np.arange(n + 1)
    X = np.tile(x, (n + 1, 1)).T
    D = np.outer(c, 1 / c) / (X - X.T + np.eye(n + 1))
    D -= np.diag(D.sum(1))
    D *= 2 / L  # map to [0, L] (x = L at index 0, x = 0 at index n)
    D2 = D @ D
    I, Z = np.eye(n + 1), np.zeros((n + 1, n + 1))
    # K [w; θ] = ω² M [w; θ]:  -kGA(w'' - θ') = ω² ρA w,  -(EI θ'' + kGA(w' - θ)) = ω² ρI θ
    K = np.block([[-kGA * D2, kGA * D], [-kGA * D, -EI * D2 + kGA * I]])
    M = np.block([[rhoA * I, Z], [Z, rhoI * I]])
    m = n + 1
    # boundary rows: w(0)=θ(0)=0 (index n); at L (index 0): θ'(L)=0, w'(L) − θ(L) = 0
    rows = {n: np.r_[I[n], np.zeros(m)], m + n: np.r_[np.zeros(m), I[n]],
            0: np.r_[D[0], -I[0]], m: np.r_[np.zeros(m), D[0]]}
    for r, v in rows.items():
        K[r] = v; M[r] = 0
    ev = np.linalg.eigvals(np.linalg.solve(K, M))
    ev = ev[np.abs(ev) > 1e-300]
    lam = 1 / ev.real[ev.real > 0]
    return float(np.sqrt(np.min(lam)))


def _mode1_state(rod, L, amplitude):
    """Straight cantilever displaced into its first Euler–Bernoulli mode (tip deflection
    ``amplitude``), sections normal to the deflected line, at rest."""
    s = np.asarray(rod.arc_length()) / L
    b = 1.8751040687
    sig = (np.cosh(b) + np.cos(b)) / (np.sinh(b) + np.sin(b))
    mode = lambda u: np.cosh(b * u) - np.cos(b * u) - sig * (np.sinh(b * u) - np.sin(b * u))
    dmode = lambda u: b * (np.sinh(b * u) + np.sin(b * u) - sig * (np.cosh(b * u) - np.cos(b * u)))
    A = amplitude / mode(1.0)
    phi = np.stack([s * L, 0 * s, A * mode(s)], -1)
    R = jax.vmap(lambda a: lie.exp_so3(jnp.array([0.0, -1.0, 0.0]) * a))(jnp.asarray(A * dmode(s) / L))
    return jb.RodState(jnp.asarray(phi), R, jnp.zeros_like(phi), jnp.zeros_like(phi))


@pytest.mark.slow
def test_first_frequency_timoshenko():
    n = 20
    scene, c = p1(n)
    rod = scene.rod
    scene = jb.Scene(rod)  # no gravity: free vibration about the straight state
    L = c["length_m"]
    EI, kGA, rhoA, rhoI = [float(x) for x in (rod.K[0, 1], rod.C[0, 2], rod.rhoA[0], rod.rhoJ[0, 1])]
    w_ref = timoshenko_cantilever_omega1(L, EI, kGA, rhoA, rhoI)
    w_eb = 1.8751**2 * np.sqrt(EI / (rhoA * L**4))
    assert 0.99 * w_eb < w_ref < w_eb  # Timoshenko slightly below Euler–Bernoulli
    x0 = _mode1_state(rod, L, 1e-4 * L)  # first EB mode shape, amplitude 1e-4 ℓ
    T = 2 * np.pi / w_ref
    dt = 2e-5
    nsteps = int(np.ceil(11 * T / dt))
    sol = jb.simulate(scene, jb.ExplicitLGVI(dt=dt), x0, t1=nsteps * dt, save_every=1, checkpoint=jb.checkpointing.NoCheckpoint())
    z = np.asarray(sol.tip[:, 2])
    t = np.asarray(sol.ts)
    i = np.where((z[:-1] > 0) & (z[1:] <= 0))[0]
    tc = t[i] + dt * z[i] / (z[i] - z[i + 1])  # interpolated downward zero crossings
    assert len(tc) >= 11
    period = (tc[-1] - tc[0]) / (len(tc) - 1)
    rel = abs(2 * np.pi / period - w_ref) / w_ref
    assert rel < 5e-3, (2 * np.pi / period, w_ref, rel)


@pytest.mark.slow
def test_kelvin_voigt_modal_damping_ratio():
    """Stiffness-proportional Kelvin–Voigt damping ``F = αC, G = αK`` gives every mode of the
    linearised discrete rod the damping ratio ``ζ = αω/2`` exactly (the damping matrix is α times
    the stiffness matrix): a free decay from the first mode shape must show it in the logarithmic
    decrement of the tip, with ω the measured frequency. This checks the explicit step's
    Kelvin–Voigt force (the strain rates of each step, its previous strains carried from the step
    before) against a closed form."""
    scene, c = p1(5)  # ζ = αω/2 holds on any mesh
    rod, L = scene.rod, c["length_m"]
    w1 = 1.8751**2 * np.sqrt(float(rod.K[0, 1]) / (float(rod.rhoA[0]) * L**4))
    zeta = 0.005  # small: the damping of the stiff shear–rotation mode limits Δt ∝ 1/α
    alpha = 2 * zeta / w1
    scene = jb.Scene(rod, damping=jb.KelvinVoigt.from_ratio(rod, alpha))  # no gravity: decay about straight
    x0 = _mode1_state(rod, L, 1e-4 * L)
    dt = 0.9 * jb.explicit_stability_limit(scene, x0).dt_max  # the damping of the stiff modes sets it
    every = 10
    nsteps = every * int(np.ceil(3.2 * 2 * np.pi / w1 / (dt * every)))
    sol = jb.simulate(scene, jb.ExplicitLGVI(dt=dt), x0, t1=nsteps * dt, save_every=every, checkpoint=jb.checkpointing.NoCheckpoint())
    z, t = np.asarray(sol.tip[:, 2]), np.asarray(sol.ts)
    i = np.where((z[1:-1] > z[:-2]) & (z[1:-1] >= z[2:]))[0] + 1  # maxima, refined by a parabola
    a, b_, c_ = z[i - 1], z[i], z[i + 1]
    off = 0.5 * (a - c_) / (a - 2 * b_ + c_)
    peaks, tp = b_ - 0.25 * (a - c_) * off, t[i] + off * (t[1] - t[0])
    assert len(peaks) >= 3, peaks
    wd = 2 * np.pi * (len(peaks) - 1) / (tp[-1] - tp[0])
    delta = np.log(peaks[0] / peaks[-1]) / (len(peaks) - 1)
    zeta_meas = delta / np.sqrt(4 * np.pi**2 + delta**2)
    wn = wd / np.sqrt(1 - zeta_meas**2)
    np.testing.assert_allclose(zeta_meas, alpha * wn / 2, rtol=1e-3)
    assert abs(zeta_meas - zeta) < 0.05 * zeta  # and ω is near the Euler–Bernoulli estimate


@pytest.mark.slow
def test_static_deflection_under_small_distributed_load():
    n = 20
    scene, c = p1(n)
    rod = scene.rod
    L, EI, kGA = c["length_m"], float(rod.K[0, 1]), float(rod.C[0, 2])
    q = 0.1 * EI / L**3  # qℓ³/EI = 0.1
    c_d = 2 * 2 * 0.8 * float(rod.rhoA[0]) * 35.0  # strongly damped first mode
    scene = jb.Scene(rod, loads=(jb.DistributedForce(jnp.array([0.0, 0.0, -q])),), drag=jb.Drag(c=c_d))
    sol = jb.simulate(scene, jb.ExplicitLGVI(dt=2e-5), t1=1.5)
    w_ref = q * L**4 / (8 * EI) + q * L**2 / (2 * kGA)
    np.testing.assert_allclose(-float(sol.tip[-1, 2]), w_ref, rtol=1e-2)
    assert float(jnp.max(jnp.abs(sol.states.v[-1]))) < 1e-6


def test_magnetic_torque_sign_and_magnitude():
    Mag, B = 1e5, 0.02
    mu = Mag * np.pi * 1e-6
    rod = soft_rod(10, mu=mu)
    scene = jb.Scene(rod, field=jb.UniformField(jnp.array([0.0, 0.0, B])))
    f, tau = jb.applied_forces(scene, rod.rest_phi, rod.rest_R, 0.0)
    w = rod.node_weights()
    # torque per length μ × Rᵀb = |μ||b| along −y: turns the dipole (along x) toward the field (z)
    np.testing.assert_allclose(tau[1:-1] / w[1:-1, None], np.array([0.0, -mu * B, 0.0]) * np.ones((9, 1)), rtol=1e-12, atol=1e-12)
    assert float(jnp.max(jnp.abs(f))) < 1e-12  # uniform field: no force
    sol = jb.simulate(scene, jb.ExplicitLGVI(dt=2e-5), t1=0.01)
    assert float(sol.tip[-1, 2]) > 1e-4  # bends toward +z


@pytest.mark.slow
@pytest.mark.parametrize("aligned", [True, False])
def test_free_magnetic_rod_aligned_stable_antialigned_unstable(aligned):
    mu = 1e5 * np.pi * 1e-6
    rod = soft_rod(6, mu=mu)
    b = jnp.array([0.02, 0.0, 0.0]) * (1 if aligned else -1)
    scene = jb.Scene(rod, left=jb.Free(), right=jb.Free(), field=jb.UniformField(b))
    tilt = 1e-3
    R0 = jnp.broadcast_to(lie.exp_so3(jnp.array([0.0, tilt, 0.0])), rod.rest_R.shape)
    phi0 = rod.rest_phi @ R0[0].T
    x0 = jb.RodState(phi0, R0, jnp.zeros_like(phi0), jnp.zeros_like(phi0))
    sol = jb.simulate(scene, jb.ExplicitLGVI(dt=2e-5), x0, t1=0.4, save_every=500)
    axis = sol.states.phi[:, -1] - sol.states.phi[:, 0]
    ang = np.arccos(np.clip(np.asarray(axis[:, 0] / jnp.linalg.norm(axis, axis=-1)), -1, 1))
    if aligned:
        assert ang.max() < 2 * tilt  # oscillates about alignment
    else:
        assert ang.max() > 100 * tilt  # departs from the unstable anti-aligned state


def test_gradient_field_force_matches_energy_fd():
    mu = 1e5 * np.pi * 1e-6
    rod = soft_rod(6, mu=mu)
    src = jb.DipoleSource(position=jnp.array([0.03, 0.01, 0.02]), moment=jnp.array([0.0, 0.5, 1.0]))
    scene = jb.Scene(rod, field=src)
    f, _ = jb.applied_forces(scene, rod.rest_phi, rod.rest_R, 0.0)
    V = lambda p: jb.potential_energy(scene, p, rod.rest_R, 0.0) - jb.elastic_energy(rod, p, rod.rest_R)
    eps = 1e-7
    fd = np.zeros(rod.rest_phi.shape)
    for j in range(rod.n_nodes):
        for k in range(3):
            e = jnp.zeros_like(rod.rest_phi).at[j, k].set(eps)
            fd[j, k] = -(V(rod.rest_phi + e) - V(rod.rest_phi - e)) / (2 * eps)
    fmag = f - (-jax.grad(lambda p: jb.elastic_energy(rod, p, rod.rest_R))(rod.rest_phi))
    np.testing.assert_allclose(fmag, fd, rtol=1e-6, atol=1e-9 * float(jnp.max(jnp.abs(fd))))
    assert float(jnp.max(jnp.abs(fd))) > 1e-6


def test_forces_and_torques_match_finite_differences():
    from helpers import random_config

    rod = soft_rod(5, mu=0.3)
    scene = jb.Scene(rod, gravity=jnp.array([0.0, 0.0, -9.81]), field=jb.UniformField(jnp.array([0.01, 0.02, -0.03])))
    phi, R = random_config(rod, jax.random.PRNGKey(7), scale=0.02)
    f, tau = jb.applied_forces(scene, phi, R, 0.0)
    V = lambda p, r: jb.potential_energy(scene, p, r, 0.0)
    eps = 1e-6
    for j in (0, 2, 5):
        for k in range(3):
            e = jnp.zeros(3).at[k].set(eps)
            dfp = (V(phi.at[j].add(e), R) - V(phi.at[j].add(-e), R)) / (2 * eps)
            Rp = R.at[j].set(R[j] @ lie.exp_so3(e))
            Rm = R.at[j].set(R[j] @ lie.exp_so3(-e))
            dtp = (V(phi, Rp) - V(phi, Rm)) / (2 * eps)
            np.testing.assert_allclose(-dfp, f[j, k], rtol=1e-6, atol=1e-8 * float(jnp.max(jnp.abs(f))))
            np.testing.assert_allclose(-dtp, tau[j, k], rtol=1e-6, atol=1e-8 * float(jnp.max(jnp.abs(tau))))


@pytest.mark.slow
def test_float32_close_to_float64():
    L = 0.05
    tips = {}
    for dtype in (jnp.float32, jnp.float64):
        scene, _ = p1(20, dtype=dtype)
        sol = jb.simulate(scene, jb.ExplicitLGVI(dt=1e-5), t1=0.3)
        assert sol.tip.dtype == dtype
        tips[dtype] = np.asarray(sol.tip[-1], np.float64)
    assert np.linalg.norm(tips[jnp.float32] - tips[jnp.float64]) < 2e-3 * L


@pytest.mark.slow
def test_vmap_over_scenes_equals_loop():
    Es = jnp.array([3e6, 5e6, 8e6])

    def run(E):
        rod = jb.Rod.straight(0.05, 8, jb.CircularSection(1e-3), jb.Material(E=E, nu=0.5, rho=2000.0))
        scene = jb.Scene(rod, gravity=jnp.array([0.0, 0.0, -9.81]))
        return jb.simulate(scene, jb.ExplicitLGVI(dt=2e-5, check_stability=False), t1=0.01, ts=[0.005, 0.01]).states.phi

    batched = jax.vmap(run)(Es)
    looped = jnp.stack([run(E) for E in Es])
    np.testing.assert_allclose(batched, looped, rtol=1e-12, atol=1e-15)


@pytest.mark.slow
def test_dt_above_stability_estimate_is_reported():
    scene, _ = p1(50)
    with pytest.raises(ValueError, match=r"stability estimate dt_max = 1\.[0-9]+e-05"):
        jb.simulate(scene, jb.ExplicitLGVI(dt=5e-5), t1=0.01)


def test_nan_rollout_reports_step_and_time():
    scene, _ = p1(10)
    with pytest.raises(jb.SimulationError, match=r"at step \d+ \(t = [0-9.e-]+ s\)"):
        jb.simulate(scene, jb.ExplicitLGVI(dt=2e-4, check_stability=False), t1=0.2)
    sol = jb.simulate(scene, jb.ExplicitLGVI(dt=2e-4, check_stability=False), t1=0.2, throw=False)
    assert int(sol.failed_step) > 0 or int(sol.unconverged_step) > 0


def test_moving_base_follows_prescribed_motion():
    rod = soft_rod(8)
    motion = lambda t: (jnp.array([0.0, 0.0, 0.002 * jnp.sin(30 * t)]), lie.exp_so3(jnp.array([0.0, 0.0, 0.1 * t])))
    scene = jb.Scene(rod, left=jb.Clamped(motion=motion))
    sol = jb.simulate(scene, jb.ExplicitLGVI(dt=2e-5), t1=0.05, ts=[0.05])
    np.testing.assert_allclose(sol.states.phi[-1, 0], motion(0.05)[0], atol=1e-15)
    np.testing.assert_allclose(sol.states.R[-1, 0], motion(0.05)[1], atol=1e-14)
    np.testing.assert_allclose(sol.states.v[-1, 0, 2], 0.002 * 30 * np.cos(1.5), rtol=1e-10)
    np.testing.assert_allclose(sol.states.omega[-1, 0], [0, 0, 0.1], atol=1e-12)


@pytest.mark.slow
def test_mesh_too_coarse_is_reported():
    # a full roll-up (M = 2πEI/ℓ) on two elements needs relative rotations of π between neighbours
    rod = soft_rod(2)
    EI, L = float(rod.K[0, 1]), float(rod.length)
    scene = jb.Scene(rod, loads=(jb.EndMoment(jnp.array([0.0, -2 * np.pi * EI / L, 0.0])),), drag=jb.Drag(c=0.05))
    with pytest.raises(jb.SimulationError, match="mesh too coarse at step"):
        jb.simulate(scene, jb.ExplicitLGVI(dt=2e-5), t1=0.2)
    sol = jb.simulate(scene, jb.ExplicitLGVI(dt=2e-5), t1=0.2, throw=False)
    assert int(sol.coarse_step) > 0
