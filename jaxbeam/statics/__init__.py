"""Static equilibria: Newton on (R³ × SO(3))^(N+1) with load or arc-length continuation, branch
switching, stability and modes.

**Residual.** The unknowns are increments ``(dφ_j, dθ_j)`` (N+1, 6) about a configuration,
retracted as ``φ + dφ``, ``R exp(hat(dθ))``. The residual is the negative nodal force/torque
balance of :func:`jaxbeam.applied_forces` (elastic, gravity, field, every load — follower loads and
3D end moments included, so it is a residual, not a minimisation, and its Jacobian is not
symmetric); constrained rows are the increments themselves. Force rows are scaled by ``ℓ²/EI`` and
torque rows by ``ℓ/EI`` (``EI`` the largest bending stiffness), so the tolerance is dimensionless
and the Jacobian on the dimensionless unknowns ``z = (dφ/ℓ, dθ)`` is the dimensionless tangent
stiffness.

**Homotopy.** Large loads are reached by continuation in a parameter ``λ ∈ [0, 1]`` that
interpolates every floating-point leaf between two scenes (the scene with its loads scaled by the
start and the requested load factor, or two scenes of a sweep). The continuation
(:func:`jaxbeam.statics.continuation.continuation`) is one
``lax.while_loop`` whose every pass evaluates the residual, its block-tridiagonal Jacobian and
``∂r/∂λ`` with a single linearisation (coloured JVPs plus one seed for ``λ``), factors the Jacobian
once (O(N) block LU) and solves for two right-hand sides: the Newton correction ``a = −J⁻¹r`` and
the tangent ``b = −J⁻¹ ∂r/∂λ``. The pass then does one of: a position relaxation after a predictor
(rotations held: removes the stiff stretch/shear residual the predictor leaves, which otherwise
costs several damped Newton iterations), a Newton correction (full steps capped by a trust region
on ``max|z|``, damped by a natural-monotonicity test on successive corrections: a residual-norm line
search stalls on stiff rods, whose stretch rows dominate any residual norm), or the acceptance of a
converged point followed by the next predictor. The corrector's trust region, damping and
stopping tests are the Newton policies of :mod:`jaxbeam.solvers.newton`. Two ways of stepping share that
loop:

* *load control*: ``λ`` is prescribed per step; tangent predictor ``Δλ·b``; steps grow ×1.5 after
  easy steps and halve after failures;
* *pseudo-arc-length* (Riks/Crisfield): ``λ`` is an unknown and each step adds the constraint
  ``⟨t_z, Δz⟩ + t_λ Δλ = Δs`` with the unit tangent ``t`` of the last point (``⟨·,·⟩`` the mean over
  nodes). The bordered system ``[J ∂r/∂λ; t_zᵀ t_λ]`` is solved by bordering with the two
  block-tridiagonal solves above (``dλ = −(g + ⟨t_z, a⟩)/(⟨t_z, b⟩ + t_λ)``, ``dz = a + dλ b``), so
  the path goes through limit points (folds) where ``J`` is singular and load control jumps.

A converged point whose distance from its predictor exceeds the predictor step (and 0.25 in ``z``)
is rejected as a branch jump and the step halved. Every factorisation also yields a *stability
index*: for conservative loads the number of negative eigenvalues of the tangent stiffness (block
elimination is a congruence, so by Haynsworth's inertia additivity it is the sum over the 6×6
Schur complements; it sees two eigenvalues crossing together, as the in- and out-of-plane modes
of a round rod do), otherwise the sign of ``det J``. A step across which the index changes is
halved until it is shorter than ``10·min_step``: this locates critical points (bifurcations,
limit points; the first is reported as ``critical_factor``) and redoes steps that jumped past an
imperfect bifurcation onto the unstable branch, which a predictor–corrector alone does not notice.
Constrained increments do not enter the configuration, so the Jacobian has no coupling between
free rows and constrained columns and its free block is the tangent stiffness itself.

**Branch switching.** Newton happily converges to unstable equilibria (a rod in an antiparallel
field stays straight). With ``branch="stable"``, a converged equilibrium with negative stability
is left along its critical mode: the continuation is rerun from the start with an imperfection —
a generalised force ``η·w_j·v_j`` along the critical eigenvector ``v`` of the tangent stiffness
(``w_j`` the nodal Voronoi weights over ℓ) — which selects the branch bending along ``v``, then
the imperfection is removed by continuation in ``η`` at the full load. All passes run in one
compiled loop (a ``lax.scan`` over the three phases).

**Layouts.** The machinery is generic in a static *layout*
(:mod:`jaxbeam.statics.layouts`: block size, number of position components, base configuration,
retraction, free rows, z weights, scaled residual, stability). Three layouts: the 3D Cosserat rod
(``model="3d"``); the planar reduced model (``model="planar"``, an in-plane scene checked by
:func:`jaxbeam.integrators.planar.check_planar`: 3 unknowns per node ``(dx, dz, dθ_y)``, 3×3 blocks, the
residual of :func:`jaxbeam.integrators.planar.planar_forces`; its stability index and ``stability`` see
in-plane perturbations only); and the Kirchhoff (inextensible, unshearable) rod of a scene with
``constraint=Inextensible()``: 9 unknowns per node (increments and multipliers), the constraint
rows ``ε = ε₀``, the stability index from the inertia of the symmetrised saddle-point Jacobian less
its constraint rows. Results, paths and derivatives have the same form for all; every option
(load control, arc length, branch switching, sweeps, paths, stability) works for every layout.

**Derivatives.** The result is attached to the scene by the implicit function theorem at the
reached parameter (:func:`jaxbeam.statics.continuation.implicit`, using the loop's last
Jacobian), never through the
iterations. A dead end moment's body torque ``R_Nᵀ M`` is exact for any rotation; continuation
carries the configuration through turns beyond π so the unwrapped rotation Σ log λ_j is the one
reached.

**Stability.** The index comes free with each factorisation (above). The ``stability`` value, the
smallest eigenvalue of the tangent stiffness, and the critical mode are computed in O(N) by
shift-invert subspace iteration with the block LU (:func:`jaxbeam.statics.eigen.lowest_mode`; the
shift is placed below the most negative eigenvalue by the inertia of shifted factorisations), or on
request by a dense eigendecomposition (``stability="dense"``). :func:`natural_modes` uses a dense
``eigh`` (fine for N ≲ 200).

**Modules.** :mod:`~jaxbeam.statics.results` (result types), :mod:`~jaxbeam.statics.homotopy`
(load scaling, start, tolerance), :mod:`~jaxbeam.statics.layouts`, :mod:`~jaxbeam.statics.eigen`
(lowest modes), :mod:`~jaxbeam.statics.continuation` (the loop and the compiled cores),
:mod:`~jaxbeam.statics.solve` (entry points), :mod:`~jaxbeam.statics.modes` (tangent stiffness,
natural modes).
"""

from __future__ import annotations

from .modes import Modes, natural_modes, tangent_stiffness
from .results import StaticPath, StaticResult, StaticSolveError
from .solve import arclength_path, solve_static, static_sweep

__all__ = [
    "StaticResult",
    "StaticPath",
    "StaticSolveError",
    "solve_static",
    "static_sweep",
    "arclength_path",
    "tangent_stiffness",
    "Modes",
    "natural_modes",
]
