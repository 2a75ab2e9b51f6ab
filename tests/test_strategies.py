"""Strategy objects and the failure convention: checkpointing strategies (same gradient as the
former ``checkpoint=True | "steps" | False``, which warn), Jacobian reuse policies (the lagged
Jacobian of the midpoint rule converges to the fresh one's steps), and ``Solution.result``
(the :class:`~jaxbeam.integrators.outcome.RESULTS` item of a converged, a non-finite and an unconverged run,
and the error message built from it)."""

import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import soft_rod

import jaxbeam as jb
from jaxbeam.checkpointing import NoCheckpoint, RecursiveCheckpoint, StepCheckpoint
from jaxbeam.integrators.outcome import RESULTS, failure_message, first_failure
from jaxbeam.solvers.newton import FreshJacobian, LaggedJacobian

N, DT, STEPS = 5, 2e-5, 64
W = jnp.array([0.3, -0.7, 1.1])


def _scene(s):
    rod0 = soft_rod(N)
    return jb.Scene(rod0.with_(K=rod0.K * s[:, None]), gravity=jnp.array([0.0, 0.0, -9.81]))


def _grad(checkpoint):
    integ = jb.ExplicitLGVI(dt=DT, check_stability=False)
    loss = lambda s: jnp.sum(jb.simulate(_scene(s), integ, t1=STEPS * DT, checkpoint=checkpoint).tip[-1] * W)
    return np.asarray(jax.grad(loss)(1.0 + 0.5 * jnp.linspace(0.0, 1.0, N)))


@pytest.fixture(scope="module")
def grads():
    return {}


@pytest.mark.slow
@pytest.mark.parametrize("old, new", [(True, RecursiveCheckpoint()), ("steps", StepCheckpoint()), (False, NoCheckpoint())])
def test_checkpoint_object_equals_old_spelling(grads, old, new):
    """Each strategy object runs the program of its former spelling (bit-equal gradient); the
    former spelling warns, naming the new one; the strategies agree with each other to round-off."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)  # the new spelling does not warn
        g_new = _grad(new)
    with pytest.warns(DeprecationWarning, match=rf"jaxbeam\.{type(new).__name__}\(\)"):
        g_old = _grad(old)
    np.testing.assert_array_equal(g_old, g_new)
    assert np.all(np.isfinite(g_new)) and np.max(np.abs(g_new)) > 0
    grads[type(new).__name__] = g_new
    if len(grads) == 3:
        ref = grads["NoCheckpoint"]
        for name, g in grads.items():
            np.testing.assert_allclose(g, ref, rtol=1e-9, atol=1e-16, err_msg=name)


def test_recursive_checkpoint_block_length():
    """An explicit block length (here with a remainder: 64 = 6·10 + 4) changes memory, not the
    gradient; the default is the divisor of the step count nearest √n (8 for 64 steps)."""
    assert RecursiveCheckpoint().blocks(STEPS) == 8
    assert RecursiveCheckpoint().blocks(15) is None  # short runs are not blocked
    assert RecursiveCheckpoint(block_length=10).blocks(STEPS) == 10
    assert RecursiveCheckpoint(block_length=64).blocks(STEPS) is None
    np.testing.assert_allclose(_grad(RecursiveCheckpoint(block_length=10)), _grad(NoCheckpoint()), rtol=1e-9,
                               atol=1e-16)


def test_bad_checkpoint_refused():
    with pytest.raises(ValueError, match="checkpoint must be"):
        jb.simulate(_scene(jnp.ones(N)), jb.ExplicitLGVI(dt=DT), t1=DT, checkpoint="blocks")
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="block_length"):
            RecursiveCheckpoint(block_length=bad)


def test_jacobian_policies_and_old_spellings():
    """The former strings and ``theta_max=`` warn with the new spelling and mean the same policy;
    bad values are refused by name where the integrator is built."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        assert jb.GeneralizedAlpha(1e-3).jacobian_reuse == FreshJacobian()
        assert jb.ImplicitMidpoint(1e-3, jacobian=LaggedJacobian(0.3)).jacobian_reuse == LaggedJacobian(0.3)
    with pytest.warns(DeprecationWarning, match=r"jacobian=jaxbeam\.LaggedJacobian\(\)"):
        ga = jb.GeneralizedAlpha(1e-3, jacobian="lagged")
    assert ga.jacobian_reuse == LaggedJacobian()
    with pytest.warns(DeprecationWarning, match=r"jacobian=jaxbeam\.FreshJacobian\(\)"):
        assert jb.ImplicitMidpoint(1e-3, jacobian="fresh").jacobian_reuse == FreshJacobian()
    with pytest.warns(DeprecationWarning, match=r"LaggedJacobian\(theta_max=0\.5\)"):
        ga = jb.GeneralizedAlpha(1e-3, jacobian="lagged", theta_max=0.5)
    assert ga.jacobian_reuse == LaggedJacobian(theta_max=0.5)
    with pytest.warns(DeprecationWarning, match=r"theta_max= is deprecated"):
        ga = jb.GeneralizedAlpha(1e-3, jacobian=LaggedJacobian(), theta_max=0.4)
    assert ga.jacobian_reuse.theta_max == 0.4
    with pytest.raises(ValueError, match="jacobian"):
        jb.ImplicitMidpoint(1e-3, jacobian="stale")
    for bad in (0.0, 1.0, 1.5):
        with pytest.raises(ValueError, match="theta_max"):
            LaggedJacobian(theta_max=bad)


@pytest.mark.slow
@pytest.mark.parametrize("constrained", [False, True])
def test_midpoint_lagged_jacobian_converges_to_fresh_solution(constrained):
    """Implicit midpoint with the lagged Jacobian (factors kept across iterations and steps) gives
    the fresh-Jacobian trajectory to the Newton tolerance (rtol 1e-10 on each step's increment),
    every step converged, with the Kirchhoff constraint (9×9 blocks with multipliers) too; the
    free, unloaded rod's linear momentum stays conserved (discrete Noether) to that tolerance."""
    rod = soft_rod(6 if not constrained else 4)
    kw = {"constraint": jb.Inextensible()} if constrained else {}
    scene = jb.Scene(rod, left=jb.Free(), **kw)
    x0 = scene.initial_state()
    n = x0.phi.shape[0]
    s = jnp.linspace(0.0, 1.0, n)[:, None]
    v, w = jnp.array([0.01, 0.02, 0.05]) * (1.0 - 3 * s), jnp.array([3.0, 0.0, 1.0]) * s
    if constrained:  # velocities tangent to the constraint manifold
        v, w = jb.constraints.project_velocity(scene, x0.phi, x0.R, v, w)
    x0 = jb.RodState(x0.phi, x0.R, v, w)
    dt, steps = 2e-3, 20
    fresh = jb.simulate(scene, jb.ImplicitMidpoint(dt), x0, t1=steps * dt, save_every=4)
    lag = jb.simulate(scene, jb.ImplicitMidpoint(dt, jacobian=LaggedJacobian()), x0, t1=steps * dt, save_every=4)
    assert bool(jnp.all(lag.converged)) and lag.result == RESULTS.successful
    L = float(rod.length)
    gap = float(jnp.max(jnp.abs(lag.states.phi - fresh.states.phi))) / L
    dmax = float(jnp.max(jnp.abs(fresh.states.phi[-1] - x0.phi))) / L
    print("midpoint lagged vs fresh: max position gap / ℓ", gap, "motion / ℓ", dmax)
    assert dmax > 1e-3  # the rod moved
    assert gap < 1e-8, gap
    p0 = jb.linear_momentum(scene, x0)
    p = jax.vmap(lambda st: jb.linear_momentum(scene, st))(lag.states)
    scale = float(jnp.sum(rod.node_mass() * jnp.linalg.norm(x0.v, axis=-1)))  # Σ m|v|
    assert float(jnp.max(jnp.abs(p - p0))) <= 1e-9 * scale, (p, p0, scale)


def test_first_failure_order_and_messages():
    """The earliest failure wins; on a tie a too-coarse mesh, then a non-finite state (whose
    step's solves all fail), then an unconverged solve; batched reports give batched items.
    Every failure message names a remedy."""
    cases = [((-1, -1, -1), RESULTS.successful), ((5, 3, -1), RESULTS.newton_unconverged),
             ((3, 5, -1), RESULTS.nonfinite_state), ((4, 4, 4), RESULTS.mesh_too_coarse),
             ((4, 4, -1), RESULTS.nonfinite_state), ((-1, -1, 7), RESULTS.mesh_too_coarse),
             ((9, -1, 2), RESULTS.mesh_too_coarse)]
    for flags, want in cases:
        assert bool(first_failure(*flags) == want), (flags, RESULTS[first_failure(*flags)])
    assert bool(first_failure(-1, 2, -1, RESULTS.rotation_unconverged) == RESULTS.rotation_unconverged)
    batch = first_failure(jnp.array([-1, 3]), jnp.array([-1, -1]), jnp.array([-1, -1]))
    np.testing.assert_array_equal(batch == RESULTS.nonfinite_state, [False, True])
    assert RESULTS[RESULTS.successful] == ""
    for item in (RESULTS.nonfinite_state, RESULTS.newton_unconverged, RESULTS.rotation_unconverged,
                 RESULTS.mesh_too_coarse):
        assert ". Remedy: " in RESULTS[item]
        msg = failure_message(item, step=3, time=0.25, who="X")
        assert msg.startswith("X: ") and " at step 3 (t = 0.25 s)" in msg and "Remedy: " in msg


@pytest.mark.slow
def test_solution_result_converged_nonfinite_unconverged():
    """``Solution.result``: successful for a converged run; the non-finite item for an explicit
    run at a step far beyond its stability limit; the Newton item for generalized-α with
    ``max_iter=1`` against a step load. The raised error is the item's message with the step and
    time put in."""
    ok = jb.simulate(_scene(jnp.ones(N)), jb.ExplicitLGVI(dt=DT), t1=8 * DT)
    assert bool(ok.result == RESULTS.successful)

    unstable = jb.simulate(_scene(jnp.ones(N)), jb.ExplicitLGVI(dt=2e-3, check_stability=False), t1=0.2, throw=False)
    k = int(unstable.failed_step)
    assert k > 0 and (int(unstable.unconverged_step) < 0 or int(unstable.unconverged_step) >= k)
    assert bool(unstable.result == RESULTS.nonfinite_state), RESULTS[unstable.result]
    with pytest.raises(jb.SimulationError) as e:
        jb.simulate(_scene(jnp.ones(N)), jb.ExplicitLGVI(dt=2e-3, check_stability=False), t1=0.2)
    assert str(e.value) == failure_message(RESULTS.nonfinite_state, step=k, time=k * 2e-3, who="ExplicitLGVI",
                                           detail=" with dt = 0.002 s")

    scene = jb.Scene(soft_rod(6), loads=(jb.EndForce(jnp.array([0.0, 0.0, 1e3])),))
    stuck = jb.simulate(scene, jb.GeneralizedAlpha(1e-2, max_iter=1), t1=0.02, throw=False)
    assert int(stuck.unconverged_step) == 1
    assert bool(stuck.result == RESULTS.newton_unconverged), RESULTS[stuck.result]
    with pytest.raises(jb.SimulationError) as e:
        jb.simulate(scene, jb.GeneralizedAlpha(1e-2, max_iter=1), t1=0.02)
    assert str(e.value) == failure_message(RESULTS.newton_unconverged, step=1, time=0.01, who="GeneralizedAlpha")
    assert "raise max_iter" in str(e.value)


def test_scene_file_jacobian_string_becomes_the_object_without_a_warning():
    """A scene file can only hold strings: ``integrator.options.jacobian = "lagged"`` builds a
    :class:`LaggedJacobian` (with the file's ``theta_max``), not the deprecated string option."""
    import warnings

    from jaxbeam.io.scenefile import load_scene

    root = Path(__file__).resolve().parents[1]
    spec = load_scene(root / "examples" / "scenes" / "P1.toml").replace(**{
        "integrator.kind": "generalized_alpha", "integrator.dt": 1e-3, "integrator.options.jacobian": "lagged",
        "integrator.options.theta_max": 0.3, "output.t_end": 0.01, "output.save_interval": 0.01})
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        _, integ, _ = spec.build()
    assert integ.jacobian == jb.LaggedJacobian(theta_max=0.3)
    bad = spec.replace(**{"integrator.options.jacobian": "sometimes"})
    with pytest.raises(ValueError, match="integrator.options.jacobian"):
        bad.build()


# --------------------------------------------------------------------------- Newton policies
def _atan_residual(x, p):
    return jnp.arctan(x) - p


def test_backtracking_rescues_a_newton_iteration_that_diverges():
    """``arctan(x) = p`` from x₀ = 3: full Newton steps overshoot and diverge (|x| grows each
    iteration past |x| ≈ 1.39); :class:`~jaxbeam.solvers.newton.Backtracking` on the residual norm
    converges to ``tan p`` in a few iterations, and the implicit-function derivative is
    ``1 + tan² p``."""
    from jaxbeam.solvers.newton import Backtracking, NoLineSearch, ResidualNorm, newton_solve

    x0, p = jnp.full((1, 1), 3.0), jnp.asarray(0.1)
    term = ResidualNorm(rtol=0.0, atol=1e-13)
    x, st, _ = newton_solve(_atan_residual, x0, p, termination=term, line_search=NoLineSearch(), max_iter=8)
    assert not bool(st.converged) and float(jnp.abs(x[0, 0])) > 10, (x, st)
    x, st, _ = newton_solve(_atan_residual, x0, p, termination=term, line_search=Backtracking(), max_iter=30)
    assert bool(st.converged) and int(st.iterations) < 15, st
    np.testing.assert_allclose(float(x[0, 0]), np.tan(0.1), rtol=1e-12)
    solve = lambda q: newton_solve(_atan_residual, x0, q, termination=term, line_search=Backtracking(),
                                   max_iter=30)[0][0, 0]
    np.testing.assert_allclose(float(jax.grad(solve)(p)), 1 + np.tan(0.1) ** 2, rtol=1e-10)


def test_newton_policies_refuse_bad_settings_naming_them():
    from jaxbeam.solvers.newton import Backtracking, CorrectionNorm, NaturalMonotonicity, newton_solve

    with pytest.raises(ValueError, match="decrease"):
        Backtracking(decrease=1.5)
    with pytest.raises(ValueError, match="norm"):
        Backtracking(norm="1")
    with pytest.raises(ValueError, match="steps"):
        NaturalMonotonicity(steps=-1)
    with pytest.raises(ValueError, match="line_search"):
        jb.GeneralizedAlpha(1e-3, line_search="armijo")
    with pytest.raises(ValueError, match="LaggedJacobian"):
        newton_solve(_atan_residual, jnp.ones((1, 1)), 0.0, termination=CorrectionNorm(), jacobian=LaggedJacobian())
    # the former spellings translate to the policies, trial for trial
    assert jb.GeneralizedAlpha(1e-3, ls_steps=4).line_search_policy == NaturalMonotonicity(steps=3)
    assert jb.GeneralizedAlpha(1e-3, ls_steps=4, line_search="residual").line_search_policy == \
        Backtracking(steps=3, decrease=0.0, norm="2")
    assert jb.GeneralizedAlpha(1e-3, line_search=Backtracking()).line_search_policy == Backtracking()
