"""Rod definition, discrete strains, seed tensor conventions, invariances and input validation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import helix, random_config, soft_rod

import jaxbeam as jb
from jaxbeam.geometry import lie


def test_seed_tensors_match_trace_forms():
    key = jax.random.PRNGKey(0)
    A = jax.random.normal(key, (3, 3))
    Js = A @ A.T + 3 * jnp.eye(3)  # a standard (positive definite) inertia
    J = jb.seed_tensor(Js)
    np.testing.assert_allclose(jb.standard_tensor(J), Js, atol=1e-13)
    w = jnp.array([0.3, -1.2, 0.7])
    Om = lie.hat(w)
    # (2.7): ½ tr(Ωᵀ J Ω) = ½ ωᵀ J_s ω
    np.testing.assert_allclose(0.5 * jnp.trace(Om.T @ J @ Om), 0.5 * w @ Js @ w, rtol=1e-13)
    # (2.8): ½ tr(Γᵀ D Γ) = ½ κᵀ K κ; (2.16) M = σ(DΓ) = ½ hat(Kκ)
    K = jnp.diag(jnp.array([2.0, 3.0, 5.0]))
    D = jb.seed_tensor(K)
    np.testing.assert_allclose(0.5 * jnp.trace(Om.T @ D @ Om), 0.5 * w @ K @ w, rtol=1e-13)
    np.testing.assert_allclose(lie.skew(D @ Om), 0.5 * lie.hat(K @ w), atol=1e-13)


def test_section_properties():
    A, Iy, Iz, Jt = jb.CircularSection(2.0).properties()
    np.testing.assert_allclose([A, Iy, Jt], [4 * np.pi, 4 * np.pi, 8 * np.pi])
    A, Iy, Iz, Jt = jb.TubeSection(2.0, 1.0).properties()
    np.testing.assert_allclose([A, Iy], [3 * np.pi, 15 * np.pi / 4])
    A, Iy, Iz, Jt = jb.RectangularSection(width=2.0, height=1.0).properties()
    np.testing.assert_allclose([A, Iy, Iz], [2.0, 2 / 12, 8 / 12])
    np.testing.assert_allclose(Jt, 2 * (1 / 3 - 0.21 * 0.5 * (1 - 1 / 192)), rtol=1e-12)


def test_precurved_rod_is_stress_free():
    phi, R, _ = helix(30)
    rod = jb.Rod.from_rest_shape(phi, R, EA=10.0, GA=5.0, GJ=1e-3, EI=2e-3, rhoA=1e-2, rhoJ=1e-8)
    scene = jb.Scene(rod, left=jb.Free(), right=jb.Free())
    assert abs(float(jb.elastic_energy(rod, rod.rest_phi, rod.rest_R))) < 1e-25
    f, tau = jb.applied_forces(scene, rod.rest_phi, rod.rest_R, 0.0)
    assert float(jnp.max(jnp.abs(f))) < 1e-12 and float(jnp.max(jnp.abs(tau))) < 1e-12


def test_strains_second_order_in_h():
    errs = []
    for n in (10, 20, 40):
        phi, R, kex = helix(n)
        # strains measured with the exact arc length of each element (not its chord)
        s = np.full(n, 2 * np.pi * np.sqrt(0.02**2 + (0.01 / (2 * np.pi)) ** 2) / n)
        eps, kap = jb.element_strains(jnp.asarray(phi), jnp.asarray(R), jnp.asarray(s))
        errs.append(max(float(jnp.max(jnp.abs(eps - jnp.array([1.0, 0, 0])))), float(jnp.max(jnp.abs(kap - kex))) * s[0]))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 1.9), orders


def test_frame_indifference():
    rod = soft_rod(12)
    phi, R = random_config(rod, jax.random.PRNGKey(3))
    v = jax.random.normal(jax.random.PRNGKey(4), phi.shape)
    w = jax.random.normal(jax.random.PRNGKey(5), phi.shape)
    Q = lie.random_rotation(jax.random.PRNGKey(6))
    c = jnp.array([1.0, -2.0, 0.5])
    E1 = jb.elastic_energy(rod, phi, R)
    E2 = jb.elastic_energy(rod, phi @ Q.T + c, Q @ R)
    np.testing.assert_allclose(E2, E1, rtol=1e-12)
    # kinetic: spatial velocities rotate, body angular velocities are unchanged
    np.testing.assert_allclose(jb.kinetic_energy(rod, v @ Q.T, w), jb.kinetic_energy(rod, v, w), rtol=1e-12)
    # midpoint rotation (not R_j) keeps the strain objective *and* symmetric: reversing the rod
    eps, kap = jb.element_strains(phi, R, rod.h)
    eps2, kap2 = jb.element_strains(phi @ Q.T + c, Q @ R, rod.h)
    np.testing.assert_allclose(eps2, eps, atol=1e-13)
    np.testing.assert_allclose(kap2, kap, atol=1e-10)


def test_lumped_masses_and_properties_along_rod():
    E = jnp.linspace(1e6, 5e6, 8)
    rod = jb.Rod.straight(0.1, 8, jb.CircularSection(1e-3), jb.Material(E=E, nu=0.5, rho=1000.0))
    np.testing.assert_allclose(jnp.sum(rod.node_mass()), 1000.0 * np.pi * 1e-6 * 0.1, rtol=1e-12)
    np.testing.assert_allclose(rod.K[:, 1], E * np.pi * 1e-12 / 4, rtol=1e-12)
    np.testing.assert_allclose(rod.length, 0.1, rtol=1e-14)


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: jb.Material(E=-1.0, nu=0.3, rho=1.0), "E"),
        (lambda: jb.Material(E=1.0, nu=0.3, rho=0.0), "rho"),
        (lambda: jb.Material(E=1.0, nu=0.7, rho=1.0), "nu"),
        (lambda: jb.CircularSection(0.0), "radius"),
        (lambda: jb.Rod.straight(0.0, 5, jb.CircularSection(1e-3), jb.Material(E=1.0, nu=0.3, rho=1.0)), "length"),
        (lambda: jb.Rod.straight(-1.0, 5, jb.CircularSection(1e-3), jb.Material(E=1.0, nu=0.3, rho=1.0)), "length"),
        (lambda: jb.Rod.straight(1.0, 0, jb.CircularSection(1e-3), jb.Material(E=1.0, nu=0.3, rho=1.0)), "n_elements"),
        (lambda: soft_rod(4).with_(C=-soft_rod(4).C), "stiffness"),
        (lambda: jb.Rod.from_rest_shape(soft_rod(4).rest_phi, soft_rod(4).rest_R, EA=1.0, GA=1.0, GJ=0.0, EI=1.0, rhoA=1.0, rhoJ=1.0), "stiffness"),
        (lambda: jb.Rod.from_rest_shape(soft_rod(4).rest_phi, soft_rod(4).rest_R, EA=1.0, GA=1.0, GJ=1.0, EI=1.0, rhoA=-1.0, rhoJ=1.0), "rhoA"),
        (lambda: jb.Rod.from_rest_shape(soft_rod(4).rest_phi, 1.01 * soft_rod(4).rest_R, EA=1.0, GA=1.0, GJ=1.0, EI=1.0, rhoA=1.0, rhoJ=1.0), "rest_R"),
        (lambda: jb.Scene(soft_rod(4)).initial_state(phi=jnp.full((5, 3), jnp.nan)), "phi"),
        (lambda: jb.Scene(soft_rod(4)).initial_state(R=jnp.zeros((5, 3, 3))), "R"),
        (lambda: jb.Clamped(rotation=jnp.diag(jnp.array([1.0, 1.0, -1.0]))), "rotation"),
        (lambda: jb.Scene(soft_rod(4), gravity=jnp.array([0.0, 1.0])), "gravity"),
    ],
)
def test_bad_input_names_the_parameter(build, match):
    with pytest.raises(ValueError, match=match):
        build()


def test_zero_stiffness_allowed_explicitly():
    rod = soft_rod(4)
    r = jb.Rod.from_rest_shape(rod.rest_phi, rod.rest_R, EA=0.0, GA=0.0, GJ=0.0, EI=0.0, rhoA=1.0, rhoJ=1e-6, allow_zero_stiffness=True)
    assert float(jnp.max(r.C)) == 0.0
