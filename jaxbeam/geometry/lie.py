"""The rotation group SO(3): hat/vee, exponential and logarithm, Cayley map, tangent maps.

Conventions (used everywhere in jaxbeam):

* ``hat(w) @ v == cross(w, v)``, ``vee(hat(w)) == w``.
* Batched 3×3 products in the primal hot paths are :func:`mv`, :func:`mtv`, :func:`mm`, :func:`mtm`
  (broadcast-multiply-sum): on CPU a ``dot_general`` of 3×3 blocks is a kernel of its own, which
  these fuse into their neighbours (fewer, larger kernels: the explicit step and its gradient run
  faster). Linear maps that are vmapped over many tangents (Newton Jacobians, the tangent
  stiffness) keep ``einsum``/``@``, which are faster there than the broadcast forms.
* Rotations are perturbed on the right (left-trivialised, body frame): ``R exp(hat(d))``.
* ``exp(theta + d) ≈ exp(theta) exp(hat(dexp_r(theta) d))`` with the *right* Jacobian
  ``dexp_r(theta) = I - (1 - cos t)/t² Θ + (t - sin t)/t³ Θ²`` (``Θ = hat(theta)``, ``t = |theta|``),
  and ``log(R exp(hat(xi))) ≈ log(R) + dexp_r_inv(log R) xi``.

Every map is written for a single rotation (``(3,)`` or ``(3, 3)``) and vmapped by the caller.
Values and derivatives are finite at and near the identity and near a half turn: ``exp`` and
``log`` carry ``jax.custom_jvp`` rules with the closed-form tangent maps, so derivatives never go
through ``arccos`` of a trace or a ``0/0`` Taylor branch.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = [
    "hat",
    "vee",
    "skew",
    "exp_so3",
    "log_so3",
    "dexp_r",
    "dexp_r_inv",
    "dexp_l",
    "dexp_l_inv",
    "cayley",
    "cayley_inv",
    "rotation_from_quaternion",
    "quaternion_from_rotation",
    "is_rotation",
    "random_rotation",
    "mv",
    "mtv",
    "mm",
    "mtm",
]


def mv(A, x):
    """``A x`` for stacks of 3×3 matrices and vectors, ``(..., 3, 3), (..., 3) -> (..., 3)``."""
    return jnp.sum(A * x[..., None, :], axis=-1)


def mtv(A, x):
    """``Aᵀ x``, shapes as :func:`mv`."""
    return jnp.sum(A * x[..., :, None], axis=-2)


def mm(A, B):
    """``A B`` for stacks of 3×3 matrices."""
    return jnp.sum(A[..., :, :, None] * B[..., None, :, :], axis=-2)


def mtm(A, B):
    """``Aᵀ B`` for stacks of 3×3 matrices."""
    return jnp.sum(A[..., :, :, None] * B[..., :, None, :], axis=-3)


def hat(w):
    """Skew matrix of a vector: ``hat(w) @ v = w × v``. Shape ``(..., 3) -> (..., 3, 3)``."""
    w = jnp.asarray(w)
    z = jnp.zeros_like(w[..., 0])
    return jnp.stack(
        [
            jnp.stack([z, -w[..., 2], w[..., 1]], -1),
            jnp.stack([w[..., 2], z, -w[..., 0]], -1),
            jnp.stack([-w[..., 1], w[..., 0], z], -1),
        ],
        -2,
    )


def vee(W):
    """Axial vector of the skew part of a matrix (inverse of :func:`hat` on so(3))."""
    W = jnp.asarray(W)
    return 0.5 * jnp.stack(
        [W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]], -1
    )


def skew(X):
    """The seed's σ(X) = (X − Xᵀ)/2 (2.14)."""
    return 0.5 * (X - jnp.swapaxes(X, -1, -2))


def small_angle_threshold(dtype):
    """Threshold on t² below which the maps use Taylor series (truncated at t⁴: error ~ t⁶ ≈ eps²)."""
    eps = jnp.finfo(dtype).eps
    return float(eps) ** (1.0 / 3.0)


def exp_coefficients(t2):
    """a = sin t / t, b = (1 − cos t)/t², c = (t − sin t)/t³ as smooth functions of t²."""
    small = t2 < small_angle_threshold(t2.dtype)
    t2s = jnp.where(small, jnp.ones_like(t2), t2)
    t = jnp.sqrt(t2s)
    a = jnp.where(small, 1 - t2 / 6 + t2 * t2 / 120, jnp.sin(t) / t)
    b = jnp.where(small, 0.5 - t2 / 24 + t2 * t2 / 720, (1 - jnp.cos(t)) / t2s)
    c = jnp.where(small, 1.0 / 6 - t2 / 120 + t2 * t2 / 5040, (t - jnp.sin(t)) / (t2s * t))
    return a, b, c


def _exp_impl(theta):
    t2 = jnp.dot(theta, theta)
    a, b, _ = exp_coefficients(t2)
    W = hat(theta)
    return jnp.eye(3, dtype=theta.dtype) + a * W + b * mm(W, W)


def dexp_r(theta):
    """Right Jacobian of exp: ``exp(θ + d) ≈ exp(θ) exp(hat(dexp_r(θ) d))``."""
    theta = jnp.asarray(theta)
    t2 = jnp.dot(theta, theta)
    _, b, c = exp_coefficients(t2)
    W = hat(theta)
    return jnp.eye(3, dtype=theta.dtype) - b * W + c * mm(W, W)


def dexp_l(theta):
    """Left Jacobian of exp: ``exp(θ + d) ≈ exp(hat(dexp_l(θ) d)) exp(θ)``."""
    return dexp_r(-jnp.asarray(theta))


def dexp_inv_coefficient(t2):
    """d = 1/t² − (1 + cos t)/(2 t sin t); finite on [0, π] (→ 1/12 at 0, 1/π² at π)."""
    small = t2 < small_angle_threshold(t2.dtype)
    t2s = jnp.where(small, jnp.ones_like(t2), t2)
    t = jnp.sqrt(t2s)
    # (1 + cos t)/(2 sin t) = cot(t/2)/2, written with half angles to stay accurate near π
    half = 0.5 * t
    d = 1.0 / t2s - 0.5 * jnp.cos(half) / (jnp.sin(half) * t)
    return jnp.where(small, 1.0 / 12 + t2 / 720 + t2 * t2 / 30240, d)


def dexp_r_inv(theta):
    """Inverse of :func:`dexp_r` (closed form ``I + Θ/2 + d(t) Θ²``), finite for |θ| ≤ π."""
    theta = jnp.asarray(theta)
    t2 = jnp.dot(theta, theta)
    W = hat(theta)
    return jnp.eye(3, dtype=theta.dtype) + 0.5 * W + dexp_inv_coefficient(t2) * mm(W, W)


def dexp_l_inv(theta):
    """Inverse of :func:`dexp_l`."""
    return dexp_r_inv(-jnp.asarray(theta))


@jax.custom_jvp
def exp_so3(theta):
    """Exponential map so(3) → SO(3) of a rotation vector ``theta`` (3,)."""
    return _exp_impl(theta)


@exp_so3.defjvp
def _exp_jvp(primals, tangents):
    (theta,), (dtheta,) = primals, tangents
    R = exp_so3(theta)
    return R, R @ hat(dexp_r(theta) @ dtheta)


def quaternion_from_rotation(R):
    """Unit quaternion (w, x, y, z), w ≥ 0, of a rotation matrix (Shepperd's robust method)."""
    R = jnp.asarray(R)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    cands = jnp.stack(
        [
            jnp.stack([1 + tr, R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]),
            jnp.stack([R[2, 1] - R[1, 2], 1 + 2 * R[0, 0] - tr, R[0, 1] + R[1, 0], R[0, 2] + R[2, 0]]),
            jnp.stack([R[0, 2] - R[2, 0], R[0, 1] + R[1, 0], 1 + 2 * R[1, 1] - tr, R[1, 2] + R[2, 1]]),
            jnp.stack([R[1, 0] - R[0, 1], R[0, 2] + R[2, 0], R[1, 2] + R[2, 1], 1 + 2 * R[2, 2] - tr]),
        ]
    )
    k = jnp.argmax(jnp.stack([tr, R[0, 0], R[1, 1], R[2, 2]]))
    q = cands[k]
    q = q / jnp.linalg.norm(q)
    return jnp.where(q[0] < 0, -q, q)


def rotation_from_quaternion(q):
    """Rotation matrix of a (not necessarily normalised) quaternion (w, x, y, z)."""
    q = jnp.asarray(q)
    q = q / jnp.linalg.norm(q)
    w, v = q[0], q[1:]
    V = hat(v)
    return jnp.eye(3, dtype=q.dtype) + 2 * w * V + 2 * mm(V, V)


def _log_impl(R):
    q = quaternion_from_rotation(R)
    w, v = q[0], q[1:]
    s2 = jnp.dot(v, v)
    small = s2 < small_angle_threshold(R.dtype) ** 2
    s = jnp.sqrt(jnp.where(small, jnp.ones_like(s2), s2))
    # theta = 2 atan2(s, w) v / s ; series 2/w (1 - s²/(3w²)) for small s
    factor = jnp.where(small, 2.0 / w * (1 - s2 / (3 * w * w)), 2 * jnp.arctan2(s, w) / s)
    return factor * v


@jax.custom_jvp
def log_so3(R):
    """Logarithm SO(3) → so(3) as a rotation vector with |θ| ≤ π.

    Tangent rule: for ``dR``, the body increment ``ξ = vee(skew(Rᵀ dR))`` maps to
    ``dθ = dexp_r_inv(θ) ξ`` (finite up to the half turn, where log itself is ambiguous).
    """
    return _log_impl(R)


@log_so3.defjvp
def _log_jvp(primals, tangents):
    (R,), (dR,) = primals, tangents
    theta = log_so3(R)  # recursive call: higher derivatives also use this rule
    xi = vee(R.T @ dR)
    return theta, dexp_r_inv(theta) @ xi


def cayley(f):
    """Cayley map ``cay(f) = (I + f^)(I − f^)⁻¹ = I + 2/(1+|f|²)(f^ + f^²)``."""
    f = jnp.asarray(f)
    F = hat(f)
    return jnp.eye(3, dtype=f.dtype) + 2.0 / (1 + jnp.dot(f, f)) * (F + mm(F, F))


def cayley_inv(R):
    """Inverse Cayley map: ``f = vee((R − Rᵀ)) / (1 + tr R)`` (undefined at a half turn)."""
    R = jnp.asarray(R)
    return 2 * vee(R) / (1 + jnp.trace(R))


def is_rotation(R, atol=None):
    """True where ``R`` is orthogonal with det +1 within ``atol`` (default 1e3·eps)."""
    R = jnp.asarray(R)
    if atol is None:
        atol = 1e3 * float(jnp.finfo(R.dtype).eps) if jnp.issubdtype(R.dtype, jnp.floating) else 1e-9
    eye = jnp.eye(3, dtype=R.dtype)
    orth = jnp.max(jnp.abs(jnp.swapaxes(R, -1, -2) @ R - eye), axis=(-1, -2)) <= atol
    det = jnp.abs(jnp.linalg.det(R) - 1) <= atol
    return orth & det


def random_rotation(key, shape=(), dtype=None):
    """Uniformly distributed random rotations of the given batch shape."""
    dtype = dtype or jnp.result_type(float)
    q = jax.random.normal(key, (*shape, 4), dtype=dtype)
    return jnp.vectorize(rotation_from_quaternion, signature="(4)->(3,3)")(q)
