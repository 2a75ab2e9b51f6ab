"""The diffrax route (adaptive Runge–Kutta on the semi-discrete equations of motion).

Scenes: P1 with 8 elements. The convergence checks use P1 with its weight applied as a dead
distributed load ramped smoothly from zero, ``sin²(πt/2T)``, so that the stiff shear/axial modes
of the mesh (ω ≈ 6·10⁴ rad/s) are not set ringing by a step load and the midpoint rule reaches
its asymptotic order at steps that resolve only the bending motion; the energy check uses P1 as
given (gravity switched on at t = 0, undamped). One compilation per solver/scene structure.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam.integrators.diffrax_route import fastest_time_scale, simulate_diffrax

T = 0.05  # s: a quarter of the first bending period
N = 8


def _ramp(t):
    return jnp.sin(0.5 * jnp.pi * t / T) ** 2


@pytest.fixture(scope="module")
def ramp_case():
    base, c = jb.case_scene("P1", N)
    f = jnp.array([0.0, 0.0, -c["density_kg_m3"] * np.pi * c["radius_m"] ** 2 * 9.81])
    scene = jb.Scene(base.rod, left=jb.Clamped(), right=jb.Free(), loads=(jb.DistributedForce(f, scale=_ramp),))
    ref = simulate_diffrax(scene, t1=T, ts=[0.5 * T, T], solver="dopri8", rtol=1e-12, atol=1e-14)
    return scene, ref, c["length_m"]


@eqx.filter_jit
def _midpoint(scene, dt, n):
    """n steps of ``ImplicitMidpoint.step`` — the step that ``jb.simulate`` scans — with a dynamic
    step count, so that one compilation serves every dt of the refinement."""
    integ = jb.ImplicitMidpoint(dt)
    s0 = scene.initial_state()
    aux = integ.init(scene, s0, jnp.zeros(()))

    def body(k, c):
        s, a, ok = c
        s, a, st = integ.step(scene, s, a, k * dt, s0)
        return s, a, ok & st.converged

    s, _, ok = jax.lax.fori_loop(0, n, body, (s0, aux, jnp.asarray(True)))
    return s, ok


@pytest.mark.slow
def test_midpoint_converges_to_diffrax_at_second_order(ramp_case):
    scene, ref, L = ramp_case
    ns = (20, 40, 80)
    tips, errs = {}, []
    for n in ns:
        s, ok = _midpoint(scene, jnp.asarray(T / n), jnp.asarray(n))
        assert bool(ok)
        tips[n] = np.asarray(s.phi[-1])
        errs.append(np.linalg.norm(tips[n] - np.asarray(ref.tip[-1])) / L)
        # the whole state converges, not only the tip
        assert np.max(np.abs(np.asarray(s.R) - np.asarray(ref.states.R[-1]))) < 2e3 * errs[-1]
    errs = np.array(errs)
    ratios = errs[:-1] / errs[1:]
    order = np.polyfit(np.log(T / np.array(ns)), np.log(errs), 1)[0]
    assert np.all((ratios > 3.2) & (ratios < 5.0)), ratios
    assert 1.8 < order < 2.2, order
    assert errs[-1] < 1e-5  # dt = 6.25e-4 s: agreement to 1e-5·ℓ
    # Richardson extrapolation of the two finest runs removes the O(dt²) term
    rich = (4 * tips[80] - tips[40]) / 3
    assert np.linalg.norm(rich - np.asarray(ref.tip[-1])) / L < 0.1 * errs[-1]


def test_implicit_kvaerno5_agrees_with_large_steps(ramp_case):
    scene, ref, L = ramp_case
    sol = simulate_diffrax(scene, t1=T, ts=[0.5 * T, T], solver="kvaerno5", rtol=1e-9, atol=1e-11)
    err = np.max(np.linalg.norm(np.asarray(sol.tip - ref.tip), axis=-1)) / L
    assert err < 1e-7, err
    assert bool(sol.success) and int(sol.num_accepted_steps) > 0
    # L-stable: steps far above the fastest period of the mesh (the explicit solvers' bound)
    assert float(sol.mean_dt) > 10 * float(fastest_time_scale(scene.rod)), sol.stats


def _p1_batch_energy(gs, max_steps):
    scene, _ = jb.case_scene("P1", N)

    def one(g):
        sc = eqx.tree_at(lambda s: s.gravity, scene, g)
        sol = simulate_diffrax(sc, t1=0.02, ts=[0.0, 0.01, 0.02], solver="tsit5", rtol=1e-10, atol=1e-12, max_steps=max_steps)
        H = jax.vmap(lambda st: jb.energies(sc, st).total)(sol.states)
        return sol.tip, H, sol.states.R

    return jax.jit(jax.vmap(one))(gs)


def test_energy_conserved_rotations_orthonormal_under_jit_vmap():
    _, c = jb.case_scene("P1", N)
    g = jnp.asarray(c["gravity_m_s2"])
    tips, H, R = _p1_batch_energy(jnp.stack([g, 0.5 * g]), 4000)
    mgl = c["derived"]["energy_scale_mgL_J"]
    dH = np.abs(np.asarray(H) - np.asarray(H[:, :1])) / mgl
    assert np.max(dH) < 1e-9, dH  # rtol = 1e-10 (measured 2e-14)
    # the run did something: the tip fell by a good fraction of the static deflection
    assert float(tips[0, -1, 2]) < -1e-4 and float(tips[1, -1, 2]) < -0.4e-4
    RtR = np.einsum("...ji,...jk->...ik", np.asarray(R), np.asarray(R))
    assert np.max(np.abs(RtR - np.eye(3))) < 1e-12
    assert np.max(np.abs(np.linalg.det(np.asarray(R)) - 1)) < 1e-12
    # batch member 0 equals the unbatched run
    scene, _ = jb.case_scene("P1", N)
    one = simulate_diffrax(scene, t1=0.02, ts=[0.0, 0.01, 0.02], solver="tsit5", rtol=1e-10, atol=1e-12, max_steps=4000)
    assert np.max(np.abs(np.asarray(one.tip) - np.asarray(tips[0]))) < 1e-13


def test_failure_raises_simulation_error():
    scene, _ = jb.case_scene("P1", N)
    # same compiled structure as above (t1 and ts are traced); 4000 steps cannot reach t = 1 s
    with pytest.raises(jb.SimulationError, match=r"max_steps reached at t = "):
        simulate_diffrax(scene, t1=1.0, ts=[0.0, 0.5, 1.0], solver="tsit5", rtol=1e-10, atol=1e-12, max_steps=4000)
    sol = simulate_diffrax(scene, t1=1.0, ts=[0.0, 0.5, 1.0], solver="tsit5", rtol=1e-10, atol=1e-12, max_steps=4000, throw=False)
    assert not bool(sol.success) and 0.0 < float(sol.t_reached) < 0.5
    assert int(sol.num_steps) == 4000


def test_bad_input_names_parameter():
    scene, _ = jb.case_scene("P1", 2)
    with pytest.raises(ValueError, match="solver"):
        simulate_diffrax(scene, t1=0.01, solver="euler-ish")
    with pytest.raises(ValueError, match="rtol"):
        simulate_diffrax(scene, t1=0.01, rtol=-1.0)
    with pytest.raises(ValueError, match="ts"):
        simulate_diffrax(scene, t1=0.01, ts=[0.02])
    with pytest.raises(ValueError, match="t1"):
        simulate_diffrax(scene, t1=0.0)
