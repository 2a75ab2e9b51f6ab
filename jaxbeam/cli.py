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


class CliError(Exception):
    """An error the command line reports in one paragraph, with exit status ``code``."""

    def __init__(self, message, code=2):
        super().__init__(message)
        self.code = code


def _x64():
    import jax

    jax.config.update("jax_enable_x64", True)


def _parse_set(items):
    out = {}
    for it in items or []:
        if "=" not in it:
            raise CliError(f"--set expects KEY=VALUE with a TOML value, e.g. --set rod.n_elements=10; got {it!r}")
        k, v = it.split("=", 1)
        try:
            out[k.strip()] = tomllib.loads(f"x = {v}")["x"]
        except tomllib.TOMLDecodeError as e:
            raise CliError(f"--set {k.strip()}: {v!r} is not a TOML value ({e}); strings need quotes, "
                           f"e.g. --set {k.strip()}='\"text\"'") from None
    return out


def _spec(args):
    from .io.scenefile import load_scene

    spec = load_scene(_existing(args.scene, "scene file"))
    sets = _parse_set(getattr(args, "set", None))
    return spec.replace(**sets) if sets else spec


def _existing(path, what):
    """``path`` as a ``Path`` if it names a readable file, else a :class:`CliError` saying why."""
    p = Path(path)
    if not p.exists():
        near = sorted(q.name for q in p.parent.glob(f"*{p.suffix}")) if p.parent.is_dir() and p.suffix else []
        hint = f" ({p.parent} holds: {', '.join(near[:6])}{' ...' if len(near) > 6 else ''})" if near else ""
        raise CliError(f"no such {what}: {path}{hint}")
    if p.is_dir():
        raise CliError(f"{path} is a folder; the {what} must be a file")
    return p


# messages of the Python API name its parameters; on the command line the scene-file key (or the
# command's option) is what a user changes. Applied in order, each phrase at most once.
_SCENE_KEYS = (
    ("pass check_stability=False to run anyway",
     "set integrator.options.check_stability = false in the scene file (or --set integrator.options.check_stability=false) to run anyway"),
    ("check_stability=False", "integrator.options.check_stability = false"),
    ("use an implicit integrator (GeneralizedAlpha)", 'use an implicit integrator (integrator.kind = "generalized_alpha")'),
    ("run with GeneralizedAlpha", 'run with integrator.kind = "generalized_alpha"'),
    ("Reduce dt", "Reduce integrator.dt"),
    ("reduce dt", "reduce integrator.dt"),
    ("increase n_elements", "increase rod.n_elements"),
    ("raise max_iter", "raise integrator.options.max_iter"),
    ("add damping", "add damping (a [damping] table)"),
    ("; throw=False returns the partial Solution", ""),
    (" throw=False returns the partial Solution.", ""),
    ("a smaller first_step", "a smaller --first-step"),
    ("more max_steps", "more --max-steps"),
    ("continuation='arclength'", "--continuation arclength"),
    ("; pass raise_on_failure=False to get the partial result", ""),
    ("; pass throw=False to get the partial result", ""),
    ("a better initial guess (init=), ", ""),
)


def _scene_words(msg):
    for old, new in _SCENE_KEYS:
        msg = msg.replace(old, new, 1)
    return msg


def _paragraph(msg):
    """One paragraph: the lines of ``msg`` (a list of scene-file problems keeps one per line)."""
    return "\n".join(line.rstrip() for line in str(msg).strip().splitlines() if line.strip())


def _explain(e, args):
    """(message, exit status) for an exception ending a command."""
    from .io.scenefile import SceneFileError

    cmd = f"jaxbeam {args.cmd}"
    if isinstance(e, CliError):
        return f"{cmd}: {e}", e.code
    if isinstance(e, SceneFileError):
        return f"{cmd}: {e}\nEdit the scene file (or override a key with --set KEY=VALUE).", 2
    if isinstance(e, FileNotFoundError):
        return f"{cmd}: no such file or folder: {e.filename or e}", 2
    if isinstance(e, IsADirectoryError):
        return f"{cmd}: {e.filename} is a folder, not a file", 2
    if isinstance(e, PermissionError):
        return f"{cmd}: permission denied: {e.filename or e}", 2
    if isinstance(e, OSError):
        return f"{cmd}: {e.strerror or e}{': ' + str(e.filename) if e.filename else ''}", 2
    name = type(e).__name__
    if name == "SimulationError":
        out = getattr(args, "output", None)
        where = f" The saves before it are in {out} (jaxbeam plot {out} -o pictures)." if out else ""
        return f"{cmd}: the simulation failed: {_scene_words(str(e))}{where}", 1
    if name == "StaticSolveError":
        return f"{cmd}: no equilibrium found: {_scene_words(str(e))}", 1
    if isinstance(e, ValueError):
        return f"{cmd}: {_scene_words(str(e))}", 2
    return (f"{cmd}: unexpected {name}: {e}. Rerun with --debug for the traceback; if the input is valid, "
            "please report it with the scene file."), 1


def _nice(x):
    """Largest 1-2-5 × 10^k value ≤ x."""
    e = math.floor(math.log10(x))
    for m in (5, 2, 1):
        if m * 10**e <= x:
            return m * 10**e
    return 10**e


# ----------------------------------------------------------------------------- commands
def cmd_run(args):
    from .io.results import run_to_file
    from .runtime.progress import ProgressBar

    spec = _spec(args)
    out = Path(args.output)
    _writable(out)
    if out.exists() and not (args.resume or args.overwrite):
        raise CliError(f"{out} exists: pass --resume to continue it or --overwrite to replace it")
    bar = None if args.quiet else ProgressBar()
    info = run_to_file(spec, out, resume=args.resume, chunk_saves=args.chunk_saves, progress=bar,
                       fmt="npz" if args.npz else None, pause=args.pause,
                       min_chunk_seconds=args.min_chunk_seconds)
    print(f"jaxbeam run: {info.summary()}", file=sys.stderr)
    if args.plot:
        for f in _pictures(info.path, args.plot, args):
            print(f)
    return 0 if info.complete else 1


def _pictures(results, folder, args):
    from .io.plot import plot_results

    return plot_results(results, folder, gif=not getattr(args, "no_gif", False), vtk=getattr(args, "vtk", False),
                        frames=getattr(args, "frames", 40))


def _static_options(args):
    names = ("continuation", "max_steps", "max_iter", "first_step", "branch", "tol")
    return {k: getattr(args, k) for k in names if getattr(args, k, None) is not None}


def _reactions(scene, state, t=0.0):
    """Force (N) and moment (N·m, about the end node) the supports exert on the rod, spatial frame,
    at each end that fixes a position or a rotation: minus the net nodal force and torque there
    (the supports balance it at equilibrium)."""
    import numpy as np

    from .model.energy import applied_forces

    f, tau = applied_forces(scene, state.phi, state.R, t)
    f, tau, R = np.asarray(f), np.asarray(tau), np.asarray(state.R)
    out = {}
    for side, j in (("left", 0), ("right", -1)):
        bc = getattr(scene, side)
        if getattr(bc, "fixes_position", False) or getattr(bc, "fixes_rotation", False):
            force = -f[j] if bc.fixes_position else np.zeros(3)
            moment = -(R[j] @ tau[j]) if bc.fixes_rotation else np.zeros(3)
            out[side] = (type(bc).__name__.lower(), force, moment)
    return out


def _vec(x, unit):
    """``[a, b, c] unit``, components below 1e-12 of the largest (round-off) shown as 0."""
    x = [float(c) for c in x]
    big = max(abs(c) for c in x)
    return "[" + ", ".join(f"{(c if abs(c) > 1e-12 * big else 0.0) + 0.0:.5g}" for c in x) + f"] {unit}"


def cmd_static(args):
    import numpy as np

    from .statics import solve_static

    spec = _spec(args)
    if args.output:
        _writable(args.output)
    scene = spec.build_scene()
    t = time.perf_counter()
    res = solve_static(scene, **_static_options(args))
    elapsed = time.perf_counter() - t
    name = spec["meta"].get("name", Path(args.scene).stem)
    phi = np.asarray(res.state.phi)
    L = float(scene.rod.length)
    rest = np.asarray(scene.rod.rest_phi)
    du = phi[-1] - rest[-1]
    p = print
    p(f"{name}: static equilibrium, {scene.rod.n_elements} elements, {phi.dtype}")
    p(f"  solve: {'converged' if bool(res.converged) else 'NOT converged'} at load factor {float(res.load_factor):.4g} "
      f"in {int(res.steps)} continuation steps, {int(res.iterations)} Newton iterations, residual {float(res.residual):.3g} "
      f"(scaled max-norm); {elapsed:.2f} s with compilation")
    p(f"  tip position: {_vec(phi[-1], 'm')}; displacement from rest {_vec(du, 'm')}, "
      f"|Δ| = {np.linalg.norm(du):.4g} m = {np.linalg.norm(du) / L:.4g} ℓ")
    for side, (kind, force, moment) in _reactions(scene, res.state).items():
        p(f"  reaction at the {side} end ({kind}): force {_vec(force, 'N')}, moment {_vec(moment, 'N·m')} "
          "(on the rod, spatial frame, about the end node)")
    st, crit = float(res.stability), float(res.critical_factor)
    if st != st:
        p("  stability: not computed")
    else:
        p(f"  stability: {st:.4g} ({'stable' if st > 0 else 'UNSTABLE'}: smallest eigenvalue of the tangent stiffness, "
          "dimensionless, per unit length; negative = unstable)"
          + ("" if crit != crit else f"; the stability index changed at load factor {crit:.4g} (bifurcation or limit point)"))
    if args.output or args.plot:
        from .io.results import static_results, write_results

        r = static_results(spec, res, scene)
        if args.output:
            p(f"wrote {write_results(r, args.output, 'npz' if args.npz else None)}")
        if args.plot:
            for f in _pictures(r, args.plot, args):
                print(f)
    return 0


def _writable(path):
    out = Path(path)
    if out.is_dir():
        raise CliError(f"{out} is a folder; -o names the results file (.h5 or .npz)")
    if not out.parent.is_dir():
        raise CliError(f"cannot write {out}: the folder {out.parent} does not exist")


def cmd_plot(args):
    from .io.results import load_results

    path = _existing(args.results, "results file")
    try:
        results = load_results(path)
    except Exception as e:  # noqa: BLE001 - h5py/NumPy/JSON errors of a file that is not ours
        raise CliError(f"{path} is not a results file of `jaxbeam run` or `jaxbeam static` (.h5 or .npz): "
                       f"{type(e).__name__}: {e}") from e
    files = _pictures(results, args.output, args)
    for f in files:
        print(f)
    return 0


def scene_info(spec) -> dict:
    """Numbers shown by ``jaxbeam info`` (stiffnesses, frequencies, magneto-elastic number, steps)."""
    import numpy as np

    from .integrators.stability import explicit_stability_limit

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
    safety = 0.9
    est = explicit_stability_limit(scene, safety=safety)
    # the power iteration's ω_max is the undamped one: Kelvin–Voigt damping only cuts the step
    undamped = safety * 2.0 / est.omega_max if est.omega_max > 0 else math.inf
    out = dict(length=L, n_elements=rod.n_elements, EA=float(np.mean(C[:, 0])), GA=float(np.mean(C[:, 1])),
               GJ=float(np.mean(K[:, 0])), EI=EI, rhoA=rhoA, mass=rhoA * L, boundary=bc, freqs=freqs,
               magnetoelastic=mu * B * L**2 / EI, mu=mu, B=B, dt_max=est.dt_max, dt_formula=est.dt_formula,
               omega_max=est.omega_max, dt=rs.dt, dt_max_undamped=undamped,
               damped=scene.damping is not None, integrator=spec["integrator"]["kind"], t_end=rs.t_end)
    T1 = 1 / freqs[0] if freqs else None
    damping_cut = out["damped"] and undamped > 2 * est.dt_max
    if (T1 is None or T1 / est.dt_max <= 2e4) and not (damping_cut and T1 is not None):
        out["suggest"] = ("explicit_lgvi", _nice(0.5 * est.dt_max))
    else:
        from .io.scenefile import integrator_class

        kind = next((k for k in ("generalized_alpha", "implicit_midpoint") if integrator_class(k) is not None), "generalized_alpha")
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
    if i["damped"]:
        f = i["dt_max_undamped"] / i["dt_max"]
        p(f"  Kelvin–Voigt damping lowers the explicit stable step {f:.3g}×: dt_max ≈ {i['dt_max_undamped']:.3g} s "
          f"undamped, {i['dt_max']:.3g} s damped (the stiffest, most damped modes limit an explicit step"
          + (f"; damping.alpha = {spec['damping']['alpha']:.3g} s damps the first mode by ζ₁ = α·ω₁/2 = "
             f"{spec['damping']['alpha'] * math.pi * i['freqs'][0]:.3g}" if "alpha" in spec["damping"] and i["freqs"] else "")
          + "). "
          "Generalized-α (integrator.kind = \"generalized_alpha\") is unconditionally stable and damps those "
          "modes itself: its step is set by the motion you want to resolve.")
    from .io.scenefile import integrator_class

    avail = "" if integrator_class(i["integrator"]) is not None else "  [not available in this installation]"
    p(f"  scene integrator: {i['integrator']}{avail} dt = {i['dt']:.3g} s → {int(round(i['t_end'] / i['dt']))} steps to t_end = {i['t_end']:.4g} s"
      + ("  [above the explicit limit!]" if i["integrator"] == "explicit_lgvi" and i["dt"] > i["dt_max"] else ""))
    p(f"  suggested: integrator.kind = \"{i['suggest'][0]}\", dt = {i['suggest'][1]:.3g} s")
    return 0


def cmd_bench(args):
    import jax

    from .environment.boundary import Clamped, Free
    from .integrators import ExplicitLGVI
    from .model.rod import CircularSection, Material, Rod
    from .model.scene import Scene
    from .simulate import simulate

    rod = Rod.straight(0.05, args.n_elements, CircularSection(1e-3), Material(E=5e6, nu=0.5, rho=2000.0))
    scene = Scene(rod, Clamped(), Free(), gravity=jax.numpy.asarray([0.0, 0.0, -9.81]))
    from .integrators.stability import explicit_stability_limit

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
    debug = argparse.ArgumentParser(add_help=False)
    debug.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show the Python traceback of an error instead of a one-paragraph message")
    p = argparse.ArgumentParser(prog="jaxbeam", description="Geometrically exact 3D beams in JAX",
                                epilog="Run `jaxbeam COMMAND -h` for a command's options.", parents=[debug])
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    r = sub.add_parser("run", parents=[debug], help="simulate a scene file into a results file (HDF5, or .npz)")
    r.add_argument("scene", help="scene file (.toml or .json)")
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
    _picture_options(r)
    r.set_defaults(fn=cmd_run)
    s = sub.add_parser("static", parents=[debug], help="static equilibrium: tip, reactions, stability, iterations")
    s.add_argument("scene", help="scene file (.toml or .json)")
    s.add_argument("-o", "--output", default=None, help="results file (.h5, or .npz) with the equilibrium as one save")
    s.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scene key, e.g. rod.n_elements=5")
    s.add_argument("--npz", action="store_true", help="write .npz even when h5py is installed")
    s.add_argument("--continuation", choices=("load", "arclength"), default=None,
                   help="load stepping (default) or pseudo-arc-length (through limit points)")
    s.add_argument("--branch", choices=("path", "stable"), default=None,
                   help="'stable': leave an unstable equilibrium along its critical mode")
    s.add_argument("--max-steps", type=int, default=None, help="continuation step tries")
    s.add_argument("--max-iter", type=int, default=None, help="Newton corrections per step")
    s.add_argument("--first-step", type=float, default=None, help="first load increment (fraction of the load)")
    s.add_argument("--tol", type=float, default=None, help="max-norm of the scaled residual")
    _picture_options(s)
    s.set_defaults(fn=cmd_static)
    pl = sub.add_parser("plot", parents=[debug], help="pictures (and GIF / VTK) from a results file")
    pl.add_argument("results", help="results file (.h5 or .npz) of `jaxbeam run` or `jaxbeam static`")
    pl.add_argument("-o", "--output", required=True, help="output folder")
    pl.add_argument("--no-gif", action="store_true", help="no animation")
    pl.add_argument("--vtk", action="store_true", help="also write .vtp frames and a .pvd series")
    pl.add_argument("--frames", type=int, default=40, help="frames in the animation")
    pl.set_defaults(fn=cmd_plot)
    i = sub.add_parser("info", parents=[debug], help="stiffnesses, frequencies, stability estimate, suggested step")
    i.add_argument("scene", help="scene file (.toml or .json)")
    i.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scene key, e.g. rod.n_elements=5")
    i.set_defaults(fn=cmd_info)
    b = sub.add_parser("bench", parents=[debug], help="small built-in timing")
    b.add_argument("--n-elements", type=int, default=20)
    b.add_argument("--steps", type=int, default=2000)
    b.add_argument("--repeat", type=int, default=3)
    b.set_defaults(fn=cmd_bench)
    return p


def _picture_options(p):
    p.add_argument("--plot", metavar="FOLDER", default=None, help="also write the pictures (as `jaxbeam plot`) here")
    p.add_argument("--no-gif", action="store_true", help="with --plot: no animation")
    p.add_argument("--vtk", action="store_true", help="with --plot: also write .vtp frames and a .pvd series")
    p.add_argument("--frames", type=int, default=40, help="with --plot: frames in the animation")


def main(argv=None) -> int:
    """Run the command line; returns the exit status (0: success, 1: the simulation or solve
    failed, 2: bad input). Errors are one paragraph on stderr; ``--debug`` raises them instead."""
    args = build_parser().parse_args(argv)
    debug = getattr(args, "debug", False)
    try:
        # input files are checked before JAX starts (a seconds-long import), so a wrong path answers at once
        for attr, what in (("scene", "scene file"), ("results", "results file")):
            if getattr(args, attr, None) is not None:
                _existing(getattr(args, attr), what)
        _x64()
        return int(args.fn(args) or 0)
    except KeyboardInterrupt:
        if debug:
            raise
        print(f"jaxbeam {args.cmd}: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 - every error ends in one paragraph (--debug: the traceback)
        if debug:
            raise
        msg, code = _explain(e, args)
        print(_paragraph(msg) + " (--debug shows the traceback)", file=sys.stderr)
        return code


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
