"""Gradients through generalized-α rollouts (Newton solves differentiated by the implicit function
theorem), reverse and forward mode, for every family of design parameters, against central finite
differences (the implicit midpoint rule: ``test_midpoint_gradients.py``, a file of its own so that
the two compilations of ~2 minutes each run on different test workers).

The scene is the one of ``test_gradients.py`` (field control points, piecewise linear and spline;
a moving dipole source; magnetisation, EI, GJ, EA and rest-curvature profiles; drag and
Kelvin–Voigt damping; the initial velocity), rolled out 225 implicit steps. Its Kelvin–Voigt force
must stay differentiable in the strain rates, or Newton's Jacobian and the implicit-function
derivative miss the velocity dependence (a stop_gradient there once gave derivatives 0.4 % off
while Newton still converged). One compilation gives the value, the jvp (forward mode) and the
gradient (reverse mode, the transpose of the same linearisation); its value output gives the
difference quotients. The two integrators take the two rematerialising checkpoint modes
(generalized-α √-blocks here, the midpoint rule every step), whose recomputed steps keep their
Newton solutions and redo only the linearisation at them."""

import pytest

import jaxbeam as jb
from helpers import DESIGN_P0, check_design_derivatives, design_loss, forward_and_reverse

STEPS, DT = 225, 2e-5  # as for the explicit integrator (the dipole pulls the rod in within ~0.04 s)
T1 = STEPS * DT
FAMILIES = list(DESIGN_P0) + ["initial_velocity"]


@pytest.fixture(scope="module")
def derivs():
    integ = jb.GeneralizedAlpha(DT, rho_inf=0.8, jacobian=jb.newton.LaggedJacobian())
    return forward_and_reverse(lambda p, v: design_loss(p, v, integ, T1, checkpoint=jb.checkpointing.RecursiveCheckpoint()))


@pytest.mark.slow
@pytest.mark.parametrize("family", FAMILIES)
def test_genalpha_rollout_gradient_matches_fd(derivs, family):
    """Reverse and forward derivative along a random direction in one family vs a fourth-order
    central difference (relative error ≤ 1e-6)."""
    check_design_derivatives(derivs, family, "genalpha" + family)
