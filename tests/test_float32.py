"""float32 rollouts of the explicit integrator: the compensated state updates keep a float32
rollout on the float64 one where the plain step drifts; the float64 step is unchanged; the
compensation's carried data chains across chunks and differentiates; the round-off warning."""

import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam.integrators.explicit import Compensation
from jaxbeam.runtime import precision
from jaxbeam.runtime.precision import RoundoffWarning, roundoff_estimate, warn_roundoff
from jaxbeam.simulate import rollout_saves


def _tips(dtype, compensated, n=20, dt=2e-5, steps=6000, saves=4):
    scene, case = jb.case_scene("P2", n, dtype=dtype)
    integ = jb.ExplicitLGVI(dt=dt, check_stability=False, compensated=compensated)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RoundoffWarning)
        sol = jb.simulate(scene, integ, t1=steps * dt, save_every=steps // saves, checkpoint=jb.checkpointing.NoCheckpoint())
    assert sol.states.phi.dtype == dtype and sol.states.R.dtype == dtype
    return np.asarray(sol.tip, np.float64), case["length_m"]


def test_float32_compensated_stays_on_float64_where_plain_drifts():
    """P2, N = 20, 6000 steps (0.12 s, two swings of the magnetic switch-on): the plain float32
    step's rotation updates lose orthogonality step by step, the tip drifting ~2e-5·ℓ from the
    float64 rollout; compensated, float32 stays within its force round-off (~4e-7·ℓ)."""
    ref, L = _tips(jnp.float64, None)
    plain, _ = _tips(jnp.float32, False)
    comp, _ = _tips(jnp.float32, None)  # the float32 default is compensated
    e_plain = np.max(np.linalg.norm(plain - ref, axis=-1)) / L
    e_comp = np.max(np.linalg.norm(comp - ref, axis=-1)) / L
    assert e_comp < 2e-6, e_comp
    assert e_plain > 5e-6, e_plain  # the plain step does drift here ...
    assert e_plain > 10 * e_comp, (e_plain, e_comp)  # ... and compensation removes most of it


# tip and tip angular velocity of P2 (N = 8, Δt = 2e-5 s, 300 steps) with the explicit step as it
# was before compensation existed (the float64 step must be the same computation)
_REF_TIP = np.array([0.04973013906640578, 0.0, 0.00271211889868702])
_REF_OMEGA_TIP = np.array([0.0, 16.82655615739599, 0.0])


def test_float64_step_unchanged():
    scene, case = jb.case_scene("P2", 8, dtype=jnp.float64)
    run = lambda c: jb.simulate(scene, jb.ExplicitLGVI(dt=2e-5, check_stability=False, compensated=c),
                                t1=300 * 2e-5, checkpoint=jb.checkpointing.NoCheckpoint())
    default, plain, comp = run(None), run(False), run(True)
    assert not jb.ExplicitLGVI(dt=1e-5).is_compensated(jnp.float64)
    assert jb.ExplicitLGVI(dt=1e-5).is_compensated(jnp.float32)
    np.testing.assert_array_equal(default.states.phi, plain.states.phi)  # the default is the plain step
    np.testing.assert_array_equal(default.states.R, plain.states.R)
    np.testing.assert_allclose(plain.tip[-1], _REF_TIP, rtol=0, atol=1e-13)
    np.testing.assert_allclose(plain.states.omega[-1, -1], _REF_OMEGA_TIP, rtol=1e-10, atol=1e-10)
    # the compensated step is the same scheme: equal to round-off in float64
    np.testing.assert_allclose(comp.tip[-1], plain.tip[-1], rtol=0, atol=1e-13 * case["length_m"])
    np.testing.assert_allclose(comp.states.R, plain.states.R, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_compensated_chunks_chain_and_differentiate():
    """The Compensation in the aux carries across chunks (kill-and-resume chains chunks with the
    returned aux), holding at most half an ulp of the state; a √-checkpointed float32 gradient
    matches float64's."""
    scene, _ = jb.case_scene("P2", 4, dtype=jnp.float32)
    integ = jb.ExplicitLGVI(dt=2e-5, check_stability=False)
    x0 = scene.initial_state()
    t0 = jnp.asarray(0.0, jnp.float32)
    aux0 = integ.init(scene, x0, t0)
    assert isinstance(aux0[-1], Compensation)
    one = rollout_saves(scene, integ, x0, aux0, t0, jnp.asarray([60, 60]), 2)
    a = rollout_saves(scene, integ, x0, aux0, t0, jnp.asarray([60, 60]), 1)
    b = rollout_saves(scene, integ, a[6], a[5], jnp.asarray(60 * 2e-5, jnp.float32), jnp.asarray([60, 60]), 1)
    # (two programs that differ only in their traced save count already differ at round-off)
    np.testing.assert_allclose(one[6].phi, b[6].phi, rtol=0, atol=1e-7 * 0.05)
    np.testing.assert_allclose(one[6].R, b[6].R, rtol=0, atol=1e-6)
    lo = b[5][-1]
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(lo))
    assert float(jnp.max(jnp.abs(lo.R))) > 0 and float(jnp.max(jnp.abs(lo.phi))) > 0  # carried, not zero
    assert float(jnp.max(jnp.abs(lo.phi))) <= 0.5 * float(jnp.max(jnp.spacing(jnp.abs(b[6].phi))))

    def grad(dtype):
        sc, _ = jb.case_scene("P2", 4, dtype=dtype)

        def loss(b):
            s = eqx.tree_at(lambda s: s.field.b, sc, jnp.stack([0.0 * b, 0.0 * b, b]))
            return jb.simulate(s, integ, t1=64 * 2e-5, checkpoint=jb.checkpointing.RecursiveCheckpoint()).tip[-1, 2]

        return float(jax.grad(loss)(jnp.asarray(0.02, dtype)))

    g32, g64 = grad(jnp.float32), grad(jnp.float64)
    assert np.isfinite(g32) and abs(g32 - g64) <= 1e-4 * abs(g64), (g32, g64)


def test_compensated_with_damping_and_drag():
    """The carried Kelvin–Voigt strains and the Compensation share the aux: a damped, dragged
    P2 rollout (N = 10, 2000 steps) in float32 stays on float64 where the plain step drifts."""

    def tips(dtype, compensated):
        scene, _ = jb.case_scene("P2", 10, dtype=dtype)
        scene = eqx.tree_at(lambda s: (s.damping, s.drag), scene,
                            (jb.KelvinVoigt.from_ratio(scene.rod, 1e-6), jb.Drag(c=jnp.asarray(0.04, dtype))),
                            is_leaf=lambda x: x is None)
        integ = jb.ExplicitLGVI(dt=5e-6, check_stability=False, compensated=compensated)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RoundoffWarning)
            return np.asarray(jb.simulate(scene, integ, t1=2000 * 5e-6, save_every=500).tip, np.float64)

    ref = tips(jnp.float64, None)
    e_plain = np.max(np.linalg.norm(tips(jnp.float32, False) - ref, axis=-1)) / 0.05
    e_comp = np.max(np.linalg.norm(tips(jnp.float32, True) - ref, axis=-1)) / 0.05
    assert e_comp < 1e-6 and e_plain > 10 * e_comp, (e_plain, e_comp)


def test_roundoff_warning():
    scene, _ = jb.case_scene("P2", 20, dtype=jnp.float32)
    plain = jb.ExplicitLGVI(dt=4e-6, compensated=False)
    with pytest.warns(RoundoffWarning, match="compensated=True"):
        est = warn_roundoff(scene, plain, 125_000, jnp.float32)
    assert est == pytest.approx(precision.PLAIN_PER_STEP * 125_000 * np.finfo(np.float32).eps)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warn_roundoff(scene, jb.ExplicitLGVI(dt=4e-6), 125_000, jnp.float32)  # compensated: below the scale
        warn_roundoff(scene, plain, 10**9, jnp.float64)  # float64: never at any affordable step count
        warn_roundoff(scene, plain, 1000, jnp.float32)  # short float32 run
    assert roundoff_estimate(125_000, jnp.float32, True) < roundoff_estimate(125_000, jnp.float32, False) / 100
    with pytest.warns(RoundoffWarning, match="jax_enable_x64"):  # an integrator without the option
        warn_roundoff(scene, jb.GeneralizedAlpha(dt=1e-4), 10**6, jnp.float32)


def test_simulate_warns(monkeypatch):
    """:func:`jaxbeam.simulate` calls the check (thresholds lowered so a short run trips it)."""
    monkeypatch.setattr(precision, "DISCRETISATION_H2", 0.0)
    monkeypatch.setattr(precision, "ROUNDOFF_FLOOR", 0.0)
    scene, _ = jb.case_scene("P1", 2, dtype=jnp.float32)
    with pytest.warns(RoundoffWarning, match="10 steps in float32"):
        jb.simulate(scene, jb.ExplicitLGVI(dt=1e-5, compensated=False), t1=1e-4)
