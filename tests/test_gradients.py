"""Gradients through rollouts (≥ 200 steps) against central finite differences, in reverse and
forward mode, for every family of design parameters; batching of gradients.

One scene carries every parameter family at once (field control points, piecewise-linear and
spline; a moving dipole source; magnetisation, EI, GJ, EA and rest-curvature profiles; drag and
Kelvin–Voigt damping; the initial velocity), so the value, the forward and the reverse derivative
are compiled once (``helpers.forward_and_reverse``) and checked family by family along random
directions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from helpers import DESIGN_N as N, DESIGN_P0 as P0, check_design_derivatives, design_loss, forward_and_reverse, soft_rod

DT, STEPS = 2e-5, 225
W = jnp.array([0.3, -0.7, 1.1])
T1 = STEPS * DT
X = jnp.linspace(0, 1, N)
INTEG = jb.ExplicitLGVI(dt=DT, check_stability=False)


def loss(p, v0, checkpoint=None):
    return design_loss(p, v0, INTEG, T1, checkpoint)


@pytest.fixture(scope="module")
def derivs():
    return forward_and_reverse(lambda p, v: loss(p, v))


@pytest.mark.slow
@pytest.mark.parametrize("family", list(P0) + ["initial_velocity"])
def test_rollout_gradient_matches_fd(derivs, family):
    check_design_derivatives(derivs, family, family)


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
