"""Magnetic actuation as built: coils linear in their currents, external permanent magnets,
discrete magnets on the device, bounds and units — against closed forms, Magpylib (numpy) and
the elastica of a cantilever with a rigid tip magnet."""

import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import rk4
from scipy.optimize import brentq
from scipy.special import ellipe as sp_ellipe
from scipy.special import ellipkm1

import jaxbeam as jb
from jaxbeam.environment import bounds, coils, elliptic, magnets
from jaxbeam.environment.fields import MU0
from jaxbeam.geometry import lie, poses
from jaxbeam.io import units
from jaxbeam.model import devices
from jaxbeam.model.energy import magnetic_energy, magnetic_forces
from jaxbeam.statics import solve_static

magpy = pytest.importorskip("magpylib")
from scipy.spatial.transform import Rotation  # noqa: E402

# Magpylib uses scipy's CODATA μ₀, jaxbeam μ₀ = 4π·1e-7 (1.3e-10 apart): the field of a current
# or a dipole moment is compared through Magpylib's H (B = μ₀H there); a magnet's B depends on its
# polarisation only and is compared directly.
MU0_NP = 4e-7 * np.pi


@eqx.filter_jit
def _field_at(f, pts, t):
    return jax.vmap(lambda x: f(x, t))(pts)


def field_at(f, pts, t=0.0):
    return np.asarray(_field_at(f, jnp.asarray(pts), jnp.asarray(t, float)))


def magpy_B(src, pts):
    """Magpylib's field of a current or dipole source with jaxbeam's μ₀."""
    return src.getH(pts) * MU0_NP


def rel(a, b):
    return float(np.max(np.linalg.norm(a - b, axis=-1)) / np.max(np.linalg.norm(b, axis=-1)))


def central_jacobian(f, x, e):
    cols = [(f(x + e * d) - f(x - e * d)) / (2 * e) for d in np.eye(3)]
    return np.stack(cols, -1)


RNG = np.random.default_rng(7)
POS = np.array([0.003, 0.001, -0.002])
ROTVEC = np.array([0.3, -0.5, 0.8])


# ------------------------------------------------------------------------------ elliptic
def test_elliptic_integrals_against_scipy():
    """K and E by Bulirsch's cel (ten AGM steps) agree with scipy to round-off for
    m ∈ [0, 1 − 1e-30], and their derivatives are finite and match dK/dm = (E − (1−m)K)/(2m(1−m))."""
    m = np.concatenate([np.linspace(0.0, 0.999, 40), 1 - np.logspace(-3, -15, 13)])
    kc = np.sqrt(1 - m)
    K = np.asarray(elliptic.cel(kc, 1.0, 1.0, 1.0))
    E = np.asarray(elliptic.ellipe(m))
    np.testing.assert_allclose(K, ellipkm1(kc**2), rtol=5e-16 * 4)
    np.testing.assert_allclose(E, sp_ellipe(m), rtol=5e-16 * 4)
    mm = m[1:-5]
    dK = np.asarray(jax.vmap(jax.grad(elliptic.ellipk))(jnp.asarray(mm)))
    Km, Em = ellipkm1(1 - mm), sp_ellipe(mm)
    np.testing.assert_allclose(dK, (Em - (1 - mm) * Km) / (2 * mm * (1 - mm)), rtol=1e-11)


# ------------------------------------------------------------------------------ coils
def test_loop_on_axis_and_off_axis_against_magpylib():
    """Loop field on the axis equals μ₀IR²/(2(R²+z²)^{3/2}) to round-off; off the axis, at 300
    random points around a tilted, shifted loop, Magpylib's to 1e-14 of the largest field."""
    a, I = 0.05, 2.5
    loop = coils.LoopCoil(a, current=I)
    z = np.linspace(-0.2, 0.2, 21)
    B = field_at(loop, np.stack([0 * z, 0 * z, z], -1))
    np.testing.assert_allclose(B[:, 2], MU0 * I * a**2 / (2 * (a**2 + z**2) ** 1.5), rtol=4e-16)
    assert np.all(B[:, :2] == 0)
    n = Rotation.from_rotvec(ROTVEC).apply([0, 0, 1.0])
    tilted = coils.LoopCoil(a, centre=POS, axis=n, current=I)
    pts = RNG.normal(size=(300, 3)) * 0.06
    src = magpy.current.Circle(current=I, diameter=2 * a, position=POS, orientation=Rotation.from_rotvec(ROTVEC))
    assert rel(field_at(tilted, pts), magpy_B(src, pts)) < 1e-14


@pytest.mark.slow
def test_loop_smooth_on_and_near_axis():
    """First and second derivatives of the loop field on its axis (where the exact expression in
    r has 0/0 derivatives) are finite and match central differences, and value and Jacobian are
    continuous across the switch to the near-axis series."""
    a = 0.05
    loop = coils.LoopCoil(a)
    f = eqx.filter_jit(loop.unit_field)
    x0 = jnp.array([0.0, 0.0, 0.02])
    J = np.asarray(eqx.filter_jit(jax.jacfwd(loop.unit_field))(x0))
    Jfd = central_jacobian(lambda x: np.asarray(f(x)), np.asarray(x0), 1e-6)
    np.testing.assert_allclose(J, Jfd, rtol=1e-8, atol=1e-9 * np.abs(J).max())
    H = np.asarray(jax.jit(jax.hessian(lambda x: loop.unit_field(x)[2]))(x0))
    e = 1e-4
    fd2 = (f(x0 + jnp.array([e, 0, 0]))[2] - 2 * f(x0)[2] + f(x0 - jnp.array([e, 0, 0]))[2]) / e**2
    assert np.all(np.isfinite(H))
    np.testing.assert_allclose(H[0, 0], float(fd2), rtol=1e-5)
    np.testing.assert_allclose(np.trace(H), 0.0, atol=1e-12 * np.abs(H).max())  # ∇²B_z = 0
    # both sides of the switch to the series at r = 1e-4 a agree with Magpylib
    src = magpy.current.Circle(current=1.0, diameter=2 * a)
    for r in (0.99e-4 * a, 1.01e-4 * a):
        x = np.array([r, 0.0, 0.02])
        np.testing.assert_allclose(np.asarray(f(jnp.asarray(x))), magpy_B(src, x), rtol=1e-13, atol=1e-25)
    # the centre
    np.testing.assert_allclose(np.asarray(f(jnp.zeros(3))), [0, 0, MU0 / (2 * a)], rtol=1e-15)
    assert np.all(np.isfinite(np.asarray(eqx.filter_jit(jax.jacfwd(loop.unit_field))(jnp.zeros(3)))))


@pytest.mark.slow
def test_helmholtz_and_maxwell_pairs():
    """Helmholtz pair: B(0) = (4/5)^{3/2} μ₀NI/R, with ∂²B_z/∂z² = 0 there, so the deviation
    along the axis is fourth order in z. Maxwell pair: B(0) = 0 and ∂B_z/∂z = 3μ₀NIR²d/(R²+d²)^{5/2}
    (d = √3R/2) with ∂³B_z/∂z³ = 0."""
    Rc, N, I = 0.1, 50.0, 3.0
    hh = coils.helmholtz_pair(Rc, N, current=I)
    B0 = float(hh(jnp.zeros(3), 0.0)[2])
    np.testing.assert_allclose(B0, (4 / 5) ** 1.5 * MU0 * N * I / Rc, rtol=1e-14)
    bz = jax.jit(lambda z: hh(jnp.array([0.0, 0.0, z]), 0.0)[2])
    d2 = float(jax.jit(jax.grad(jax.grad(bz)))(0.0))
    assert abs(d2) * Rc**2 / B0 < 1e-13
    dev = [abs(float(bz(z)) - B0) / B0 for z in (0.1 * Rc, 0.05 * Rc)]
    assert 15.5 < dev[0] / dev[1] < 16.5, dev
    mx = coils.maxwell_pair(Rc, N, current=I)
    gz = jax.jit(lambda z: mx(jnp.array([0.0, 0.0, z]), 0.0)[2])
    d = np.sqrt(3) / 2 * Rc
    assert abs(float(gz(0.0))) < 1e-20
    np.testing.assert_allclose(float(jax.jit(jax.grad(gz))(0.0)), 3 * MU0 * N * I * Rc**2 * d / (Rc**2 + d**2) ** 2.5, rtol=1e-14)
    G = np.asarray(jax.jit(jax.jacfwd(lambda x: mx(x, 0.0)))(jnp.zeros(3)))
    np.testing.assert_allclose(G, np.diag([-0.5, -0.5, 1.0]) * G[2, 2], atol=1e-14 * abs(G[2, 2]))
    assert abs(float(jax.jit(jax.grad(jax.grad(jax.grad(gz))))(0.0))) * Rc**2 / G[2, 2] < 1e-12


def test_coil_system_linear_in_currents():
    """B(x)(aI₁ + bI₂) = aB(x)I₁ + bB(x)I₂ to round-off for a system of loop, pack, solenoid and
    dipole-model coils; keyframed currents interpolate; a wrong current count is refused."""
    cs = [coils.LoopCoil(0.05, centre=(0.1, 0, 0), axis=(-1, 0, 0), turns=100),
          coils.LoopPack.thick(0.02, 0.04, 0.05, 200, 2, 3, centre=(0, 0.1, 0), axis=(0, -1, 0.2)),
          coils.SheetSolenoid(0.03, 0.08, 300, centre=(0, 0, -0.12)),
          coils.DipoleCoil.from_directions([[0.0, -0.1, 0.05], [0.01, -0.11, 0.05]], [[0, 1, 0], [0, 1, 1]], [1e-3, 2e-3])]
    I1, I2 = np.array([1.0, -2.0, 0.5, 3.0]), np.array([-0.3, 0.7, 2.0, -1.0])
    pts = RNG.normal(size=(50, 3)) * 0.02
    B = lambda I: field_at(coils.CoilSystem(cs, I), pts)
    a, b = 1.7, -0.6
    lhs, rhs = B(a * I1 + b * I2), a * B(I1) + b * B(I2)
    assert rel(lhs, rhs) < 1e-15
    U = np.asarray(jax.vmap(coils.CoilSystem(cs, I1).unit_fields)(jnp.asarray(pts)))
    assert rel(U @ I1, B(I1)) < 1e-15
    kf = coils.CoilSystem(cs, coils.KeyframeCurrents([0.0, 1.0], [I1, I2]))
    assert kf.time_varying
    np.testing.assert_allclose(field_at(kf, pts, 0.25), B(0.75 * I1 + 0.25 * I2), rtol=1e-13, atol=1e-20)
    with pytest.raises(ValueError, match="currents: expected 4"):
        coils.CoilSystem(cs, I1[:3])
    with pytest.raises(ValueError, match="currents: expected 4"):
        coils.CoilSystem(cs, coils.FunctionCurrents(lambda t: jnp.ones(5), 5))


def test_solenoid_as_loops_converges_to_sheet():
    """A solenoid of n loops converges to the closed-form current sheet at second order (away
    from the winding); the sheet's centre field is μ₀(N/L)I·(L/2)/√((L/2)²+a²)."""
    a, Ls, N = 0.02, 0.06, 400.0
    sheet = coils.SheetSolenoid(a, Ls, N)
    np.testing.assert_allclose(float(sheet(jnp.zeros(3), 0.0)[2]), MU0 * N / Ls * 0.5 * Ls / np.hypot(0.5 * Ls, a),
                               rtol=1e-14)
    pts = np.array([[0.005, 0.0, 0.01], [0.03, 0.01, 0.02], [0.0, 0.0, 0.05], [0.01, -0.004, -0.002]])
    ref = field_at(sheet, pts)
    err = [rel(field_at(coils.LoopPack.solenoid(a, Ls, N, n), pts), ref) for n in (40, 80)]
    assert err[1] < 1e-3 and 3.8 < err[0] / err[1] < 4.2, err


def test_dipole_coil_against_magpylib():
    pos = np.array([[0.02, 0.0, -0.05], [-0.01, 0.03, -0.04]])
    mom = np.array([[0.1, 0.2, 1.0], [0.0, -0.5, 0.3]])
    c = coils.DipoleCoil(pos, mom, current=2.0)
    pts = RNG.normal(size=(100, 3)) * 0.02
    ref = sum(magpy_B(magpy.misc.Dipole(moment=2.0 * m, position=p), pts) for p, m in zip(pos, mom))
    assert rel(field_at(c, pts), ref) < 1e-14


# ------------------------------------------------------------------------------ magnets
def _posed():
    return poses.FixedPose(POS, ROTVEC), Rotation.from_rotvec(ROTVEC)


def test_magnets_against_magpylib():
    """Cylinder (axial), ring, cuboid and sphere, tilted and shifted, at 300 points inside and
    outside: Magpylib's B to 1e-14 of the largest field."""
    P, rot = _posed()
    pts = RNG.normal(size=(300, 3)) * 0.01
    Jv = np.array([0.3, -0.7, 1.1])
    kw = dict(position=POS, orientation=rot)
    cases = [
        (magnets.CylinderMagnet(0.005, 0.01, 1.2, pose=P), magpy.magnet.Cylinder(polarization=(0, 0, 1.2), dimension=(0.01, 0.01), **kw)),
        (magnets.CylinderMagnet(0.005, 0.01, 1.2, inner_radius=0.002, pose=P),
         magpy.magnet.CylinderSegment(polarization=(0, 0, 1.2), dimension=(0.002, 0.005, 0.01, 0, 360), **kw)),
        (magnets.CuboidMagnet((0.01, 0.006, 0.004), Jv, pose=P), magpy.magnet.Cuboid(polarization=Jv, dimension=(0.01, 0.006, 0.004), **kw)),
        (magnets.SphereMagnet(0.004, Jv, pose=P), magpy.magnet.Sphere(polarization=Jv, diameter=0.008, **kw)),
    ]
    for mine, theirs in cases:
        assert rel(field_at(mine, pts), theirs.getB(pts)) < 1e-14, type(mine).__name__


def test_magnets_dipole_limit():
    """Far away each magnet's field tends to that of its dipole ``J V/μ₀``: the relative
    difference falls as (size/distance)² (the first correction of a centrosymmetric magnet is
    the octupole), and the sphere is the dipole exactly."""
    P, _ = _posed()
    ms = [magnets.CylinderMagnet(0.005, 0.012, 1.2, pose=P), magnets.CuboidMagnet((0.01, 0.006, 0.004), (0.3, -0.7, 1.1), pose=P),
          magnets.CylinderMagnet(0.005, 0.012, 1.2, inner_radius=0.003, pose=P)]
    d = RNG.normal(size=(20, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    for m in ms:
        mom = m.moment(0.0)
        err = []
        for dist in (0.2, 0.4):
            pts = POS + dist * d
            dip = np.stack([np.asarray(coils.dipole_field(jnp.asarray(x - POS), mom)) for x in pts])
            err.append(rel(field_at(m, pts), dip))
        assert err[1] < 5e-4 and 3.8 < err[0] / err[1] < 4.2, (type(m).__name__, err)
    s = magnets.SphereMagnet(0.004, (0.3, -0.7, 1.1), pose=P)
    pts = POS + 0.01 * d
    dip = np.stack([np.asarray(coils.dipole_field(jnp.asarray(x - POS), s.moment(0.0))) for x in pts])
    assert rel(field_at(s, pts), dip) < 1e-15


@pytest.mark.slow
def test_magnet_gradient_wrt_position_on_axis():
    """The gradient of a cylinder magnet's field with respect to its position at a point on its
    axis (NaN in a naive implementation) is finite and matches central differences; also for a
    cuboid on its central axis and a sphere."""
    x = jnp.array([0.0, 0.0, 0.02])
    makers = [lambda p: magnets.CylinderMagnet(0.005, 0.01, 1.2, position=p),
              lambda p: magnets.CuboidMagnet((0.01, 0.006, 0.004), 1.2, position=p),
              lambda p: magnets.SphereMagnet(0.004, 1.2, position=p)]
    for mk in makers:
        b = jax.jit(lambda p: mk(p)(x, 0.0))
        J = np.asarray(jax.jit(jax.jacfwd(b))(jnp.zeros(3)))
        assert np.all(np.isfinite(J))
        fd = central_jacobian(lambda p: np.asarray(b(jnp.asarray(p))), np.zeros(3), 1e-6)
        np.testing.assert_allclose(J, fd, rtol=1e-7, atol=1e-8 * np.abs(J).max())
        H = np.asarray(jax.jit(jax.hessian(lambda p: b(p)[2]))(jnp.zeros(3)))
        assert np.all(np.isfinite(H)) and abs(np.trace(H)) < 1e-10 * np.abs(H).max()


def test_force_and_torque_between_magnets_far_apart():
    """Force ∇(m₂·b₁) and torque m₂ × b₁ of a cylinder magnet on a point dipole tend to the
    dipole–dipole formulas; the relative difference falls as (size/distance)²."""
    P, _ = _posed()
    c = magnets.CylinderMagnet(0.005, 0.012, 1.2, pose=P)
    m1 = np.asarray(c.moment(0.0))
    m2 = np.array([0.2, -0.4, 0.1])
    u = np.array([0.6, 0.3, -0.74])
    u /= np.linalg.norm(u)
    err = []
    for dist in (0.15, 0.3):
        r = dist * u
        F, tau = eqx.filter_jit(magnets.dipole_force_torque)(c, jnp.asarray(POS + r), jnp.asarray(m2))
        k = 3 * MU0_NP / (4 * np.pi * dist**4)
        F_ref = k * (np.dot(m1, u) * m2 + np.dot(m2, u) * m1 + np.dot(m1, m2) * u - 5 * np.dot(m1, u) * np.dot(m2, u) * u)
        b_ref = MU0_NP / (4 * np.pi * dist**3) * (3 * u * np.dot(u, m1) - m1)
        err.append(max(np.linalg.norm(F - F_ref) / np.linalg.norm(F_ref),
                       np.linalg.norm(tau - np.cross(m2, b_ref)) / np.linalg.norm(np.cross(m2, b_ref))))
    assert err[1] < 1e-3 and 3.7 < err[0] / err[1] < 4.3, err


def test_moving_magnet_poses():
    """A rotating and a keyframed magnet give, at each time, the field of the fixed magnet at
    that pose."""
    w = np.array([0.0, 0.0, 2.0])
    rot = magnets.CylinderMagnet(0.005, 0.01, 1.2, pose=poses.RotatingPose(POS, w, ROTVEC))
    x = jnp.array([0.03, -0.01, 0.02])
    t = 0.4
    Rt = Rotation.from_rotvec(w * t) * Rotation.from_rotvec(ROTVEC)
    fixed = magnets.CylinderMagnet(0.005, 0.01, 1.2, pose=poses.FixedPose(POS, Rt.as_rotvec()))
    np.testing.assert_allclose(np.asarray(rot(x, t)), np.asarray(fixed(x, 0.0)), rtol=1e-13)
    kp = poses.KeyframePose([0.0, 1.0], [POS, POS + 0.01], [np.zeros(3), [0.0, 0.8, 0.0]])
    kf = magnets.CuboidMagnet((0.01, 0.006, 0.004), 1.0, pose=kp)
    ref = magnets.CuboidMagnet((0.01, 0.006, 0.004), 1.0, pose=poses.FixedPose(POS + 0.0025, [0.0, 0.2, 0.0]))
    np.testing.assert_allclose(np.asarray(kf(x, 0.25)), np.asarray(ref(x, 0.0)), rtol=1e-12)
    assert kf.time_varying and rot.time_varying and not fixed.time_varying


# ------------------------------------------------------------------------------ devices
C1 = {
    "shaft": {"length_m": 0.5, "youngs_modulus_Pa": 1.7e8, "poisson_ratio": 0.45, "density_kg_m3": 1100.0},
    "tip": {"length_m": 0.034, "youngs_modulus_Pa": 2.1e7, "poisson_ratio": 0.45, "density_kg_m3": 1100.0},
    "outer_diameter_m": 0.00133, "inner_diameter_m": 0.0008,
    "magnets": [{"at_arclength_from_tip_start_m": s, "length_m": 0.004, "outer_diameter_m": 0.00133,
                 "inner_diameter_m": 0.00086, "remanence_T": 1.45, "density_kg_m3": 7500.0,
                 "magnetisation_direction": "along the rod axis, towards the tip"} for s in (0.0, 0.03)],
}


@pytest.mark.parametrize("n_tip", [4, 17])
def test_device_from_case_totals(n_tip):
    """The C1 catheter: EI of shaft and tip, each magnet's moment Br·V/μ₀ (the case's derived
    3.7312e-3 A·m²), total dipole, mass of tube plus magnets, whatever the mesh."""
    rod, mags = devices.device_from_case(C1, n_shaft=5, n_tip=n_tip)
    assert rod.n_elements == 5 + n_tip
    np.testing.assert_allclose(float(rod.K[0, 1]), 2.2693e-05, rtol=1e-4)
    for m in mags:
        np.testing.assert_allclose(float(m.moment()[0]), 0.0037312124999999995 * 4e-7 * np.pi / MU0, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(rod.node_dipole()).sum(0), [2 * float(mags[0].moment()[0]), 0, 0], rtol=1e-13)
    tube = 1100.0 * np.pi / 4 * (0.00133**2 - 0.0008**2) * 0.534
    np.testing.assert_allclose(float(rod.node_mass().sum()), tube + 2 * 7500.0 * float(mags[0].volume), rtol=1e-12)


def test_bad_input_refused_by_name():
    with pytest.raises(ValueError, match="radius"):
        coils.LoopCoil(0.0)
    with pytest.raises(ValueError, match="inner_diameter"):
        devices.RingMagnet(0.1, 0.004, 0.001, 0.0012)
    rod = jb.Rod.straight(0.1, 5, jb.CircularSection(1e-3), jb.Material(E=1e6, nu=0.4, rho=1000.0))
    with pytest.raises(ValueError, match="beyond the rod's length"):
        devices.add_magnets(rod, [devices.RingMagnet(0.098, 0.004, 0.002)])
    with pytest.raises(ValueError, match="inner_radius"):
        magnets.CylinderMagnet(0.005, 0.01, 1.2, inner_radius=0.005)
    with pytest.raises(ValueError, match="currents: expected 2"):
        bounds.CurrentLimits(10.0, 2).from_unconstrained(jnp.zeros(3))
    with pytest.raises(ValueError, match="no unit"):
        units.parse_quantity(25, "flux density", name="field")
    assert units.parse_quantity("25 mT", "flux density") == pytest.approx(0.025)
    assert 25 * units.mT == pytest.approx(0.025) and 1.33 * units.mm == pytest.approx(1.33e-3)
    with pytest.raises(ValueError, match="expected a flux density"):
        units.parse_quantity("25 mm", "flux density")
    with pytest.warns(UserWarning, match="T"):
        bounds.check_field_magnitude(jb.UniformField(jnp.array([0.0, 0.0, 25.0])), rod.rest_phi)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert bounds.check_field_magnitude(jb.UniformField(jnp.array([0.0, 0.0, 0.025])), rod.rest_phi) == pytest.approx(0.025)
    with pytest.raises(ValueError, match="above the limit"):
        bounds.check_field_magnitude(jb.UniformField(jnp.array([0.0, 0.0, 0.05])), rod.rest_phi, limit=0.03)


def test_bounds_maps():
    """From any unconstrained point the currents respect the per-coil and power limits (the
    power bound active when the box alone would exceed it); magnetisation stays below Br/μ₀."""
    lim = bounds.CurrentLimits([10.0, 5.0, 8.0], 3, resistance=[0.5, 1.0, 2.0], max_power=40.0)
    Z = jnp.asarray(RNG.normal(size=(200, 3)) * 3)
    I = jax.vmap(lim.from_unconstrained)(Z)
    assert np.all(np.abs(I) <= np.array([10.0, 5.0, 8.0]) + 1e-12)
    P = np.asarray(jax.vmap(lim.power)(I))
    assert np.all(P <= 40.0 * (1 + 1e-12)) and np.max(P) > 39.99
    lim.check(I)
    small = jnp.array([0.1, -0.2, 0.05])
    np.testing.assert_allclose(lim.from_unconstrained(lim.to_unconstrained(small)), small, rtol=1e-12)
    with pytest.raises(ValueError, match="coil 1"):
        lim.check(jnp.array([0.0, 6.0, 0.0]))
    for z in (Z[0], jnp.zeros(3)):  # also at zero current (zero power)
        g = jax.grad(lambda z: jnp.sum(lim.from_unconstrained(z) * jnp.array([1.0, 2.0, 3.0])))(z)
        assert np.all(np.isfinite(g)) and np.all(g != 0)
    A = 1e-6
    mu = bounds.bounded_magnetisation(jnp.asarray(RNG.normal(size=(50, 3)) * 5), A, 0.1)
    assert np.all(np.linalg.norm(mu, axis=1) < 0.1 / MU0 * A)
    assert np.all(np.isfinite(np.asarray(jax.jacfwd(lambda z: bounds.bounded_magnetisation(z, A))(jnp.zeros(3)))))


# ------------------------------------------------------------------------------ tip-magnet elastica
EL_L, EL_R, EL_S = 1.0, 0.01, 10.0  # rod length, section radius, magnet stiffening
EL_LM = 0.2  # magnet length at the tip
EL_LAMBDA, EL_BETA = 2.0, np.deg2rad(120.0)  # |m||b|L/EI, field angle


def tip_magnet_elastica():
    """Tip (x, y) and angle of the inextensible cantilever (EI = 1, θ(0) = 0) carrying a tip magnet
    over [L − ℓ, L], bending stiffness S·EI, moment m along the tangent, in a uniform field b at
    angle β. A uniform field exerts no force, so the internal force vanishes: the moment is
    constant, M₀, on the flexible part (a circular arc, θ = M₀s/EI), and over the magnet the
    field's distributed couple (|m||b|/ℓ) sin(β − θ) gives θ' = M/(S EI), M' = −(|m||b|/ℓ) sin(β − θ),
    M(L) = 0. Shooting on the tip angle θ_L (integrating the magnet back to L − ℓ by RK4) leaves
    one equation, θ(L−ℓ) = M(L−ℓ)(L−ℓ)/EI, for a scalar root-find."""
    c = EL_LAMBDA / EL_LM  # |m||b|/(ℓ EI) with EI = 1, L = 1
    Lf = EL_L - EL_LM

    def back(thL, steps=400):
        # y = (θ, M, x, y) integrated from s = L down to L − ℓ (ds < 0)
        rhs = lambda y: -np.array([y[1] / EL_S, -c * np.sin(EL_BETA - y[0]), np.cos(y[0]), np.sin(y[0])])
        return rk4(rhs, np.array([thL, 0.0, 0.0, 0.0]), EL_LM / steps, steps)

    res = lambda thL: back(thL)[0] - back(thL)[1] * Lf
    thL = brentq(res, 0.0, EL_BETA)
    th, M, dx, dy = back(thL)
    k = M  # curvature of the flexible arc
    arc = np.array([np.sin(th) / k, (1 - np.cos(th)) / k])
    return arc - np.array([dx, dy]), thL


def elastica_scene(n):
    I = np.pi * EL_R**4 / 4
    rod = jb.Rod.straight(EL_L, n, jb.CircularSection(EL_R), jb.Material(E=1.0 / I, nu=0.3, rho=1.0))
    Br = 1.0
    mag = devices.RingMagnet(EL_L - EL_LM, EL_LM, 2 * EL_R, 0.0, Br, 1.0)
    rod = devices.add_magnets(rod, [mag], stiffening=EL_S)
    m = float(mag.moment()[0])
    b = EL_LAMBDA * 1.0 / (m * EL_L)
    return jb.Scene(rod, field=jb.UniformField(b * jnp.array([np.cos(EL_BETA), np.sin(EL_BETA), 0.0])))


@pytest.mark.slow
def test_tip_magnet_cantilever_against_elastica():
    """A cantilever with a rigid-ish (10× stiffer) tip magnet in a uniform field: tip position
    against the shooting solution of the elastica with the magnet's field couple, converging
    at second order in N (the magnet covers whole elements)."""
    ref, thL = tip_magnet_elastica()
    assert 0.3 < thL < EL_BETA  # a real bend, not the trivial state
    errs = []
    for n in (10, 20):
        res = solve_static(elastica_scene(n))
        assert bool(res.converged)
        tip = np.asarray(res.tip)
        assert abs(tip[2]) < 1e-12
        errs.append(np.linalg.norm(tip[:2] - ref) / EL_L)
    assert errs[1] < 2e-3, errs
    assert 1.8 < np.log2(errs[0] / errs[1]) < 2.2, errs


# ------------------------------------------------------------------------------ gradients
def _bent_config(rod):
    s = np.asarray(rod.arc_length())
    th = 1.2 * s / float(rod.length)
    k = 1.2 / float(rod.length)
    phi = np.stack([np.sin(th) / k, (1 - np.cos(th)) / k, 0.02 * s], -1)
    R = jax.vmap(lambda a: lie.exp_so3(jnp.array([0.1 * a, 0.0, a])))(jnp.asarray(th))
    return jnp.asarray(phi), R


def fd(f, x, d, e):
    return float((f(x + e * d) - f(x - e * d)) / (2 * e))


@pytest.mark.slow
def test_gradients_against_central_differences():
    """Magnetic energy and a force component of a bent magnet-tipped rod, differentiated w.r.t.
    coil currents, an external magnet's position and orientation, and the device magnet's arc
    length, against central differences (relative 1e-7)."""
    base = jb.Rod.straight(0.05, 8, jb.CircularSection(5e-4), jb.Material(E=1e6, nu=0.45, rho=1100.0))
    phi, R = _bent_config(base)
    phi = phi + jnp.array([0.0, 0.0, 0.01])
    cs = [coils.LoopCoil(0.03, centre=(0.0, 0.0, -0.03), axis=(0, 0, 1), turns=100),
          coils.SheetSolenoid(0.02, 0.04, 200, centre=(0.0, 0.06, 0.0), axis=(0, -1, 0))]

    def loss(I, p, rv, start):
        rod = devices.add_magnets(base, [devices.RingMagnet(start, 0.006, 1e-3, 4e-4, 1.3, 7500.0)])
        field = jb.SumField(coils.CoilSystem(cs, I),
                            magnets.CylinderMagnet(0.01, 0.02, 1.2, pose=poses.FixedPose(p, rv)))
        f, tau = magnetic_forces(rod, field, phi, R, 0.0)
        return magnetic_energy(rod, field, phi, R, 0.0) * 1e3 + f[-2, 1] * 10 + tau[-1, 2] * 1e3

    args = dict(I=jnp.array([1.0, -2.0]), p=jnp.array([0.02, -0.03, -0.04]), rv=jnp.array([0.2, 0.1, 0.0]),
                start=jnp.asarray(0.041))
    lossj = jax.jit(lambda a: loss(**a))
    g = jax.jit(jax.grad(lambda a: loss(**a)))(args)
    for k, step in (("I", 1e-4), ("p", 1e-6), ("rv", 1e-5), ("start", 1e-6)):
        d = jnp.asarray(RNG.normal(size=np.shape(args[k])))
        num = fd(lambda x: lossj({**args, k: x}), args[k], d, step)
        ana = float(jnp.vdot(g[k], d))
        assert abs(num) > 1e-8 and abs(ana - num) <= 1e-7 * abs(num), (k, ana, num)
