"""How a run ended: the :class:`Solution` of a rollout, :class:`SimulationError`, and the
:class:`RESULTS` enumeration (``equinox.Enumeration``, as diffrax's and
optimistix's ``RESULTS``), whose messages say what went wrong and the remedy.

A rollout records the first step of each kind of failure (``Solution.failed_step``,
``unconverged_step``, ``coarse_step``; −1 where none); :func:`first_failure` turns them into one
:data:`RESULTS` item, the earliest failure. On a tie a too-coarse mesh comes first (it explains
what follows), then a non-finite state (every solve of a step with NaN or inf in it is also
unconverged: the explicit integrators' rotation updates and the implicit ones' Newton solves all
test finiteness), then an unconverged solve. ``Solution.result`` holds it, and
:func:`jaxbeam.simulate` raises :class:`jaxbeam.SimulationError` with :func:`failure_message`:
the item's message with the integrator, step and time put in. The items are JAX values (they
pass through ``jit`` and ``vmap``); compare them with ``==`` (``sol.result == RESULTS.successful``)
and read a message with ``RESULTS[item]``.

Every message other than ``successful``'s reads ``"<what>[: <why>]. Remedy: <remedy>"``.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ..model.scene import RodState

__all__ = ["RESULTS", "SimulationError", "Solution", "failure_message", "first_failure"]

_REMEDY = ". Remedy: "


class RESULTS(eqx.Enumeration):
    """Outcome of a rollout (see the module docstring)."""

    successful = ""
    nonfinite_state = ("non-finite state (NaN or inf). Remedy: reduce dt (an explicit integrator's below "
                       "jaxbeam.explicit_stability_limit), add damping, or use an implicit integrator")
    newton_unconverged = ("solve did not converge. Remedy: reduce dt, or raise max_iter; in float32 loosen the "
                          "Newton tolerances (e.g. rtol=1e-4, atol=1e-6: the float64 defaults lie below float32 "
                          "round-off)")
    rotation_unconverged = ("solve did not converge: the per-node rotation update (the explicit step's Cayley "
                            "solve) found no root. Remedy: reduce dt (the rotation per step must stay below a "
                            "half turn)")
    mesh_too_coarse = ("mesh too coarse: two neighbouring sections turned by more than 0.9·π relative to each other, "
                       "where the discrete curvature log(R_jᵀR_{j+1}) is about to wrap. Remedy: increase n_elements "
                       "(or reduce the load)")


def first_failure(failed_step, unconverged_step, coarse_step, unconverged=None):
    """The :data:`RESULTS` item of the earliest failure among the three step reports (−1: none;
    arrays of any batch shape, traced or not); ``unconverged``: the item an unconverged step
    stands for (default ``RESULTS.newton_unconverged``; the explicit integrator's is
    ``RESULTS.rotation_unconverged``)."""
    unconverged = RESULTS.newton_unconverged if unconverged is None else unconverged
    ks = jnp.broadcast_arrays(*(jnp.asarray(k, jnp.int32) for k in (failed_step, unconverged_step, coarse_step)))
    if ks[0].ndim:  # a batch of reports (RESULTS.where takes a scalar predicate): one item per sample
        return jax.vmap(lambda *k: first_failure(*k, unconverged))(*ks)
    big = jnp.iinfo(jnp.int32).max
    f, u, c = (jnp.where(k >= 0, k, big) for k in ks)
    first = jnp.minimum(jnp.minimum(f, u), c)
    any_ = first < big
    r = RESULTS.where(any_ & (u == first), unconverged, RESULTS.successful)  # later lines win a tie
    r = RESULTS.where(any_ & (f == first), RESULTS.nonfinite_state, r)
    return RESULTS.where(any_ & (c == first), RESULTS.mesh_too_coarse, r)


def failure_message(item, *, step=None, time=None, who=None, detail="", partial=True):
    """The error text of a failure ``item`` (concrete): ``"<who>: <what> at step k (t = … s)<detail>
    [: <why>]. Remedy: <remedy>"`` plus, with ``partial``, that ``throw=False`` returns the partial
    result. ``step``/``time`` are left out when None."""
    what, _, remedy = RESULTS[item].partition(_REMEDY)
    head, _, why = what.partition(": ")
    where = "" if step is None else f" at step {int(step)}" + ("" if time is None else f" (t = {time:.6g} s)")
    text = f"{who + ': ' if who else ''}{head}{where}{detail}{': ' + why if why else ''}"
    if remedy:
        text += f"{_REMEDY}{remedy}" + ("; throw=False returns the partial Solution." if partial else ".")
    return text


class SimulationError(RuntimeError):
    """A rollout produced a non-finite state or a solve did not converge."""


class Solution(eqx.Module):
    """Result of :func:`simulate`.

    ``ts`` (S,), ``states`` (a :class:`RodState` with a leading save axis S), per-save solver
    statistics over the steps since the previous save (``iterations``: max Newton iterations,
    ``residual``: max relative residual, ``converged``: all steps converged), ``failed_step``
    (first step whose state is not finite, −1 if none), ``unconverged_step`` (first step whose
    solve did not converge, −1 if none) and ``coarse_step`` (first step where the relative rotation
    of two neighbouring sections exceeded 0.9·π: the mesh is too coarse for the curvature), and
    ``result``, the :class:`~jaxbeam.RESULTS` item of the earliest of these failures
    (``RESULTS.successful`` if none; ``RESULTS[sol.result]`` is its message with the remedy;
    ``None`` only in a Solution built outside :func:`simulate`).

    ``ts`` are the times of the returned states: the requested save times, or the steps they were
    moved to with ``off_grid="nearest"``. ``stability_check`` says what became of the integrator's
    step-size stability check: ``"passed (…)"`` with the estimate, ``"skipped: …"`` when the scene
    is traced (under ``jit``/``grad``/``vmap``, where it cannot run), ``"disabled (…)"``, or
    ``"none (…)"`` for integrators without one."""

    # shapes in jaxtyping notation (documentation only); S saves, "*B" batch axes of a vmapped run
    ts: Float[Array, "*B S"]
    states: RodState  # fields (*B, S, N+1, ...)
    iterations: Int[Array, "*B S"]
    residual: Float[Array, "*B S"]
    converged: Bool[Array, "*B S"]
    failed_step: Int[Array, "*B"]
    unconverged_step: Int[Array, "*B"]
    coarse_step: Int[Array, "*B"]
    dt: float = eqx.field(static=True)
    t0: float = eqx.field(static=True)
    stability_check: str = eqx.field(static=True, default="")
    result: RESULTS | None = None

    @property
    def tip(self):
        """Tip (x = ℓ) positions at the save times, (S, 3)."""
        return self.states.phi[..., -1, :]
