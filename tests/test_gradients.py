"""Gradients through rollouts (≥ 200 steps) against central finite differences, in reverse and
forward mode, for every family of design parameters; batching of gradients.

One scene carries every parameter family at once (field control points, piecewise-linear and
spline; a moving dipole source; magnetisation, EI, GJ, EA and rest-curvature profiles; drag and
Kelvin–Voigt damping; the initial velocity), so the reverse and forward derivatives are compiled
once and checked family by family along random directions."""

import zlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from helpers import soft_rod

N, DT, STEPS = 6, 2e-5, 225
MU = 1e5 * np.pi * 1e-6
W = jnp.array([0.3, -0.7, 1.1])
T1 = STEPS * DT
X = jnp.linspace(0, 1, N)

P0 = {
    "field_linear": jnp.array([[0.0, 0.0, 0.01], [0.005, 0.0, 0.02], [0.0, 0.01, 0.015], [-0.01, 0.0, 0.02]]),
    "field_spline": jnp.array([[0.0, 0.002, 0.0], [0.004, 0.0, 0.003], [0.0, -0.003, 0.002], [0.001, 0.0, 0.0]]),
    "dipole_position": jnp.array([[0.03, 0.0, 0.03], [0.05, 0.002, 0.03]]),
    "dipole_moment": jnp.array([0.0, 0.1, 0.8]),
    "magnetisation": 1.0 + 0.3 * X,
    "EI": 1.0 + 0.5 * X,
    "GJ": 1.0 - 0.3 * X,
    "EA": 1.0 + 0.2 * X**2,
    "kappa0": 5.0 * jnp.sin(3 * X),
    "damping": jnp.array([0.05, 1.0, 1e-6]),
}


def build(p):
    rod = soft_rod(N, mu=MU)
    rod = rod.with_(
        mu=jnp.stack([p["magnetisation"] * MU, 0.2 * p["magnetisation"] * MU, 0 * X], -1),
        K=jnp.stack([p["GJ"] * rod.K[0, 0], p["EI"] * rod.K[0, 1], p["EI"] * rod.K[0, 2]], -1),
        C=rod.C.at[:, 0].set(p["EA"] * rod.C[0, 0]),
        kappa0=jnp.stack([0 * X, p["kappa0"], 0.3 * p["kappa0"]], -1),
    )
    ts = jnp.linspace(0.0, T1, 4)
    field = jb.SumField(
        jb.PiecewiseLinearField(ts, p["field_linear"]),
        jb.SplineField(ts, p["field_spline"]),
        jb.DipoleSource(position=p["dipole_position"], moment=p["dipole_moment"], times=jnp.array([0.0, T1])),
    )
    c, c_rot, alpha = p["damping"]
    return jb.Scene(
        rod, gravity=jnp.array([0.0, 0.0, -9.81]), field=field,
        loads=(jb.EndMoment(jnp.array([1e-5, 0.0, 0.0]), follower=True),),
        drag=jb.Drag(c=c, c_rot=c_rot * 1e-6), damping=jb.KelvinVoigt.from_ratio(rod, alpha),
    )


def loss(p, v0, checkpoint=False):
    scene = build(p)
    x0 = scene.initial_state()
    x0 = jb.RodState(x0.phi, x0.R, x0.v.at[1:].set(v0[1:]), x0.omega)
    sol = jb.simulate(scene, jb.ExplicitLGVI(dt=DT, check_stability=False), x0, t1=T1,
                      ts=[T1 / 3, T1], checkpoint=checkpoint)
    twist = sol.states.R[-1, -1, 1, 2]
    return jnp.sum(sol.tip[-1] * W) / 0.05 + twist + 10 * jnp.sum(sol.states.omega[-1, -1] ** 2) * DT


V0 = 0.01 * jnp.ones((N + 1, 3)) * jnp.array([0.1, 0.5, 1.0])
ZERO = jax.tree.map(jnp.zeros_like, P0)


def _direction(name, key):
    return {k: (jax.random.normal(key, v.shape) if k == name else jnp.zeros_like(v)) for k, v in P0.items()}


@pytest.fixture(scope="module")
def derivs():
    f = jax.jit(lambda p, v: loss(p, v))
    g = jax.jit(jax.grad(lambda p, v: loss(p, v), argnums=(0, 1)))(P0, V0)
    jv = jax.jit(lambda dp, dv: jax.jvp(lambda p, v: loss(p, v), (P0, V0), (dp, dv))[1])
    return f, g, jv


def _fd(f, dp, dv, rel_step=1e-3):
    """Fourth-order central difference (Richardson of two central quotients)."""
    c = lambda e: (f(jax.tree.map(lambda a, b: a + e * b, P0, dp), V0 + e * dv)
                   - f(jax.tree.map(lambda a, b: a - e * b, P0, dp), V0 - e * dv)) / (2 * e)
    return float((4 * c(rel_step / 2) - c(rel_step)) / 3)


def _scale_dir(d):
    # step relative to each parameter's magnitude (a tenth of the family's largest where zero)
    scale = lambda p: jnp.where(p != 0, jnp.abs(p), 0.1 * jnp.max(jnp.abs(p)))
    return {k: v * scale(P0[k]) for k, v in d.items()}


@pytest.mark.parametrize("family", list(P0) + ["initial_velocity"])
def test_rollout_gradient_matches_fd(derivs, family):
    f, (gp, gv), jv = derivs
    key = jax.random.PRNGKey(zlib.crc32(family.encode()))
    if family == "initial_velocity":
        dp, dv = ZERO, jax.random.normal(key, V0.shape) * 0.01
    else:
        dp, dv = _scale_dir(_direction(family, key)), jnp.zeros_like(V0)
    rev = float(sum(jnp.vdot(gp[k], dp[k]) for k in P0) + jnp.vdot(gv, dv))
    fwd = float(jv(dp, dv))
    fd = _fd(f, dp, dv)
    assert abs(fd) > 1e-8, fd
    assert abs(rev - fd) <= 1e-6 * abs(fd), (rev, fd)
    assert abs(fwd - fd) <= 1e-6 * abs(fd), (fwd, fd)


def test_checkpointed_gradient_equals_plain(derivs):
    _, (gp, gv), _ = derivs
    gp2, gv2 = jax.jit(jax.grad(lambda p, v: loss(p, v, checkpoint=True), argnums=(0, 1)))(P0, V0)
    for k in P0:
        np.testing.assert_allclose(gp2[k], gp[k], rtol=1e-9, atol=1e-12 * float(jnp.max(jnp.abs(gp[k]))))
    np.testing.assert_allclose(gv2, gv, rtol=1e-9, atol=1e-14)


def test_vmap_grad_equals_per_sample_and_batched_sum():
    """16 EI designs: vmap(grad) equals grad per sample; grad of the batched sum equals the sum."""
    rod0 = soft_rod(N)
    scene_of = lambda s: jb.Scene(rod0.with_(K=rod0.K * s[:, None]), gravity=jnp.array([0.0, 0.0, -9.81]))
    single = lambda s: jnp.sum(jb.simulate(scene_of(s), jb.ExplicitLGVI(dt=DT, check_stability=False),
                                           t1=T1, checkpoint=False).tip[-1] * W)
    S = (1.0 + 0.5 * X)[None] * (1.0 + 0.05 * jnp.arange(16.0))[:, None]
    gv = jax.jit(jax.vmap(jax.grad(single)))(S)
    g1 = jax.jit(jax.grad(single))
    for i in (0, 7, 15):
        np.testing.assert_allclose(gv[i], g1(S[i]), rtol=1e-10, atol=1e-16)
    gsum = jax.jit(jax.grad(lambda S: jnp.sum(jax.vmap(single)(S))))(S)
    np.testing.assert_allclose(gsum, gv, rtol=1e-10, atol=1e-16)
