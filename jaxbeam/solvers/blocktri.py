"""Block-tridiagonal linear algebra: storage, O(n) solve, and colored Jacobian assembly.

The Jacobian of a discretised rod residual couples node ``i`` only to nodes
``i - 1``, ``i`` and ``i + 1``.  This module stores such matrices in compact
block form, solves them in O(n b^3) with a block LU (block Thomas algorithm,
partial pivoting *inside* each block, no pivoting *across* blocks), and
assembles them from a residual function with ``3 b`` colored JVPs. The same factorisation
optionally counts the negative eigenvalues of a symmetric matrix (its inertia, from the
Schur complements: :func:`block_inertia`), which is how static solvers track stability.

Everything is jittable and vmappable; the solve is differentiable in forward
and reverse mode with respect to both the matrix blocks and the right-hand side
(via :func:`jax.lax.custom_linear_solve`).
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.scipy.linalg import lu_factor, lu_solve

__all__ = [
    "BlockTridiagonal",
    "assemble_block_tridiagonal",
    "block_inertia",
    "block_tridiagonal_solve",
]

_HI = lax.Precision.HIGHEST  # avoid TF32/bf16 passes for float32 on accelerators


def _mm(a: jax.Array, b: jax.Array) -> jax.Array:
    """Matrix product ``a @ b`` at full precision."""
    return jnp.matmul(a, b, precision=_HI)


def _mT(a: jax.Array) -> jax.Array:
    """Swap the last two axes."""
    return jnp.swapaxes(a, -1, -2)


class BlockTridiagonal(eqx.Module):
    """Block-tridiagonal matrix with ``n`` square blocks of size ``b``.

    Fields (component-last):
      * ``lower``: ``(n-1, b, b)``, ``lower[i-1] = A[i, i-1]`` for ``i = 1..n-1``;
      * ``diag``:  ``(n, b, b)``,   ``diag[i] = A[i, i]``;
      * ``upper``: ``(n-1, b, b)``, ``upper[i] = A[i, i+1]`` for ``i = 0..n-2``.

    ``n = 1`` is allowed (``lower`` and ``upper`` then have shape ``(0, b, b)``).
    Shapes are validated at construction; a batch of matrices is obtained by
    ``jax.tree.map(jnp.stack, ...)`` or by constructing inside ``jax.vmap``.
    """

    lower: jax.Array = eqx.field(converter=jnp.asarray)
    diag: jax.Array = eqx.field(converter=jnp.asarray)
    upper: jax.Array = eqx.field(converter=jnp.asarray)

    def __check_init__(self):
        d = self.diag
        if d.ndim != 3 or d.shape[1] != d.shape[2] or d.shape[0] < 1 or d.shape[1] < 1:
            raise ValueError(
                f"BlockTridiagonal: field 'diag' must have shape (n, b, b) with "
                f"n, b >= 1; got {d.shape}"
            )
        n, b = d.shape[0], d.shape[1]
        for name in ("lower", "upper"):
            arr = getattr(self, name)
            if arr.shape != (n - 1, b, b):
                raise ValueError(
                    f"BlockTridiagonal: field '{name}' must have shape "
                    f"{(n - 1, b, b)} (diag has shape {d.shape}); got {arr.shape}"
                )

    @property
    def n_blocks(self) -> int:
        """Number of block rows ``n``."""
        return self.diag.shape[-3]

    @property
    def block_size(self) -> int:
        """Size ``b`` of each square block."""
        return self.diag.shape[-1]

    @property
    def dtype(self):
        """Common (promoted) dtype of the three block arrays."""
        return jnp.result_type(self.lower, self.diag, self.upper)

    def _check_vec(self, x: jax.Array, name: str) -> None:
        n, b = self.n_blocks, self.block_size
        if x.ndim not in (2, 3) or x.shape[:2] != (n, b):
            raise ValueError(
                f"{name} must have shape ({n}, {b}) or ({n}, {b}, k); got {x.shape}"
            )

    def matvec(self, x: jax.Array) -> jax.Array:
        """Return ``A @ x`` for ``x`` of shape ``(n, b)`` (or ``(n, b, k)``)."""
        x = jnp.asarray(x)
        self._check_vec(x, "x")
        sub = "nij,nj->ni" if x.ndim == 2 else "nij,njk->nik"
        y = jnp.einsum(sub, self.diag, x, precision=_HI)
        y = y.at[1:].add(jnp.einsum(sub, self.lower, x[:-1], precision=_HI))
        y = y.at[:-1].add(jnp.einsum(sub, self.upper, x[1:], precision=_HI))
        return y

    def to_dense(self) -> jax.Array:
        """Return the dense ``(n*b, n*b)`` matrix."""
        n, b = self.n_blocks, self.block_size
        i = np.arange(n)
        m = jnp.zeros((n, b, n, b), self.dtype)
        m = m.at[i, :, i, :].set(self.diag)
        m = m.at[i[1:], :, i[:-1], :].set(self.lower)
        m = m.at[i[:-1], :, i[1:], :].set(self.upper)
        return m.reshape(n * b, n * b)

    def transpose(self) -> BlockTridiagonal:
        """Return the block-tridiagonal matrix ``A^T``."""
        return BlockTridiagonal(
            lower=_mT(self.upper), diag=_mT(self.diag), upper=_mT(self.lower)
        )

    def solve(self, rhs: jax.Array, *, rtol=None) -> tuple[jax.Array, jax.Array]:
        """Solve ``A x = rhs``; see :func:`block_tridiagonal_solve`. Returns ``(x, ok)``."""
        return block_tridiagonal_solve(self, rhs, rtol=rtol)

    @classmethod
    def from_dense(cls, M: jax.Array, block_size: int) -> BlockTridiagonal:
        """Take the tridiagonal blocks of a dense ``(n*b, n*b)`` matrix (rest ignored)."""
        M = jnp.asarray(M)
        b = int(block_size)
        if M.ndim != 2 or M.shape[0] != M.shape[1] or b < 1 or M.shape[0] % b or M.shape[0] == 0:
            raise ValueError(
                f"from_dense: M must be square with size a positive multiple of "
                f"block_size={block_size}; got shape {M.shape}"
            )
        n = M.shape[0] // b
        m4 = jnp.swapaxes(M.reshape(n, b, n, b), 1, 2)  # (n, n, b, b)
        i = np.arange(n)
        return cls(lower=m4[i[1:], i[:-1]], diag=m4[i, i], upper=m4[i[:-1], i[1:]])


class BlockLU(eqx.Module):
    """Block LU factors ``A = L U`` of a :class:`BlockTridiagonal` matrix.

    ``L`` is block lower bidiagonal with diagonal blocks ``S_i`` (Schur
    complements, stored as their inverses ``inv[i] = S_i^{-1}``) and sub-diagonal
    blocks ``lower[i] = A[i, i-1]`` (``lower[0] = 0``); ``U`` is unit block upper
    bidiagonal with super-diagonal blocks ``c[i] = S_i^{-1} A[i, i+1]``
    (``c[n-1] = 0``). Storing inverses (from a partially pivoted LU of each
    ``S_i``) makes every substitution step two small matrix products: inside a
    scan, LAPACK's triangular solves with their pivot permutation cost about 75
    XLA:CPU kernels per block and substitution, the products about 19, and a
    solve at small N is kernel-bound.
    """

    lower: jax.Array  # (n, b, b), zero-padded at the front
    inv: jax.Array  # (n, b, b)
    c: jax.Array  # (n, b, b), zero at the end


def _negative_pivots(S: jax.Array) -> jax.Array:
    """Number of negative eigenvalues of a small symmetric matrix ``S`` (b, b): the negative
    pivots of its LDLᵀ elimination (Sylvester's law of inertia) with symmetric diagonal pivoting
    (the largest remaining ``|d|`` first; a symmetric permutation keeps the inertia). Unrolled
    over ``b`` (no LAPACK call: cheap inside a scan and under ``vmap``); a pivot that cancels to
    below ``tiny`` is taken as ``+tiny``, which is the inertia of a nearby matrix."""
    b = S.shape[-1]
    tiny = jnp.finfo(S.dtype).tiny
    count = jnp.zeros((), jnp.int32)
    A = S
    for k in range(b):
        if k < b - 1:
            p = k + jnp.argmax(jnp.abs(jnp.diagonal(A)[k:]))
            perm = jnp.arange(b).at[k].set(p).at[p].set(k)
            A = A[perm][:, perm]
        d = A[k, k]
        count = count + (d < 0)
        if k < b - 1:
            dk = jnp.where(jnp.abs(d) > tiny, d, tiny)
            A = A.at[k + 1:, k + 1:].add(-jnp.outer(A[k + 1:, k], A[k, k + 1:]) / dk)
    return count


def block_factor(A: BlockTridiagonal, rtol, *, index: str | None = None, colscale=None, rowscale=None):
    """Block LU factorisation by a forward scan; returns ``(factors, ok)``, or with ``index``
    ``(factors, ok, idx)``.

    ``ok`` is False if some pivot of some Schur complement ``S_i = D_i - L_i C_{i-1}``
    satisfies ``|u_jj| <= rtol * scale_i`` with
    ``scale_i = max(max|S_i|, max|D_i|, max|L_i C_{i-1}|)`` (the terms are
    included so that a Schur complement that cancels to round-off is caught).

    ``index`` (static):

    * ``"inertia"``: ``A·diag(colscale)`` is symmetric (``colscale`` (b,) or (n, b), positive;
      default ones). Block elimination is then a congruence, so by Haynsworth's inertia
      additivity the number of negative eigenvalues of ``A·diag(colscale)`` (equal to that of
      ``A`` when ``colscale`` is one) is the sum over the symmetric Schur complements
      ``S_i·diag(colscale_i)`` of their negative eigenvalues: ``idx`` is that count (int32).
      It counts an eigenvalue pair crossing zero together, which a determinant sign misses.
      ``rowscale`` ((b,) or (n, b), positive; default ones) scales the rows too: the count is then
      that of the symmetric ``diag(rowscale)·A·diag(colscale)`` (e.g. a saddle-point matrix
      whose constraint rows and multiplier columns are scaled alike); its Schur complements are
      ``diag(rowscale_i)·S_i·diag(colscale_i)``.
    * ``"det_sign"``: ``idx`` is the sign of ``det A`` (±1, from the LU pivots and row swaps), for
      a matrix without symmetry.
    """
    if index not in (None, "inertia", "det_sign"):
        raise ValueError(f"index must be None, 'inertia' or 'det_sign'; got {index!r}")
    n, b, dtype = A.n_blocks, A.block_size, A.dtype
    zero = jnp.zeros((1, b, b), dtype)
    lower = jnp.concatenate([zero, A.lower.astype(dtype)])
    upper = jnp.concatenate([A.upper.astype(dtype), zero])
    cs = jnp.broadcast_to(jnp.ones((b,), dtype) if colscale is None else jnp.asarray(colscale, dtype), (n, b))
    rs = None if rowscale is None else jnp.broadcast_to(jnp.asarray(rowscale, dtype), (n, b))

    def step(c_prev, blocks):
        l, d, u, dc = blocks[:4]
        lc = _mm(l, c_prev)
        s = d - lc
        lu, piv = lu_factor(s)
        inv = lu_solve((lu, piv), jnp.eye(b, dtype=s.dtype))
        pivots, swaps = jnp.diagonal(lu), jnp.sum(piv != jnp.arange(b))
        c = _mm(inv, u)
        scale = jnp.maximum(jnp.max(jnp.abs(s)), jnp.maximum(jnp.max(jnp.abs(d)), jnp.max(jnp.abs(lc))))
        ok = jnp.all(jnp.abs(pivots) > rtol * scale)
        if index == "inertia":
            sd = s * dc[None, :] if rs is None else blocks[4][:, None] * s * dc[None, :]
            idx = _negative_pivots(0.5 * (sd + _mT(sd)))
        elif index == "det_sign":
            idx = jnp.sum(pivots < 0) + swaps
        else:
            idx = jnp.zeros((), jnp.int32)
        return c, (inv, c, ok, idx)

    xs = (lower, A.diag.astype(dtype), upper, cs) + (() if rs is None else (rs,))
    _, (invs, cs_, oks, idx) = lax.scan(step, jnp.zeros((b, b), dtype), xs)
    cs_ = cs_.at[-1].set(0)  # U_{n-1} = 0 by definition; avoids 0 * inf if S_{n-1} is singular
    f = BlockLU(lower, invs, cs_)
    if index is None:
        return f, jnp.all(oks)
    total = jnp.sum(idx)
    idx = total if index == "inertia" else jnp.where(total % 2 == 0, 1, -1)
    return f, jnp.all(oks), idx.astype(jnp.int32)


def block_inertia(A: BlockTridiagonal, *, colscale=None) -> jax.Array:
    """Number of negative eigenvalues of the symmetric ``A·diag(colscale)`` (``colscale`` (b,) or
    (n, b) positive, default ones: of ``A`` itself) from one O(n b³) block factorisation
    (Sylvester's law of inertia over the Schur complements; see :func:`block_factor`). The Schur
    complements must be nonsingular (true unless an eigenvalue of a leading block section is
    zero); symmetry is assumed, not checked (the Schur complements are symmetrised)."""
    return block_factor(lax.stop_gradient(A), 0.0, index="inertia", colscale=colscale)[2]


def _as_matrix_rhs(r: jax.Array) -> tuple[jax.Array, bool]:
    return (r[..., None], True) if r.ndim == 2 else (r, False)


def block_substitute(f: BlockLU, r: jax.Array) -> jax.Array:
    """Solve ``A x = r`` given the factors (forward then backward block substitution)."""
    r, vec = _as_matrix_rhs(r)
    b, k = r.shape[1], r.shape[2]
    zero = jnp.zeros((b, k), r.dtype)

    def fwd(y_prev, blk):
        l, inv, ri = blk
        y = _mm(inv, ri - _mm(l, y_prev))
        return y, y

    _, ys = lax.scan(fwd, zero, (f.lower, f.inv, r))

    def bwd(x_next, blk):
        c, y = blk
        x = y - _mm(c, x_next)
        return x, x

    _, xs = lax.scan(bwd, zero, (f.c, ys), reverse=True)
    return xs[..., 0] if vec else xs


def _substitute_transpose(f: BlockLU, g: jax.Array) -> jax.Array:
    """Solve ``A^T z = g`` reusing the factors of ``A`` (``A^T = U^T L^T``)."""
    g, vec = _as_matrix_rhs(g)
    b, k = g.shape[1], g.shape[2]
    zero_v = jnp.zeros((b, k), g.dtype)
    zero_m = jnp.zeros((1, b, b), f.c.dtype)
    c_prev = jnp.concatenate([zero_m, f.c[:-1]])  # C_{i-1}, zero for i = 0
    l_next = jnp.concatenate([f.lower[1:], zero_m])  # A[i+1, i], zero for i = n-1

    def fwd(w_prev, blk):  # U^T w = g
        c, gi = blk
        w = gi - _mm(_mT(c), w_prev)
        return w, w

    _, ws = lax.scan(fwd, zero_v, (c_prev, g))

    def bwd(z_next, blk):  # L^T z = w
        l, inv, w = blk
        z = _mm(_mT(inv), w - _mm(_mT(l), z_next))
        return z, z

    _, zs = lax.scan(bwd, zero_v, (l_next, f.inv, ws), reverse=True)
    return zs[..., 0] if vec else zs


def block_tridiagonal_solve(
    A: BlockTridiagonal, rhs: jax.Array, *, rtol=None
) -> tuple[jax.Array, jax.Array]:
    """Solve ``A x = rhs`` for a block-tridiagonal ``A`` in O(n b^3).

    Block LU (block Thomas algorithm) with ``lax.scan``: forward elimination,
    then back substitution.  Each Schur complement is inverted through its LU
    with partial pivoting, so non-symmetric blocks and blocks with zero
    leading entries are fine; there is no pivoting *across* blocks, so the
    method relies on the Schur complements being nonsingular (true e.g. for
    SPD or block diagonally dominant ``A``).

    Args:
      A: the matrix.
      rhs: ``(n, b)`` or ``(n, b, k)`` (``k`` right-hand sides).
      rtol: relative pivot tolerance for breakdown detection; default
        ``100 * eps`` of the dtype.  ``rtol=0`` only flags exact zero pivots.

    Returns:
      ``(x, ok)``: ``x`` has the shape of ``rhs`` and the promoted dtype of
      ``A`` and ``rhs``; ``ok`` is a boolean scalar, False when some pivot of
      some Schur complement is tiny (``|u_jj| <= rtol * scale``, where scale is
      the largest entry of the Schur complement or of the terms forming it) or
      when ``x`` is not finite.  Never raises on breakdown.

    Differentiable in forward and reverse mode w.r.t. the blocks of ``A`` and
    ``rhs`` (implicit differentiation via ``lax.custom_linear_solve``; tangent
    and cotangent solves reuse the factorisation).  Jittable and vmappable.
    """
    rhs = jnp.asarray(rhs)
    A._check_vec(rhs, "rhs")
    dtype = jnp.result_type(A.lower, A.diag, A.upper, rhs, 1.0)
    A = BlockTridiagonal(A.lower.astype(dtype), A.diag.astype(dtype), A.upper.astype(dtype))
    rhs = rhs.astype(dtype)
    if rtol is None:
        rtol = 100 * jnp.finfo(dtype).eps
    # The factorisation is only used to *apply* A^{-1}; derivatives come from
    # custom_linear_solve through `matvec`'s dependence on A.
    factors, ok = block_factor(lax.stop_gradient(A), rtol)
    x = lax.custom_linear_solve(
        lambda v: A.matvec(v),
        rhs,
        solve=lambda _, r: block_substitute(factors, r),
        transpose_solve=lambda _, r: _substitute_transpose(factors, r),
    )
    ok = ok & jnp.all(jnp.isfinite(x))
    return x, ok


def assemble_block_tridiagonal(
    fn: Callable[[jax.Array], jax.Array], x: jax.Array
) -> BlockTridiagonal:
    """Jacobian of a nearest-neighbour-coupled ``fn: (n, b) -> (n, b)`` at ``x``.

    ``fn``'s output block ``i`` must depend only on input blocks ``i-1, i, i+1``
    (not checked: other couplings are silently aliased into the band).  Extra
    arguments go in via a closure / ``functools.partial``.  Uses
    ``min(n, 3) * b`` JVPs (one linearisation, vmapped over seeds): seed
    ``(c, j)`` is the unit tangent in component ``j`` of every node
    ``k = c (mod 3)``; since ``i-1, i, i+1`` have distinct residues mod 3, each
    output row block reads off exactly one Jacobian block per seed.
    """
    x = jnp.asarray(x)
    if x.ndim != 2:
        raise ValueError(f"assemble_block_tridiagonal: x must have shape (n, b); got {x.shape}")
    n, b = x.shape
    ncol = min(n, 3)
    node_in_color = np.arange(n)[None, :] % 3 == np.arange(ncol)[:, None]  # (ncol, n)
    seeds = node_in_color[:, None, :, None] & np.eye(b, dtype=bool)[None, :, None, :]
    seeds = jnp.asarray(seeds.reshape(ncol * b, n, b), dtype=x.dtype)  # (ncol*b, n, b)

    y, lin = jax.linearize(fn, x)
    if y.shape != x.shape:
        raise ValueError(
            f"assemble_block_tridiagonal: fn must map shape {x.shape} to itself; got {y.shape}"
        )
    cols = jax.vmap(lin)(seeds).reshape(ncol, b, n, b)  # [color, in comp j, row node i, out comp]

    def gather(colors, rows):  # -> (len(rows), b_out, b_in)
        return _mT(cols[colors, :, rows, :])

    i = np.arange(n)
    return BlockTridiagonal(
        lower=gather((i[1:] - 1) % 3, i[1:]),
        diag=gather(i % 3, i),
        upper=gather((i[:-1] + 1) % 3, i[:-1]),
    )
