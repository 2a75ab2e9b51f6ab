"""``jaxbeam`` command line: run / static / plot / info / bench (see ``jaxbeam -h``)."""

from __future__ import annotations

import argparse
import math
import sys
import time
import tomllib
from pathlib import Path

__all__ = ["main"]

# β_n ℓ of the first Euler–Bernoulli modes by (left, right) boundary kind
_BETA = {
    ("clamped", "free"): (1.875104, 4.694091, 7.854757, 10.995541),
    ("clamped", "clamped"): (4.730041, 7.853205, 10.995608, 14.137165),
    ("free", "free"): (4.730041, 7.853205, 10.995608, 14.137165),
    ("pinned", "pinned"): tuple(n * math.pi for n in range(1, 5)),
    ("clamped", "pinned"): (3.926602, 7.068583, 10.210176, 13.351769),
    ("pinned", "free"): (3.926602, 7.068583, 10.210176, 13.351769),
}


def _x64():
    import jax

    jax.config.update("jax_enable_x64", True)


def _parse_set(items):
    out = {}
    for it in items or []:
        if "=" not in it:
            raise SystemExit(f"jaxbeam: --set expects KEY=VALUE (a TOML value); got {it!r}")
        k, v = it.split("=", 1)
        try:
            out[k.strip()] = tomllib.loads(f"x = {v}")["x"]
        except tomllib.TOMLDecodeError as e:
            raise SystemExit(f"jaxbeam: --set {k}: {v!r} is not a TOML value ({e})")
    return out


def _spec(args):
    from .scenefile import SceneFileError, load_scene

    try:
        spec = load_scene(args.scene)
        sets = _parse_set(getattr(args, "set", None))
        return spec.replace(**sets) if sets else spec
    except SceneFileError as e:
        print(e, file=sys.stderr)
        raise SystemExit(2)


def _nice(x):
    """Largest 1-2-5 × 10^k value ≤ x."""
    e = math.floor(math.log10(x))
    for m in (5, 2, 1):
        if m * 10**e <= x:
            return m * 10**e
    return 10**e


# ----------------------------------------------------------------------------- commands
def cmd_run(args):
    from .progress import ProgressBar
    from .results import run_to_file

    spec = _spec(args)
    bar = None if args.quiet else ProgressBar()
    out = Path(args.output)
    if out.exists() and not (args.resume or args.overwrite):
        print(f"jaxbeam: {out} exists: pass --resume to continue it or --overwrite", file=sys.stderr)
        return 2
    info = run_to_file(spec, out, resume=args.resume, chunk_saves=args.chunk_saves, progress=bar,
                       fmt="npz" if args.npz else None, pause=args.pause,
                       min_chunk_seconds=args.min_chunk_seconds)
    other = info.wall - info.compute
    print(f"jaxbeam: wrote {info.path} ({info.n_saved} saves, {info.n_chunks} chunks"
          f"{', resumed at save ' + str(info.resumed_from) if info.resumed_from else ''}); "
          f"wall {info.wall:.3f} s = rollout {info.compute:.3f} s (incl. compilation) + energies "
          f"{info.diagnostics:.3f} s + file {info.io:.3f} s + progress {info.progress * 1e3:.2f} ms + other "
          f"{other - info.diagnostics - info.io - info.progress:.3f} s; overhead {100 * info.overhead:.1f}%",
          file=sys.stderr)
    return 0 if info.complete else 1


def cmd_static(args):
    import jaxbeam

    fn = getattr(jaxbeam, "solve_static", None)
    if fn is None:
        print("jaxbeam static: this installation has no jaxbeam.solve_static (the static solver is not "
              "part of this version); use `jaxbeam run` with damping to reach equilibrium instead.", file=sys.stderr)
        return 3
    spec = _spec(args)
    scene, _, _ = spec.build()
    res = fn(scene)
    state = getattr(res, "state", res)
    phi = getattr(state, "phi", None)
    if phi is not None:
        import numpy as np

        print("tip position (m):", np.asarray(phi)[-1].tolist())
        if args.output:
            np.savez(args.output, phi=np.asarray(phi), R=np.asarray(state.R))
            print(f"wrote {args.output}")
    else:
        print(res)
    return 0


def cmd_plot(args):
    from .plot import plot_results

    files = plot_results(args.results, args.output, gif=not args.no_gif, vtk=args.vtk, frames=args.frames)
    for f in files:
        print(f)
    return 0


def scene_info(spec) -> dict:
    """Numbers shown by ``jaxbeam info`` (stiffnesses, frequencies, magneto-elastic number, steps)."""
    import numpy as np

    from .stability import explicit_stability_limit

    scene, rs = spec.build_scene(), spec.run_settings()
    rod = scene.rod
    L = float(rod.length)
    C, K = np.asarray(rod.C), np.asarray(rod.K)
    EI = float(np.mean(K[:, 1]))
    rhoA = float(np.mean(np.asarray(rod.rhoA)))
    bc = (spec["boundary"]["left"]["kind"], spec["boundary"]["right"]["kind"])
    beta = _BETA.get(bc) or _BETA.get(bc[::-1])
    freqs = [b**2 / (2 * math.pi) * math.sqrt(EI / (rhoA * L**4)) for b in beta] if beta else []
    mu = float(np.mean(np.linalg.norm(np.asarray(rod.mu), axis=-1)))
    B = 0.0
    if scene.field is not None:
        import jax

        B = float(np.max(np.linalg.norm(np.asarray(jax.vmap(lambda x: scene.field(x, 0.0))(rod.rest_phi)), axis=-1)))
    est = explicit_stability_limit(scene)
    out = dict(length=L, n_elements=rod.n_elements, EA=float(np.mean(C[:, 0])), GA=float(np.mean(C[:, 1])),
               GJ=float(np.mean(K[:, 0])), EI=EI, rhoA=rhoA, mass=rhoA * L, boundary=bc, freqs=freqs,
               magnetoelastic=mu * B * L**2 / EI, mu=mu, B=B, dt_max=est.dt_max, dt_formula=est.dt_formula,
               omega_max=est.omega_max, dt=rs.dt, integrator=spec["integrator"]["kind"], t_end=rs.t_end)
    T1 = 1 / freqs[0] if freqs else None
    if T1 is None or T1 / est.dt_max <= 2e4:
        out["suggest"] = ("explicit_lgvi", _nice(0.5 * est.dt_max))
    else:
        from .scenefile import _integrator_class

        kind = next((k for k in ("generalized_alpha", "implicit_midpoint") if _integrator_class(k) is not None), "generalized_alpha")
        out["suggest"] = (kind, _nice(T1 / 100))
    return out


def cmd_info(args):
    spec = _spec(args)
    i = scene_info(spec)
    name = spec["meta"].get("name", Path(args.scene).stem)
    p = print
    p(f"{name}: rod ℓ = {i['length']:.6g} m, {i['n_elements']} elements, mass {i['mass']:.4g} kg, ends {i['boundary'][0]}–{i['boundary'][1]}")
    p(f"  stiffness (mean): EA = {i['EA']:.5g} N, kGA = {i['GA']:.5g} N, GJ = {i['GJ']:.5g} N·m², EI = {i['EI']:.5g} N·m²; ρA = {i['rhoA']:.5g} kg/m")
    if i["freqs"]:
        p("  Euler–Bernoulli frequencies f_n = (β_nℓ)²/(2π)·√(EI/(ρAℓ⁴)): " + ", ".join(f"{f:.4g}" for f in i["freqs"]) + " Hz")
    else:
        p("  Euler–Bernoulli frequencies: no closed form for these ends")
    p(f"  magneto-elastic number M·B·A·ℓ²/EI = {i['magnetoelastic']:.4g} (|μ| = {i['mu']:.4g} A·m, |B| = {i['B']:.4g} T)")
    p(f"  explicit stability: dt_max ≈ {i['dt_max']:.3g} s (ω_max = {i['omega_max']:.3g} rad/s; analytic bound {i['dt_formula']:.3g} s)")
    from .scenefile import _integrator_class

    avail = "" if _integrator_class(i["integrator"]) is not None else "  [not available in this installation]"
    p(f"  scene integrator: {i['integrator']}{avail} dt = {i['dt']:.3g} s → {int(round(i['t_end'] / i['dt']))} steps to t_end = {i['t_end']:.4g} s"
      + ("  [above the explicit limit!]" if i["integrator"] == "explicit_lgvi" and i["dt"] > i["dt_max"] else ""))
    p(f"  suggested: integrator.kind = \"{i['suggest'][0]}\", dt = {i['suggest'][1]:.3g} s")
    return 0


def cmd_bench(args):
    import jax

    from .boundary import Clamped, Free
    from .integrators import ExplicitLGVI
    from .rod import CircularSection, Material, Rod
    from .scene import Scene
    from .simulate import simulate

    rod = Rod.straight(0.05, args.n_elements, CircularSection(1e-3), Material(E=5e6, nu=0.5, rho=2000.0))
    scene = Scene(rod, Clamped(), Free(), gravity=jax.numpy.asarray([0.0, 0.0, -9.81]))
    from .stability import explicit_stability_limit

    dt = _nice(0.5 * explicit_stability_limit(scene).dt_max)
    integ = ExplicitLGVI(dt, check_stability=False)
    t1 = args.steps * dt
    t = time.perf_counter()
    jax.block_until_ready(simulate(scene, integ, t1=t1).states.phi)
    first = time.perf_counter() - t
    best = math.inf
    for _ in range(args.repeat):
        t = time.perf_counter()
        jax.block_until_ready(simulate(scene, integ, t1=t1).states.phi)
        best = min(best, time.perf_counter() - t)
    print(f"bench: explicit LGVI, P1-like cantilever, N = {args.n_elements}, {args.steps} steps, {jax.default_backend()} "
          f"{jax.numpy.asarray(1.0).dtype}, dt = {dt:.3g} s: first call {first:.3f} s (with compilation), best of {args.repeat} "
          f"{best:.4f} s = {1e6 * best / args.steps:.2f} µs/step")
    return 0


def build_parser():
    p = argparse.ArgumentParser(prog="jaxbeam", description="Geometrically exact 3D beams in JAX")
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="simulate a scene file into a results file (HDF5, or .npz)")
    r.add_argument("scene")
    r.add_argument("-o", "--output", required=True, help="results file (.h5, or .npz)")
    r.add_argument("--resume", action="store_true", help="continue a partial results file")
    r.add_argument("--overwrite", action="store_true", help="replace an existing results file")
    r.add_argument("--chunk-saves", type=int, default=None, help="save times per chunk (default output.chunk_saves)")
    r.add_argument("--min-chunk-seconds", type=float, default=1.0,
                   help="size chunks to about this much computing (no recompilation; keeps the per-chunk overhead near 1%%; 0: fixed --chunk-saves)")
    r.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scene key, e.g. rod.n_elements=5")
    r.add_argument("--npz", action="store_true", help="write .npz even when h5py is installed")
    r.add_argument("--pause", type=float, default=0.0, help="sleep this long after each chunk (demos, crash tests)")
    r.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    r.set_defaults(fn=cmd_run)
    s = sub.add_parser("static", help="static equilibrium (needs jaxbeam.solve_static)")
    s.add_argument("scene")
    s.add_argument("-o", "--output", default=None)
    s.add_argument("--set", action="append", metavar="KEY=VALUE")
    s.set_defaults(fn=cmd_static)
    pl = sub.add_parser("plot", help="pictures (and GIF / VTK) from a results file")
    pl.add_argument("results")
    pl.add_argument("-o", "--output", required=True, help="output folder")
    pl.add_argument("--no-gif", action="store_true")
    pl.add_argument("--vtk", action="store_true", help="also write .vtp frames and a .pvd series")
    pl.add_argument("--frames", type=int, default=40, help="frames in the animation")
    pl.set_defaults(fn=cmd_plot)
    i = sub.add_parser("info", help="stiffnesses, frequencies, stability estimate, suggested step")
    i.add_argument("scene")
    i.add_argument("--set", action="append", metavar="KEY=VALUE")
    i.set_defaults(fn=cmd_info)
    b = sub.add_parser("bench", help="small built-in timing")
    b.add_argument("--n-elements", type=int, default=20)
    b.add_argument("--steps", type=int, default=2000)
    b.add_argument("--repeat", type=int, default=3)
    b.set_defaults(fn=cmd_bench)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    _x64()
    return int(args.fn(args) or 0)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
