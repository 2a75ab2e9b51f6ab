"""Adaptive diffrax solvers on the semi-discrete equations of motion (DESIGN.md §3(d)).

The spatial discretisation is the one every jaxbeam integrator uses; only time is treated
differently. The semi-discrete system per node j is

    φ̇_j = v_j,   Ṙ_j = R_j hat(ω_j),   m_j v̇_j = f_j,   J_j ω̇_j + ω_j × J_j ω_j = τ_j,

with ``(f, τ)`` the conservative, load, Kelvin–Voigt and drag forces of
:func:`jaxbeam.integrators._common.accelerations` (constrained rows zero). It is handed to a
diffrax Runge–Kutta solver with an adaptive PID step-size controller: an explicit one (Tsit5,
Dopri5, Dopri8) or an L-stable implicit one (Kvaerno5, whose stage equations are solved by
optimistix's Newton method with a dense LU from lineax, at the controller's tolerances). The time-step
methods of jaxbeam (:class:`ExplicitLGVI`, :class:`ImplicitMidpoint`, :class:`GeneralizedAlpha`)
are consistent discretisations of the same ODE, so they converge to this route's solution as
``dt → 0`` — which makes it an independent, tolerance-controlled reference.

**Rotation representation.** Each section rotation is carried as a unit quaternion ``q_j``
(Hamilton convention, ``R(q⊗p) = R(q) R(p)``) advanced by ``q̇ = ½ q ⊗ (0, ω)``. Reasons:

* a quaternion is a global, singularity-free parametrisation with 4 smooth, polynomial
  equations per node, so a generic Runge–Kutta solver applies unchanged and its error control
  sees well-scaled O(1) components;
* ``½ q ⊗ (0, ω)`` is orthogonal to ``q``, so ``|q|`` is an exact invariant of the flow and
  drifts only by the (controlled) local error; the vector field evaluates the rotation of
  ``q/|q|``, so the drift never enters the physics, and every returned ``R`` is built from a
  normalised quaternion — orthonormal to round-off, whatever the tolerance;
* rotation matrices with ``Ṙ = R hat(ω)`` would cost 9 unknowns per node and leave SO(3)
  at the tolerance level (the strains then see a non-rotation); local rotation vectors
  re-anchored per interval need a restart of the adaptive solver at every re-anchoring and are
  singular at |θ| = 2π within an interval (fast spinning).

**Boundary conditions.** Constrained end rows of the ODE state are frozen (zero derivative); the
vector field and the returned states overwrite them with ``scene.apply_boundary`` at the current
time (with the initial state as reference), so a moving base (``Clamped(motion=...)``) enters
with its prescribed pose and velocity.

**Scaling and error norm.** The solver's state is ``(φ/ℓ, q, v·t_s/ℓ, ω·t_s)``, with ℓ the rod
length and ``t_s`` a time scale, by default ``1/ω_e`` (:func:`fastest_time_scale`, the fastest
period of the mesh over 2π); diffrax's error norm is the RMS of ``error / (atol + rtol·|y|)``
over these components. A velocity error thus counts as the displacement it would cause over one
fastest period: the tolerance is a tolerance on the configuration (in units of ℓ and radians),
and oscillations of the stiff modes whose amplitude lies below it need not be resolved — which is
what lets Kvaerno5 step over them. (In SI units ω of the tiny sections is huge and would dominate
the norm, and its round-off floor lies above tight tolerances, so Newton fails.)

This route is for references and adaptive runs of small to moderate meshes: the explicit
solvers are limited by the highest frequency of the mesh like any explicit method (on P1 their
step sits at the stability bound whatever the tolerance), and Kvaerno5 materialises a dense
Jacobian at every Newton iteration (O(N²) per Jacobian, O(N³) per factorisation; ~0.1–1 s per step
at N = 10 on a shared 2-core CPU). **Use the explicit solvers at tight tolerances only**
(rtol ≲ 1e-6 on P1): at the stability bound a loose tolerance lets the unresolved stiff modes grow
before the error estimate sees them — on P1 with 10 elements, rtol = atol = 1e-4 ends in
max_steps (reported), and 1e-5 with a PI controller returned a tip off by 3e-2·ℓ without any
failure flag.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .._checks import concrete
from ..geometry.lie import quaternion_from_rotation, rotation_from_quaternion
from ..model.scene import RodState, Scene
from ..runtime.xla_options import filter_jit
from ._common import accelerations
from .outcome import SimulationError

__all__ = ["simulate_diffrax", "DiffraxSolution", "DIFFRAX_SOLVERS", "fastest_time_scale"]

DIFFRAX_SOLVERS = {
    "tsit5": diffrax.Tsit5,
    "dopri5": diffrax.Dopri5,
    "dopri8": diffrax.Dopri8,
    # Newton (optimistix, dense LU from lineax) at the controller's tolerances for the stage
    # equations, instead of diffrax's default chord iteration: the chord iteration fails on these
    # meshes so often (more than half of the steps rejected on P1) that Kvaerno5 is then held to
    # steps no larger than Tsit5's
    "kvaerno5": lambda: diffrax.Kvaerno5(root_finder=diffrax.with_stepsize_controller_tols(optx.Newton)()),
}

_q_of_R = jax.vmap(quaternion_from_rotation)
_R_of_q = jax.vmap(rotation_from_quaternion)


class DiffraxSolution(eqx.Module):
    """Result of :func:`simulate_diffrax`.

    ``ts`` (S,) save times, ``states`` (a :class:`RodState` with a leading save axis S; rotations
    orthonormal to round-off), solver statistics ``num_steps`` (attempted), ``num_accepted_steps``,
    ``num_rejected_steps``, ``t_reached`` (the time the solver got to: ``t1`` on success),
    ``success`` (diffrax reported success and every saved state is finite) and diffrax's
    ``result``. ``solver`` names the diffrax solver."""

    ts: jax.Array
    states: RodState
    num_steps: jax.Array
    num_accepted_steps: jax.Array
    num_rejected_steps: jax.Array
    t_reached: jax.Array
    success: jax.Array
    result: diffrax.RESULTS
    solver: str = eqx.field(static=True)
    t0: float = eqx.field(static=True)

    @property
    def tip(self):
        """Tip (x = ℓ) positions at the save times, (S, 3)."""
        return self.states.phi[..., -1, :]

    @property
    def stats(self):
        """Solver statistics as a dict (``num_steps``, ``num_accepted_steps``,
        ``num_rejected_steps``, ``mean_dt``)."""
        return dict(num_steps=self.num_steps, num_accepted_steps=self.num_accepted_steps,
                    num_rejected_steps=self.num_rejected_steps, mean_dt=self.mean_dt)

    @property
    def mean_dt(self):
        """Mean accepted step ``(t_reached − t0) / num_accepted_steps``."""
        return (self.t_reached - self.t0) / jnp.maximum(self.num_accepted_steps, 1)


def _qmul_pure(q, w):
    """``q ⊗ (0, w)`` for quaternions q (..., 4) and vectors w (..., 3)."""
    q0, qv = q[..., :1], q[..., 1:]
    s = -jnp.sum(qv * w, -1, keepdims=True)
    return jnp.concatenate([s, q0 * w + jnp.cross(qv, w)], -1)


def fastest_time_scale(rod):
    """``1/ω_e``: the inverse of an element-level estimate of the highest frequency of the mesh,
    ``ω_e² = max(4C/(ρA h²), 4K/(ρJ h²), kGA/(ρI))`` (axial/shear and torsion/bending waves over
    one element, the rotary-inertia shear mode), in seconds (no gradient)."""
    h2 = rod.h[:, None] ** 2
    w2 = jnp.maximum(jnp.max(4 * rod.C / (rod.rhoA[:, None] * h2)), jnp.max(4 * rod.K / (rod.rhoJ * h2)))
    w2 = jnp.maximum(w2, jnp.max(rod.C[:, 1:] / rod.rhoJ[:, 1:]))
    return jax.lax.stop_gradient(1.0 / jnp.sqrt(w2))


class _Scales(eqx.Module):
    length: jax.Array  # ℓ (m): positions are stored as φ/ℓ
    time: jax.Array  # t_s (s): velocities as v·t_s/ℓ, angular velocities as ω·t_s


def _to_state(scene, y, t, reference, sc):
    phi, q, v, w = y
    R = _R_of_q(q)
    st = RodState(phi * sc.length, R, v * (sc.length / sc.time), w / sc.time)
    return scene.apply_boundary(st, t, reference)


def _from_state(state, sc):
    return (state.phi / sc.length, _q_of_R(state.R).astype(state.phi.dtype),
            state.v * (sc.time / sc.length), state.omega * sc.time)


def _vector_field(t, y, args):
    scene, reference, sc = args
    st = _to_state(scene, y, t, reference, sc)
    acc = accelerations(scene, st.phi, st.R, st.v, st.omega, t)
    pf = jnp.asarray(scene.position_free())[:, None]
    rf = jnp.asarray(scene.rotation_free())[:, None]
    q = y[1]
    dphi = jnp.where(pf, st.v / sc.length, 0.0)
    dq = jnp.where(rf, 0.5 * _qmul_pure(q, st.omega), 0.0)
    return dphi, dq, acc[:, :3] * (sc.time / sc.length), acc[:, 3:] * sc.time


def _make_solver(solver):
    if isinstance(solver, str):
        key = solver.lower()
        if key not in DIFFRAX_SOLVERS:
            raise ValueError(f"solver must be one of {sorted(DIFFRAX_SOLVERS)} or a diffrax solver; got {solver!r}")
        return DIFFRAX_SOLVERS[key](), key
    if isinstance(solver, diffrax.AbstractSolver):
        return solver, type(solver).__name__.lower()
    raise ValueError(f"solver must be one of {sorted(DIFFRAX_SOLVERS)} or a diffrax solver; got {solver!r}")


@filter_jit
def _solve(scene, state0, t0, t1, ts, dt0, solver, controller, max_steps, adjoint, name, t0f, time_scale):
    dtype = state0.phi.dtype
    ts_ = fastest_time_scale(scene.rod) if time_scale is None else jnp.asarray(time_scale, dtype)
    sc = _Scales(jnp.asarray(scene.rod.length, dtype), ts_.astype(dtype))
    y0 = _from_state(state0, sc)
    saveat = diffrax.SaveAt(subs=[diffrax.SubSaveAt(ts=ts), diffrax.SubSaveAt(t1=True)])
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(_vector_field), solver, t0, t1, dt0, y0, args=(scene, state0, sc), saveat=saveat,
        stepsize_controller=controller, max_steps=max_steps, adjoint=adjoint, throw=False,
    )
    states = jax.vmap(lambda t, y: _to_state(scene, y, t, state0, sc))(ts, sol.ys[0])
    t_reached = sol.ts[1][0]
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in jax.tree.leaves(states)]))
    ok = (sol.result == diffrax.RESULTS.successful) & finite
    return DiffraxSolution(
        ts=ts, states=states, num_steps=jnp.asarray(sol.stats["num_steps"]),
        num_accepted_steps=jnp.asarray(sol.stats["num_accepted_steps"]),
        num_rejected_steps=jnp.asarray(sol.stats["num_rejected_steps"]),
        t_reached=t_reached, success=ok, result=sol.result, solver=name, t0=t0f,
    )


def simulate_diffrax(
    scene: Scene,
    state0: RodState | None = None,
    *,
    t1: float,
    ts=None,
    t0: float = 0.0,
    solver="tsit5",
    rtol: float = 1e-8,
    atol: float = 1e-10,
    max_steps: int = 100_000,
    dt0: float | None = None,
    pcoeff: float = 0.0,
    icoeff: float = 1.0,
    time_scale: float | None = None,
    adjoint=None,
    throw: bool = True,
) -> DiffraxSolution:
    """Integrate ``scene`` from ``state0`` (default: rest) over ``[t0, t1]`` with an adaptive
    diffrax solver on the semi-discrete equations of motion (see the module docstring).

    ``solver``: ``"tsit5"``, ``"dopri5"``, ``"dopri8"`` (explicit) or ``"kvaerno5"`` (implicit,
    for stiff meshes), or any diffrax solver instance. ``rtol``/``atol``: tolerances of the PID
    step-size controller (``pcoeff``, ``icoeff``; the default is an integral controller), which
    also set Kvaerno5's Newton tolerances. ``ts``: save times in ``[t0, t1]`` (default ``[t1]``;
    the initial state is included when ``t0`` is among them). ``dt0``: first step (default:
    chosen by diffrax). ``max_steps``: bound on attempted steps. ``time_scale``: ``t_s`` (s) of the
    velocity scaling in the error norm (default :func:`fastest_time_scale`). ``adjoint``: a diffrax adjoint
    (default ``RecursiveCheckpointAdjoint``, reverse mode; pass ``diffrax.ForwardMode()`` for
    ``jvp``). Works under ``jax.jit`` and ``jax.vmap`` (a batch runs until its slowest member).

    Raises :class:`jaxbeam.SimulationError` naming the time reached when diffrax stops early
    (``max_steps`` reached, step size collapsed) or a saved state is not finite, unless
    ``throw=False`` (inspect ``success``, ``t_reached``). Under a transformation the error is
    raised by ``eqx.error_if`` without the time."""
    if not isinstance(scene, Scene):
        raise ValueError(f"scene must be a jaxbeam.Scene; got {type(scene).__name__}")
    if state0 is None:
        state0 = scene.initial_state()
    elif concrete(state0.phi) is not None:
        state0.check("state0")
    slv, name = _make_solver(solver)
    for nm, val in (("rtol", rtol), ("atol", atol)):
        val = concrete(val)
        if val is not None and not (np.all(np.isfinite(val)) and np.all(val > 0)):
            raise ValueError(f"{nm} must be positive; got {val}")
    if int(max_steps) < 1:
        raise ValueError(f"max_steps must be ≥ 1; got {max_steps}")
    t0f, t1f = float(t0), float(t1)
    if not t1f > t0f:
        raise ValueError(f"t1 must be greater than t0 = {t0f}; got {t1f}")
    if time_scale is not None and concrete(time_scale) is not None and not float(time_scale) > 0:
        raise ValueError(f"time_scale must be positive; got {time_scale}")
    if dt0 is not None and not float(dt0) > 0:
        raise ValueError(f"dt0 must be positive; got {dt0}")
    ts_np = np.asarray([t1f] if ts is None else ts, dtype=float).reshape(-1)
    if ts_np.size == 0 or np.any(np.diff(ts_np) < 0) or ts_np[0] < t0f or ts_np[-1] > t1f * (1 + 1e-14) + 1e-300:
        raise ValueError(f"ts must be ascending within [t0, t1] = [{t0f}, {t1f}]; got {ts_np}")
    dtype = state0.phi.dtype
    # tolerances as arrays: a tolerance sweep reuses one compilation
    controller = diffrax.PIDController(rtol=jnp.asarray(rtol, dtype), atol=jnp.asarray(atol, dtype),
                                       pcoeff=float(pcoeff), icoeff=float(icoeff))
    adjoint = diffrax.RecursiveCheckpointAdjoint() if adjoint is None else adjoint
    sol = _solve(scene, state0, jnp.asarray(t0f, dtype), jnp.asarray(t1f, dtype), jnp.asarray(np.minimum(ts_np, t1f), dtype),
                 None if dt0 is None else jnp.asarray(dt0, dtype), slv, controller, int(max_steps), adjoint, name, t0f,
                 None if time_scale is None else jnp.asarray(time_scale, dtype))
    if throw:
        sol = _raise_on_failure(sol, int(max_steps), rtol, atol)
    return sol


def _reason(sol):
    for item, text in ((diffrax.RESULTS.max_steps_reached, "max_steps reached"),
                       (diffrax.RESULTS.dt_min_reached, "minimum step size reached")):
        if bool(sol.result == item):
            return text
    if bool(sol.result == diffrax.RESULTS.successful):
        return "non-finite state (NaN or inf)"
    return "solver failure"


def _raise_on_failure(sol, max_steps, rtol, atol):
    ok = concrete(sol.success)
    if ok is None:
        states = eqx.error_if(
            sol.states, ~sol.success,
            "jaxbeam diffrax route stopped early (max_steps reached, step size collapsed or non-finite "
            "state); rerun with throw=False and read DiffraxSolution.t_reached / result",
        )
        return eqx.tree_at(lambda s: s.states, sol, states)
    if bool(np.all(ok)):
        return sol

    t = float(np.min(np.asarray(sol.t_reached)))
    raise SimulationError(
        f"diffrax {sol.solver}: {_reason(sol) if np.ndim(ok) == 0 else 'solve failed'} at t = {t:.6g} s after "
        f"{int(np.max(np.asarray(sol.num_steps)))} steps (max_steps = {max_steps}, rtol = {rtol:g}, atol = {atol:g}). "
        "Remedy: raise max_steps, loosen rtol/atol"
        + (", or use solver='kvaerno5' on a stiff mesh" if sol.solver != "kvaerno5" else "")
        + "; throw=False returns the partial solution."
    )
