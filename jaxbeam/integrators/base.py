"""The integrator interface shared by every time stepper.

An integrator is an immutable ``eqx.Module`` holding its settings (``dt`` and solver options).
:func:`jaxbeam.simulate` calls

* ``check(scene, state)`` once on the host before compiling (stability limits, settings), and
* ``init(scene, state, t)`` → ``aux`` (whatever the stepper carries between steps, e.g. forces
  evaluated at the end of the previous step), then
* ``step(scene, state, aux, t, reference)`` → ``(state, aux, StepStats)`` inside ``lax.scan``.

``reference`` is the initial state, used for ends that are held at their initial pose.
"""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp

from ..solvers.newton import NEWTON_SOLUTION
from .outcome import RESULTS

__all__ = ["AbstractIntegrator", "StepStats"]


class StepStats(eqx.Module):
    """Per-step solver report: Newton ``iterations`` (the maximum over the step's solves), the final
    relative ``residual`` and whether the step ``converged``."""

    iterations: jax.Array
    residual: jax.Array
    converged: jax.Array

    @staticmethod
    def ok(dtype):
        """A converged, zero-iteration report (the neutral element of the aggregation)."""
        return StepStats(jnp.asarray(0, jnp.int32), jnp.asarray(0, dtype), jnp.asarray(True))


class AbstractIntegrator(eqx.Module):
    """Base class of all integrators (see the module docstring for the protocol)."""

    dt: eqx.AbstractVar[float]
    #: Rematerialise every step inside its √-block in reverse mode
    #: (``simulate(checkpoint=RecursiveCheckpoint())``),
    #: keeping only the step inputs and the converged Newton solutions (``newton.NEWTON_SOLUTION``),
    #: so the recomputation is the step's linearisation, not its iterations: 1.8–3× less memory
    #: than storing the block's linearisations, as fast (``benchmarks/gradients.py``). An
    #: integrator whose solves are not so named should set it False.
    remat_steps: ClassVar[bool] = True
    #: What a step rematerialised inside a √-block keeps (``jax.ad_checkpoint.checkpoint_name``
    #: names): by default the converged Newton solutions; an integrator may add intermediate
    #: values whose recomputation costs more than their storage (the explicit step: the strain
    #: map's logarithms, ``strain_map.STRAIN_GEOMETRY``). ``StepCheckpoint()`` keeps the
    #: solutions only (it stores every step, where the extra memory did not pay).
    remat_keep: ClassVar[tuple[str, ...]] = (NEWTON_SOLUTION,)
    #: The :class:`~jaxbeam.RESULTS` item an unconverged step stands for in ``Solution.result``
    #: and in :func:`jaxbeam.simulate`'s error (its message carries the remedy).
    unconverged_result: ClassVar = RESULTS.newton_unconverged

    def check(self, scene, state) -> str | None:
        """Host-side validation before a rollout; raises ``ValueError`` naming the problem, and
        returns a report of what was checked (``None``: nothing to report)."""
        return None

    @abc.abstractmethod
    def init(self, scene, state, t):
        """Initial carried data."""

    @abc.abstractmethod
    def step(self, scene, state, aux, t, reference):
        """Advance one step from time ``t`` to ``t + dt``."""
