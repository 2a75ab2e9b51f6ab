"""Time integrators behind one interface (:class:`AbstractIntegrator`)."""

from .base import AbstractIntegrator as AbstractIntegrator, StepStats as StepStats
from .explicit import ExplicitLGVI as ExplicitLGVI, solve_cayley as solve_cayley
