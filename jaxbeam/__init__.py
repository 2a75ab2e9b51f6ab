"""jaxbeam: differentiable geometrically exact 3D beams (Simo–Reissner / Cosserat rods) in JAX.

The package imports lazily (PEP 562): ``import jaxbeam`` loads no submodule and does not import
JAX, so the command line answers ``jaxbeam --help`` at once. ``jaxbeam.X`` and
``from jaxbeam import X`` import the submodule that defines ``X`` on first use (:data:`_EXPORTS`
maps each public name to it); submodules (``jaxbeam.lie``, ``jaxbeam.scenefile`` ...) are
reachable as attributes the same way. To export a new name, add one entry to :data:`_EXPORTS`.

Nothing here has to run before JAX starts: the XLA compiler options of :mod:`jaxbeam.xla_options`
are passed to each compilation (decided at the first one), not set through ``XLA_FLAGS``.
"""

import importlib
import sys
import types

__version__ = "0.1.0"

#: public name -> submodule (relative to the package) that defines it. A name mapped to itself
#: (``"lie": "lie"``) where the submodule has no attribute of that name is the submodule.
_EXPORTS = {
    # submodules exported as namespaces
    "lie": "lie",
    "constraints": "constraints",
    "sharding": "sharding",
    "xla_options": "xla_options",
    # boundary conditions and loads
    "AbstractBoundary": "boundary",
    "AbstractLoad": "loads",
    "Clamped": "boundary",
    "DistributedForce": "loads",
    "DistributedTorque": "loads",
    "EndForce": "loads",
    "EndMoment": "loads",
    "Free": "boundary",
    "KeyframeMotion": "boundary",
    "Pinned": "boundary",
    # diagnostics
    "Energies": "diagnostics",
    "angular_momentum": "diagnostics",
    "deformed_length": "diagnostics",
    "energies": "diagnostics",
    "field_power": "diagnostics",
    "linear_momentum": "diagnostics",
    "load_power": "diagnostics",
    "momentum_scales": "diagnostics",
    # energies and forces
    "applied_forces": "energy",
    "dissipative_forces": "energy",
    "elastic_energy": "energy",
    "elastic_forces": "energy",
    "internal_forces": "energy",
    "kinetic_energy": "energy",
    "load_forces": "energy",
    "magnetic_forces": "energy",
    "potential_energy": "energy",
    "pullback_forces": "energy",
    # strain map
    "StrainGeometry": "strain_map",
    "strain_geometry": "strain_map",
    "strain_pullback": "strain_map",
    "strain_pullback_tangent": "strain_map",
    "strain_pushforward": "strain_map",
    # fields
    "AbstractField": "fields",
    "DipoleSource": "fields",
    "FunctionField": "fields",
    "GradientField": "fields",
    "PiecewiseLinearField": "fields",
    "SplineField": "fields",
    "SumField": "fields",
    "UniformField": "fields",
    # integrators
    "AbstractIntegrator": "integrators",
    "ExplicitLGVI": "integrators",
    "StepStats": "integrators",
    "GeneralizedAlpha": "integrators",
    "ImplicitMidpoint": "integrators",
    "DiffraxSolution": "integrators",
    "simulate_diffrax": "integrators",
    # rods
    "CircularSection": "rod",
    "Material": "rod",
    "RectangularSection": "rod",
    "Rod": "rod",
    "TubeSection": "rod",
    "arc_centreline": "rod",
    "element_strains": "rod",
    "seed_tensor": "rod",
    "standard_tensor": "rod",
    "Inextensible": "constraints",
    # scenes and rollouts
    "Drag": "scene",
    "KelvinVoigt": "scene",
    "RodState": "scene",
    "Scene": "scene",
    "SimulationError": "simulate",
    "Solution": "simulate",
    "simulate": "simulate",
    "StabilityEstimate": "stability",
    "explicit_stability_limit": "stability",
    "highest_frequency": "stability",
    # benchmark cases
    "case_scene": "cases",
    "cases_dir": "cases",
    "load_case": "cases",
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
    "SceneFileError": "scenefile",
    "SceneSpec": "scenefile",
    "load_scene": "scenefile",
    "save_scene": "scenefile",
    "load_results": "results",
    "run_to_file": "results",
    "static_results": "results",
    "write_results": "results",
    # batches over devices
    "batch_simulate": "sharding",
    "batch_static": "sharding",
    "batch_value_and_grad": "sharding",
    "init_distributed": "sharding",
    "sharded_map": "sharding",
    "sharded_vmap": "sharding",
    # planar model
    "PlanarLGVI": "planar",
    "check_planar": "planar",
    # compiler options and the persistent compilation cache
    "compiler_options": "xla_options",
    "filter_jit": "xla_options",
    "jit": "xla_options",
    "enable_compilation_cache": "compilation_cache",
    "disable_compilation_cache": "compilation_cache",
    "clear_compilation_cache": "compilation_cache",
    "compilation_cache_dir": "compilation_cache",
    # strategies: what reverse mode stores, Jacobian reuse, outcomes
    "AbstractCheckpoint": "checkpointing",
    "NoCheckpoint": "checkpointing",
    "RecursiveCheckpoint": "checkpointing",
    "StepCheckpoint": "checkpointing",
    "AbstractJacobianReuse": "newton",
    "FreshJacobian": "newton",
    "LaggedJacobian": "newton",
    "Backtracking": "newton",
    "NaturalMonotonicity": "newton",
    "NoLineSearch": "newton",
    "RESULTS": "outcome",
    "grid_step": "simulate",
    # precision
    "RoundoffWarning": "precision",
    "roundoff_estimate": "precision",
    # obstacles (signed distances)
    "AbstractObstacle": "obstacles",
    "HalfSpace": "obstacles",
    "Sphere": "obstacles",
    "Capsule": "obstacles",
    "Cylinder": "obstacles",
    "Tube": "obstacles",
    "TorusSection": "obstacles",
    "VesselTree": "obstacles",
    "Union": "obstacles",
    "Intersection": "obstacles",
    "Complement": "obstacles",
    "Moving": "obstacles",
    "MeshObstacle": "mesh_sdf",
    "smooth_min": "obstacles",
    "smooth_max": "obstacles",
    # contact, friction, fluid
    "Contact": "contact",
    "Friction": "contact",
    "contact_energy": "contact",
    "contact_forces": "contact",
    "friction_forces": "contact",
    "contact_gaps": "contact",
    "check_penetration": "contact",
    "feeder_reaction": "diagnostics",
    "Fluid": "fluid",
    "fluid_drag_forces": "fluid",
    "buoyancy_energy": "fluid",
    "buoyancy_forces": "fluid",
    "slender_body_coefficients": "fluid",
    "BLOOD_DENSITY": "fluid",
    "BLOOD_VISCOSITY": "fluid",
    # field sources: coils, permanent magnets, poses
    "AbstractCoil": "coils",
    "LoopCoil": "coils",
    "LoopPack": "coils",
    "SheetSolenoid": "coils",
    "DipoleCoil": "coils",
    "AbstractCurrents": "coils",
    "ConstantCurrents": "coils",
    "KeyframeCurrents": "coils",
    "FunctionCurrents": "coils",
    "CoilSystem": "coils",
    "helmholtz_pair": "coils",
    "maxwell_pair": "coils",
    "dipole_field": "coils",
    "eight_coil_geometry": "coils",
    "AbstractMagnet": "magnets",
    "SphereMagnet": "magnets",
    "CylinderMagnet": "magnets",
    "CuboidMagnet": "magnets",
    "dipole_force_torque": "magnets",
    "cuboid_field": "magnets",
    "AbstractPose": "poses",
    "FixedPose": "poses",
    "KeyframePose": "poses",
    "FunctionPose": "poses",
    "RotatingPose": "poses",
    # devices and physical bounds
    "RingMagnet": "devices",
    "Segment": "devices",
    "add_magnets": "devices",
    "graded_rod": "devices",
    "device_from_case": "devices",
    "magnet_coverage": "devices",
    "REMANENCE": "bounds",
    "CurrentLimits": "bounds",
    "bounded_magnetisation": "bounds",
    "field_magnitude": "bounds",
    "check_field_magnitude": "bounds",
    "units": "units",
    "block_inertia": "blocktri",
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def _resolve(name):
    module = importlib.import_module(f"{__name__}.{_EXPORTS[name]}")
    if name == _EXPORTS[name] and not hasattr(module, name):
        return module  # a submodule exported as a namespace
    return getattr(module, name)


def __getattr__(name):
    if name in _EXPORTS:
        value = _resolve(name)
    elif not name.startswith("__"):
        try:  # any other submodule, as the eager package made them reachable (jaxbeam.scenefile)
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
