"""Layouts: the unknowns of a static problem, one static, hashable description that the
continuation, Jacobian, block LU, implicit-function and stability machinery share.

A layout has ``b`` unknowns per node, the first ``npos`` of them positions. It gives the base
configuration built from ``(φ, R)`` and read back, the retraction ``base ⊕ δ``, the rows that carry
an equation (``free``; the others are ``δ = 0``) and those that carry a force (``force_rows``:
where a branch-switching imperfection acts), the weights to the dimensionless increments ``z``
(norms of the trust region, the arc length and the branch-jump test), the scalings that make the
Jacobian symmetric for the inertia count, the scaled residual, the internal forces of a result and
the stability value with its critical mode. Three layouts:

* :class:`Cosserat` (``model="3d"``): ``(dφ, dθ)`` per node, ``φ + dφ``, ``R exp(hat(dθ))``;
* :class:`Planar` (``model="planar"``): ``(dx, dz, dθ_y)`` of an in-plane scene
  (:mod:`jaxbeam.integrators.planar`), 3×3 blocks;
* :class:`Kirchhoff` (a scene with ``constraint=Inextensible()``): ``(dφ, dθ, λ̃)`` per node, the
  multiplier layout of :mod:`jaxbeam.model.constraints` (9×9 saddle-point blocks), multipliers
  ``λ = λ̃·EI/ℓ²``; the constraint rows ``g_e = ε_e − ε₀_e``.

Every option of the static solves (load control, arc length, branch switching, sweeps, paths,
stability) works for every layout.
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..geometry.lie import exp_so3
from ..integrators.planar import embed_planar, planar_angles, planar_forces
from ..model import constraints as K
from ..model.energy import applied_forces, internal_forces
from ..solvers.blocktri import BlockTridiagonal
from .eigen import lowest_mode, smallest_mode
from .homotopy import conservative_loads, scales

__all__ = ["LAYOUTS", "AbstractLayout", "Cosserat", "Kirchhoff", "Planar", "layout_of"]


def retract_cosserat(base, delta):
    """``(φ + dφ, R exp(hat(dθ)))`` for increments ``delta`` (N+1, ≥6)."""
    phi, R = base[0], base[1]
    return phi + delta[:, :3], R @ jax.vmap(exp_so3)(delta[:, 3:6])


def free6(scene):
    """(N+1, 6) boolean mask of the free position and rotation dofs."""
    pf, rf = scene.position_free(), scene.rotation_free()
    return np.concatenate([np.repeat(pf[:, None], 3, 1), np.repeat(rf[:, None], 3, 1)], 1)


class AbstractLayout(eqx.Module):
    """The unknowns of a static problem (see the module docstring)."""

    name: ClassVar[str] = ""
    b: ClassVar[int] = 0
    npos: ClassVar[int] = 0
    #: whether a predictor is followed by a relaxation of the positions at fixed rotations (it
    #: removes the stiff stretch/shear residual a predictor leaves; nothing to remove when the
    #: stretch is constrained)
    relax: ClassVar[bool] = True

    def base(self, phi, R):
        """The base configuration of a start ``(φ, R)``."""
        return (phi, R)

    def configuration(self, base):
        """``(φ, R)`` of a base configuration."""
        return base[0], base[1]

    def force_rows(self, scene):
        """(N+1, b) boolean mask of the free force and torque rows."""
        return self.free(scene)

    def weights(self, rod, dtype):
        """(b,) weights taking an increment to the dimensionless ``z`` (positions / ℓ)."""
        L = jax.lax.stop_gradient(rod.length)
        return jnp.concatenate([jnp.full((self.npos,), 1.0, dtype) / L, jnp.ones((self.b - self.npos,), dtype)])

    def index_scaling(self, scene, dtype):
        """``(rowscale or None, colscale)``: ``diag(rowscale)·J·diag(colscale)`` is symmetric for
        conservative loads (the inertia of the factorisation is then the stability index)."""
        return None, 1.0 / self.weights(scene.rod, dtype)

    def index_offset(self, scene):
        """Negative eigenvalues of the symmetrised Jacobian that are not the stiffness's."""
        return 0

    def forces(self, scene, base):
        """Internal force and moment per element (N, 3), material frame."""
        phi, R = self.configuration(base)
        return internal_forces(scene.rod, phi, R)

    def stability(self, scene, J, dense=False, index=None):
        """``(stability, critical mode (N+1, b) in z units, unit max-norm)`` from the scaled
        residual's Jacobian ``J`` at an equilibrium: the smallest eigenvalue (of the symmetric
        part; the smallest real part for non-conservative loads) of the dimensionless stiffness
        ``∂r/∂z`` on the free dofs, per unit length (``Ks = W^-½ K W^-½`` with ``W`` the nodal
        Voronoi weights over ℓ), so that it approximates that of the continuum operator and does
        not scale with N. ``dense`` (static): by a dense eigendecomposition (O(N³)) instead of the
        O(N) subspace iteration; ``index``: the continuation's stability index at ``J`` (the
        inertia, for conservative loads), if known."""
        conservative = conservative_loads(scene)
        n1, nb, npos = J.n_blocks, self.b, self.npos
        L, _ = scales(scene.rod)
        free = jnp.asarray(self.free(scene), J.dtype)
        col = jnp.broadcast_to(jnp.concatenate([jnp.full((npos,), L, J.dtype), jnp.ones((nb - npos,), J.dtype)]),
                               (n1, nb))
        sw = jnp.broadcast_to(jnp.sqrt(jax.lax.stop_gradient(scene.rod.node_weights()) / L)[:, None], (n1, nb))
        if dense:
            free_m = self.free(scene).reshape(-1)
            colf, w = col.reshape(-1), (sw * sw).reshape(-1)[free_m]
            Ks = (J.to_dense() * colf[None, :])[np.ix_(free_m, free_m)] / jnp.sqrt(w[:, None] * w[None, :])
            lam, v = smallest_mode(Ks, conservative)
            full = jnp.zeros((nb * n1,), J.dtype).at[np.nonzero(free_m)[0]].set(v / jnp.sqrt(w))
            i = jnp.argmax(jnp.abs(full))
            return lam, (full / full[i]).reshape(n1, nb)
        r, c = 1 / sw, col / sw
        Ks = BlockTridiagonal(r[1:, :, None] * J.lower * c[:-1, None, :], r[:, :, None] * J.diag * c[:, None, :],
                              r[:-1, :, None] * J.upper * c[1:, None, :])
        lam, v = lowest_mode(Ks, free, free, conservative, index=index if conservative else None)
        v = v / sw
        i = jnp.argmax(jnp.abs(v))
        return lam, v / v.reshape(-1)[i]


class Cosserat(AbstractLayout):
    """The full (Simo–Reissner) model: ``(dφ, dθ)`` per node, retraction ``φ + dφ, R exp(hat(dθ))``."""

    name: ClassVar[str] = "3d"
    b: ClassVar[int] = 6
    npos: ClassVar[int] = 3

    def retract(self, base, delta):
        return retract_cosserat(base, delta)

    def free(self, scene):
        return free6(scene)

    def residual(self, scene, base, delta, free, t):
        """Scaled residual (−f ℓ²/EI, −τ ℓ/EI) at the base retracted by the free increments."""
        phi, R = retract_cosserat(base, jnp.where(free, delta, 0.0))
        L, EI = scales(scene.rod)
        f, tau = applied_forces(scene, phi, R, t)
        return jnp.concatenate([-f * (L * L / EI), -tau * (L / EI)], -1)


class Planar(AbstractLayout):
    """The planar reduced model (:mod:`jaxbeam.integrators.planar`): ``(dx, dz, dθ_y)`` per node on an in-plane
    base, retraction ``φ + (dx, 0, dz), R exp(dθ_y e_y)``; the residual is the planar model's
    (:func:`~jaxbeam.integrators.planar.planar_forces`: gradient of the planar potential plus projected
    loads). Its stability sees in-plane perturbations only."""

    name: ClassVar[str] = "planar"
    b: ClassVar[int] = 3
    npos: ClassVar[int] = 2

    def retract(self, base, delta):
        phi, R = base
        dphi = jnp.stack([delta[:, 0], jnp.zeros_like(delta[:, 0]), delta[:, 1]], -1)
        return phi + dphi, R @ embed_planar(delta[:, :2], delta[:, 2])[1]

    def free(self, scene):
        pf, rf = scene.position_free(), scene.rotation_free()
        return np.stack([pf, pf, rf], 1)

    def residual(self, scene, base, delta, free, t):
        """Scaled residual (−f_xz ℓ²/EI, −τ_y ℓ/EI) of the planar model at ``base + δ``."""
        phi, R = base
        d = jnp.where(free, delta, 0.0)
        xz = phi[:, (0, 2)] + d[:, :2]
        theta = planar_angles(R) + d[:, 2]
        L, EI = scales(scene.rod)
        f, tau = planar_forces(scene, xz, theta, t)
        return jnp.concatenate([-f * (L * L / EI), -tau[:, None] * (L / EI)], -1)


class Kirchhoff(AbstractLayout):
    """The inextensible, unshearable rod (``constraint=Inextensible()``, the constrained
    equations (3.2)): ``(dφ, dθ, λ̃)`` per node (the multiplier layout of
    :mod:`jaxbeam.model.constraints`), base ``(φ, R, λ̃)``; residual: the force/torque balance with the
    constraint forces ``f_c(q, λ)`` (rows scaled by ``ℓ²/EI`` and ``ℓ/EI``) and the constraints
    ``g_e = ε_e − ε₀_e``, multipliers ``λ = λ̃·EI/ℓ²``; the internal force of a result is the
    multiplier (``StaticResult.n = λ``, material frame). The multipliers have weight 0 in the
    norms (trust region, arc length): they follow the configuration. Stability: the smallest
    eigenvalue of the tangent stiffness (Hessian of the Lagrangian, dimensionless by
    ``D = (√(ℓ³/EI), √(ℓ/EI))``) projected onto the constraint tangent space of the free dofs; the
    stability index is the inertia of the symmetrised saddle-point Jacobian
    ``[D K D, D Gᵀ H c; c H G D, 0]`` (``H = diag(h_e)``, ``c = EI/ℓ²``) less its ``3N``
    constraint rows (Haynsworth), in O(N); ``dense``: by a dense SVD null space and
    eigendecomposition (O(N³))."""

    name: ClassVar[str] = "kirchhoff"
    b: ClassVar[int] = 9
    npos: ClassVar[int] = 3
    relax: ClassVar[bool] = False

    def base(self, phi, R):
        return (phi, R, jnp.zeros(phi.shape, phi.dtype))

    def retract(self, base, delta):
        phi, R = retract_cosserat(base, delta)
        return phi, R, base[2] + delta[:, 6:]

    def _masks(self, scene):
        """``(q, g)``: (N+1, 9) masks of the free dofs and of the constraint rows."""
        n = scene.n_nodes
        q = np.zeros((n, 9), bool)
        q[:, :6] = free6(scene)
        g = np.zeros((n, 9), bool)
        g[(slice(1, None) if K.offset(scene) else slice(None, -1)), 6:] = True
        return q, g

    def free(self, scene):
        q, g = self._masks(scene)
        return q | g

    def force_rows(self, scene):
        return self._masks(scene)[0]

    def weights(self, rod, dtype):
        L = jax.lax.stop_gradient(rod.length)
        return jnp.concatenate([jnp.full((3,), 1.0, dtype) / L, jnp.ones((3,), dtype), jnp.zeros((3,), dtype)])

    def _scalings(self, scene, dtype):
        """Row scaling of the force/torque rows (ℓ²/EI, ℓ/EI) and ``D = (√(ℓ³/EI), √(ℓ/EI))``
        (the stiffness in the variables ``x̂ = D⁻¹ x`` is ``D K D``), each (N+1, 9)."""
        L, EI = scales(scene.rod)
        is_pos = np.zeros((scene.n_nodes, 9), bool)
        is_pos[:, :3] = True
        row_s = jnp.where(is_pos, L * L / EI, L / EI).astype(dtype)
        D = jnp.where(is_pos, jnp.sqrt(L**3 / EI), jnp.sqrt(L / EI)).astype(dtype)
        return row_s, D

    def index_scaling(self, scene, dtype):
        q, g = self._masks(scene)
        row_s, D = self._scalings(scene, dtype)
        L, EI = scales(scene.rod)
        h = jax.lax.stop_gradient(scene.rod.h).astype(dtype)
        one = jnp.ones((1,), dtype)
        hslot = jnp.concatenate([one, h] if K.offset(scene) else [h, one])
        r = jnp.where(q, D / row_s, jnp.where(g, hslot[:, None] * EI / L**2, 1.0))
        c = jnp.where(q, D, 1.0)
        return r, c

    def index_offset(self, scene):
        return int(self._masks(scene)[1].sum())

    def residual(self, scene, base, delta, free, t):
        d = jnp.where(free, delta, 0.0)
        phi, R, lt = self.retract(base, d)
        rod = scene.rod
        L, EI = scales(rod)
        off = K.offset(scene)
        _, lam = K.unpack(jnp.concatenate([d[:, :6], lt], -1), off)
        f, tau = applied_forces(scene, phi, R, t)
        fc, tc = K.constraint_forces(rod, phi, R, lam * EI / L**2)
        r6 = jnp.concatenate([-(f + fc) * (L * L / EI), -(tau + tc) * (L / EI)], -1)
        return K.pack_rows(r6, K.constraint_violation(rod, phi, R), delta, off)

    def forces(self, scene, base):
        phi, R, lt = base
        L, EI = scales(scene.rod)
        _, lam = K.unpack(jnp.concatenate([jnp.zeros(phi.shape[:1] + (6,), phi.dtype), lt], -1), K.offset(scene))
        return lam * EI / L**2, internal_forces(scene.rod, phi, R)[1]

    def stability(self, scene, J, dense=False, index=None):
        conservative = conservative_loads(scene)
        n, dtype = J.n_blocks, J.dtype
        q, g = self._masks(scene)
        row_s, D = self._scalings(scene, dtype)
        zw = self.weights(scene.rod, dtype)
        if dense:
            qi, gi = np.nonzero(q.reshape(-1))[0], np.nonzero(g.reshape(-1))[0]
            Jd = J.to_dense()
            rs, Dq = row_s.reshape(-1)[qi], D.reshape(-1)[qi]
            # true stiffness (the row scaling ℓ²/EI, ℓ/EI undone), then D K D; the constraint G x = G D x̂
            Kqq = (Jd[qi][:, qi] / rs[:, None]) * Dq[:, None] * Dq[None, :]
            G = Jd[gi][:, qi] * Dq[None, :]
            _, _, Vt = jnp.linalg.svd(G)
            Z = Vt[G.shape[0]:].T  # G has full row rank 3N on the free dofs when one end is free
            lam, u = smallest_mode(Z.T @ Kqq @ Z, conservative)
            x = jnp.zeros((n * 9,), dtype).at[qi].set(Dq * (Z @ u)).reshape(n, 9)
        else:
            r, c = self.index_scaling(scene, dtype)
            S = BlockTridiagonal(r[1:, :, None] * J.lower * c[:-1, None, :], r[:, :, None] * J.diag * c[:, None, :],
                                 r[:-1, :, None] * J.upper * c[1:, None, :])
            qj = jnp.asarray(q)
            lam, y = lowest_mode(S, qj, qj, conservative, offset=int(g.sum()), index=index if conservative else None)
            x = jnp.where(qj, c * y, 0.0)
        z = x * zw
        i = jnp.argmax(jnp.abs(z))
        return lam, z / z.reshape(-1)[i]


LAYOUTS = {"3d": Cosserat(), "planar": Planar()}


def layout_of(model):
    """The layout of ``model`` (``"3d"`` or ``"planar"``); ``ValueError`` naming ``model`` else."""
    if not isinstance(model, str) or model not in LAYOUTS:
        raise ValueError(f"model must be '3d' or 'planar'; got {model!r}")
    return LAYOUTS[model]
