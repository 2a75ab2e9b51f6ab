"""What reverse mode stores of a rollout: the checkpointing strategies of :func:`jaxbeam.simulate`.

A rollout is a ``lax.scan`` over steps; differentiating it in reverse mode needs each step's
linearisation on the way back. The strategies trade memory for recomputation:

* :class:`RecursiveCheckpoint` (the default): the steps are cut into blocks of about √n steps;
  only block inputs are stored, and each block is recomputed when the backward pass reaches it
  (memory ∝ √n, one extra forward rollout). Inside a block each step is rematerialised as well,
  keeping only its input and converged Newton solutions (``AbstractIntegrator.remat_steps``).
* :class:`StepCheckpoint`: every step's input and Newton solutions are stored and the step's
  linearisation is recomputed once on the way back (memory ∝ n × the state, no extra forward
  rollout: about :class:`NoCheckpoint`'s speed at a fraction of its memory).
* :class:`NoCheckpoint`: every step's linearisation is stored (memory ∝ n × a step's residuals;
  diffrax's ``DirectAdjoint`` in spirit: plain autodiff through the loop).

Whatever the strategy, the gradient is the same (to round-off): only memory and time change.
The strategies are immutable ``eqx.Module`` s whose settings are static, so they pass through
``jax.jit`` as part of the compiled program's structure. The former spellings ``True``,
``"steps"`` and ``False`` are accepted by :func:`as_checkpoint` with a ``DeprecationWarning``.
"""

from __future__ import annotations

import math
import warnings

import equinox as eqx
import numpy as np

__all__ = ["AbstractCheckpoint", "NoCheckpoint", "RecursiveCheckpoint", "StepCheckpoint", "as_checkpoint"]


class AbstractCheckpoint(eqx.Module):
    """Base class of the checkpointing strategies accepted by ``simulate(checkpoint=...)``."""


class RecursiveCheckpoint(AbstractCheckpoint):
    """√-block checkpointing (the default of :func:`jaxbeam.simulate`): memory ∝ √steps, one
    extra forward rollout.

    ``block_length``: steps per block; ``None`` (default) picks a divisor of the step count
    within a factor 2 of √n (one block scan, no remainder, so the step is compiled once), else
    ⌈√n⌉ with a remainder. Runs of fewer than 16 steps (with the default) or of no more steps
    than ``block_length`` are not blocked."""

    block_length: int | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        b = self.block_length
        if b is not None and not (isinstance(b, (int, np.integer)) and not isinstance(b, bool) and b >= 1):
            raise ValueError(f"RecursiveCheckpoint: block_length must be a positive integer or None; got {b!r}")

    def blocks(self, n: int) -> int | None:
        """Block length for a run of ``n`` steps, or ``None`` when the run is not blocked."""
        if self.block_length is None:
            return None if n < 16 else default_block_length(n)
        b = int(self.block_length)
        return b if b < n else None


class StepCheckpoint(AbstractCheckpoint):
    """Every step's input (and Newton solutions) stored, each step rematerialised once in the
    backward pass: memory ∝ steps × the state, no extra forward rollout."""


class NoCheckpoint(AbstractCheckpoint):
    """No rematerialisation: every step's linearisation is stored (memory ∝ steps × a step's
    residuals); the fastest gradient when it fits in memory."""


def default_block_length(n: int) -> int:
    """Block length for √-checkpointing n steps: the divisor b of n within a factor 2 of √n with
    the least n/b + b (one block scan and no remainder scan: the step is compiled once, not
    twice), else ⌈√n⌉ with a remainder."""
    r = math.sqrt(n)
    divisors = [b for b in range(max(1, int(r / 2)), int(2 * r) + 1) if n % b == 0]
    return min(divisors, key=lambda b: n // b + b) if divisors else math.ceil(r)


_OLD = {True: ("True", "RecursiveCheckpoint()"), False: ("False", "NoCheckpoint()"),
        "steps": ("'steps'", "StepCheckpoint()")}


def as_checkpoint(checkpoint, *, stacklevel: int = 3) -> AbstractCheckpoint:
    """``checkpoint`` as a strategy object: an :class:`AbstractCheckpoint` is returned as is; the
    former spellings ``True``, ``"steps"`` and ``False`` are translated with a
    ``DeprecationWarning`` naming the new spelling; anything else is a ``ValueError``."""
    if isinstance(checkpoint, AbstractCheckpoint):
        return checkpoint
    key: bool | str
    if isinstance(checkpoint, (bool, np.bool_)):
        key = bool(checkpoint)
    elif isinstance(checkpoint, str) and checkpoint == "steps":
        key = "steps"
    else:
        raise ValueError("checkpoint must be jaxbeam.RecursiveCheckpoint(), jaxbeam.StepCheckpoint() or "
                         f"jaxbeam.NoCheckpoint(); got {checkpoint!r}")
    old, new = _OLD[key]
    warnings.warn(f"simulate(checkpoint={old}) is deprecated and will be removed in the next release: pass "
                  f"checkpoint=jaxbeam.{new}", DeprecationWarning, stacklevel=stacklevel)
    return {True: RecursiveCheckpoint(), False: NoCheckpoint(), "steps": StepCheckpoint()}[key]
