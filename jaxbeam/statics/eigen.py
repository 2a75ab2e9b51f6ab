"""Eigenvalues of block-tridiagonal tangents: the O(N) lowest mode (shift-invert subspace
iteration on the block LU, the shift placed by inertia counts) and the dense smallest mode."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..solvers.blocktri import BlockTridiagonal, block_factor, block_substitute

__all__ = ["lowest_mode", "smallest_mode"]


_RITZ = 6  # subspace size of the iterative stability analysis (a round rod's bending pair, torsion, three more)
_RITZ_ITERS = (6, 10)  # shift-invert subspace iterations: symmetric (Ritz values converge twice as fast), not


def _ritz_eig_host(H):
    """Smallest-real-part eigenvalue of each (…, p, p) real ``H`` and the real part of its unit
    eigenvector (host numpy: ``eig`` of a non-symmetric matrix has no device kernel everywhere)."""
    w, V = np.linalg.eig(H)
    i = np.argmin(w.real, axis=-1)
    lam = np.take_along_axis(w.real, i[..., None], -1)[..., 0]
    v = np.take_along_axis(V, i[..., None, None], -1)[..., 0].real
    v = v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-300)
    return lam.astype(H.dtype), v.astype(H.dtype)


def lowest_mode(S, shift_w, mask, conservative, offset=0, index=None):
    """Smallest eigenvalue (smallest real part for a non-symmetric ``S``) of the block-tridiagonal
    operator ``S`` on the dofs ``mask`` (N+1, b) and its eigenvector (unit 2-norm, zero off
    ``mask``), in O(N), by shift-invert subspace iteration (``_RITZ`` vectors, ``_RITZ_ITERS``
    iterations, Rayleigh–Ritz). ``index``: the inertia of ``S`` if known (saves a factorisation).

    Symmetric ``S`` (``conservative``): the number of eigenvalues below ``σ`` is the inertia of
    ``S − σ·diag(shift_w)`` less ``offset`` (the negative-pivot count of its block factorisation;
    ``offset`` is the number of constraint rows of a saddle-point ``S``, whose eigenproblem is
    then the one reduced to the constraints' null space, and the dofs off ``mask`` are decoupled
    with positive diagonal). The shift is 0 when no eigenvalue is negative, so the eigenvalues
    nearest zero are the smallest; otherwise it is placed below the most negative eigenvalue (a
    geometric search ``σ = −4^j`` until no eigenvalue lies below it, then four bisections), so the
    subspace converges to the most negative modes. Non-symmetric: shift 0, the Ritz values nearest
    zero, their smallest real part. Each iteration is one block substitution with ``_RITZ``
    right-hand sides; each inertia count one O(N b³) factorisation. The loops are while loops,
    so under ``vmap`` the search runs only while some lane needs it."""
    n1, nb = S.n_blocks, S.block_size
    dtype = S.dtype
    S = jax.tree.map(jax.lax.stop_gradient, S)

    def shifted(sig):
        return BlockTridiagonal(S.lower, S.diag - sig * jax.vmap(jnp.diag)(shift_w), S.upper)

    if conservative:
        def count(sig):
            return block_factor(shifted(sig), 0.0, index="inertia")[2] - offset

        zero, one = jnp.zeros((), dtype), jnp.ones((), dtype)
        i0 = jnp.zeros((), jnp.int32)

        def grow(c):  # lo ← 4 lo until no eigenvalue lies below it; hi keeps the last lo with one
            lo, _, j, _ = c
            lo2 = jnp.where(j == 0, -one, 4 * lo)
            return lo2, lo, j + 1, count(lo2)

        n0 = count(zero) if index is None else jnp.asarray(index, jnp.int32) - offset
        lo, hi, _, _ = jax.lax.while_loop(lambda c: (c[3] > 0) & (c[2] < 40), grow, (zero, zero, i0, n0))

        def bisect(c):
            lo, hi, k = c
            mid = 0.5 * (lo + hi)
            below = count(mid) > 0
            return jnp.where(below, lo, mid), jnp.where(below, mid, hi), k + 1

        sigma, _, _ = jax.lax.while_loop(lambda c: (c[0] < 0) & (c[2] < 4), bisect, (lo, hi, i0))
    else:
        sigma = jnp.zeros((), dtype)
    fac, _ = block_factor(shifted(sigma), 0.0)
    fr = jnp.asarray(mask, dtype)[..., None]

    def orth(Y):
        return jnp.linalg.qr((fr * Y).reshape(n1 * nb, _RITZ))[0].reshape(n1, nb, _RITZ)

    X0 = jnp.asarray(np.random.default_rng(0).standard_normal((n1, nb, _RITZ)), dtype)
    X = jax.lax.fori_loop(0, _RITZ_ITERS[0 if conservative else 1], lambda _, X: orth(block_substitute(fac, X)), orth(X0))
    H = jnp.einsum("nbi,nbj->ij", X, fr * S.matvec(X), precision=jax.lax.Precision.HIGHEST)
    if conservative:
        th, Y = jnp.linalg.eigh(0.5 * (H + H.T))
        lam, y = th[0], Y[:, 0]
    else:
        lam, y = jax.pure_callback(_ritz_eig_host, (jax.ShapeDtypeStruct((), dtype),
                                                    jax.ShapeDtypeStruct((_RITZ,), dtype)), H,
                                   vmap_method="broadcast_all")
    return lam, jnp.einsum("nbi,i->nb", X, y)



def smallest_mode(Ks, conservative):
    """Smallest eigenvalue of a dense ``Ks`` (of its symmetric part, or its smallest real part)
    and its eigenvector (unit 2-norm; non-symmetric: computed on the host)."""
    if conservative:
        w, V = jnp.linalg.eigh(0.5 * (Ks + Ks.T))
        return w[0], V[:, 0]

    def cb(a):
        w, V = np.linalg.eig(a)
        i = int(np.argmin(w.real))
        v = V[:, i].real
        return w[i].real.astype(a.dtype), (v / max(np.linalg.norm(v), 1e-300)).astype(a.dtype)

    shape = (jax.ShapeDtypeStruct((), Ks.dtype), jax.ShapeDtypeStruct(Ks.shape[:1], Ks.dtype))
    return jax.pure_callback(cb, shape, Ks, vmap_method="sequential")
