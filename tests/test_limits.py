"""Limits the full 3D discrete model must reproduce (issue 6, item 3), against analytic answers:

* the elastic string (the seed's (4.2), corrected: ∂ttφ = (EA/ρA)∂xxφ − g e_z) — rotations frozen
  by a rotary inertia 10¹⁶ times the physical one, isotropic C = EA·I, K = 0;
* the unbound beam (4.3), C = K = 0: sections fall and turn independently (free fall exactly,
  each section a rigid body in the field, against a numpy RK4 solution);
* small-amplitude waves about the straight rest state: axial and torsional waves of a
  clamped–free rod, the linear Timoshenko beam (pinned–pinned, closed-form frequency equation,
  with its shear–rotation coupling and mode shapes), and Euler–Bernoulli as the slender limit.

The seed's linearised (4.33), (4.37), (4.45)–(4.50) drop terms and are not used."""

import jax
import jax.numpy as jnp
import numpy as np

import jaxbeam as jb
from jaxbeam.geometry import lie


def straight_nodes(n, length):
    x = np.linspace(0.0, length, n + 1)
    return np.stack([x, 0 * x, 0 * x], -1), np.broadcast_to(np.eye(3), (n + 1, 3, 3))


def zero_crossing_omega(t, y):
    """Angular frequency from the interpolated downward zero crossings of ``y(t)``."""
    i = np.where((y[:-1] > 0) & (y[1:] <= 0))[0]
    tc = t[i] + (t[i + 1] - t[i]) * y[i] / (y[i] - y[i + 1])
    assert len(tc) >= 8, len(tc)
    return 2 * np.pi * (len(tc) - 1) / (tc[-1] - tc[0])


def families(rod, shapes):
    """Mass-weighted share of each mode's kinetic norm in (axial x, bending in x–y (v, θ_z),
    bending in x–z (w, θ_y), torsion θ_x, remaining rotations), (k, 5)."""
    m, J, s = np.asarray(rod.node_mass()), np.asarray(rod.node_inertia()), np.asarray(shapes)
    e = np.stack([
        m * s[:, :, 0] ** 2,
        m * s[:, :, 1] ** 2 + J[:, 2] * s[:, :, 5] ** 2,
        m * s[:, :, 2] ** 2 + J[:, 1] * s[:, :, 4] ** 2,
        J[:, 0] * s[:, :, 3] ** 2,
    ], -1).sum(1)
    return e / e.sum(-1, keepdims=True)


def family_omegas(rod, modes, k, share=0.999):
    """Sorted angular frequencies of the modes whose norm lies (≥ ``share``) in family ``k``."""
    f = families(rod, modes.shapes)
    w = np.asarray(modes.omega)
    return np.sort(w[f[:, k] >= share]), f


# ------------------------------------------------------------------ elastic string (4.2)
EA_S, RHOA_S, L_S, N_S = 100.0, 0.01, 1.0, 16
C_S = np.sqrt(EA_S / RHOA_S)  # 100 m/s
BIG_J = 1e16


def string_rod(n=N_S):
    """Isotropic C = EA·I, K = 0, rotary inertia ×BIG_J: the rotations stay frozen on the time
    scales here (the shape error their drift causes scales as 1/BIG_J: 2e-4 of the sag at 10¹²,
    2e-8 at 10¹⁶)."""
    phi, R = straight_nodes(n, L_S)
    rhoJ = np.tile(BIG_J * RHOA_S * np.array([2e-6, 1e-6, 1e-6]), (n, 1))
    return jb.Rod.from_rest_shape(phi, R, EA=EA_S, GA=EA_S, GJ=0.0, EI=0.0, rhoA=RHOA_S, rhoJ=rhoJ,
                                  allow_zero_stiffness=True)


def test_string_standing_wave_frequencies():
    """Pinned–pinned string: every translational mode frequency equals the lumped-mass string's
    exact discrete value (2c/h) sin(kπh/2ℓ) (axial and both transverse directions: one speed for
    isotropic C), i.e. c·kπ/ℓ up to the second-order dispersion (kπh/ℓ)²/24; mode shapes
    sin(kπx/ℓ)."""
    rod = string_rod()
    scene = jb.Scene(rod, left=jb.Pinned(), right=jb.Pinned())
    modes = jb.natural_modes(scene, n_modes=6 * (N_S + 1))
    m, J, s = np.asarray(rod.node_mass()), np.asarray(rod.node_inertia()), np.asarray(modes.shapes)
    et = np.sum(m[None, :, None] * s[:, :, :3] ** 2, (1, 2))
    er = np.sum(J[None] * s[:, :, 3:] ** 2, (1, 2))
    trans = et / (et + er) > 0.5
    assert trans.sum() == 3 * (N_S - 1)  # interior nodes × 3 directions
    w = np.sort(np.asarray(modes.omega)[trans])
    h = L_S / N_S
    k = np.arange(1, N_S)
    disc = 2 * C_S / h * np.sin(k * np.pi * h / (2 * L_S))
    np.testing.assert_allclose(w.reshape(-1, 3), np.repeat(disc[:, None], 3, 1), rtol=1e-6)
    cont = C_S * k[:4] * np.pi / L_S
    rel = np.abs(w.reshape(-1, 3)[:4, 0] / cont - 1)
    bound = (k[:4] * np.pi * h / L_S) ** 2 / 24
    assert np.all(rel <= 1.01 * bound), (rel, bound)
    # shapes: each of the three modes at ω₂ is sin(2πx/ℓ) times a constant direction (the triplet
    # may mix directions): share of the displacement field in span{sin(2πx/ℓ) ⊗ e_d}
    x = np.asarray(rod.rest_phi[:, 0])
    target = np.sin(2 * np.pi * x / L_S)
    idx = np.nonzero(trans & np.isclose(np.asarray(modes.omega), disc[1], rtol=1e-6))[0]
    assert idx.size == 3
    for i in idx:
        u = s[i, :, :3]
        mac = np.sum((target @ u) ** 2) / ((target @ target) * np.sum(u * u))
        assert mac > 0.999999, mac


def test_string_rollout_sag_and_waves():
    """Explicit rollout of the string under gravity (−z) from the exact sag parabola
    z = −(ρA g/2EA) x(ℓ−x), with a transverse mode-1 (y) and an axial mode-2 (x) displacement:
    z stays on the parabola, and x, y follow the exact Störmer–Verlet solution of the discrete
    wave equation (cos(ω̃Δt) = 1 − (ωΔt)²/2); the measured frequency is c·π/ℓ to O(h²)."""
    g = 9.81
    rod = string_rod()
    scene = jb.Scene(rod, left=jb.Pinned(), right=jb.Pinned(), gravity=jnp.array([0.0, 0.0, -g]))
    x = np.asarray(rod.rest_phi[:, 0])
    sag = -RHOA_S * g / (2 * EA_S) * x * (L_S - x)
    A, B = 1e-3 * L_S, 2e-4 * L_S
    phi0 = np.stack([x + B * np.sin(2 * np.pi * x / L_S), A * np.sin(np.pi * x / L_S), sag], -1)
    x0 = scene.initial_state(phi=phi0)
    h = L_S / N_S
    w1, w2 = (2 * C_S / h * np.sin(k * np.pi * h / (2 * L_S)) for k in (1, 2))
    dt = 2e-4  # ω_max Δt = (2c/h)Δt ≈ 0.64 < 2
    T = 10 * 2 * np.pi / w1
    n = int(np.ceil(T / dt / 10)) * 10
    sol = jb.simulate(scene, jb.ExplicitLGVI(dt=dt, check_stability=False), x0, t1=n * dt, save_every=2,
                      checkpoint=jb.checkpointing.NoCheckpoint())
    t = np.asarray(sol.ts)
    phi = np.asarray(sol.states.phi)
    verlet = lambda w: np.arccos(1 - 0.5 * (w * dt) ** 2) / dt
    exact_y = A * np.sin(np.pi * x / L_S)[None] * np.cos(verlet(w1) * t)[:, None]
    exact_x = x[None] + B * np.sin(2 * np.pi * x / L_S)[None] * np.cos(verlet(w2) * t)[:, None]
    assert np.max(np.abs(phi[:, :, 2] - sag[None])) < 1e-6 * np.max(np.abs(sag))
    assert np.max(np.abs(phi[:, :, 1] - exact_y)) < 1e-6 * A
    assert np.max(np.abs(phi[:, :, 0] - exact_x)) < 1e-6 * B
    wm = zero_crossing_omega(t, phi[:, N_S // 2, 1])
    rel = abs(wm / (C_S * np.pi / L_S) - 1)
    assert rel < 1.1 * (np.pi * h / L_S) ** 2 / 24 + 1e-4, rel


# ------------------------------------------------------------------ unbound beam (4.3)
MU_U = np.array([0.02, 0.0, 0.005])  # dipole per length (A·m), material frame
RHOJ_U = np.array([2e-6, 1e-6, 1e-6])  # kg·m (symmetric top: J_y = J_z)
B_U = np.array([0.0, 0.003, 0.01])  # T
G_U = np.array([0.0, 0.0, -9.81])


def _hat(w):
    z = np.zeros(w.shape[:-1])
    return np.stack([np.stack([z, -w[..., 2], w[..., 1]], -1), np.stack([w[..., 2], z, -w[..., 0]], -1),
                     np.stack([-w[..., 1], w[..., 0], z], -1)], -2)


def rigid_body_rk4(R, w, T, dt):
    """Each section as a free rigid body in the uniform field: Ṙ = R ŵ,
    J ẇ + w × J w = μ × Rᵀb (numpy RK4, all sections at once, projected back onto SO(3))."""
    def rhs(R, w):
        tau = np.cross(MU_U, np.einsum("nji,j->ni", R, B_U))
        return R @ _hat(w), (tau - np.cross(w, RHOJ_U * w)) / RHOJ_U

    for _ in range(int(round(T / dt))):
        k1 = rhs(R, w)
        k2 = rhs(R + dt / 2 * k1[0], w + dt / 2 * k1[1])
        k3 = rhs(R + dt / 2 * k2[0], w + dt / 2 * k2[1])
        k4 = rhs(R + dt * k3[0], w + dt * k3[1])
        R = R + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        w = w + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    u, _, vt = np.linalg.svd(R)
    return u @ vt, w


def test_unbound_beam_sections_fall_and_turn_independently():
    """C = K = 0 (allowed explicitly): with random initial rotations, velocities and spins, every
    node falls exactly as φ₀ + v₀t + ½gt² (Störmer–Verlet is exact for a constant force) and every
    section turns as an independent magnetised rigid body (a 3D compass/symmetric top), second
    order in Δt against RK4."""
    n, L = 6, 0.1
    phi0, R0 = straight_nodes(n, L)
    rod = jb.Rod.from_rest_shape(phi0, R0, EA=0.0, GA=0.0, GJ=0.0, EI=0.0, rhoA=0.01,
                                 rhoJ=np.tile(RHOJ_U, (n, 1)), mu=MU_U, allow_zero_stiffness=True)
    scene = jb.Scene(rod, left=jb.Free(), right=jb.Free(), gravity=jnp.asarray(G_U),
                     field=jb.UniformField(jnp.asarray(B_U)))
    rng = np.random.default_rng(0)
    Ri = np.asarray(jax.vmap(lie.exp_so3)(jnp.asarray(rng.normal(size=(n + 1, 3)))))
    v0, w0 = 0.1 * rng.normal(size=(n + 1, 3)), 3.0 * rng.normal(size=(n + 1, 3))
    x0 = jb.RodState(jnp.asarray(phi0), jnp.asarray(Ri), jnp.asarray(v0), jnp.asarray(w0))
    T = 1.0  # ≈ 2.3 periods of the small-angle compass frequency √(|μ||b|/J) = 14.7 rad/s
    Rr, wr = rigid_body_rk4(Ri, w0, T, 5e-4)
    errs = []
    for dt in (2e-3, 1e-3):
        # sections are unbound: neighbours may turn by any angle, so the coarse-mesh flag (which
        # guards the curvature log) is not an error here; non-finite or unconverged steps are
        sol = jb.simulate(scene, jb.ExplicitLGVI(dt=dt, check_stability=False), x0, t1=T, throw=False)
        assert int(sol.failed_step) < 0 and int(sol.unconverged_step) < 0
        last = jax.tree.map(lambda a: np.asarray(a[-1]), sol.states)
        np.testing.assert_allclose(last.phi, phi0 + v0 * T + 0.5 * G_U * T**2, rtol=0, atol=1e-12)
        np.testing.assert_allclose(last.v, v0 + G_U * T, rtol=0, atol=1e-11)
        errs.append(max(np.abs(last.R - Rr).max(), np.abs(last.omega - wr).max() / np.abs(wr).max()))
    assert errs[1] < 2e-2, errs
    assert 1.8 < np.log2(errs[0] / errs[1]) < 2.2, errs


# ------------------------------------------------------------------ linear waves about rest
L_T = 1.0
MAT_T = jb.Material(E=1e9, nu=0.3, rho=1000.0)
SEC_T = jb.RectangularSection(0.05, 0.08)  # ℓ/height = 12.5: shear and rotary inertia matter
NS_T = (8, 16, 32)


def timoshenko_rod(n):
    return jb.Rod.straight(L_T, n, SEC_T, MAT_T, shear_correction=5 / 6)


def timoshenko_pinned(k, EI, kGA, rhoA, rhoI):
    """Both roots ω (bending, shear branch) of the pinned–pinned Timoshenko beam
    ρA w_tt = kGA(w″ − θ′), ρI θ_tt = EI θ″ + kGA(w′ − θ) for w = W sin(qx), θ = Θ cos(qx),
    q = kπ/ℓ: (kGA q² − ρAω²)(EI q² + kGA − ρIω²) = (kGA q)², and the ratio Θ/W."""
    q = k * np.pi / L_T
    a = rhoA * rhoI
    b = -(rhoA * (EI * q * q + kGA) + rhoI * kGA * q * q)
    c = kGA * q * q * EI * q * q
    d = np.sqrt(b * b - 4 * a * c)
    w = np.sqrt(np.array([(-b - d) / (2 * a), (-b + d) / (2 * a)]))
    return w, (kGA * q * q - rhoA * w**2) / (kGA * q)


def plane_data(rod, plane):
    """(EI, kGA, ρI, w index, rotation index, sign of θ_timo) for bending in x–z or x–y."""
    if plane == "xz":  # w along z, section rotation about y: w′ ≈ −θ_y
        return float(rod.K[0, 1]), float(rod.C[0, 2]), float(rod.rhoJ[0, 1]), 2, 4, -1.0
    return float(rod.K[0, 2]), float(rod.C[0, 1]), float(rod.rhoJ[0, 2]), 1, 5, 1.0  # v, θ_z: v′ ≈ θ_z


def test_timoshenko_pinned_pinned_frequencies_order_two_and_shapes():
    """Pinned–pinned Timoshenko beam (ℓ/h = 12.5, both bending planes, I_y ≠ I_z): the first
    two bending frequencies converge to the closed-form roots at second order in h, the third
    and the first shear-branch frequency agree at N = 32, Euler–Bernoulli is measurably off,
    and the modes are the Timoshenko eigenvectors (w ∝ sin, θ ∝ cos with the coupled amplitude
    ratio Θ/W, not Euler–Bernoulli's q; MAC ≥ 0.999)."""
    errs = {}
    for n in NS_T:
        rod = timoshenko_rod(n)
        modes = jb.natural_modes(jb.Scene(rod, left=jb.Pinned(), right=jb.Pinned()), n_modes=6 * (n + 1))
        rhoA = float(rod.rhoA[0])
        x = np.asarray(rod.rest_phi[:, 0])
        for fam, plane in ((2, "xz"), (1, "xy")):
            EI, kGA, rhoI, iw, ir, sg = plane_data(rod, plane)
            w, f = family_omegas(rod, modes, fam)
            for k in (1, 2, 3):
                (wb, ws), (rb, rs) = timoshenko_pinned(k, EI, kGA, rhoA, rhoI)
                errs[plane, k, n] = abs(w[k - 1] / wb - 1)
                if n == NS_T[-1]:
                    # Euler–Bernoulli (no shear, no rotary inertia) is off by far more than the error
                    web = (k * np.pi / L_T) ** 2 * np.sqrt(EI / rhoA)
                    assert abs(web / wb - 1) > 10 * errs[plane, k, n], (plane, k, web, wb, errs[plane, k, n])
                    if k == 1:  # the shear-branch root q = π/ℓ is resolved too, with its shape
                        j = int(np.argmin(np.abs(w / ws - 1)))
                        assert abs(w[j] / ws - 1) < 3e-3, (w[j], ws)
                        i = np.nonzero((f[:, fam] >= 0.999) & np.isclose(np.asarray(modes.omega), w[j]))[0][0]
                        sh = np.asarray(modes.shapes[i])
                        q = np.pi / L_T
                        sw, cw = np.sin(q * x), np.cos(q * x)
                        ratio = (sg * sh[:, ir] @ cw / (cw @ cw)) / (sh[:, iw] @ sw / (sw @ sw))
                        assert abs(ratio / rs - 1) < 2e-2, (plane, ratio, rs)
                if n == NS_T[-1] and k in (1, 2):  # mode shape of the bending branch
                    i = np.nonzero((f[:, fam] >= 0.999) & np.isclose(np.asarray(modes.omega), w[k - 1]))[0][0]
                    s = np.asarray(modes.shapes[i])
                    q = k * np.pi / L_T
                    sw, cw = np.sin(q * x), np.cos(q * x)
                    got = np.concatenate([s[:, iw], sg * s[:, ir]])
                    ref = np.concatenate([sw, rb * cw])
                    Mw = np.concatenate([np.asarray(rod.node_mass()), np.asarray(rod.node_inertia()[:, ir - 3])])
                    mac = (got @ (Mw * ref)) ** 2 / ((got @ (Mw * got)) * (ref @ (Mw * ref)))
                    assert mac >= 0.999, (plane, k, mac)
                    # shear–rotation coupling in the shape: the section rotation lags the slope,
                    # Θ/W = q(1 − ρAω²/(kGA q²)), not Euler–Bernoulli's Θ/W = q
                    ratio = (sg * s[:, ir] @ cw / (cw @ cw)) / (s[:, iw] @ sw / (sw @ sw))
                    assert abs(ratio / rb - 1) < min(4e-3, 0.5 * abs(q / rb - 1)), (plane, k, ratio, rb, q)
    for plane in ("xz", "xy"):
        assert errs[plane, 1, 32] < 8e-4 and errs[plane, 2, 32] < 3e-3 and errs[plane, 3, 32] < 6e-3, errs
        for k in (1, 2):
            for a, b in zip(NS_T[:-1], NS_T[1:]):
                p = np.log2(errs[plane, k, a] / errs[plane, k, b])
                assert 1.8 < p < 2.2, (plane, k, a, b, p, errs)


def test_axial_torsion_waves_and_euler_bernoulli_limit_clamped_free():
    """Clamped–free rod, N = 32: axial ω_k = (2k−1)π/(2ℓ)·√(EA/ρA) and torsional
    (2k−1)π/(2ℓ)·√(GJ/ρI_p) within the second-order dispersion bound ((2k−1)πh/2ℓ)²/24; the first
    two bending frequencies tend to Euler–Bernoulli (β₁ℓ = 1.8751, β₂ℓ = 4.6941) as ℓ/r grows
    (the shear/rotary-inertia deficit falls ∝ (r/ℓ)² until the mesh error is left)."""
    n, L = 32, 1.0
    h = L / n
    dev = {}
    for slender in (10.0, 30.0, 100.0):
        r = L / slender
        rod = jb.Rod.straight(L, n, jb.CircularSection(r), jb.Material(E=1e9, nu=0.3, rho=1000.0),
                              shear_correction=0.9)
        modes = jb.natural_modes(jb.Scene(rod), n_modes=6 * n)
        EA, GJ, EI = float(rod.C[0, 0]), float(rod.K[0, 0]), float(rod.K[0, 1])
        rhoA, rhoIp = float(rod.rhoA[0]), float(rod.rhoJ[0, 0])
        if slender == 10.0:
            k = np.arange(1, 4)
            for fam, c in ((0, np.sqrt(EA / rhoA)), (3, np.sqrt(GJ / rhoIp))):
                w, _ = family_omegas(rod, modes, fam)
                ref = (2 * k - 1) * np.pi / (2 * L) * c
                rel = np.abs(w[:3] / ref - 1)
                assert np.all(rel <= 1.05 * ((2 * k - 1) * np.pi * h / (2 * L)) ** 2 / 24), (fam, rel)
                assert np.all(w[:3] < ref)  # lumped-mass dispersion lowers them
        f = families(rod, modes.shapes)  # circular section: the two bending planes are degenerate
        wb = np.sort(np.asarray(modes.omega)[f[:, 1] + f[:, 2] >= 0.999])
        np.testing.assert_allclose(wb[0:6:2], wb[1:6:2], rtol=1e-8)
        wb = wb[::2]
        web = np.array([1.8751040687, 4.6940911330]) ** 2 * np.sqrt(EI / (rhoA * L**4))
        dev[slender] = wb[:2] / web - 1
    d = {s: np.abs(v) for s, v in dev.items()}
    assert np.all(d[10.0] > 3 * d[30.0]) and np.all(d[30.0] > d[100.0]), dev
    assert np.all(np.array([dev[s] for s in dev]) < 0), dev  # Timoshenko and mesh lower them
    assert d[100.0][0] < 8e-4 and d[100.0][1] < 3e-3, dev
    # deficit = mesh error + a·(r/ℓ)²: fitted on ℓ/r = 30, 100, it predicts ℓ/r = 10 within 10 %
    s2 = np.array([30.0, 100.0]) ** -2.0
    a_fit = (d[30.0][0] - d[100.0][0]) / (s2[0] - s2[1])
    pred = d[100.0][0] - a_fit * s2[1] + a_fit / 100.0
    assert abs(pred / d[10.0][0] - 1) < 0.1, (pred, d[10.0][0])
    # the thick rod is 1–3 % below Euler–Bernoulli: the model is not an Euler–Bernoulli beam
    assert 5e-3 < d[10.0][0] < 3e-2, dev


def test_timoshenko_frequency_from_rollout():
    """Dynamics, not the eigen-solver: start the pinned–pinned beam (N = 16) in the continuum
    Timoshenko mode 1 (w = A sin(πx/ℓ), θ = A·(Θ/W) cos(πx/ℓ), A = 1e-5 ℓ) and measure ω from
    interpolated zero crossings of the midspan deflection over 10 periods (ExplicitLGVI)."""
    n = NS_T[1]
    rod = timoshenko_rod(n)
    scene = jb.Scene(rod, left=jb.Pinned(), right=jb.Pinned())
    EI, kGA, rhoI, _, _, _ = plane_data(rod, "xz")
    (wb, _), (rb, _) = timoshenko_pinned(1, EI, kGA, float(rod.rhoA[0]), rhoI)
    x = np.asarray(rod.rest_phi[:, 0])
    A = 1e-5 * L_T
    q = np.pi / L_T
    phi = np.stack([x, 0 * x, A * np.sin(q * x)], -1)
    th = -A * rb * np.cos(q * x)  # θ_y = −θ_timo
    R = jax.vmap(lambda a: lie.exp_so3(jnp.array([0.0, 1.0, 0.0]) * a))(jnp.asarray(th))
    x0 = scene.initial_state(phi=phi, R=R)
    h = L_T / n  # half the analytic explicit limit min(h/c, 2√(ρI/kGA))
    dt_max = 0.5 * min(h / np.sqrt(float(rod.C[0, 0] / rod.rhoA[0])), 2 * np.sqrt(rhoI / kGA))
    T = 10.5 * 2 * np.pi / wb
    steps = int(np.ceil(T / dt_max / 4)) * 4
    dt = T / steps
    sol = jb.simulate(scene, jb.ExplicitLGVI(dt=dt, check_stability=False), x0, t1=steps * dt, save_every=4,
                      checkpoint=jb.checkpointing.NoCheckpoint())
    wm = zero_crossing_omega(np.asarray(sol.ts), np.asarray(sol.states.phi[:, n // 2, 2]))
    rel = abs(wm / wb - 1)
    # N = 16 modal error of this mode is 1.6e-3 (test above); the time discretisation adds ≪ that
    assert rel < 2.5e-3, (wm, wb, rel)
