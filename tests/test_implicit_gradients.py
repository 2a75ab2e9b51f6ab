"""Gradients through rollouts of the implicit integrators (Newton solves differentiated by the
implicit function theorem), reverse and forward mode, for every family of design parameters,
against central finite differences.

The scene is the one of ``test_gradients.py`` (field control points, piecewise linear and spline;
a moving dipole source; magnetisation, EI, GJ, EA and rest-curvature profiles; drag and
Kelvin–Voigt damping; the initial velocity), rolled out 225 implicit steps. Its Kelvin–Voigt force
must stay differentiable in the strain rates, or Newton's Jacobian and the implicit-function
derivative miss the velocity dependence (a stop_gradient there once gave derivatives 0.4 % off
while Newton still converged). One compilation per integrator gives the value, the jvp (forward
mode) and the gradient (reverse mode, the transpose of the same linearisation); its value output
gives the difference quotients. The two integrators take the two rematerialising checkpoint modes
(generalized-α √-blocks, the midpoint rule every step), whose recomputed steps keep their Newton
solutions and redo only the linearisation at them."""

import zlib

import jax
import jax.numpy as jnp
import pytest

import jaxbeam as jb
from helpers import DESIGN_P0 as P0, DESIGN_V0 as V0, design_direction, design_loss, fd_directional, forward_and_reverse

STEPS, DT = 225, 2e-5  # as for the explicit integrator (the dipole pulls the rod in within ~0.04 s)
T1 = STEPS * DT
FAMILIES = list(P0) + ["initial_velocity"]


@pytest.fixture(scope="module", params=["genalpha", "midpoint"])
def derivs(request):
    kind = request.param
    integ = (jb.GeneralizedAlpha(DT, rho_inf=0.8, jacobian="lagged") if kind == "genalpha"
             else jb.ImplicitMidpoint(DT, rtol=1e-13, atol=1e-15))
    checkpoint = True if kind == "genalpha" else "steps"
    return kind, forward_and_reverse(lambda p, v: design_loss(p, v, integ, T1, checkpoint=checkpoint))


@pytest.mark.parametrize("family", FAMILIES)
def test_implicit_rollout_gradient_matches_fd(derivs, family):
    """Reverse (gradient · direction) and forward (jvp) derivative along a random direction in one
    family vs a fourth-order central difference (relative error ≤ 1e-6)."""
    kind, both = derivs
    dp, dv = design_direction(family, jax.random.PRNGKey(zlib.crc32((kind + family).encode())))
    _, fwd, (gp, gv) = both(P0, V0, dp, dv)
    rev = float(sum(jnp.vdot(gp[k], dp[k]) for k in P0) + jnp.vdot(gv, dv))
    fd = fd_directional(lambda p, v: both(p, v, dp, dv)[0], P0, V0, dp, dv)
    assert abs(fd) > 1e-8, fd
    assert abs(rev - fd) <= 1e-6 * abs(fd), (kind, family, rev, fd)
    assert abs(float(fwd) - fd) <= 1e-6 * abs(fd), (kind, family, float(fwd), fd)
