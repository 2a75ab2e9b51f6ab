"""Complete elliptic integrals in JAX: Bulirsch's general integral ``cel`` and ``K``, ``E``.

``jax.scipy.special`` has no complete elliptic integrals, so they are computed here by
Bulirsch's algorithm (R. Bulirsch, Numer. Math. 13, 305–315, 1969), an arithmetic–geometric
mean iteration that converges quadratically. A fixed number of iterations (no data-dependent
loop) keeps it ``jit``/``vmap``-able and differentiable by plain autodiff: ten iterations give
round-off accuracy in float64 for ``1e-16 ≤ kc ≤ 1`` (iterations past convergence only scale
the AGM's variables by 2 and leave the quotient unchanged).

    cel(kc, p, c, s) = ∫₀^{π/2} (c cos²θ + s sin²θ) / ((cos²θ + p sin²θ) √(cos²θ + kc² sin²θ)) dθ

with ``K(m) = cel(√(1−m), 1, 1, 1)``, ``E(m) = cel(√(1−m), 1, 1, 1−m)`` and
``Π(n, m) = cel(√(1−m), 1−n, 1, 1)``.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["cel", "cel_continued", "ellipk", "ellipe"]

#: AGM iterations: ten reach round-off in float64 down to kc = 1e-16 (tested against scipy)
N_ITER = 10


def cel(kc, p, c, s, n_iter: int = N_ITER):
    """Bulirsch's complete elliptic integral (module docstring), elementwise. ``kc ≠ 0``; ``p``
    of either sign (``p ≤ 0`` gives the Cauchy principal value)."""
    kc, p, c, s = jnp.broadcast_arrays(*(jnp.asarray(a) for a in (kc, p, c, s)))
    dt = jnp.result_type(kc, p, c, s, float)
    kc, p, c, s = (a.astype(dt) for a in (kc, p, c, s))
    pos = p > 0
    # both branches evaluated with safe arguments, so neither value nor derivative is NaN
    ps = jnp.sqrt(jnp.where(pos, p, 1.0))
    f = kc * kc
    g = jnp.where(pos, 1.0, 1.0 - p)
    pn = jnp.sqrt(jnp.where(pos, 1.0, (f - p) / g))
    cn = (c - s) / g
    sn = -(1.0 - f) * (s - c * p) / (g * g * pn) + cn * pn
    p, c, s = jnp.where(pos, ps, pn), jnp.where(pos, c, cn), jnp.where(pos, s / ps, sn)
    em = jnp.ones_like(kc)
    qc = jnp.abs(kc)
    kk = qc
    for _ in range(n_iter):
        g = kk / p
        c, s = c + s / p, 2.0 * (s + c * g)
        p = p + g
        em, qc = em + qc, 2.0 * jnp.sqrt(kk)
        kk = em * qc
    return 0.5 * jnp.pi * (s + c * em) / (em * (em + p))


def ellipk(m):
    """Complete elliptic integral of the first kind ``K(m)`` (parameter ``m = k²`` < 1)."""
    m = jnp.asarray(m)
    one = jnp.ones_like(m, dtype=jnp.result_type(m, float))
    return cel(jnp.sqrt(1.0 - m), one, one, one)


def ellipe(m):
    """Complete elliptic integral of the second kind ``E(m)`` (parameter ``m = k²`` ≤ 1)."""
    m = jnp.asarray(m)
    one = jnp.ones_like(m, dtype=jnp.result_type(m, float))
    kc = jnp.sqrt(1.0 - m)
    return cel(jnp.where(kc > 0, kc, 1e-300 if one.dtype == jnp.float64 else 1e-30), one, one, 1.0 - m)


def cel_continued(qc, p, cc, ss, em, kk, n_iter: int = N_ITER):
    """Bulirsch's iteration continued from a prepared state (the first step done by the
    caller), as the numerically stable current-loop expressions of Ortner et al. (Magnetism 3,
    11–31, 2023) use it; returns ``π/2 (ss + cc·em)/(em (em + p))``."""
    for _ in range(n_iter):
        qc = 2.0 * jnp.sqrt(kk)
        kk = em * qc
        g = kk / p
        cc, ss = cc + ss / p, 2.0 * (ss + cc * g)
        p = p + g
        em = em + qc
    return 0.5 * jnp.pi * (ss + cc * em) / (em * (em + p))
