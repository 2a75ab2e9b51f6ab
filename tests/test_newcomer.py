"""A newcomer's programs, written the way the README suggests, with default options.

Each test reproduces a program a new user wrote that used to fail: a gradient, ``jit`` and
``vmap`` of a rollout whose scene depends on the differentiated parameters (the explicit
stability check converted a tracer to a float), save times computed inside ``jit``, save times
off the step grid, ``mu`` given per element along the axis and ``rhoJ`` as a triple, an absurd
step count, and a damped rod whose stable explicit step the damping cuts.
"""

import importlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam.geometry import lie

simulate_module = importlib.import_module("jaxbeam.simulate")  # the module (jb.simulate is the function)

N = 4
L = 0.05
RADIUS = 4e-3
AREA = np.pi * RADIUS**2
DT = 1e-4  # below the explicit limit of this thick rod (1.2e-4 s at N = 4)
T1 = 160 * DT  # a third of the first bending period: stiffness matters
P0 = {"E": jnp.asarray(5e6), "M": jnp.asarray(1e5), "B": jnp.asarray(0.05)}
WEIGHTS = jnp.array([0.1, 0.3, 0.6, 1.0, 2.0])


def make_scene(E, M, B, n=N):
    """A soft magnetic cantilever in a uniform field along z, as a user builds it."""
    rod = jb.Rod.straight(L, n, jb.CircularSection(RADIUS), jb.Material(E=E, nu=0.5, rho=2000.0), mu=M * AREA)
    return jb.Scene(rod, field=jb.UniformField(jnp.array([0.0, 0.0, 1.0]) * B), gravity=jnp.array([0.0, 0.0, -9.81]))


REPORTS = []


def loss(p, ts=None):
    """Weighted tip heights at five save times (default: concrete, on the step grid)."""
    ts = np.linspace(0.0, T1, 5) if ts is None else ts
    sol = jb.simulate(make_scene(p["E"], p["M"], p["B"]), jb.ExplicitLGVI(DT), t1=T1, ts=ts)
    REPORTS.append(sol.stability_check)
    return jnp.sum(WEIGHTS * sol.tip[:, 2]) / L


@pytest.mark.slow
def test_grad_jit_vmap_of_rollout_with_default_options():
    """grad w.r.t. stiffness, magnetisation and field strength (default check_stability=True),
    against a fourth-order central difference computed by a vmap of the same loss; the vmapped
    values equal one-by-one calls; jit with ts traced gives the same value and gradient."""
    REPORTS.clear()
    value, grad = jax.value_and_grad(loss)(P0)
    assert REPORTS[-1].startswith("skipped: the scene is traced"), REPORTS[-1]
    # central differences of every parameter (steps h/2 and h, Richardson), one vmapped program
    rel = 2e-3
    rows = []
    for name in P0:
        for e in (0.5 * rel, -0.5 * rel, rel, -rel):
            rows.append({k: v * (1 + e) if k == name else v for k, v in P0.items()})
    batch = jax.tree.map(lambda *a: jnp.stack(a), *rows)
    vals = np.asarray(jax.vmap(loss)(batch)).reshape(len(P0), 4)
    assert REPORTS[-1].startswith("skipped")
    for i, name in enumerate(P0):
        h = float(P0[name]) * rel
        c1 = (vals[i, 0] - vals[i, 1]) / h
        c2 = (vals[i, 2] - vals[i, 3]) / (2 * h)
        fd = (4 * c1 - c2) / 3
        assert abs(fd) > 1e-3 / float(P0[name]), (name, fd)  # every parameter matters
        assert abs(float(grad[name]) - fd) <= 1e-6 * abs(fd), (name, float(grad[name]), fd)
    # vmap = one-by-one concrete calls (which run the stability check and pass it)
    for j in (0, 9):
        one = loss(jax.tree.map(lambda a: a[j], batch))
        assert REPORTS[-1].startswith("passed (dt = 0.0001 s ≤ dt_max"), REPORTS[-1]
        assert abs(float(one) - vals.reshape(-1)[j]) <= 1e-12 * abs(float(one))
    assert abs(float(loss(P0)) - float(value)) <= 1e-12 * abs(float(value))
    # jit with ts computed inside: saved by the rollout at traced steps, same value and gradient
    v2, g2 = jax.jit(jax.value_and_grad(lambda p: loss(p, jnp.linspace(0.0, T1, 5))))(P0)
    assert abs(float(v2) - float(value)) <= 1e-12 * abs(float(value))
    for name in P0:
        assert abs(float(g2[name]) - float(grad[name])) <= 1e-9 * abs(float(grad[name])), name


def test_traced_ts_states_equal_concrete_ts():
    """jit with ts traced (unsorted, repeated, including t0): the states equal those saved at the
    same concrete times; a traced time off the grid is refused when the program runs."""
    scene = make_scene(*P0.values())
    k = np.array([30, 0, 7, 30, 60])
    ref = jb.simulate(scene, jb.ExplicitLGVI(DT), t1=T1, ts=np.sort(k) * DT)
    run = jax.jit(lambda t: jb.simulate(scene, jb.ExplicitLGVI(DT), t1=T1, ts=t))
    sol = run(jnp.asarray(k * DT))
    order = np.argsort(np.argsort(k, kind="stable"), kind="stable")
    # the same steps in another compiled program: equal to round-off
    np.testing.assert_allclose(np.asarray(sol.states.phi), np.asarray(ref.states.phi)[order], rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.asarray(sol.states.R), np.asarray(ref.states.R)[order], rtol=0, atol=1e-13)
    np.testing.assert_allclose(np.asarray(sol.ts), k * DT, rtol=0, atol=1e-15)
    with pytest.raises(Exception, match="off the step grid"):
        jax.block_until_ready(run(jnp.asarray(k * DT + 0.3 * DT)).states.phi)


def test_off_grid_save_times():
    """Off-grid save times: the error names the time, both options and a step that fits;
    "nearest" reports the steps' times; "interpolate" matches a ten times finer rollout to the
    integration error (twenty times better than "nearest"), moves rotations along the geodesic,
    and gives the same states with ts traced under jit."""
    scene = make_scene(*P0.values())
    integ = jb.ExplicitLGVI(DT)
    ts = np.array([0.0, 13.3 * DT, 13.7 * DT, 40.4 * DT, T1])
    with pytest.raises(ValueError) as e:
        jb.simulate(scene, integ, t1=T1, ts=ts)
    msg = str(e.value)
    assert "ts[1]" in msg and "0.3·dt" in msg and "off_grid='nearest'" in msg and "off_grid='interpolate'" in msg
    fit = float(msg.split("choose dt = ")[1].split(" s")[0])
    x = np.append(ts, T1) / fit
    assert fit <= DT and np.allclose(x, np.rint(x), atol=1e-9)
    near = jb.simulate(scene, integ, t1=T1, ts=ts, off_grid="nearest")
    np.testing.assert_allclose(np.asarray(near.ts) / DT, [0, 13, 14, 40, 160], atol=1e-9)
    inter = jb.simulate(scene, integ, t1=T1, ts=ts, off_grid="interpolate")
    np.testing.assert_allclose(np.asarray(inter.ts), ts, rtol=0, atol=1e-18)
    # against a ten times finer rollout: the interpolation adds less than the integration error
    # of the coarse steps around the save times, where the nearest step is off by ~dt·velocity
    around = np.array([13, 14, 40, 41]) * DT
    grid = jb.simulate(scene, integ, t1=T1, ts=around)
    fine = jb.simulate(scene, jb.ExplicitLGVI(DT / 10), t1=T1, ts=np.sort(np.concatenate([ts[1:4], around])))
    e_int = np.max(np.abs(np.asarray(grid.tip - fine.tip[np.array([0, 3, 4, 6])])))
    err = lambda s: np.max(np.abs(np.asarray(s.tip[1:4] - fine.tip[np.array([1, 2, 5])])))
    assert err(inter) < 2 * e_int and err(inter) < err(near) / 3, (err(inter), e_int, err(near))
    # rotations: R_a exp(s log(R_aᵀ R_b)) between the states at steps 13 and 14 (s = 0.3 and 0.7)
    Ra, Rb = np.asarray(grid.states.R[0]), np.asarray(grid.states.R[1])
    for i, s in ((1, 0.3), (2, 0.7)):
        rel = jax.vmap(lie.log_so3)(jnp.asarray(np.swapaxes(Ra, -1, -2) @ Rb))
        want = Ra @ np.asarray(jax.vmap(lie.exp_so3)(s * rel))
        np.testing.assert_allclose(np.asarray(inter.states.R[i]), want, atol=1e-12)
        np.testing.assert_allclose(np.asarray(inter.states.phi[i]),
                                   (1 - s) * np.asarray(grid.states.phi[0]) + s * np.asarray(grid.states.phi[1]), atol=1e-15)
    traced = jax.jit(lambda t: jb.simulate(scene, integ, t1=T1, ts=t, off_grid="interpolate"))(jnp.asarray(ts))
    np.testing.assert_allclose(np.asarray(traced.states.phi), np.asarray(inter.states.phi), rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.asarray(traced.states.R), np.asarray(inter.states.R), rtol=0, atol=1e-13)
    with pytest.raises(ValueError, match="off_grid must be one of"):
        jb.simulate(scene, integ, t1=T1, ts=ts, off_grid="round")


def test_mu_per_element_along_axis_and_rhoJ_triple():
    """mu (N,) is the magnitude along the material axis e_x; rhoJ (3,) the same triple for every
    element; shapes that cannot be read are refused naming the parameter."""
    M = np.array([1.0, 2.0, 3.0, 4.0, 5.0]) * 1e5
    sec, mat = jb.CircularSection(RADIUS), jb.Material(E=5e6, nu=0.5, rho=2000.0)
    rod = jb.Rod.straight(L, 5, sec, mat, mu=M * AREA)
    np.testing.assert_array_equal(np.asarray(rod.mu), np.stack([M * AREA, 0 * M, 0 * M], -1))
    rod3 = jb.Rod.straight(L, 5, sec, mat, mu=(M * AREA)[:, None] * np.array([1.0, 0.0, 0.0]))
    np.testing.assert_array_equal(np.asarray(rod3.mu), np.asarray(rod.mu))
    np.testing.assert_array_equal(np.asarray(rod.with_(mu=2 * M * AREA).mu), 2 * np.asarray(rod.mu))
    triple = np.array([2.0, 1.0, 1.5]) * 1e-9
    base = jb.Rod.straight(L, 5, sec, mat)
    r = jb.Rod.from_rest_shape(base.rest_phi, base.rest_R, EA=1.0, GA=1.0, GJ=1.0, EI=1.0, rhoA=1.0, rhoJ=triple,
                               mu=M * AREA)
    np.testing.assert_array_equal(np.asarray(r.rhoJ), np.broadcast_to(triple, (5, 3)))
    np.testing.assert_array_equal(np.asarray(r.mu), np.asarray(rod.mu))
    np.testing.assert_array_equal(np.asarray(base.with_(rhoJ=triple).rhoJ), np.broadcast_to(triple, (5, 3)))
    # a tube's radii may be the differentiated parameters (its radius check needs concrete values)
    area = jax.grad(lambda r: jb.TubeSection(r, 0.5e-3).properties()[0])(1e-3)
    assert abs(float(area) - 2 * np.pi * 1e-3) <= 1e-15
    with pytest.raises(ValueError, match=r"mu \(dipole moment per length\).*got shape \(4,\)"):
        jb.Rod.straight(L, 5, sec, mat, mu=np.ones(4))
    with pytest.raises(ValueError, match=r"rhoJ \(rotary inertia per length\).*got shape \(2, 3\)"):
        jb.Rod.from_rest_shape(base.rest_phi, base.rest_R, EA=1.0, GA=1.0, GJ=1.0, EI=1.0, rhoA=1.0,
                               rhoJ=np.ones((2, 3)))


def test_absurd_step_count_refused_and_long_run_warned(monkeypatch):
    """Δt = 1e-10 s for 0.5 s is refused before anything is compiled, with a wall-time estimate
    and the parameter to change; a run estimated above LONG_RUN_S is warned about."""
    scene = make_scene(*P0.values())
    with pytest.raises(ValueError) as e:
        jb.simulate(scene, jb.ExplicitLGVI(1e-10), t1=0.5)
    msg = str(e.value)
    assert "5e+09 steps" in msg and "max_steps" in msg and "rough" in msg and "raise dt" in msg
    hours = float(msg.split("roughly ")[1].split(" h")[0])
    assert 5 < hours < 50  # 5e9 steps × (5 µs + 4 × 1 µs) ≈ 12 h
    with pytest.raises(ValueError, match="more than max_steps = 10"):
        jb.simulate(scene, jb.ExplicitLGVI(DT), t1=T1, max_steps=10)
    monkeypatch.setattr(simulate_module, "LONG_RUN_S", 1e-6)
    with pytest.warns(UserWarning, match="160 steps"):
        sol = jb.simulate(scene, jb.ExplicitLGVI(DT), t1=T1, max_steps=None)
    assert sol.stability_check.startswith("passed")


def test_damping_lowers_explicit_step_message():
    """A Kelvin–Voigt damped rod run at a step stable without damping: the error says the
    damping lowers the stable step (by the estimate's factor) and suggests GeneralizedAlpha."""
    base = make_scene(*P0.values())
    scene = jb.Scene(base.rod, field=base.field, gravity=base.gravity,
                     damping=jb.KelvinVoigt.from_ratio(base.rod, 1e-3))
    free, damped = jb.explicit_stability_limit(base).dt_max, jb.explicit_stability_limit(scene).dt_max
    assert free / damped > 10  # an order of magnitude for a 1 ms retardation time
    with pytest.raises(ValueError) as e:
        jb.simulate(scene, jb.ExplicitLGVI(DT), t1=T1)
    msg = str(e.value)
    assert "Kelvin–Voigt damping" in msg and "GeneralizedAlpha" in msg
    assert f"factor {free / damped:.3g}" in msg and f"{free:.3g} s without it" in msg
    off = jb.simulate(scene, jb.ExplicitLGVI(DT, check_stability=False), t1=2 * DT, throw=False)
    assert off.stability_check == "disabled (check_stability=False)"


@pytest.mark.parametrize("integrator", ["GeneralizedAlpha"])  # ImplicitMidpoint.check is the same code path
def test_implicit_integrators_under_jit_of_a_traced_scene(integrator):
    """The implicit integrators' host-side checks pass a traced scene: jit of a two-step rollout
    equals the same rollout outside jit."""
    integ = getattr(jb, integrator)(1e-4)
    sol = jb.simulate(make_scene(*P0.values()), integ, t1=2e-4)
    assert sol.stability_check == f"none ({integrator} has no step-size stability check)"
    out = jax.jit(lambda E: jb.simulate(make_scene(E, P0["M"], P0["B"]), integ, t1=2e-4).tip[-1])(P0["E"])
    np.testing.assert_allclose(np.asarray(out), np.asarray(sol.tip[-1]), rtol=1e-12, atol=1e-15)
