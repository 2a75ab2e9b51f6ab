"""jaxbeam: differentiable geometrically exact 3D beams (Simo–Reissner / Cosserat rods) in JAX.

The package imports lazily (PEP 562): ``import jaxbeam`` loads no submodule and does not import
JAX, so the command line answers ``jaxbeam --help`` at once. ``jaxbeam.X`` and
``from jaxbeam import X`` import the submodule that defines ``X`` on first use (:data:`_EXPORTS`
maps each public name to it); submodules (``jaxbeam.geometry.lie``, ``jaxbeam.io.scenefile`` ...) are
reachable as attributes the same way. To export a new name, add one entry to :data:`_EXPORTS`.

Nothing here has to run before JAX starts: the XLA compiler options of :mod:`jaxbeam.runtime.xla_options`
are passed to each compilation (decided at the first one), not set through ``XLA_FLAGS``.
"""

import importlib
import sys
import types

from . import _aliases

__version__ = "0.1.0"

#: public name -> submodule (relative to the package) that defines it. A name mapped to a
#: submodule of the same last name (``"lie": "geometry.lie"``) that has no attribute of that name
#: is the submodule, exported as a namespace (``jaxbeam.lie``).
_EXPORTS = {
    # submodules exported as namespaces
    "lie": "geometry.lie",
    "constraints": "model.constraints",
    "sharding": "sharding",
    "xla_options": "runtime.xla_options",
    # boundary conditions and loads
    "AbstractBoundary": "environment.boundary",
    "AbstractLoad": "environment.loads",
    "Clamped": "environment.boundary",
    "DistributedForce": "environment.loads",
    "DistributedTorque": "environment.loads",
    "EndForce": "environment.loads",
    "EndMoment": "environment.loads",
    "Free": "environment.boundary",
    "KeyframeMotion": "environment.boundary",
    "Pinned": "environment.boundary",
    # diagnostics
    "Energies": "model.diagnostics",
    "angular_momentum": "model.diagnostics",
    "deformed_length": "model.diagnostics",
    "energies": "model.diagnostics",
    "field_power": "model.diagnostics",
    "linear_momentum": "model.diagnostics",
    "load_power": "model.diagnostics",
    "momentum_scales": "model.diagnostics",
    # energies and forces
    "applied_forces": "model.energy",
    "dissipative_forces": "model.dissipation",
    "elastic_energy": "model.energy",
    "elastic_forces": "model.energy",
    "internal_forces": "model.energy",
    "kinetic_energy": "model.energy",
    "load_forces": "model.energy",
    "magnetic_forces": "model.energy",
    "potential_energy": "model.energy",
    "pullback_forces": "model.energy",
    # strain map
    "StrainGeometry": "geometry.strain_map",
    "strain_geometry": "geometry.strain_map",
    "strain_pullback": "geometry.strain_map",
    "strain_pullback_tangent": "geometry.strain_map",
    "strain_pushforward": "geometry.strain_map",
    # fields
    "AbstractField": "environment.fields",
    "DipoleSource": "environment.fields",
    "FunctionField": "environment.fields",
    "GradientField": "environment.fields",
    "PiecewiseLinearField": "environment.fields",
    "SplineField": "environment.fields",
    "SumField": "environment.fields",
    "UniformField": "environment.fields",
    # integrators
    "AbstractIntegrator": "integrators",
    "ExplicitLGVI": "integrators",
    "StepStats": "integrators",
    "GeneralizedAlpha": "integrators",
    "ImplicitMidpoint": "integrators",
    "DiffraxSolution": "integrators",
    "simulate_diffrax": "integrators",
    # rods
    "CircularSection": "model.rod",
    "Material": "model.rod",
    "RectangularSection": "model.rod",
    "Rod": "model.rod",
    "TubeSection": "model.rod",
    "arc_centreline": "model.rod",
    "element_strains": "model.rod",
    "seed_tensor": "model.rod",
    "standard_tensor": "model.rod",
    "Inextensible": "model.constraints",
    # scenes and rollouts
    "Drag": "model.scene",
    "KelvinVoigt": "model.scene",
    "RodState": "model.scene",
    "Scene": "model.scene",
    "SimulationError": "integrators.outcome",
    "Solution": "integrators.outcome",
    "simulate": "simulate",
    "StabilityEstimate": "integrators.stability",
    "explicit_stability_limit": "integrators.stability",
    "highest_frequency": "integrators.stability",
    # benchmark cases
    "case_scene": "io.cases",
    "cases_dir": "io.cases",
    "load_case": "io.cases",
    # statics
    "Modes": "statics",
    "StaticPath": "statics",
    "StaticResult": "statics",
    "arclength_path": "statics",
    "StaticSolveError": "statics",
    "natural_modes": "statics",
    "solve_static": "statics",
    "static_sweep": "statics",
    "tangent_stiffness": "statics",
    # scene files and results files
    "SceneFileError": "io.scenefile",
    "SceneSpec": "io.scenefile",
    "load_scene": "io.scenefile",
    "save_scene": "io.scenefile",
    "load_results": "io.results",
    "run_to_file": "io.results",
    "static_results": "io.results",
    "write_results": "io.results",
    # batches over devices
    "batch_simulate": "sharding",
    "batch_static": "sharding",
    "batch_value_and_grad": "sharding",
    "init_distributed": "sharding",
    "sharded_map": "sharding",
    "sharded_vmap": "sharding",
    # planar model
    "PlanarLGVI": "integrators.planar",
    "check_planar": "integrators.planar",
    # compiler options and the persistent compilation cache
    "compiler_options": "runtime.xla_options",
    "filter_jit": "runtime.xla_options",
    "jit": "runtime.xla_options",
    "enable_compilation_cache": "runtime.compilation_cache",
    "disable_compilation_cache": "runtime.compilation_cache",
    "clear_compilation_cache": "runtime.compilation_cache",
    "compilation_cache_dir": "runtime.compilation_cache",
    # strategies: what reverse mode stores, Jacobian reuse, outcomes
    "AbstractCheckpoint": "checkpointing",
    "NoCheckpoint": "checkpointing",
    "RecursiveCheckpoint": "checkpointing",
    "StepCheckpoint": "checkpointing",
    "AbstractJacobianReuse": "solvers.newton",
    "FreshJacobian": "solvers.newton",
    "LaggedJacobian": "solvers.newton",
    "Backtracking": "solvers.newton",
    "NaturalMonotonicity": "solvers.newton",
    "NoLineSearch": "solvers.newton",
    "RESULTS": "integrators.outcome",
    "grid_step": "simulate",
    # precision
    "RoundoffWarning": "runtime.precision",
    "roundoff_estimate": "runtime.precision",
    # obstacles (signed distances)
    "AbstractObstacle": "environment.obstacles",
    "HalfSpace": "environment.obstacles",
    "Sphere": "environment.obstacles",
    "Capsule": "environment.obstacles",
    "Cylinder": "environment.obstacles",
    "Tube": "environment.obstacles",
    "TorusSection": "environment.obstacles",
    "VesselTree": "environment.obstacles",
    "Union": "environment.obstacles",
    "Intersection": "environment.obstacles",
    "Complement": "environment.obstacles",
    "Moving": "environment.obstacles",
    "MeshObstacle": "environment.mesh_sdf",
    "smooth_min": "environment.obstacles",
    "smooth_max": "environment.obstacles",
    # contact, friction, fluid
    "Contact": "environment.contact",
    "Friction": "environment.contact",
    "contact_energy": "environment.contact",
    "contact_forces": "environment.contact",
    "friction_forces": "environment.contact",
    "contact_gaps": "environment.contact",
    "check_penetration": "environment.contact",
    "feeder_reaction": "model.diagnostics",
    "Fluid": "environment.fluid",
    "fluid_drag_forces": "environment.fluid",
    "buoyancy_energy": "environment.fluid",
    "buoyancy_forces": "environment.fluid",
    "slender_body_coefficients": "environment.fluid",
    "BLOOD_DENSITY": "environment.fluid",
    "BLOOD_VISCOSITY": "environment.fluid",
    # field sources: coils, permanent magnets, poses
    "AbstractCoil": "environment.coils",
    "LoopCoil": "environment.coils",
    "LoopPack": "environment.coils",
    "SheetSolenoid": "environment.coils",
    "DipoleCoil": "environment.coils",
    "AbstractCurrents": "environment.coils",
    "ConstantCurrents": "environment.coils",
    "KeyframeCurrents": "environment.coils",
    "FunctionCurrents": "environment.coils",
    "CoilSystem": "environment.coils",
    "helmholtz_pair": "environment.coils",
    "maxwell_pair": "environment.coils",
    "dipole_field": "environment.coils",
    "eight_coil_geometry": "environment.coils",
    "AbstractMagnet": "environment.magnets",
    "SphereMagnet": "environment.magnets",
    "CylinderMagnet": "environment.magnets",
    "CuboidMagnet": "environment.magnets",
    "dipole_force_torque": "environment.magnets",
    "cuboid_field": "environment.magnets",
    "AbstractPose": "geometry.poses",
    "FixedPose": "geometry.poses",
    "KeyframePose": "geometry.poses",
    "FunctionPose": "geometry.poses",
    "RotatingPose": "geometry.poses",
    # devices and physical bounds
    "RingMagnet": "model.devices",
    "Segment": "model.devices",
    "add_magnets": "model.devices",
    "graded_rod": "model.devices",
    "device_from_case": "model.devices",
    "magnet_coverage": "model.devices",
    "REMANENCE": "environment.bounds",
    "CurrentLimits": "environment.bounds",
    "bounded_magnetisation": "environment.bounds",
    "field_magnitude": "environment.bounds",
    "check_field_magnitude": "environment.bounds",
    "units": "io.units",
    "block_inertia": "solvers.blocktri",
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def _resolve(name):
    module = importlib.import_module(f"{__name__}.{_EXPORTS[name]}")
    if name == _EXPORTS[name].rpartition(".")[2] and not hasattr(module, name):
        return module  # a submodule exported as a namespace
    return getattr(module, name)


def __getattr__(name):
    if name in _EXPORTS:
        value = _resolve(name)
    elif not name.startswith("__"):
        try:  # any other submodule, as the eager package made them reachable (jaxbeam.io.scenefile)
            value = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as e:
            if e.name != f"{__name__}.{name}":
                raise
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))


class _Package(types.ModuleType):
    """The package's module type: importing a submodule binds it as an attribute of its package
    (``jaxbeam.simulate`` := the module), which would hide an exported name of the same spelling
    (the function :func:`jaxbeam.simulate`). Such a binding is dropped, so the name stays the
    exported object; ``sys.modules`` and ``from jaxbeam.simulate import ...`` are unaffected."""

    def __setattr__(self, name, value):
        if (isinstance(value, types.ModuleType) and value.__name__ == f"{__name__}.{name}"
                and name in _EXPORTS and hasattr(value, name)):
            return  # the name resolves (and is cached) from the submodule on access
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
_aliases.install(__name__, {k: v for k, v in _EXPORTS.items() if k == v.rpartition(".")[2]})
