"""What floating-point precision to use for what, and a warning when round-off would dominate.

**Which precision.** Use float64 — ``jax.config.update("jax_enable_x64", True)`` at the start of
the program, before any array is made — for validation against references, convergence
studies, gradients checked against finite differences, static solves and implicit integrators
with tight Newton tolerances, and any result needed to better than about 1e-5 of the rod length;
a CPU runs it at 1–2× float32's time per step. float32 (JAX's default) serves design sweeps,
optimisation loops and GPU batches: the explicit integrator compensates its state updates there
by default (``ExplicitLGVI(compensated=None)``), which keeps the tip within about 1e-5 of the
length of the float64 rollout over 10⁵–2.5·10⁵ steps on P1, P2 and G1
(``benchmarks/precision.py``). Without compensation (``compensated=False``) the rounding of the
rotation update ``R cay(f)`` costs orthogonality the same way step after step, and the tip error
grows linearly with the step count, up to about 0.4·steps·eps of the length (5e-3·ℓ on P2 at
N = 200 over 1.25·10⁵ steps, 1e-2·ℓ with Δt halved). In float32 the implicit integrators need
looser Newton tolerances (e.g. ``rtol=1e-4``); their step counts are small.

:func:`warn_roundoff` (called by :func:`jaxbeam.simulate`) estimates the round-off error of a
rollout from its step count and the dtype's machine epsilon, with constants measured on those
cases, and warns (:class:`RoundoffWarning`, a ``UserWarning``) when it exceeds both the
discretisation error scale of the mesh and :data:`ROUNDOFF_FLOOR`, naming the remedy.
"""

from __future__ import annotations

import warnings

import numpy as np

__all__ = ["roundoff_estimate", "discretisation_scale", "warn_roundoff", "RoundoffWarning", "ROUNDOFF_FLOOR"]

#: Tip error per step and eps, in units of the rod length, of a plain (uncompensated) explicit
#: rollout, whose round-off grows linearly in the step count: the largest measured
#: (benchmarks/precision.py, float32 against float64: 0.33 and 0.36 on P2 at N = 200 over
#: 1.25e5 and 2.5e5 steps, 0.1 on P1 at N = 50, 6e-4 on G1).
PLAIN_PER_STEP = 0.4
#: The same for the compensated step, whose residual round-off (the force evaluation's, which
#: does not accumulate in the state) stays near a floor: tip error ≈ COMPENSATED_PER_ROOT_STEP
#: ·√steps·eps·ℓ bounds the measured ones (0.14–0.26 on P1 and P2, 0.004 on G1).
COMPENSATED_PER_ROOT_STEP = 0.3
#: Spatial discretisation error ≈ DISCRETISATION_H2 / N² of the length (second order in the
#: element length; P1's tip at N = 10…80, benchmarks/explicit_core.py).
DISCRETISATION_H2 = 0.1
#: Round-off below this fraction of the length is not worth a warning, whatever the mesh.
ROUNDOFF_FLOOR = 1e-4


class RoundoffWarning(UserWarning):
    """A rollout's round-off error is expected to exceed its discretisation error."""


def roundoff_estimate(n_steps: int, dtype, compensated: bool = False) -> float:
    """Estimated tip error from round-off, in units of the rod length, of a rollout of
    ``n_steps`` steps in ``dtype``: ``PLAIN_PER_STEP·steps·eps`` for a plain step,
    ``COMPENSATED_PER_ROOT_STEP·√steps·eps`` for a compensated one."""
    eps = float(np.finfo(np.dtype(dtype)).eps)
    n = max(int(n_steps), 0)
    if compensated:
        return COMPENSATED_PER_ROOT_STEP * np.sqrt(n) * eps
    return PLAIN_PER_STEP * n * eps


def discretisation_scale(n_elements: int) -> float:
    """Order of the spatial discretisation error of a mesh of ``n_elements``, in units of the
    length (``DISCRETISATION_H2 / N²``)."""
    return DISCRETISATION_H2 / max(int(n_elements), 1) ** 2


def warn_roundoff(scene, integrator, n_steps: int, dtype, stacklevel: int = 3) -> float:
    """Issue a :class:`RoundoffWarning` (a ``UserWarning``) when the estimated round-off error of
    a rollout of ``n_steps`` in ``dtype`` (:func:`roundoff_estimate`; compensated when the
    integrator says so) exceeds both the mesh's discretisation error scale
    (:func:`discretisation_scale`) and :data:`ROUNDOFF_FLOOR`; the message names the remedy.
    Returns the estimate (in units of the rod length)."""
    is_comp = getattr(integrator, "is_compensated", None)
    comp = bool(is_comp(dtype)) if callable(is_comp) else False
    est = roundoff_estimate(n_steps, dtype, comp)
    n_el = int(scene.rod.n_elements)
    disc = discretisation_scale(n_el)
    if est > max(disc, ROUNDOFF_FLOOR):
        name = type(integrator).__name__
        if comp:
            remedy = 'run in float64: jax.config.update("jax_enable_x64", True) at the start of the program'
        elif callable(is_comp):
            remedy = (f"use {name}(..., compensated=True) (the float32 default: compensated summation of the state "
                      'updates), or float64: jax.config.update("jax_enable_x64", True) at the start of the program')
        else:
            remedy = ('run in float64: jax.config.update("jax_enable_x64", True) at the start of the program, '
                      "or use fewer, larger steps")
        warnings.warn(
            f"{name} rollout of {n_steps} steps in {np.dtype(dtype).name}: its round-off is estimated at "
            f"{est:.1e} of the rod length at the tip, above the discretisation error scale {disc:.1e} of "
            f"{n_el} elements, so round-off dominates the result. Remedy: {remedy}.",
            RoundoffWarning, stacklevel=stacklevel,
        )
    return est
