"""Checks that every static layout must pass, parametrised over the layouts (the 3D Cosserat rod,
the Kirchhoff rod with ``constraint=Inextensible()``, the planar reduced model): buckling of the
straight rod at the known critical load under a dead axial end force and in an antiparallel
field, the stable post-buckled branch, derivatives by the implicit function theorem against
central differences, arc-length continuation reaching the load-control equilibrium; and the
Kirchhoff rod as the limit of the extensible one.

One rod and one scene structure (``helpers.layout_scene``: a uniform field, a dead and a follower
end force; N = 16) serve every test, so each layout's solver compiles once for the file. The rod
is the unit rod (EI = ℓ = 1) with its bending stiffness about z doubled: its softest plane is
x–z, the plane of the planar model, so the 3D layouts buckle into the same plane and their bent
states are strictly stable (a round section's bent states come in a ring of equal energy)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import LAYOUTS, central_differences, layout_scene, solve_layout, unit_rod

import jaxbeam as jb

N = 16
L = 1.0
LAMBDA_C = np.pi**2 / 4  # P_cr ℓ²/EI = μ B_cr ℓ²/EI of the clamped–free column (θ'' = −λ sin θ)

#: the two ways of compressing the rod: a dead axial end force, an antiparallel uniform field
#: acting on the magnetisation along the rod (μ = 1 per unit length)
LOADS = {"column": lambda lam: {"F": (-lam * 1.0 / L**2, 0.0, 0.0)},
         "field": lambda lam: {"B": (-lam * 1.0 / L**2, 0.0, 0.0)}}


def make_rod(n=N):
    rod = unit_rod(n, mu=1.0, length=L)
    return rod.with_(K=rod.K.at[:, 2].multiply(2.0))


def _cases(fast):
    """(layout, load) cases, those in ``fast`` in the fast tier and the rest marked slow."""
    return [pytest.param(lay, load, marks=() if (lay, load) in fast else pytest.mark.slow)
            for lay in LAYOUTS for load in LOADS]


@pytest.mark.parametrize("layout,load", _cases({("kirchhoff", "column"), ("planar", "field")}))
def test_straight_rod_loses_stability_at_pi2_over_4(layout, load):
    """The straight rod is an equilibrium for every load and loses stability at λ = π²/4: stable
    at 0.95·λ_c (no critical point on the way), unstable at 1.05·λ_c, where the load continuation
    (which halves its steps where the stability index changes) has located the critical load to
    3e-3 (the O(h²) mesh error at N = 16 and, in the extensible layouts, the shortening are ~1e-3)."""
    rod = make_rod()
    sc = layout_scene(layout, rod, **LOADS[load](1.05 * LAMBDA_C))
    above = solve_layout(layout, sc, min_step=1e-5)
    below = solve_layout(layout, sc, load_factor=0.95 / 1.05, min_step=1e-5)
    for s in (below, above):
        assert bool(s.converged)
        np.testing.assert_allclose(np.asarray(s.state.phi[:, 1:]), 0.0, atol=1e-12)  # straight
        if load == "field":  # a uniform field exerts no force: the rest state itself
            np.testing.assert_allclose(np.asarray(s.state.phi), np.asarray(rod.rest_phi), atol=1e-12)
    assert float(above.load_factor) == 1.0 and abs(float(below.load_factor) - 0.95 / 1.05) < 1e-15
    assert float(below.stability) > 0 > float(above.stability), (below.stability, above.stability)
    assert np.isnan(float(below.critical_factor))
    np.testing.assert_allclose(float(above.critical_factor) * 1.05 * LAMBDA_C, LAMBDA_C, rtol=3e-3)


@pytest.mark.parametrize("layout,load", _cases({("planar", "field")}))
def test_stable_branch_beyond_buckling(layout, load):
    """At 1.6·λ_c the straight rod is unstable; ``branch="stable"`` leaves it along the critical
    mode to a stable, strongly bent equilibrium in the soft (x–z) plane, and the Kirchhoff rod
    keeps its length."""
    sc = layout_scene(layout, make_rod(), **LOADS[load](1.6 * LAMBDA_C))
    bent = solve_layout(layout, sc, min_step=1e-5, branch="stable")
    assert bool(bent.converged) and bool(bent.switched), bent
    assert float(bent.load_factor) == 1.0
    assert float(bent.stability) > 0, bent.stability
    assert abs(float(bent.tip[2])) > 0.2 * L, bent.tip  # buckled
    assert float(jnp.max(jnp.abs(bent.state.phi[:, 1]))) < 1e-9 * L  # in the x–z plane
    if layout == "kirchhoff":
        assert abs(float(jb.deformed_length(bent.state)) - L) < 1e-8 * L


def _tip(layout, rod):
    """Tip of the rod (EI scaled by p[0]) under a follower end force and a transverse field
    (scaled by p[1]): both loads depend on the configuration."""

    def tip(p):
        sc = layout_scene(layout, rod.with_(K=rod.K * p[0]), F_follower=(0.0, 0.0, -1.0), B=(0.0, 0.0, 5.0 * p[1]))
        return solve_layout(layout, sc, tol=1e-12, stability=False, throw=False).tip

    return tip


@pytest.mark.slow
@pytest.mark.parametrize("layout", LAYOUTS)
def test_ift_derivatives_match_central_differences(layout):
    """Forward (jacfwd: one IFT tangent per parameter) and reverse (grad of the tip's z) derivative
    of the equilibrium's tip with respect to the bending stiffness and the field strength, against
    central differences; the planar derivatives equal the 3D ones (the same equilibria)."""
    rod = make_rod()
    tip = _tip(layout, rod)
    p0 = jnp.array([1.0, 1.0])
    assert bool(solve_layout(layout, layout_scene(layout, rod, F_follower=(0.0, 0.0, -1.0), B=(0.0, 0.0, 5.0)),
                             tol=1e-12, stability=False).converged)  # differentiated at a converged point
    J = np.asarray(jax.jacfwd(tip)(p0))
    g = np.asarray(jax.grad(lambda p: tip(p)[2])(p0))
    fd = central_differences(tip, p0, 1e-5)
    assert np.all(np.abs(fd[[0, 2]]) > 1e-3), fd  # both parameters move the tip in x and z
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-9 * np.max(np.abs(fd)))
    np.testing.assert_allclose(g, fd[2], rtol=1e-6)
    if layout == "planar":
        J3 = np.asarray(jax.jacfwd(_tip("cosserat", rod))(p0))
        np.testing.assert_allclose(J, J3, rtol=1e-9, atol=1e-12 * np.max(np.abs(J3)))


@pytest.mark.slow
@pytest.mark.parametrize("layout", LAYOUTS)
def test_arclength_reaches_the_load_control_equilibrium(layout):
    """The continuation options change nothing but the path: pseudo-arc-length continuation to
    half of a transverse tip load PL²/EI = 10 (it stops where the load crosses the requested level,
    then solves there) ends at the equilibrium that load control reaches (to 1e-9ℓ, the Kirchhoff rod to
    1e-8ℓ)."""
    sc = layout_scene(layout, make_rod(), F=(0.0, 0.0, -10.0))
    a = solve_layout(layout, sc, load_factor=0.5, continuation="arclength", stability=False)
    b = solve_layout(layout, sc, load_factor=0.5, stability=False)
    assert bool(a.converged) and bool(b.converged)
    assert float(a.load_factor) == float(b.load_factor) == 0.5
    np.testing.assert_allclose(np.asarray(a.tip), np.asarray(b.tip), atol=(1e-8 if layout == "kirchhoff" else 1e-9) * L)


def test_full_model_approaches_kirchhoff_like_one_over_EA():
    """The extensible Cosserat rod's equilibrium tends to the Kirchhoff rod's as EA and GA grow,
    the gap falling like 1/EA (tip load PL²/EI = 5)."""
    rod = make_rod()
    sk = solve_layout("kirchhoff", layout_scene("kirchhoff", rod, F=(0.0, 0.0, -5.0)))
    gaps = []
    for s in (1e1, 1e2):  # (larger s: the full model's own round-off floor ~1e-7 dominates)
        full = layout_scene("cosserat", rod.with_(C=rod.C * s), F=(0.0, 0.0, -5.0))
        gaps.append(float(jnp.max(jnp.abs(solve_layout("cosserat", full).state.phi - sk.state.phi))))
    assert gaps[1] < 1e-5 and 7 < gaps[0] / gaps[1] < 13, gaps
