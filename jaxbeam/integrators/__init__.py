"""Time integrators behind one interface (:class:`AbstractIntegrator`)."""

from .base import AbstractIntegrator as AbstractIntegrator
from .base import StepStats as StepStats
from .diffrax_route import DiffraxSolution as DiffraxSolution
from .diffrax_route import simulate_diffrax as simulate_diffrax
from .explicit import ExplicitLGVI as ExplicitLGVI
from .explicit import solve_cayley as solve_cayley
from .genalpha import GeneralizedAlpha as GeneralizedAlpha
from .genalpha import genalpha_parameters as genalpha_parameters
from .midpoint import ImplicitMidpoint as ImplicitMidpoint
