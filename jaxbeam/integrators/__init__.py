"""Time integrators behind one interface (:class:`AbstractIntegrator`)."""

from .base import AbstractIntegrator as AbstractIntegrator, StepStats as StepStats
from .explicit import ExplicitLGVI as ExplicitLGVI, solve_cayley as solve_cayley
from .genalpha import GeneralizedAlpha as GeneralizedAlpha, genalpha_parameters as genalpha_parameters
from .midpoint import ImplicitMidpoint as ImplicitMidpoint
from .diffrax_route import DiffraxSolution as DiffraxSolution, simulate_diffrax as simulate_diffrax
