"""What a static solve returns: :class:`StaticResult` (an equilibrium), :class:`StaticPath` (an
equilibrium path) and the failure :class:`StaticSolveError`."""

from __future__ import annotations

import equinox as eqx
import jax
import numpy as np

from ..model.scene import RodState

__all__ = ["StaticPath", "StaticResult", "StaticSolveError", "raise_if_unconverged"]


class StaticSolveError(RuntimeError):
    """A static solve did not reach the requested load."""


class StaticResult(eqx.Module):
    """Equilibrium ``state`` (velocities zero), internal force ``n`` and moment ``m`` per element
    (N, 3, material frame), ``converged``, ``iterations`` (Jacobian evaluations over all steps:
    Newton corrections and predictor relaxations), ``steps`` (accepted continuation steps),
    ``residual`` (final scaled max-norm), ``load_factor`` reached (1 = the full scene),
    ``stability``: the smallest eigenvalue of the symmetric part of the tangent stiffness on the
    free dofs (for follower loads and end moments, which have no potential: the smallest real part
    of its eigenvalues nearest zero, or of all of them with ``stability="dense"``),
    made dimensionless by ``ℓ³/EI`` (positions) and ``ℓ/EI`` (rotations) and taken per unit length
    (relative to the nodal Voronoi weights ``h_j/ℓ``, so it converges with N instead of scaling
    like 1/N: the minimum over modes of the elastic-plus-load energy over ∫(|dφ/ℓ|² + |dθ|²));
    negative means unstable (NaN when not computed); ``critical_factor``: the load factor of the first accepted point
    past which the stability index (the number of negative eigenvalues of the tangent stiffness,
    or the sign of its determinant for non-conservative loads) had changed: a bifurcation or limit
    point, located to ``10·min_step`` by load control (NaN if none); ``switched``: whether
    ``branch="stable"`` left an unstable equilibrium along its critical mode."""

    state: RodState
    n: jax.Array
    m: jax.Array
    converged: jax.Array
    iterations: jax.Array
    steps: jax.Array
    residual: jax.Array
    load_factor: jax.Array
    stability: jax.Array
    critical_factor: jax.Array
    switched: jax.Array

    @property
    def tip(self):
        """Position of the last node (x = ℓ), (..., 3)."""
        return self.state.phi[..., -1, :]


class StaticPath(eqx.Module):
    """An equilibrium path from :func:`arclength_path`, ``K`` = ``max_points`` slots of which the
    first ``n_points`` are filled (the rest repeat the last point with ``valid`` False).

    ``load_factor`` (K,), ``state`` (:class:`RodState` with a leading axis K), ``arc_length``
    (K,) (dimensionless path length: RMS nodal increments in ℓ and rad, and the load factor),
    ``load_rate`` (K,) (``dλ/ds`` of the unit tangent: it changes sign at a limit point),
    ``index`` (K,) (the number of negative eigenvalues of the tangent stiffness for conservative
    loads, the sign of its determinant otherwise: it changes at bifurcation and limit points),
    ``iterations`` (K,) (Jacobian evaluations of each step), ``valid`` (K,), ``n_points``, ``completed`` (the path left the load bounds, rather than running out of points
    or failing) and ``failed`` (the step size fell below ``min_step``)."""

    load_factor: jax.Array
    state: RodState
    arc_length: jax.Array
    load_rate: jax.Array
    index: jax.Array
    iterations: jax.Array
    valid: jax.Array
    n_points: jax.Array
    completed: jax.Array
    failed: jax.Array

    @property
    def tip(self):
        """Tip positions along the path, (K, 3)."""
        return self.state.phi[..., -1, :]



def raise_if_unconverged(res, what):
    """Raise :class:`StaticSolveError` naming ``what`` when a concrete ``res`` did not converge."""
    c = np.asarray(res.converged) if not isinstance(res.converged, jax.core.Tracer) else None
    if c is not None and not np.all(c):
        lf = np.asarray(res.load_factor).ravel()
        raise StaticSolveError(
            f"{what} did not converge: reached load factor {lf.min():.4g} of the requested level "
            f"(residual {float(np.max(np.asarray(res.residual))):.3g}, {int(np.max(np.asarray(res.iterations)))} "
            "Newton iterations). Try a better initial guess (init=), a smaller first_step, more "
            "max_steps, continuation='arclength' (limit points, sharp turns of the path), or a finer "
            "mesh; pass throw=False to get the partial result.")
