"""Field-and-gradient evaluation cost per source type, and the field's share of the force cost.

    python benchmarks/fields.py [--quick] [--json PATH]

For each source (uniform field, one loop coil, an eight-loop-coil system, an eight-coil dipole
model, a cylinder, a cuboid and a sphere magnet) the field and its spatial Jacobian (what the
gradient force and a Newton Jacobian need) are evaluated at ``n_points`` points for ``batch``
independent point sets (vmapped), compiled once (``compile_s``) and timed as the best of a few
runs (``wall_s``). Records ``source, n_points, batch, wall_s, compile_s`` go to
``benchmarks/results/fields.json``. A second table gives, for the C1 catheter in the eight-coil
system, the time of the magnetic forces against all applied forces (elastic + gravity +
magnetic) of one step (``case = "force_share"``, with ``share``), and the share of a whole
rollout step (generalized-α and explicit) spent in the eight-coil field against the same scene in
a uniform field (``case = "step_share"``, :func:`step_share`).
"""

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("JAXBEAM_NO_COMPILATION_CACHE", "1")  # compile_s: a fresh compilation, not a disk read

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import compile_and_time  # noqa: E402

import jaxbeam as jb  # noqa: E402
from jaxbeam.environment import coils, magnets  # noqa: E402
from jaxbeam.model import devices  # noqa: E402
from jaxbeam.model.energy import applied_forces, magnetic_forces  # noqa: E402


def octo_coils(kind="loop"):
    """The eight coils of :func:`jaxbeam.environment.coils.eight_coil_geometry` (0.12 m from the centre):
    loops of radius 4 cm and 300 turns, or one point dipole each."""
    centres, axes = coils.eight_coil_geometry(0.12)
    if kind == "loop":
        return [coils.LoopCoil(0.04, centre=c, axis=a, turns=300) for c, a in zip(centres, axes)]
    return [coils.DipoleCoil(c[None], a[None] * 0.5) for c, a in zip(centres, axes)]


def sources():
    return {
        "uniform": jb.UniformField(jnp.array([0.0, 0.01, 0.02])),
        "loop": coils.LoopCoil(0.04, centre=(0.0, 0.0, -0.1), turns=300, current=5.0),
        "coil_system_8_loops": coils.CoilSystem(octo_coils("loop"), jnp.linspace(-5.0, 5.0, 8)),
        "coil_system_8_dipoles": coils.CoilSystem(octo_coils("dipole"), jnp.linspace(-5.0, 5.0, 8)),
        "cylinder_magnet": magnets.CylinderMagnet(0.02, 0.04, 1.3, position=(0.0, 0.0, -0.1)),
        "cuboid_magnet": magnets.CuboidMagnet((0.04, 0.03, 0.02), (0.0, 0.3, 1.2), position=(0.0, 0.0, -0.1)),
        "sphere_magnet": magnets.SphereMagnet(0.02, 1.3, position=(0.0, 0.0, -0.1)),
    }


def field_and_jacobian(field):
    def per_point(x):
        return field(x, 0.0), jax.jacfwd(lambda y: field(y, 0.0))(x)

    return jax.vmap(jax.vmap(per_point))


def step_share(quick):
    """Share of a rollout step spent in the field: the C1-like catheter of the example
    ``design_coil_currents`` (tip at the centre of the eight loop coils, currents on) rolled out
    10 steps from rest by generalized-α (dt = 10 ms; Newton with the coloured-JVP Jacobian: the
    field and its derivatives are evaluated at every iteration) and by the explicit LGVI
    (at its stability limit, one force evaluation per step), against the same scene with the coils replaced
    by the uniform field they make at the tip. Per Newton iteration for generalized-α (the two
    runs may iterate differently); ``share = 1 − t_uniform/t_coils``."""
    from _timing import time_interleaved

    from jaxbeam.integrators.stability import explicit_stability_limit

    recs = []
    for n_tip in (10,) if quick else (10, 40):
        rod = devices.graded_rod([
            devices.Segment(0.10, 10, jb.TubeSection(0.000665, 0.0004), jb.Material(E=1.7e8, nu=0.45, rho=1100.0)),
            devices.Segment(0.034, n_tip, jb.TubeSection(0.000665, 0.0004), jb.Material(E=2.1e7, nu=0.45, rho=1100.0))],
            [devices.RingMagnet(0.10, 0.004, 0.00133, 0.00086, 1.45), devices.RingMagnet(0.13, 0.004, 0.00133, 0.00086, 1.45)],
            origin=(-0.134, 0.0, 0.0))
        cs = [coils.LoopCoil(0.04, centre=c, axis=a, turns=500) for c, a in zip(*coils.eight_coil_geometry(0.12))]
        field = coils.CoilSystem(cs, jnp.array([3.0, -2.0, 1.0, 4.0, -1.0, 2.0, -3.0, 0.5]))
        uniform = jb.UniformField(field(rod.rest_phi[-1], 0.0))
        g = jnp.array([0.0, 0.0, -9.81])
        scenes = {name: jb.Scene(rod, gravity=g, field=f, drag=jb.Drag(c=0.01)) for name, f in
                  (("coils", field), ("uniform", uniform))}
        dt_explicit = 0.5 * float(explicit_stability_limit(scenes["coils"]).dt_max)
        for integ_name, integ in (("generalized_alpha", jb.GeneralizedAlpha(dt=0.01)),
                                  ("explicit_lgvi", jb.ExplicitLGVI(dt=dt_explicit))):
            def run(scene):
                def f(_):
                    sol = jb.simulate(scene, integ, t1=10 * integ.dt, save_every=1, throw=False,
                                      checkpoint=jb.NoCheckpoint())
                    return sol.states.phi[-1], jnp.sum(sol.iterations)
                return f

            (cc, wc, oc), (cu, wu, ou) = time_interleaved([run(scenes["coils"]), run(scenes["uniform"])],
                                                         jnp.zeros(()), repeat=5)
            it_c, it_u = (int(o(jnp.zeros(()))[1]) for o in (oc, ou))
            share = 1.0 - wu / wc
            if integ_name == "generalized_alpha" and it_c > 0 and it_u > 0:
                share = 1.0 - (wu / it_u) / (wc / it_c)  # per Newton iteration
            recs.append(dict(case="step_share", source="coil_system_8_loops", integrator=integ_name,
                             n_points=rod.n_nodes, batch=1, steps=10, dt=integ.dt, wall_s=wc / 10, compile_s=cc,
                             uniform_wall_s=wu / 10, uniform_compile_s=cu, newton_iterations=it_c,
                             uniform_newton_iterations=it_u, share=share))
            print(f"step share {integ_name} N={rod.n_elements}: coils {wc / 10 * 1e3:.3f} ms/step "
                  f"({it_c} iterations), uniform {wu / 10 * 1e3:.3f} ms/step ({it_u}): field "
                  f"{100 * share:.0f} % of the step", flush=True)
    return recs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer sizes (a minute or two)")
    ap.add_argument("--json", default=str(Path(__file__).parent / "results" / "fields.json"))
    args = ap.parse_args(argv)
    ns = (20, 100) if args.quick else (20, 100, 1000)
    batches = (1, 32) if args.quick else (1, 32, 1024)
    rng = np.random.default_rng(0)
    recs = []
    for name, f in sources().items():
        fn = field_and_jacobian(f)
        for n in ns:
            for b in batches:
                if n * b > 200_000:
                    continue
                pts = jnp.asarray(rng.normal(size=(b, n, 3)) * 0.02)
                c, w, _, _ = compile_and_time(fn, pts, repeat=3)
                recs.append(dict(source=name, n_points=n, batch=b, wall_s=w, compile_s=c))
                print(f"{name:24s} n={n:5d} batch={b:5d}  run {w * 1e3:9.3f} ms  compile {c:6.2f} s", flush=True)
    # field share of the applied forces of one step: a C1-like catheter (10 cm of shaft, the soft
    # tip with its two magnets) in the eight-coil system
    for n_tip in (10, 40) if not args.quick else (10,):
        rod = devices.graded_rod([
            devices.Segment(0.10, 10, jb.TubeSection(0.000665, 0.0004), jb.Material(E=1.7e8, nu=0.45, rho=1100.0)),
            devices.Segment(0.034, n_tip, jb.TubeSection(0.000665, 0.0004), jb.Material(E=2.1e7, nu=0.45, rho=1100.0))],
            [devices.RingMagnet(0.10, 0.004, 0.00133, 0.00086, 1.45), devices.RingMagnet(0.13, 0.004, 0.00133, 0.00086, 1.45)],
            origin=(-0.12, 0.0, 0.0))
        field = coils.CoilSystem(octo_coils("loop"), jnp.linspace(-5.0, 5.0, 8))
        scene = jb.Scene(rod, gravity=jnp.array([0.0, 0.0, -9.81]), field=field)
        phi, R = rod.rest_phi, rod.rest_R
        cm, wm, _, _ = compile_and_time(lambda q: magnetic_forces(rod, field, q, R, 0.0), phi, repeat=5)
        ca, wa, _, _ = compile_and_time(lambda q: applied_forces(scene, q, R, 0.0), phi, repeat=5)
        recs.append(dict(case="force_share", source="coil_system_8_loops", n_points=rod.n_nodes, batch=1,
                         wall_s=wm, compile_s=cm, applied_wall_s=wa, applied_compile_s=ca, share=wm / wa))
        print(f"force share N={rod.n_elements}: magnetic {wm * 1e6:.1f} us of applied {wa * 1e6:.1f} us "
              f"({100 * wm / wa:.0f} %)")
    recs += step_share(args.quick)
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(dict(device=jax.devices()[0].device_kind, records=recs), indent=1))
    print("wrote", args.json)


if __name__ == "__main__":
    main()
