"""SO(3) toolkit: values and tangent derivatives at/near the identity and near a half turn,
checked against closed forms evaluated independently in numpy."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxbeam.geometry import lie


def np_hat(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def series_dexp_r(th):
    import math

    W = -np_hat(np.asarray(th, float))
    out, term = np.zeros((3, 3)), np.eye(3)
    for k in range(80):
        out = out + term / math.factorial(k + 1)
        term = term @ W
    return out


def np_exp(th):
    import math

    W = np_hat(np.asarray(th, float))
    out, term = np.zeros((3, 3)), np.eye(3)
    for k in range(80):
        out = out + term / math.factorial(k)
        term = term @ W
    return out


AXIS = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
ANGLES = [0.0, 1e-9, 1e-4, 0.5, 2.0, np.pi - 1e-6]


def test_hat_vee():
    w = jnp.array([0.1, -2.0, 3.0])
    v = jnp.array([1.0, 0.5, -0.2])
    np.testing.assert_allclose(lie.hat(w) @ v, jnp.cross(w, v), atol=1e-15)
    np.testing.assert_allclose(lie.vee(lie.hat(w)), w, atol=1e-15)


def test_batched_products_equal_einsum_with_their_derivatives():
    """``mv``, ``mtv``, ``mm``, ``mtm`` (broadcast forms) equal the ``einsum`` products, with batch
    axes, and so do their jvp and vjp."""
    k = jax.random.split(jax.random.PRNGKey(3), 4)
    A, B = (jax.random.normal(k[i], (2, 5, 3, 3)) for i in (0, 1))
    x = jax.random.normal(k[2], (2, 5, 3))
    pairs = [(lie.mv, "...ij,...j->...i", x), (lie.mtv, "...ji,...j->...i", x),
             (lie.mm, "...ij,...jk->...ik", B), (lie.mtm, "...ji,...jk->...ik", B)]
    for f, spec, y in pairs:
        ref = lambda a, b: jnp.einsum(spec, a, b)
        np.testing.assert_allclose(f(A, y), ref(A, y), rtol=1e-13, atol=1e-13)
        ta, tb = 0.3 * A[::-1], 0.7 * y[::-1]
        np.testing.assert_allclose(jax.jvp(f, (A, y), (ta, tb))[1], jax.jvp(ref, (A, y), (ta, tb))[1], rtol=1e-13, atol=1e-13)
        c = jnp.cos(f(A, y))
        for g1, g2 in zip(jax.vjp(f, A, y)[1](c), jax.vjp(ref, A, y)[1](c)):
            np.testing.assert_allclose(g1, g2, rtol=1e-13, atol=1e-13)


@pytest.mark.slow
@pytest.mark.parametrize("t", ANGLES)
def test_exp_value_and_tangent(t):
    th = jnp.asarray(AXIS * t)
    R = lie.exp_so3(th)
    np.testing.assert_allclose(R, np_exp(AXIS * t), atol=1e-14)
    # tangent: d/dd vee(R0ᵀ exp(θ + d)) at d = 0 equals the right Jacobian (series)
    Jt = jax.jacfwd(lambda d: lie.vee(R.T @ lie.exp_so3(th + d)))(jnp.zeros(3))
    np.testing.assert_allclose(Jt, series_dexp_r(AXIS * t), atol=1e-12)
    Jr = jax.jacrev(lambda d: lie.vee(R.T @ lie.exp_so3(th + d)))(jnp.zeros(3))
    np.testing.assert_allclose(Jr, Jt, atol=1e-13)
    assert np.all(np.isfinite(jax.hessian(lambda x: jnp.sum(lie.exp_so3(x)[0]))(th)))


@pytest.mark.slow
@pytest.mark.parametrize("t", ANGLES)
def test_log_value_and_tangent(t):
    th = AXIS * t
    R = jnp.asarray(np_exp(th))
    np.testing.assert_allclose(lie.log_so3(R), th, atol=1e-9 if t > 3 else 1e-14)
    # left-trivialised tangent: d/dξ log(R exp(ξ)) at 0 = dexp_r(θ)^{-1}
    J = jax.jacfwd(lambda x: lie.log_so3(R @ lie.exp_so3(x)))(jnp.zeros(3))
    ref = np.linalg.inv(series_dexp_r(th))
    np.testing.assert_allclose(J, ref, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(lie.dexp_r_inv(jnp.asarray(th)), ref, rtol=1e-7, atol=1e-9)
    Jr = jax.jacrev(lambda x: lie.log_so3(R @ lie.exp_so3(x)))(jnp.zeros(3))
    np.testing.assert_allclose(Jr, J, atol=1e-12)
    # gradients of a scalar of log are finite (also second order)
    g = jax.grad(lambda x: jnp.sum(lie.log_so3(R @ lie.exp_so3(x)) ** 2))(jnp.zeros(3))
    H = jax.hessian(lambda x: jnp.sum(lie.log_so3(R @ lie.exp_so3(x)) ** 2))(jnp.zeros(3))
    assert np.all(np.isfinite(g)) and np.all(np.isfinite(H))


def test_log_tangent_fd_near_half_turn():
    th = AXIS * (np.pi - 1e-3)
    R = jnp.asarray(np_exp(th))
    f = lambda x: lie.log_so3(R @ lie.exp_so3(x))
    J = jax.jacfwd(f)(jnp.zeros(3))
    eps = 1e-6
    fd = np.stack([(f(eps * e) - f(-eps * e)) / (2 * eps) for e in np.eye(3)], 1)
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-7)


def test_dexp_inverse_pairs():
    for t in ANGLES:
        th = jnp.asarray(AXIS * t)
        np.testing.assert_allclose(lie.dexp_r(th) @ lie.dexp_r_inv(th), np.eye(3), atol=1e-9)
        np.testing.assert_allclose(lie.dexp_l(th) @ lie.dexp_l_inv(th), np.eye(3), atol=1e-9)


def test_random_rotations_properties():
    R = lie.random_rotation(jax.random.PRNGKey(0), (200,))
    np.testing.assert_allclose(jnp.swapaxes(R, -1, -2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-13)
    np.testing.assert_allclose(jnp.linalg.det(R), 1.0, atol=1e-13)
    th = jax.vmap(lie.log_so3)(R)
    assert np.all(np.linalg.norm(th, axis=-1) <= np.pi + 1e-12)
    np.testing.assert_allclose(jax.vmap(lie.exp_so3)(th), R, atol=1e-12)
    assert bool(jnp.all(lie.is_rotation(R)))
    assert not bool(lie.is_rotation(2 * R[0]))


def test_cayley_roundtrip_and_orthogonal():
    f = jax.random.normal(jax.random.PRNGKey(1), (50, 3))
    F = jax.vmap(lie.cayley)(f)
    np.testing.assert_allclose(jnp.swapaxes(F, -1, -2) @ F, np.broadcast_to(np.eye(3), F.shape), atol=1e-13)
    np.testing.assert_allclose(jax.vmap(lie.cayley_inv)(F), f, rtol=1e-10, atol=1e-12)
    # cay(f) is the rotation by 2·atan|f| about f
    th = jax.vmap(lie.log_so3)(F)
    np.testing.assert_allclose(np.linalg.norm(th, axis=-1), 2 * np.arctan(np.linalg.norm(f, axis=-1)), rtol=1e-10)


@pytest.mark.slow
def test_float32_finite_near_identity_and_half_turn():
    for t in [0.0, 1e-9, 1e-4, np.pi - 1e-3]:
        th = jnp.asarray(AXIS * t, jnp.float32)
        R = lie.exp_so3(th)
        assert R.dtype == jnp.float32
        J = jax.jacfwd(lambda x: lie.log_so3(R @ lie.exp_so3(x)))(jnp.zeros(3, jnp.float32))
        assert np.all(np.isfinite(J))
        np.testing.assert_allclose(J, np.linalg.inv(series_dexp_r(AXIS * t)), rtol=2e-3, atol=2e-3)
