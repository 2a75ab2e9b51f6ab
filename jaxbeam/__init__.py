"""jaxbeam: differentiable geometrically exact 3D beams (Simo–Reissner / Cosserat rods) in JAX."""

from . import lie as lie
from .boundary import (
    AbstractBoundary as AbstractBoundary,
    AbstractLoad as AbstractLoad,
    Clamped as Clamped,
    DistributedForce as DistributedForce,
    DistributedTorque as DistributedTorque,
    EndForce as EndForce,
    EndMoment as EndMoment,
    Free as Free,
    KeyframeMotion as KeyframeMotion,
    Pinned as Pinned,
)
from .diagnostics import (
    Energies as Energies,
    angular_momentum as angular_momentum,
    deformed_length as deformed_length,
    energies as energies,
    field_power as field_power,
    linear_momentum as linear_momentum,
    load_power as load_power,
    momentum_scales as momentum_scales,
)
from .energy import (
    applied_forces as applied_forces,
    dissipative_forces as dissipative_forces,
    elastic_energy as elastic_energy,
    elastic_forces as elastic_forces,
    internal_forces as internal_forces,
    kinetic_energy as kinetic_energy,
    load_forces as load_forces,
    magnetic_forces as magnetic_forces,
    potential_energy as potential_energy,
    pullback_forces as pullback_forces,
)
from .strain_map import (
    StrainGeometry as StrainGeometry,
    strain_geometry as strain_geometry,
    strain_pullback as strain_pullback,
    strain_pullback_tangent as strain_pullback_tangent,
    strain_pushforward as strain_pushforward,
)
from .fields import (
    AbstractField as AbstractField,
    DipoleSource as DipoleSource,
    FunctionField as FunctionField,
    GradientField as GradientField,
    PiecewiseLinearField as PiecewiseLinearField,
    SplineField as SplineField,
    SumField as SumField,
    UniformField as UniformField,
)
from .integrators import AbstractIntegrator as AbstractIntegrator, ExplicitLGVI as ExplicitLGVI, StepStats as StepStats
from .integrators import GeneralizedAlpha as GeneralizedAlpha, ImplicitMidpoint as ImplicitMidpoint
from .integrators import DiffraxSolution as DiffraxSolution, simulate_diffrax as simulate_diffrax
from .rod import (
    CircularSection as CircularSection,
    Material as Material,
    RectangularSection as RectangularSection,
    Rod as Rod,
    TubeSection as TubeSection,
    arc_centreline as arc_centreline,
    element_strains as element_strains,
    seed_tensor as seed_tensor,
    standard_tensor as standard_tensor,
)
from . import constraints as constraints
from .constraints import Inextensible as Inextensible
from .scene import Drag as Drag, KelvinVoigt as KelvinVoigt, RodState as RodState, Scene as Scene
from .simulate import SimulationError as SimulationError, Solution as Solution, simulate as simulate
from .stability import (
    StabilityEstimate as StabilityEstimate,
    explicit_stability_limit as explicit_stability_limit,
    highest_frequency as highest_frequency,
)

from .cases import case_scene as case_scene, cases_dir as cases_dir, load_case as load_case
from .statics import (
    Modes as Modes,
    StaticPath as StaticPath,
    StaticResult as StaticResult,
    arclength_path as arclength_path,
    StaticSolveError as StaticSolveError,
    natural_modes as natural_modes,
    solve_static as solve_static,
    static_sweep as static_sweep,
    tangent_stiffness as tangent_stiffness,
)
from .scenefile import SceneFileError as SceneFileError, SceneSpec as SceneSpec, load_scene as load_scene, save_scene as save_scene
from .results import load_results as load_results, run_to_file as run_to_file
from . import sharding as sharding
from .sharding import (
    batch_simulate as batch_simulate,
    batch_static as batch_static,
    batch_value_and_grad as batch_value_and_grad,
    init_distributed as init_distributed,
    sharded_map as sharded_map,
    sharded_vmap as sharded_vmap,
)
from .planar import PlanarLGVI as PlanarLGVI, check_planar as check_planar
from . import xla_options as xla_options
from .xla_options import compiler_options as compiler_options, filter_jit as filter_jit, jit as jit

__version__ = "0.1.0"
