"""Inextensible, unshearable (Kirchhoff) rod: constraint by multipliers in the implicit
integrators — length preserved, limit of the full model as EA, GA → ∞, second order, energy,
velocity constraint, gradients, refusals."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam.integrators.genalpha import GeneralizedAlpha
from jaxbeam.integrators.midpoint import ImplicitMidpoint
from jaxbeam.model import constraints as K

G = jnp.array([0.0, 0.0, -9.81])


def rod8(**kw):
    return jb.Rod.straight(1.0, 8, jb.CircularSection(0.01), jb.Material(E=1e7, nu=0.3, rho=1000.0), **kw)


def kirchhoff(rod, **kw):
    return jb.Scene(rod, gravity=G, constraint=jb.Inextensible(), **kw)


@eqx.filter_jit
def _run(scene, integ, n):
    """n steps (dynamic) from rest: final state, max constraint violation, max |ε̇|, max |H − H₀|,
    all converged."""
    s0 = scene.initial_state()
    aux = integ.init(scene, s0, 0.0)
    H0 = jb.energies(scene, s0).total
    rod = scene.rod

    def body(k, c):
        s, a, gmax, gdmax, emax, ok = c
        s, a, st = integ.step(scene, s, a, k * integ.dt, s0)
        g = jnp.max(jnp.abs(K.constraint_violation(rod, s.phi, s.R)))
        gd = jnp.max(jnp.abs(K.velocity_violation(rod, s.phi, s.R, s.v, s.omega)))
        e = jnp.abs(jb.energies(scene, s).total - H0)
        return s, a, jnp.maximum(gmax, g), jnp.maximum(gdmax, gd), jnp.maximum(emax, e), ok & st.converged

    z = jnp.zeros((), s0.phi.dtype)
    s, _, g, gd, e, ok = jax.lax.fori_loop(0, n, body, (s0, aux, z, z, z, jnp.asarray(True)))
    return s, g, gd, e, ok


def _ga(dt):
    return GeneralizedAlpha(jnp.asarray(dt), rho_inf=jnp.asarray(0.9))


def _mp(dt):
    return ImplicitMidpoint(jnp.asarray(dt))


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["genalpha", "midpoint"])
def test_length_preserved_and_second_order(kind):
    """The constraint (hence the length (3.24)) holds to solver tolerance at every step, and the
    tip converges with order 2 in Δt (Richardson differences of successive halvings)."""
    scene = kirchhoff(rod8())
    mk = _ga if kind == "genalpha" else _mp
    T = 0.02  # with Δt ≤ T/80 the torsion/rotary modes (ω ≈ 1e3 rad/s) are resolved
    tips = []
    for n in [80, 160, 320, 640]:
        s, g, gd, _, ok = _run(scene, mk(T / n), jnp.asarray(n))
        assert bool(ok)
        assert float(g) < 1e-11, g
        length = float(jb.deformed_length(s))
        assert abs(length - 1.0) < 1e-10, length
        if kind == "midpoint":  # RATTLE: velocities tangent to the constraint manifold
            assert float(gd) < 1e-10, gd
        tips.append(np.asarray(s.phi[-1]))
    d = [np.linalg.norm(tips[i] - tips[i + 1]) for i in range(3)]
    orders = np.log2(np.array(d[:-1]) / np.array(d[1:]))
    assert np.all(np.abs(orders - 2) < 0.15), (d, orders)
    if kind == "genalpha":  # the lagged Jacobian (9×9 blocks with multipliers): same solution, same constraint
        lag = GeneralizedAlpha(jnp.asarray(T / 80), rho_inf=jnp.asarray(0.9), jacobian=jb.LaggedJacobian())
        s, g, _, _, ok = _run(scene, lag, jnp.asarray(80))
        assert bool(ok) and float(g) < 1e-11, g
        assert float(np.linalg.norm(np.asarray(s.phi[-1]) - tips[0])) < 1e-9


def test_agrees_with_full_model_as_EA_GA_grow():
    """Same scene, full model with C = s·C₀: the gap to the Kirchhoff solution falls like 1/s
    (generalized-α, whose numerical damping removes the full model's unresolved axial/shear
    oscillations; with the undamped midpoint rule at this step they alias and the gap saturates
    near 1e-7 for s ≥ 1e3 — measured, a property of the full model at large steps)."""
    rod = rod8()
    n, dt = 60, 1e-3
    sk, *_ = _run(kirchhoff(rod), _ga(dt), jnp.asarray(n))
    gaps = []
    for s in (1e2, 1e4):
        sf, _, _, _, ok = _run(jb.Scene(rod.with_(C=rod.C * s), gravity=G), _ga(dt), jnp.asarray(n))
        assert bool(ok)
        gaps.append(float(jnp.max(jnp.abs(sf.phi - sk.phi))))
    assert gaps[1] < 2e-8, gaps
    assert gaps[0] / gaps[1] > 70, gaps


def test_midpoint_energy_bounded_second_order():
    """Undamped Kirchhoff rod under gravity: RATTLE's energy error is bounded and O(Δt²)."""
    scene = kirchhoff(rod8())
    errs = []
    for dt in (2e-3, 1e-3):
        _, _, _, e, ok = _run(scene, _mp(dt), jnp.asarray(int(round(0.2 / dt))))
        assert bool(ok)
        errs.append(float(e))
    scale = float(rod8().length * jnp.sum(rod8().node_mass()) * 9.81)
    assert errs[0] < 1e-3 * scale, errs
    assert 3.0 < errs[0] / errs[1] < 5.0, errs


@pytest.mark.slow
def test_gradient_through_constrained_rollout_matches_fd():
    """d(tip height after 200 genalpha steps)/d(bending and torsion stiffness scale) in reverse
    mode (the transpose of the IFT tangent through the saddle-point Newton) against central
    differences. (Forward mode uses the same custom_jvp rule; it is exercised for the unconstrained
    integrators in test_implicit_gradients.py and test_midpoint_gradients.py.)"""
    rod = rod8()

    def loss(s):
        sc = kirchhoff(rod.with_(K=rod.K * s))
        sol = jb.simulate(sc, GeneralizedAlpha(1e-3, rtol=1e-12), t1=0.2, checkpoint=jb.checkpointing.NoCheckpoint())
        return sol.tip[-1, 2]

    vg = jax.jit(jax.value_and_grad(loss))  # one compilation: the differences reuse its values
    g = float(vg(1.0)[1])
    e = 1e-5
    fd = (float(vg(1.0 + e)[0]) - float(vg(1.0 - e)[0])) / (2 * e)
    assert abs(g - fd) <= 1e-6 * abs(fd), (g, fd)


def test_refusals_name_the_cause():
    rod = rod8()
    with pytest.raises(ValueError, match="one end whose position is free"):
        jb.Scene(rod, left=jb.Clamped(), right=jb.Pinned(), constraint=jb.Inextensible())
    with pytest.raises(ValueError, match="ExplicitLGVI does not support"):
        jb.simulate(kirchhoff(rod), jb.ExplicitLGVI(dt=1e-6), t1=1e-5)
    bent = rod.rest_phi.at[-1, 0].add(0.01)
    with pytest.raises(ValueError, match="violates the Inextensible constraint"):
        jb.simulate(kirchhoff(rod), jb.ImplicitMidpoint(dt=1e-3), jb.RodState(bent, rod.rest_R, 0 * bent, 0 * bent), t1=1e-3)
    v = jnp.zeros_like(rod.rest_phi).at[:, 0].set(jnp.linspace(0, 1, 9))  # stretching velocity
    st = jb.RodState(rod.rest_phi, rod.rest_R, v, 0 * v)
    with pytest.raises(ValueError, match="project_velocity"):
        jb.simulate(kirchhoff(rod), jb.GeneralizedAlpha(dt=1e-3), st, t1=1e-3)
    pv, pw = K.project_velocity(kirchhoff(rod), st.phi, st.R, st.v, st.omega)
    assert float(jnp.max(jnp.abs(K.velocity_violation(rod, st.phi, st.R, pv, pw)))) < 1e-12
