"""Input validation that names the offending parameter.

Checks run on concrete values only (at construction, outside ``jit``); under a transformation the
values are tracers and the checks are skipped, because they cannot be decided at trace time.
"""

from __future__ import annotations

import jax
import numpy as np

__all__ = ["concrete", "is_traced", "check_positive", "check_nonnegative", "check_finite", "check_rotations"]


def concrete(x):
    """``np.ndarray`` of ``x`` if it is concrete, else ``None`` (a tracer)."""
    if isinstance(x, jax.core.Tracer):
        return None
    try:
        return np.asarray(x)
    except Exception:  # pragma: no cover - abstract values of other kinds
        return None


def is_traced(tree):
    """True if any leaf of ``tree`` is a tracer (the values are abstract: under ``jit``, ``grad``
    or ``vmap``), so host-side checks of its values cannot run."""
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(tree))


def check_finite(name, x):
    a = concrete(x)
    if a is not None and not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0]
        raise ValueError(f"{name} contains NaN or inf (first at index {tuple(int(i) for i in bad)})")


def check_positive(name, x, allow_zero=False):
    """Raise ``ValueError`` naming ``name`` unless every entry is > 0 (≥ 0 with ``allow_zero``)."""
    check_finite(name, x)
    a = concrete(x)
    if a is None:
        return
    bad = a < 0 if allow_zero else a <= 0
    if np.any(bad):
        idx = tuple(int(i) for i in np.argwhere(bad)[0]) if a.ndim else ()
        val = a[idx] if a.ndim else a
        need = "non-negative" if allow_zero else "positive"
        hint = "" if allow_zero else " (pass allow_zero_stiffness=True for the seed's unbound beam)"
        hint = hint if "stiff" in name or name in ("EA", "GA", "GJ", "EI", "C", "K") else ""
        raise ValueError(f"{name} must be {need}; got {val} at index {idx}{hint}")


def check_nonnegative(name, x):
    check_positive(name, x, allow_zero=True)


def check_rotations(name, R, atol=1e-6):
    """Raise unless every ``(3, 3)`` matrix of ``R`` is a rotation (orthogonal, det +1)."""
    a = concrete(R)
    if a is None:
        return
    check_finite(name, a)
    if a.shape[-2:] != (3, 3):
        raise ValueError(f"{name} must have shape (..., 3, 3); got {a.shape}")
    tol = max(atol, 100 * float(np.finfo(a.dtype).eps)) if a.dtype.kind == "f" else atol
    orth = np.max(np.abs(np.swapaxes(a, -1, -2) @ a - np.eye(3)), axis=(-1, -2))
    det = np.linalg.det(a)
    bad = (orth > tol) | (np.abs(det - 1) > tol)
    if np.any(bad):
        idx = tuple(int(i) for i in np.argwhere(np.atleast_1d(bad))[0])
        raise ValueError(
            f"{name} is not a rotation at index {idx}: |RᵀR − I| = {np.atleast_1d(orth)[idx]:.3g}, "
            f"det = {np.atleast_1d(det)[idx]:.6g}"
        )
