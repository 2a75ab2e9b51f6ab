"""Gradients through implicit-midpoint rollouts against central finite differences, reverse and
forward mode, for every family of design parameters: the checks of ``test_implicit_gradients.py``
(same scene, steps and tolerance) for the variational midpoint rule, with every step's input stored
(``checkpoint=StepCheckpoint()``) and each step rematerialised at its converged Newton solution."""

import pytest

import jaxbeam as jb
from helpers import check_design_derivatives, design_loss, forward_and_reverse
from test_implicit_gradients import DT, FAMILIES, T1


@pytest.fixture(scope="module")
def derivs():
    integ = jb.ImplicitMidpoint(DT, rtol=1e-13, atol=1e-15)
    return forward_and_reverse(lambda p, v: design_loss(p, v, integ, T1, checkpoint=jb.checkpointing.StepCheckpoint()))


@pytest.mark.slow
@pytest.mark.parametrize("family", FAMILIES)
def test_midpoint_rollout_gradient_matches_fd(derivs, family):
    """Reverse and forward derivative along a random direction in one family vs a fourth-order
    central difference (relative error ≤ 1e-6)."""
    check_design_derivatives(derivs, family, "midpoint" + family)
