"""Gradients through rollouts (225 steps) against central finite differences, in reverse and
forward mode, for every family of design parameters and every fixed-step integrator; batching and
checkpointing of gradients.

One scene carries every parameter family at once (field control points, piecewise-linear and
spline; a moving dipole source; magnetisation, EI, GJ, EA and rest-curvature profiles; drag and
Kelvin–Voigt damping; the initial velocity: ``helpers.design_scene``), so per integrator the
value, the forward and the reverse derivative are compiled once (``helpers.forward_and_reverse``:
one linearisation, its tangent and its transpose) and checked family by family along random
directions.

The integrators and the checkpoint mode each is differentiated with:

* explicit LGVI, ``NoCheckpoint()`` (every step's linearisation stored);
* generalized-α with the lagged Jacobian, ``RecursiveCheckpoint()`` (√-blocks);
* the implicit midpoint rule, ``StepCheckpoint()`` (every step's input stored).

The implicit integrators' Newton solves are differentiated by the implicit function theorem, and
their rematerialised steps keep their Newton solutions and redo only the linearisation at them.
The scene's Kelvin–Voigt force must stay differentiable in the strain rates, or Newton's Jacobian
and the implicit-function derivative miss the velocity dependence (a stop_gradient there once gave
derivatives 0.4 % off while Newton still converged).

The diffrax route (adaptive steps) is not among them: ``test_diffrax.py`` checks it against
converged references."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import DESIGN_N as N
from helpers import DESIGN_P0, check_design_derivatives, design_loss, forward_and_reverse, soft_rod

import jaxbeam as jb

DT, STEPS = 2e-5, 225  # the same for every integrator (the dipole pulls the rod in within ~0.04 s)
T1 = STEPS * DT
W = jnp.array([0.3, -0.7, 1.1])
X = jnp.linspace(0, 1, N)
FAMILIES = list(DESIGN_P0) + ["initial_velocity"]
INTEG = jb.ExplicitLGVI(dt=DT, check_stability=False)

#: integrator, the checkpoint mode its gradient uses, and the prefix of the random directions' seeds
INTEGRATORS = {
    "explicit": (lambda: INTEG, jb.checkpointing.NoCheckpoint, ""),
    "genalpha": (lambda: jb.GeneralizedAlpha(DT, rho_inf=0.8, jacobian=jb.LaggedJacobian()),
                 jb.checkpointing.RecursiveCheckpoint, "genalpha"),
    "midpoint": (lambda: jb.ImplicitMidpoint(DT, rtol=1e-13, atol=1e-15), jb.checkpointing.StepCheckpoint,
                 "midpoint"),
}


@pytest.fixture(scope="module", params=list(INTEGRATORS))
def derivs(request):
    """``(integrator name, compiled value/jvp/gradient program)``; module scope with parameters:
    pytest runs every test of one integrator before the next, so each compiles once."""
    make, checkpoint, _ = INTEGRATORS[request.param]
    integ = make()
    return request.param, forward_and_reverse(lambda p, v: design_loss(p, v, integ, T1, checkpoint=checkpoint()))


@pytest.mark.slow
@pytest.mark.parametrize("family", FAMILIES)
def test_rollout_gradient_matches_fd(derivs, family):
    """Reverse and forward derivative along a random direction in one family vs a fourth-order
    central difference (relative error ≤ 1e-6)."""
    name, both = derivs
    check_design_derivatives(both, family, INTEGRATORS[name][2] + family)


# ------------------------------------------------------------------ checkpointing, batching (explicit)
def _ei_scene(s):
    rod0 = soft_rod(N)
    return jb.Scene(rod0.with_(K=rod0.K * s[:, None]), gravity=jnp.array([0.0, 0.0, -9.81]))


def _ei_loss(s, checkpoint=jb.checkpointing.NoCheckpoint()):
    return jnp.sum(jb.simulate(_ei_scene(s), INTEG, t1=T1, checkpoint=checkpoint).tip[-1] * W)


_EI_GRAD = jax.jit(jax.grad(_ei_loss))


@pytest.mark.parametrize("checkpoint", [jb.checkpointing.RecursiveCheckpoint(), jb.checkpointing.StepCheckpoint()])
def test_checkpointed_gradient_equals_plain(checkpoint):
    """√-block rematerialisation (simulate's default) and per-step rematerialisation change nothing
    but memory and time (EI-profile scene: checkpointing is independent of what the scene holds)."""
    s = 1.0 + 0.5 * X
    np.testing.assert_allclose(jax.jit(jax.grad(lambda s: _ei_loss(s, checkpoint=checkpoint)))(s), _EI_GRAD(s),
                               rtol=1e-9, atol=1e-16)


def test_checkpoint_blocks_and_bad_mode():
    """√-blocks: a divisor of the step count near √n where there is one (one block scan, the step
    compiled once), else ⌈√n⌉ and a remainder; an unknown checkpoint mode is refused by name."""
    from jaxbeam.simulate import _block_length

    for n, b in [(16, 4), (75, 5), (225, 15), (1600, 40), (1000, 25), (97, 10)]:
        assert _block_length(n) == b, (n, _block_length(n))
    with pytest.raises(ValueError, match="checkpoint"):
        jb.simulate(_ei_scene(1.0 + 0.5 * X), INTEG, t1=T1, checkpoint="blocks")


def test_vmap_grad_equals_per_sample_and_batched_sum():
    """16 EI designs: vmap(grad) equals grad per sample; grad of the batched sum equals the sum."""
    S = (1.0 + 0.5 * X)[None] * (1.0 + 0.05 * jnp.arange(16.0))[:, None]
    gv = jax.jit(jax.vmap(jax.grad(_ei_loss)))(S)
    for i in (0, 7, 15):
        np.testing.assert_allclose(gv[i], _EI_GRAD(S[i]), rtol=1e-10, atol=1e-16)
    gsum = jax.jit(jax.grad(lambda S: jnp.sum(jax.vmap(_ei_loss)(S))))(S)
    np.testing.assert_allclose(gsum, gv, rtol=1e-10, atol=1e-16)
