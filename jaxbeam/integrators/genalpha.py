"""Lie-group generalized-α (DESIGN.md §3(c); Arnold & Brüls 2007, Brüls–Cardona–Arnold 2012).

Configuration space ℝ³ × SO(3) per node (positions spatial, rotations perturbed on the right,
angular velocity in the body frame). With step ``h``, generalized velocities ``V = (v, ω)``, true
accelerations ``V̇`` and the algorithmic accelerations ``a``:

    Δq_n   = h V_n + h²(½ − β) a_n + h² β a_{n+1},   φ_{n+1} = φ_n + Δφ,  R_{n+1} = R_n exp(Δθ),
    V_{n+1} = V_n + h(1 − γ) a_n + h γ a_{n+1},
    (1 − α_m) a_{n+1} + α_m a_n = (1 − α_f) V̇_{n+1} + α_f V̇_n,
    m v̇_{n+1} = f(q_{n+1}, V_{n+1}, t_{n+1}),   J ω̇_{n+1} + ω × Jω = τ(q_{n+1}, V_{n+1}, t_{n+1}),

with α_m = (2ρ∞−1)/(ρ∞+1), α_f = ρ∞/(ρ∞+1), γ = ½ + α_f − α_m, β = ¼(γ + ½)²: second order,
unconditionally stable on linear problems, spectral radius ρ∞ at h·ω → ∞ (ρ∞ = 1: no numerical
damping, the trapezoidal rule). The unknown of the Newton solve is the increment Δq (N+1, 6); the
residual is the equation of motion divided per node by the diagonal of the iteration matrix
M(1−α_m)/((1−α_f)βh²) + K_t (so its Jacobian has an O(1) diagonal at any h). Newton stops on the
size of the Newton *correction* (translations in ℓ, rotations in rad: ``max|δ| ≤ atol + rtol·max|Δq|``),
not on a residual norm: on stiff rods (G1) the round-off floor of the stiff axial/shear/rotary rows
lies above any residual tolerance that would make the soft bending modes accurate, so a residual
test stalls at large Δt. Full Newton steps capped at ``max_step`` (a trust region on max|δ|;
residual and natural-monotonicity line searches both stall at large steps, so they are off by
default: ``ls_steps > 0`` enables them); predictor a_{n+1} = a_n, and if Newton fails from
it (e.g. after a step load, when a_n holds huge stiff-mode transients), a retry from constant
velocity. A solution with a rotation increment |Δθ| ≥ π (an alias on another branch of exp) counts
as unconverged. Forces: the potential
(elastic, gravity, field), the loads, Kelvin–Voigt damping from the exact strain rates of V and
drag, all at t_{n+1}. Constrained nodes: their rows are ``r = delta`` about the prescribed
increment (moving bases included); their v, ω are then set by ``scene.apply_boundary``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..model import constraints as K
from ..model.scene import RodState
from ..solvers.blocktri import assemble_block_tridiagonal, block_tridiagonal_solve
from ..solvers.newton import (
    AbstractJacobianReuse,
    AbstractLineSearch,
    CorrectionNorm,
    FreshJacobian,
    LaggedJacobian,
    as_jacobian_reuse,
    as_line_search,
    empty_factors,
    newton_solve,
)
from . import _common as C
from .base import AbstractIntegrator, StepStats

__all__ = ["GeneralizedAlpha", "genalpha_parameters"]


def genalpha_parameters(rho_inf):
    """``(α_m, α_f, γ, β)`` of the Chung–Hulbert family for spectral radius ``ρ∞`` ∈ [0, 1]
    (``ρ∞`` may be a JAX array, e.g. to vmap over it or avoid recompiling)."""
    r = rho_inf if isinstance(rho_inf, jax.Array) else float(rho_inf)
    am = (2 * r - 1) / (r + 1)
    af = r / (r + 1)
    g = 0.5 + af - am
    b = 0.25 * (g + 0.5) ** 2
    return am, af, g, b


def _kinematics(dq, V_n, a_n, vd_n, h, am, af, g, b):
    a1 = (dq - h * V_n - h * h * (0.5 - b) * a_n) / (h * h * b)
    V1 = V_n + h * (1 - g) * a_n + h * g * a1
    vd1 = ((1 - am) * a1 + am * a_n - af * vd_n) / (1 - af)
    return a1, V1, vd1


def _row_scale(rod, h, am, af, b):
    """Per-node scale of the force rows: the diagonal of the iteration matrix
    M·(1−α_m)/((1−α_f)βh²) + K_t (scalar estimate per node and block), so that the scaled
    Jacobian has an O(1) diagonal whatever h (mass-dominated at small h, stiffness at large h)."""
    cm = (1 - am) / ((1 - af) * b * h * h)
    kt, kr = C.node_stiffness(rod)
    st = cm * rod.node_mass() + kt
    sr = cm * jnp.max(rod.node_inertia(), -1) + kr
    return jnp.concatenate([jnp.broadcast_to((st * rod.length)[:, None], (st.shape[0], 3)),
                            jnp.broadcast_to(sr[:, None], (sr.shape[0], 3))], -1)


def _residual(dq, args):
    scene, st, a_n, vd_n, t1, h, coef, target = args
    am, af, g, b = coef
    rod = scene.rod
    phi1, R1 = C.configuration(st, dq)
    V_n = jnp.concatenate([st.v, st.omega], -1)
    _, V1, vd1 = _kinematics(dq, V_n, a_n, vd_n, h, am, af, g, b)
    v1, w1 = V1[:, :3], V1[:, 3:]
    (f, tau), (fd, td) = C.state_forces(scene, phi1, R1, v1, w1, t1)
    m = rod.node_mass()[:, None]
    J = rod.node_inertia()
    rt = m * vd1[:, :3] - f - fd
    rr = J * vd1[:, 3:] + jnp.cross(w1, J * w1) - tau - td
    r = jnp.concatenate([rt, rr], -1) / _row_scale(rod, h, am, af, b)
    return jnp.where(C.free_mask6(scene), r, (dq - target) * _weights(rod))


def _lam_scale(rod, h, am, af, b):
    """Multiplier unit (Arnold & Brüls' scaling of the index-3 system): λ = s·λ̃ with s the
    iteration-matrix diagonal times ℓ, so the multiplier columns of the scaled Jacobian are O(1)."""
    cm = (1 - am) / ((1 - af) * b * h * h)
    return jax.lax.stop_gradient(cm * jnp.mean(rod.node_mass()) * rod.length)


def _residual_constrained(x, args):
    """Index-3 generalized-α with multipliers: the equations of motion at t_{n+1} with the
    constraint force ``f_c(q_{n+1}, λ_{n+1})`` and ``g(q_{n+1}) = 0`` (rows scaled to ℓ units)."""
    scene, st, a_n, vd_n, t1, h, coef, target = args
    am, af, g_, b = coef
    rod = scene.rod
    off = K.offset(scene)
    dq, lt = K.unpack(x, off)
    phi1, R1 = C.configuration(st, dq)
    V_n = jnp.concatenate([st.v, st.omega], -1)
    _, V1, vd1 = _kinematics(dq, V_n, a_n, vd_n, h, am, af, g_, b)
    v1, w1 = V1[:, :3], V1[:, 3:]
    (f, tau), (fd, td) = C.state_forces(scene, phi1, R1, v1, w1, t1)
    fc, tc = K.constraint_forces(rod, phi1, R1, _lam_scale(rod, h, am, af, b) * lt)
    m = rod.node_mass()[:, None]
    J = rod.node_inertia()
    rt = m * vd1[:, :3] - f - fd - fc
    rr = J * vd1[:, 3:] + jnp.cross(w1, J * w1) - tau - td - tc
    r = jnp.concatenate([rt, rr], -1) / _row_scale(rod, h, am, af, b)
    r = jnp.where(C.free_mask6(scene), r, (dq - target[:, :6]) * _weights(rod))
    gc = K.constraint_violation(rod, phi1, R1) * (rod.h / rod.length)[:, None]
    return K.pack_rows(r, gc, x, off)


def _constrained_acceleration(scene, state, t, bh2):
    """Initial acceleration of the constrained rod from the saddle-point system
    ``(M + bh2·K_t) a + Gᵀλ = F``, ``G a + g''(V, V) = 0`` (one block-tridiagonal solve; bh2 = 0:
    the consistent acceleration, bh2 = βh²: stiff rotary modes filtered as in the unconstrained
    case)."""
    rod = scene.rod
    off = K.offset(scene)
    m = rod.node_mass()[:, None]
    J = rod.node_inertia()
    lam_s = jax.lax.stop_gradient(jnp.mean(rod.node_mass()) * rod.length)
    curv = K.constraint_curvature(rod, state.phi, state.R, state.v, state.omega)
    free = C.free_mask6(scene)

    def fn(y):
        a, lt = K.unpack(y, off)
        phi, R = C.configuration(state, bh2 * a)
        acc = C.accelerations(scene, phi, R, state.v, state.omega, t)
        fc, tc = K.constraint_forces(rod, phi, R, lam_s * lt)
        acc = acc + jnp.concatenate([fc / m, tc / J], -1) * free
        r = jnp.where(free, a - acc, a)
        _, ga = jax.jvp(lambda p, th: K.constraint_violation(rod, p, state.R @ C._vexp(th)),
                        (state.phi, jnp.zeros_like(state.phi)), (a[:, :3], a[:, 3:]))
        return K.pack_rows(r, (ga + curv) * rod.h[:, None], y, off)

    z = jnp.zeros((state.phi.shape[0], 9), state.phi.dtype)
    y, _ = block_tridiagonal_solve(assemble_block_tridiagonal(fn, z), -fn(z), rtol=0.0)
    return K.unpack(y, off)[0]


def _principal(x):
    """A Newton solution on the principal branch of exp (|Δθ| < π, where exp is one-to-one)."""
    return jnp.max(jnp.linalg.norm(x[:, 3:6], axis=-1)) < jnp.pi


def _weights(rod):
    """Units of the increment test: translations in rod lengths, rotations in radians."""
    return jnp.concatenate([jnp.full((3,), 1.0 / rod.length), jnp.ones((3,), rod.h.dtype)])


def _filtered_acceleration(scene, state, t, h, rho_inf):
    """Initial acceleration with the unresolved stiff modes filtered out:
    a₀ = (I + βh²M⁻¹K_t)⁻¹ V̇₀ (one block-tridiagonal solve). Modes with hω ≪ 1 keep a₀ ≈ V̇₀
    (error O(h²ω²)); stiff axial/shear/rotary modes get a₀ ≈ F/(βh²K) instead of F/M."""
    b = genalpha_parameters(rho_inf)[3]
    bh2 = b * h * h

    def fn(y):
        phi, R = C.configuration(state, bh2 * y)
        return y - C.accelerations(scene, phi, R, state.v, state.omega, t)

    z = jnp.zeros_like(state.phi, shape=(state.phi.shape[0], 6))
    J = assemble_block_tridiagonal(fn, z)
    y, _ = block_tridiagonal_solve(J, -fn(z), rtol=0.0)
    return y


class GeneralizedAlpha(AbstractIntegrator):
    """Lie-group generalized-α with time step ``dt`` and spectral radius ``rho_inf`` ∈ [0, 1].

    Newton (block-tridiagonal Jacobian by coloured JVPs, O(N) block LU) stops when the last
    correction satisfies ``max|δ| ≤ atol + rtol·max|Δq|`` (units ℓ and rad), or after ``max_iter``
    iterations (per predictor; ``iterations`` counts both tries); ``StepStats.residual`` is the last
    correction max|δ|. ``max_step`` caps each correction (a trust region). ``line_search``: the
    damping of the Newton corrections (:mod:`jaxbeam.solvers.newton`), off by default (full steps within
    the trust region); a policy object — :class:`~jaxbeam.solvers.newton.Backtracking` (the residual
    norm must decrease, Armijo; for stiff contact, where full steps overshoot and Newton
    diverges), :class:`~jaxbeam.solvers.newton.NaturalMonotonicity` (Deuflhard's test on the simplified
    correction), :class:`~jaxbeam.solvers.newton.NoLineSearch` — or, as before, ``"natural"`` /
    ``"residual"`` with ``ls_steps > 0`` trials. ``initial_acceleration``: "filtered" (default,
    a₀ = (I + βh²M⁻¹K)⁻¹V̇₀: the resolved modes keep their consistent acceleration, the unresolved
    stiff ones do not get a step-load kick h·V̇₀ that would throw the next rotations out of Newton's
    basin), "consistent" (a₀ = V̇₀) or "zero". ``jacobian``: :class:`~jaxbeam.FreshJacobian`
    (default: assemble and factor the Jacobian at every Newton iteration) or
    :class:`~jaxbeam.LaggedJacobian` ``(theta_max=0.2)`` (keep the block-LU factors from iteration
    to iteration and from step to step, refactor only when a lagged iteration contracts by less
    than ``theta_max``, breaks down or leaves the trust region; stop on the estimated error
    θ/(1−θ)·|δ|; ``iterations`` then counts lagged iterations too, and ``max_iter`` counts each as
    ¼): 1.4–3× faster single rollouts (10× with ``Inextensible()``), same results to the
    Newton tolerance, same derivatives (the implicit-function tangent always uses the exact
    Jacobian at the solution). Under ``vmap`` every lane pays for any lane's refactorisation
    (``lax.cond`` becomes a select), so batches are faster with fresh Jacobians. The former
    spellings ``jacobian="fresh"``/``"lagged"`` and ``theta_max=`` still work for one release,
    with a ``DeprecationWarning``. An unconverged step is
    reported in :class:`StepStats` and :func:`jaxbeam.simulate` raises ``SimulationError`` naming
    the step and time (``throw=False`` returns the flagged Solution instead)."""

    dt: float
    rho_inf: float = 0.8
    rtol: float = 1e-10
    atol: float = 1e-12
    max_iter: int = 25
    ls_steps: int = 0
    lin_rtol: float = 0.0
    line_search: AbstractLineSearch | str = "natural"
    max_step: float = 0.3
    initial_acceleration: str = "filtered"
    jacobian: AbstractJacobianReuse | str = FreshJacobian()
    theta_max: float | None = None  # deprecated: LaggedJacobian(theta_max=...)

    def __check_init__(self):  # a bad or former spelling is answered where the integrator is built
        as_jacobian_reuse(self.jacobian, self.theta_max, owner="GeneralizedAlpha")
        as_line_search(self.line_search, self.ls_steps, owner="GeneralizedAlpha")

    @property
    def line_search_policy(self) -> AbstractLineSearch:
        """The damping of the Newton corrections (``line_search`` and ``ls_steps`` translated)."""
        return as_line_search(self.line_search, self.ls_steps)

    @property
    def jacobian_reuse(self) -> AbstractJacobianReuse:
        """The Jacobian reuse policy (the former string spellings translated)."""
        return as_jacobian_reuse(self.jacobian, self.theta_max, warn=False)

    def check(self, scene, state):
        if not self.dt > 0:
            raise ValueError(f"dt must be positive; got {self.dt}")
        if self.initial_acceleration not in ("filtered", "consistent", "zero"):
            raise ValueError(f"initial_acceleration must be 'filtered', 'consistent' or 'zero'; got {self.initial_acceleration!r}")
        if not 0.0 <= float(self.rho_inf) <= 1.0:
            raise ValueError(f"rho_inf (spectral radius at infinite frequency) must lie in [0, 1]; got {self.rho_inf}")
        if int(self.max_iter) < 1:
            raise ValueError(f"max_iter must be ≥ 1; got {self.max_iter}")
        K.check_constraint(scene, state)

    def init(self, scene, state, t):
        aux = self._init_accelerations(scene, state, t)
        if isinstance(self.jacobian_reuse, LaggedJacobian):  # block-LU factors carried from step to step (none yet)
            b = 9 if scene.constraint is not None else 6
            aux = aux + (empty_factors(state.phi.shape[0], b, state.phi.dtype),)
        return aux

    def _init_accelerations(self, scene, state, t):
        if scene.constraint is not None:
            lam0 = jnp.zeros((scene.rod.n_elements, 3), state.phi.dtype)
            if self.initial_acceleration == "zero":
                vd0 = jnp.zeros((state.phi.shape[0], 6), state.phi.dtype)
            else:
                b = genalpha_parameters(self.rho_inf)[3]
                bh2 = b * jnp.asarray(self.dt, state.phi.dtype) ** 2 if self.initial_acceleration == "filtered" else 0.0
                vd0 = _constrained_acceleration(scene, state, t, bh2)
            return vd0, vd0, lam0
        vd0 = C.accelerations(scene, state.phi, state.R, state.v, state.omega, t)
        if self.initial_acceleration == "zero":
            vd0 = jnp.zeros_like(vd0)
        elif self.initial_acceleration == "filtered":
            vd0 = _filtered_acceleration(scene, state, t, jnp.asarray(self.dt, vd0.dtype), self.rho_inf)
        return vd0, vd0  # (a_0, V̇_0)

    def step(self, scene, state, aux, t, reference):
        dtype = state.phi.dtype
        h = jnp.asarray(self.dt, dtype)
        coef = genalpha_parameters(self.rho_inf)
        am, af, g, b = coef
        constrained = scene.constraint is not None
        reuse = self.jacobian_reuse
        lagged = isinstance(reuse, LaggedJacobian)
        jac = aux[-1] if lagged else None
        if lagged:
            aux = aux[:-1]
        if constrained:
            a_n, vd_n, lam_n = aux
            off = K.offset(scene)
        else:
            a_n, vd_n = aux
        t1 = t + h
        V_n = jnp.concatenate([state.v, state.omega], -1)
        w = _weights(scene.rod)
        if constrained:
            w = jnp.concatenate([w, jnp.ones((3,), w.dtype)])

        # predictor a_{n+1} = a_n; if Newton fails from it, a retry from constant velocity (one
        # Newton loop with a fallback guess: the solver is compiled once, not twice)
        def guess(gs):
            gs = C.prescribe_increment(scene, state, gs, t1, reference)
            return K.pack(gs, lam_n, off) if constrained else gs

        args = (scene, state, a_n, vd_n, t1, h, coef, guess(h * V_n + h * h * 0.5 * a_n))
        dq, ns, factors = newton_solve(
            _residual_constrained if constrained else _residual, args[-1], args, weights=w,
            termination=CorrectionNorm(float(self.rtol), float(self.atol)), line_search=self.line_search_policy,
            jacobian=reuse, factors=jac, max_iter=self.max_iter, max_step=self.max_step, lin_rtol=self.lin_rtol,
            fallback=guess(h * V_n), accept=_principal,
        )
        tail = ((factors, ns.converged),) if lagged else ()
        if constrained:
            dq, lam1 = K.unpack(dq, off)
        a1, V1, vd1 = _kinematics(dq, V_n, a_n, vd_n, h, am, af, g, b)
        phi1, R1 = C.configuration(state, dq)
        new = scene.apply_boundary(RodState(phi1, R1, V1[:, :3], V1[:, 3:]), t1, reference)
        stats = StepStats(ns.iterations.astype(jnp.int32), ns.residual, ns.converged)
        if constrained:
            return new, (a1, vd1, lam1) + tail, stats
        return new, (a1, vd1) + tail, stats
