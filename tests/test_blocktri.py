"""Tests for jaxbeam.solvers.blocktri (block-tridiagonal storage, solve, assembly)."""

import functools

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from jaxbeam.solvers.blocktri import (  # noqa: E402
    BlockTridiagonal,
    assemble_block_tridiagonal,
    block_tridiagonal_solve,
)

solve_jit = jax.jit(block_tridiagonal_solve)


def _dense(A):
    """Dense float64 numpy copy of a BlockTridiagonal (built on the host, no compiles)."""
    L, D, U = (np.asarray(a, np.float64) for a in (A.lower, A.diag, A.upper))
    n, b = D.shape[0], D.shape[1]
    M = np.zeros((n, b, n, b))
    for i in range(n):
        M[i, :, i] = D[i]
        if i > 0:
            M[i, :, i - 1] = L[i - 1]
        if i < n - 1:
            M[i, :, i + 1] = U[i]
    return M.reshape(n * b, n * b)


def _random_bt(key, n, b, kind, dtype=np.float64):
    """Random block-tridiagonal test matrix of the given kind (numpy arithmetic, seeded jax keys)."""
    keys = jax.random.split(key, 3)
    L, D, U = (np.array(jax.random.normal(k, (m, b, b), dtype)) for k, m in zip(keys, (n - 1, n, n - 1)))
    eye = np.eye(b, dtype=dtype)
    if kind == "diagdom":
        return BlockTridiagonal(L, D + 3.0 * b * eye, U)
    if kind == "nondom":  # zero (0,0) entries everywhere: block LU needs pivoting inside blocks
        for a in (L, D, U):
            a[:, 0, 0] = 0.0
        return BlockTridiagonal(L, D, U)
    # symmetric, then shift the spectrum
    D = D + D.transpose(0, 2, 1)
    lam = np.linalg.eigvalsh(_dense(BlockTridiagonal(L, D, L.transpose(0, 2, 1))))
    if kind == "spd":
        shift = 1.0 - lam[0]
    elif kind == "nearsing":  # SPD with smallest eigenvalue 1e-9 * spread
        shift = 1e-9 * (lam[-1] - lam[0]) - lam[0]
    else:
        raise ValueError(kind)
    return BlockTridiagonal(L, D + shift * eye, L.transpose(0, 2, 1))


@pytest.mark.parametrize("kind", ["spd", "diagdom", "nondom", "nearsing"])
@pytest.mark.parametrize("b", [3, 6])
@pytest.mark.parametrize("n", [1, 2, 7, 50])
def test_solve_matches_dense(n, b, kind):
    key = jax.random.PRNGKey(1000 * n + 10 * b + len(kind))
    ka, kr = jax.random.split(key)
    A = _random_bt(ka, n, b, kind)
    r = jax.random.normal(kr, (n, b))
    x, ok = solve_jit(A, r)
    M, x, r = _dense(A), np.asarray(x), np.asarray(r)
    xd = np.linalg.solve(M, r.ravel())
    assert bool(ok)
    assert x.shape == (n, b) and x.dtype == np.float64
    res = np.linalg.norm(M @ x.ravel() - r.ravel()) / (np.linalg.norm(M) * np.linalg.norm(x) + np.linalg.norm(r))
    assert res < 1e-12
    cond = np.linalg.cond(M)
    err = np.linalg.norm(x.ravel() - xd) / np.linalg.norm(xd)
    assert err < 1e-13 * cond + 1e-12
    if kind == "nearsing":
        assert cond > 1e7  # really near-singular


def test_pivoting_permutation_block():
    P = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 2.0], [3.0, 0.0, 0.0]])
    A = BlockTridiagonal(np.zeros((0, 3, 3)), P[None], np.zeros((0, 3, 3)))
    x, ok = solve_jit(A, np.array([[1.0, 2.0, 3.0]]))
    assert bool(ok)
    np.testing.assert_allclose(x, [[1.0, 1.0, 1.0]], rtol=1e-15)


def test_multiple_rhs_and_transpose_solve():
    n, b, k = 7, 3, 4
    ka, kr, kw = jax.random.split(jax.random.PRNGKey(3), 3)
    A = _random_bt(ka, n, b, "nondom")
    R = jax.random.normal(kr, (n, b, k))
    X, ok = solve_jit(A, R)
    M = _dense(A)
    assert bool(ok) and X.shape == (n, b, k)
    Xd = np.linalg.solve(M, np.asarray(R).reshape(n * b, k)).reshape(n, b, k)
    np.testing.assert_allclose(X, Xd, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(jax.jit(BlockTridiagonal.matvec)(A, X), R, rtol=1e-10, atol=1e-10)
    # reverse mode uses the transposed solve: grad of <w, x> w.r.t. rhs is A^{-T} w
    w = jax.random.normal(kw, (n, b))
    g = jax.jit(jax.grad(lambda r: jnp.vdot(w, block_tridiagonal_solve(A, r)[0])))(R[..., 0])
    np.testing.assert_allclose(g.ravel(), np.linalg.solve(M.T, np.asarray(w).ravel()), rtol=1e-10, atol=1e-10)


def test_dense_roundtrip_transpose_and_validation():
    A = _random_bt(jax.random.PRNGKey(5), 4, 2, "nondom")
    M = A.to_dense()
    np.testing.assert_array_equal(M, _dense(A))
    np.testing.assert_array_equal(A.transpose().to_dense(), M.T)
    B = BlockTridiagonal.from_dense(M, 2)
    for f in ("lower", "diag", "upper"):
        np.testing.assert_array_equal(getattr(A, f), getattr(B, f))
    assert A.n_blocks == 4 and A.block_size == 2
    one = BlockTridiagonal(np.zeros((0, 2, 2)), np.ones((1, 2, 2)), np.zeros((0, 2, 2)))
    np.testing.assert_array_equal(one.to_dense(), np.ones((2, 2)))
    np.testing.assert_array_equal(one.matvec(np.ones((1, 2))), [[2.0, 2.0]])
    with pytest.raises(ValueError, match="lower"):
        BlockTridiagonal(np.zeros((2, 2, 2)), np.zeros((4, 2, 2)), np.zeros((3, 2, 2)))
    with pytest.raises(ValueError, match="upper"):
        BlockTridiagonal(np.zeros((3, 2, 2)), np.zeros((4, 2, 2)), np.zeros((3, 2, 3)))
    with pytest.raises(ValueError, match="diag"):
        BlockTridiagonal(np.zeros((3, 2, 2)), np.zeros((4, 2, 3)), np.zeros((3, 2, 2)))
    with pytest.raises(ValueError, match="rhs"):
        block_tridiagonal_solve(A, np.zeros((4, 3)))
    with pytest.raises(ValueError, match="block_size"):
        BlockTridiagonal.from_dense(M, 3)


def test_singular_reports_not_ok():
    n, b = 7, 3
    A = _random_bt(jax.random.PRNGKey(6), n, b, "diagdom")
    r = np.ones((n, b))
    # (a) zero block row: zero diagonal block and zero couplings in row 3
    L, D, U = (np.array(a) for a in (A.lower, A.diag, A.upper))
    L[2], D[3], U[3] = 0.0, 0.0, 0.0
    Z = BlockTridiagonal(L, D, U)
    assert not bool(solve_jit(Z, r)[1])
    assert not bool(jax.jit(functools.partial(block_tridiagonal_solve, rtol=0.0))(Z, r)[1])
    # (b) rank-deficient with all blocks nonzero: Neumann "Laplacian" K (x) tridiag(-1, 2, -1)
    K = np.eye(b) + 0.1 * np.asarray(jax.random.normal(jax.random.PRNGKey(7), (b, b)))
    K = K @ K.T
    D = np.broadcast_to(2 * K, (n, b, b)).copy()
    D[0] = D[-1] = K
    C = np.broadcast_to(-K, (n - 1, b, b))
    assert np.linalg.matrix_rank(_dense(BlockTridiagonal(C, D, C))) == (n - 1) * b
    assert not bool(solve_jit(BlockTridiagonal(C, D, C), r)[1])
    # the same matrix slightly regularised is fine
    x, ok = solve_jit(BlockTridiagonal(C, D + 1e-6 * np.eye(b), C), r)
    assert bool(ok) and np.all(np.isfinite(x))
    # (c) non-finite input
    assert not bool(solve_jit(A, np.where(np.arange(n * b).reshape(n, b) == 4, np.nan, r))[1])
    # (d) n = 1, rank-1 block (goes through the method)
    S = BlockTridiagonal(np.zeros((0, 2, 2)), np.array([[[1.0, 2.0], [2.0, 4.0]]]), np.zeros((0, 2, 2)))
    assert not bool(S.solve(np.ones((1, 2)))[1])


@pytest.mark.parametrize("kind", ["diagdom", "nondom"])
def test_float32(kind):
    n, b = 50, 6
    ka, kr = jax.random.split(jax.random.PRNGKey(8))
    A = _random_bt(ka, n, b, kind, np.float32)
    r = jax.random.normal(kr, (n, b), jnp.float32)
    x, ok = solve_jit(A, r)
    assert x.dtype == jnp.float32 and bool(ok)
    M, x, r = _dense(A), np.asarray(x, np.float64), np.asarray(r, np.float64)
    res = np.linalg.norm(M @ x.ravel() - r.ravel()) / (np.linalg.norm(M) * np.linalg.norm(x))
    assert res < 1e-5
    xd = np.linalg.solve(M, r.ravel())
    assert np.linalg.norm(x.ravel() - xd) / np.linalg.norm(xd) < 1e-6 * np.linalg.cond(M)
    loss = lambda A, r: jnp.sum(block_tridiagonal_solve(A, r)[0])  # noqa: E731
    g = jax.jit(jax.grad(loss, argnums=(0, 1)))(A, r.astype(np.float32))
    assert g[0].diag.dtype == jnp.float32 and g[1].dtype == jnp.float32


def _loss(A, r):
    return jnp.sum(block_tridiagonal_solve(A, r)[0] ** 2)


def test_vmap_matches_loop():
    n, b, B = 7, 3, 5
    keys = jax.random.split(jax.random.PRNGKey(9), B + 1)
    mats = [_random_bt(k, n, b, "nondom") for k in keys[:B]]
    # make system 2 singular (zero block row 0): ok is per system
    mats[2] = BlockTridiagonal(mats[2].lower, mats[2].diag.at[0].set(0.0), mats[2].upper.at[0].set(0.0))
    As = jax.tree.map(lambda *a: np.stack(a), *mats)
    R = jax.random.normal(keys[B], (B, n, b))
    X, ok = jax.jit(jax.vmap(block_tridiagonal_solve))(As, R)
    assert ok.shape == (B,) and ok.tolist() == [True, True, False, True, True]
    for i in range(B):
        xi, oki = solve_jit(mats[i], R[i])
        assert bool(oki) == bool(ok[i])
        if bool(oki):
            np.testing.assert_allclose(X[i], xi, rtol=1e-12, atol=1e-12)
    # shared matrix, batched rhs
    X0, ok0 = jax.jit(jax.vmap(block_tridiagonal_solve, in_axes=(None, 0)))(mats[0], R)
    assert bool(np.all(ok0))
    for i in range(B):
        np.testing.assert_allclose(X0[i], solve_jit(mats[0], R[i])[0], rtol=1e-12, atol=1e-12)
    # vmap of grad equals per-system grad
    G = jax.jit(jax.vmap(jax.grad(_loss)))(As, R)
    G3 = jax.jit(jax.grad(_loss))(mats[3], R[3])
    np.testing.assert_allclose(G.lower[3], G3.lower, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(G.diag[3], G3.diag, rtol=1e-10, atol=1e-12)


def _nn_residual(x, W, V):
    """Nonlinear nearest-neighbour residual coupling node i to i-1 and i+1."""
    z = jnp.zeros_like(x[:1])
    xp = jnp.concatenate([x[1:], z])  # x_{i+1}
    xm = jnp.concatenate([z, x[:-1]])  # x_{i-1}
    return jnp.sin(x) * (xp @ W.T) + xm**2 * jnp.cos(xm[:, :1]) + (jnp.tanh(x) @ V.T) * x[:, :1] + 0.3 * xm @ W


@functools.partial(jax.jit, static_argnums=0)
def _assemble_and_jacfwd(n, x, W, V):
    fn = functools.partial(_nn_residual, W=W, V=V)
    return assemble_block_tridiagonal(fn, x), jax.jacfwd(fn)(x)


@pytest.mark.parametrize("b", [3, 5])
@pytest.mark.parametrize("n", [1, 2, 3, 10])
def test_assemble_matches_jacfwd(n, b):
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(11 + n + b), 3)
    x = jax.random.normal(k1, (n, b))
    W, V = jax.random.normal(k2, (b, b)), jax.random.normal(k3, (b, b))
    A, J = _assemble_and_jacfwd(n, x, W, V)
    J = np.asarray(J).reshape(n * b, n * b)
    Jb = _dense(BlockTridiagonal.from_dense(J, b))
    np.testing.assert_array_equal(J, Jb)  # the test function really is block tridiagonal
    np.testing.assert_allclose(_dense(A), J, rtol=1e-13, atol=1e-13)
    if n > 1:
        assert np.abs(A.upper).max() > 0.1 and np.abs(A.lower).max() > 0.1


def _fd_setup(n=7, b=3):
    keys = jax.random.split(jax.random.PRNGKey(12), 6)
    A = _random_bt(keys[0], n, b, "nondom")
    A = BlockTridiagonal(A.lower, A.diag + 2.0 * np.eye(b), A.upper)
    r = jax.random.normal(keys[1], (n, b))
    dA = BlockTridiagonal(*(jax.random.normal(k, a.shape) for k, a in zip(keys[2:5], (A.lower, A.diag, A.upper))))
    dr = jax.random.normal(keys[5], (n, b))
    return A, r, dA, dr


@jax.jit
def _f(A, r):
    x, _ = block_tridiagonal_solve(A, r)
    w = jnp.cos(jnp.arange(x.size, dtype=x.dtype)).reshape(x.shape)
    return jnp.sum(w * x) + 0.5 * jnp.sum(x**3)


def _fd(f, primals, tangents, h=1e-6):
    plus = jax.tree.map(lambda a, d: a + h * d, primals, tangents)
    minus = jax.tree.map(lambda a, d: a - h * d, primals, tangents)
    return (f(*plus) - f(*minus)) / (2 * h)


def test_jvp_and_grad_vs_finite_differences():
    A, r, dA, dr = _fd_setup()
    fd = _fd(_f, (A, r), (dA, dr))
    fdA = _fd(_f, (A, r), (dA, jnp.zeros_like(r)))
    jvp = jax.jit(lambda p, t: jax.jvp(_f, p, t)[1])
    assert abs(jvp((A, r), (dA, dr)) - fd) / abs(fd) < 1e-6
    assert abs(jvp((A, r), (dA, jnp.zeros_like(r))) - fdA) / abs(fdA) < 1e-6
    gA, gr = jax.jit(jax.grad(_f, argnums=(0, 1)))(A, r)
    dotA = sum(jnp.vdot(a, d) for a, d in zip(jax.tree.leaves(gA), jax.tree.leaves(dA)))
    assert abs(dotA - fdA) / abs(fdA) < 1e-6
    assert abs(dotA + jnp.vdot(gr, dr) - fd) / abs(fd) < 1e-6


def test_jvp_wrt_rhs_is_solve_of_tangent():
    A, r, _, dr = _fd_setup()
    (x, ok), (dx, _) = jax.jit(lambda r, dr: jax.jvp(lambda r: block_tridiagonal_solve(A, r), (r,), (dr,)))(r, dr)
    assert bool(ok)
    np.testing.assert_allclose(dx, solve_jit(A, dr)[0], rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(x, solve_jit(A, r)[0], rtol=1e-15, atol=1e-15)


def test_second_order_hvp():
    A, r, _, dr = _fd_setup()
    g = jax.jit(jax.grad(_f, argnums=1))
    hvp = jax.jit(lambda r, dr: jax.jvp(lambda r: jax.grad(_f, argnums=1)(A, r), (r,), (dr,))[1])(r, dr)
    fd = (g(A, r + 1e-5 * dr) - g(A, r - 1e-5 * dr)) / 2e-5
    assert jnp.linalg.norm(hvp - fd) / jnp.linalg.norm(fd) < 1e-6
