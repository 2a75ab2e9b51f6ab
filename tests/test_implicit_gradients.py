"""Gradients through rollouts of the implicit integrators (Newton solves differentiated by the
implicit function theorem), reverse and forward mode, against central finite differences.

The scene carries Kelvin–Voigt damping: its force must stay differentiable in the strain rates,
or Newton's Jacobian and the implicit-function derivative miss the velocity dependence (a
stop_gradient there once gave derivatives 0.4 % off while Newton still converged)."""

import zlib

import jax
import jax.numpy as jnp
import pytest

import jaxbeam as jb

STEPS, DT = 200, 1e-3
T1 = STEPS * DT


def build(p):
    scene0, _ = jb.case_scene("P3", 4)
    rod = scene0.rod
    rod = rod.with_(K=rod.K * p["EI"][:, None])
    field = jb.PiecewiseLinearField(jnp.linspace(0.0, T1, 3), p["field"])
    return jb.Scene(rod, gravity=scene0.gravity, field=field, drag=jb.Drag(c=p["drag"]),
                    damping=jb.KelvinVoigt.from_ratio(rod, p["kv"]))


P0 = {"EI": jnp.array([1.0, 1.2, 0.9, 1.1]), "field": jnp.array([[0.0, 0.0, 0.02], [0.01, 0.0, 0.02], [0.0, 0.005, 0.015]]),
      "drag": jnp.asarray(0.04418, jnp.float64), "kv": jnp.asarray(2e-6, jnp.float64)}  # not weak-typed: the perturbed points reuse the compilation


@pytest.mark.parametrize("kind", ["genalpha", "midpoint"])
def test_implicit_rollout_gradient_matches_fd(kind):
    """Reverse mode (generalized-α) and forward mode (midpoint) against central differences. One
    compilation per integrator: the difference quotients reuse the differentiated function's
    primal output (a rollout of either integrator costs ~10⁴ HLO ops; each compilation ≈ 15–40 s)."""
    integ = (jb.GeneralizedAlpha(DT, rho_inf=0.8) if kind == "genalpha"
             else jb.ImplicitMidpoint(DT, rtol=1e-13, atol=1e-15))

    def loss(p):
        sol = jb.simulate(build(p), integ, t1=T1, ts=[T1 / 2, T1], checkpoint=False)
        return jnp.sum(sol.tip * jnp.array([0.3, -0.5, 1.0])) / 0.05

    key = jax.random.PRNGKey(zlib.crc32(kind.encode()))
    keys = jax.random.split(key, len(P0))
    d = {k: 0.1 * jnp.abs(v) * jax.random.normal(kk, v.shape) + 1e-3 * (v == 0) * jax.random.normal(kk, v.shape)
         for (k, v), kk in zip(P0.items(), keys)}
    if kind == "genalpha":
        vg = jax.jit(jax.value_and_grad(loss))
        f = lambda p: vg(p)[0]
        g = vg(P0)[1]
        deriv = sum(jnp.vdot(g[k], d[k]) for k in P0)
    else:
        fj = jax.jit(lambda p, dd: jax.jvp(loss, (p,), (dd,)))
        f = lambda p: fj(p, d)[0]
        deriv = fj(P0, d)[1]
    step = lambda e: jax.tree.map(lambda a, b: a + e * b, P0, d)
    c = lambda e: (f(step(e)) - f(step(-e))) / (2 * e)
    fd = (4 * c(5e-3) - c(1e-2)) / 3
    assert abs(float(fd)) > 1e-6
    assert abs(float(deriv - fd)) <= 1e-6 * abs(float(fd)), (float(deriv), float(fd))
