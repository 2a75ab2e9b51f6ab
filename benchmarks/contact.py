"""Contact benchmarks: work–precision of a fed guidewire in a bend, PyElastica side by side on a
plane, the cost of contact per step, and the step sizes a contact scene allows.

(a) *Work–precision* (case ``feed_bend``): a polymer guidewire (5 cm, radius 0.5 mm, E = 170 MPa,
ρ = 1100 kg/m³, Kelvin–Voigt damping of 1 µs, which damps the axial waves of the start without
cutting the explicit step much) is pushed by a feeder (``Clamped(motion=...)``: 15 cm/s after a smooth
20 ms start) from a straight capped tube into a 90° bend (:class:`~jaxbeam.environment.obstacles.TorusSection`
of bend radius 2 cm, both of lumen radius 1.5 mm, joined by an
:class:`~jaxbeam.environment.obstacles.Intersection`), with regularised Coulomb friction μ_a = 0.1 axially,
μ_t = 0.2 transversely (stick velocity 2 mm/s); 0.2 s, the tip sliding 70° round the bend. The
explicit LGVI at fractions of its estimated stable step and generalized-α at growing steps
against a reference (generalized-α on twice the mesh, ``--quick``: the same mesh, at a small
step): ``error`` is the largest tip distance from the reference's over 10 save times, over the
rod length; ``force_error`` the largest feeder-force difference (axial reaction of the clamp,
:func:`jaxbeam.model.diagnostics.feeder_reaction`) over the reference's largest force. Records with
method ``reference`` hold the reference's own error estimated by rerunning it at twice its step
(Richardson, ``|ref(Δt) − ref(2Δt)|/3``). Each (method, N) is compiled once (the step size and
count are traced): ``compile_s`` is a first call of one step per save, ``wall_s`` the run.

(b) *PyElastica side by side* (cases ``incline_slide``, ``incline_stick``, ``floor_stop``): a free
rod (5 cm, radius 1 mm, E = 5 MPa, ν = 0.5, ρ = 2000 kg/m³, 10 elements in both codes) lying on a
plane, gravity tilted by α over it, axial friction μ = 0.3 (transverse 0.6): sliding at α = 0.5
(acceleration g(sin α − μ cos α), measured from the centroid's second difference over the
thirds of 60 ms, so that the start does not enter), sticking at α = 0.2 (displacement 0; error:
the displacement over the frictionless one, ½ g sin α T²), and stopping on a level floor from
5 cm/s (stopping distance v₀²/(2μg); error relative to it). jaxbeam: penalty contact
(:meth:`Contact.for_rod`) and regularised friction (stick velocity 0.1 mm/s; with the elliptic
cone, axially 0.16 mm/s), explicit and
generalized-α at several steps (on ``floor_stop`` its Newton does not converge at the stop for
Δt ≥ 0.5 ms: NaN error, ``converged`` false). PyElastica 1.0: ``RodPlaneContactWithAnisotropicFriction`` with a
``Plane`` (its normal force cancels the rod's pushing force and adds a spring ``k = k_jb·h`` and a
critical damper; kinetic = static coefficients [μ, μ, 2μ], slip velocity tolerance 0.1 mm/s),
``PositionVerlet`` at several steps; ``wall_s`` the ``integrate`` calls, ``compile_s`` numba's
warm-up (a tiny system, once). Same process, same machine.

(c) *Cost*: a rod lying on a floor under gravity (every element in contact, 3 Gauss points each)
against the same rod in free space, per step of the explicit LGVI and of generalized-α, at
N = 20, 80, 320 (case ``cost_free`` / ``cost_floor``), and a rod (N = 80) lying in a straight
:class:`~jaxbeam.environment.obstacles.VesselTree` of 1, 4, 16 collinear segments (``cost_tree``, field
``primitives``: each Gauss point evaluates every segment). ``wall_s`` is the best time per step
over a fixed-step rollout (compiled once, ``compile_s`` apart; the free and the contact programs
timed interleaved), ``ratio`` the contact step over the free-space step; ``error`` is unused (NaN).

(step) *Largest step*: a rod lying in a tube (radial clearance 1 mm), fed at 1 cm/s through its
clamped end with axial friction μ = 0.1; generalized-α at growing steps (one compilation: the
step size is traced) against the explicit LGVI's estimated stable step on the same scene
(:func:`jaxbeam.explicit_stability_limit` at the start, contact stiffness included; with the
scene's Kelvin–Voigt damping, which sets the explicit limit, and without it).
``error``: the feeder force at the end (64 ms, ``--quick``; 128 ms) relative to its steady value
μ q L (the friction of the whole rod); NaN where a step did not converge; ``wall_s`` of the first
step size includes the compilation.

Records: ``case, method, n_elements, dt, wall_s, compile_s, error`` (and fields per part; the
``feed_bend`` records also carry the tip path, ``tip``, and the feeder force, ``detail``). The
machine these records come from is a shared two-core CPU: compare times within one part.

    python benchmarks/contact.py [--quick] [--json PATH] [--parts a,b,c,step] [--no-pyelastica]
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import io
import json
import math
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

import jaxbeam as jb  # noqa: E402
from jaxbeam.environment.contact import Contact, Friction  # noqa: E402
from jaxbeam.environment.obstacles import HalfSpace, Intersection, TorusSection, Tube, VesselTree  # noqa: E402
from jaxbeam.model.diagnostics import feeder_reaction  # noqa: E402

try:  # optional (the ``bench`` extra)
    import elastica as ea
except ImportError:  # pragma: no cover
    ea = None

ROOT = Path(__file__).resolve().parents[1]
R = 1e-3
NAN = float("nan")


def rod_of(n, length=0.05):
    return jb.Rod.straight(length, n, jb.CircularSection(R), jb.Material(E=5e6, nu=0.5, rho=2000.0))


def make_integrator(method, dt):
    if method == "explicit":
        return jb.ExplicitLGVI(dt=dt, check_stability=False)
    return jb.GeneralizedAlpha(dt=dt, max_iter=40)


def rec(case, method, n, dt, wall, comp, err, **kw):
    return dict(case=case, method=method, n_elements=int(n), dt=float(dt), wall_s=float(wall), compile_s=float(comp),
                error=float(err), **kw)


# ----------------------------------------------------------------------------------------------
# a rollout with save points: scene and initial state are arguments (one compilation per method
# and scene structure; a scene closed over as a constant lets XLA fold the distances of a rod
# lying on a lumen's axis into values whose second derivatives break Newton's linear solve)
# ----------------------------------------------------------------------------------------------


@eqx.filter_jit
def saved_rollout(scene, x0, method: str, dt, n_per_save, n_saves: int, probe):
    """``(probe outputs at each save (n_saves, ...), all steps converged and finite)``."""
    integ = make_integrator(method, dt)
    aux = integ.init(scene, x0, jnp.zeros((), x0.phi.dtype))

    def interval(c, i):
        def body(k, c):
            s, a, ok = c
            s, a, st = integ.step(scene, s, a, (i * n_per_save + k) * dt, x0)
            return s, a, ok & st.converged & jnp.all(jnp.isfinite(s.phi))

        c = jax.lax.fori_loop(0, n_per_save, body, c)
        return c, probe(scene, c[0], (i + 1) * n_per_save * dt)

    c, out = jax.lax.scan(interval, (x0, aux, jnp.asarray(True)), jnp.arange(n_saves))
    return out, c[2]


def timed_rollout(scene, x0, method, dt, T, n_saves, probe, repeat=1):
    """Compile (a first call of one step per save: ``compile_s``), then run ``T`` in
    ``n_saves`` intervals (best of ``repeat``: ``wall_s``). Returns ``(out, ok, wall_s, compile_s)``."""
    nps = int(round(T / n_saves / dt))
    t0 = time.perf_counter()
    jax.block_until_ready(saved_rollout(scene, x0, method, jnp.asarray(dt), jnp.asarray(1), n_saves, probe))
    comp = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out, ok = jax.block_until_ready(saved_rollout(scene, x0, method, jnp.asarray(dt), jnp.asarray(nps), n_saves, probe))
        best = min(best, time.perf_counter() - t0)
    return jax.tree.map(np.asarray, out), bool(ok), best, comp


# ----------------------------------------------------------------------------------------------
# (a) work–precision: a guidewire fed into a bend
# ----------------------------------------------------------------------------------------------

BEND = dict(L=0.05, r=5e-4, E=1.7e8, nu=0.45, rho=1100.0, Rw=1.5e-3, Rb=0.02, V=0.15, ramp=0.02, tip0=-0.002,
            mu_a=0.1, mu_t=0.2, vs=2e-3, T=0.2, n_saves=10, smoothing=1e-4, kv=1e-6)


def bend_lumen(p=BEND):
    """A straight capped tube along x ending at the origin, continued by a 90° bend towards +y,
    joined by a smooth maximum over ``smoothing`` (the exact maximum, ``smoothing=0``, makes
    generalized-α's first step fail on a rod lying on the tube's axis: reported to the library)."""
    return Intersection((Tube((-0.2, 0.0, 0.0), (0.0, 0.0, 0.0), p["Rw"], capped=True),
                         TorusSection((0.0, p["Rb"], 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0), p["Rb"], p["Rw"],
                                      np.pi / 2)), smoothing=p["smoothing"])


@functools.cache  # one scene (one feed function, a static field) per N
def bend_scene(n, p=None):
    p = BEND if p is None else p
    L, tip0 = p["L"], p["tip0"]
    rod = jb.Rod.straight(L, n, jb.CircularSection(p["r"]), jb.Material(E=p["E"], nu=p["nu"], rho=p["rho"]),
                          origin=(tip0 - L, 0.0, 0.0))
    c = Contact.for_rod(rod, (bend_lumen(p),), p["r"], friction=Friction(p["mu_a"], p["mu_t"], p["vs"]))
    V, ramp = p["V"], p["ramp"]

    def feed(t):
        s = jnp.where(t < ramp, t * t / (2 * ramp), t - ramp / 2)
        return jnp.array([tip0 - L + V * s, 0.0, 0.0]), jnp.eye(3)

    return jb.Scene(rod, left=jb.Clamped(motion=feed), contact=c, damping=jb.KelvinVoigt.from_ratio(rod, p["kv"]))


def bend_probe(scene, s, t):
    F, _ = feeder_reaction(scene, s, t)
    return s.phi[-1], F @ s.R[0][:, 0], s.phi


def feed_bend_records(quick):
    p = BEND
    T, ns, L = p["T"], p["n_saves"], p["L"]
    Ns = [20] if quick else [20, 40]
    ref_N, ref_dt = (20, 2.5e-4) if quick else (40, 1.25e-4)
    ga_dts = [4e-3, 2e-3, 1e-3] if quick else [4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4]
    ex_fracs = [0.9] if quick else [0.9, 0.45]
    recs, runs = [], {}

    def one(method, n, dt, repeat=1):
        sc = bend_scene(n)
        x0 = sc.initial_state()
        out, ok, wall, comp = timed_rollout(sc, x0, method, dt, T, ns, bend_probe, repeat)
        key = (method, n)
        comp = comp if key not in runs else 0.0  # compiled by the first dt of this (method, N)
        runs.setdefault(key, True)
        return out, ok, wall, comp

    ref, ok, wall, comp = one("genalpha", ref_N, ref_dt)
    ref2, ok2, wall2, _ = one("genalpha", ref_N, 2 * ref_dt)
    Fmax = float(np.max(np.abs(ref[1])))
    est = float(np.max(np.linalg.norm(ref[0] - ref2[0], axis=1))) / 3 / L
    fest = float(np.max(np.abs(ref[1] - ref2[1]))) / 3 / Fmax
    recs.append(rec("feed_bend", "reference", ref_N, ref_dt, wall, comp, est, force_error=fest, converged=ok and ok2,
                    note="error: Richardson estimate |ref(dt) - ref(2 dt)|/3 over L; genalpha"))
    print(f"[a] reference genalpha N={ref_N} dt={ref_dt:g}: wall {wall:.1f} s, compile {comp:.1f} s; "
          f"own error ≈ {est:.1e} L (tip), {fest:.1e} (force); max feeder force {1e3 * Fmax:.2f} mN", flush=True)
    tips = {"reference": ref[0].tolist()}
    forces = {"reference": ref[1].tolist()}
    shapes = {"reference": ref[2][-1].tolist()}
    for n in Ns:
        sc = bend_scene(n)
        dt_e = jb.explicit_stability_limit(sc, sc.initial_state()).dt_max
        recs.append(rec("feed_bend_stable_step", "explicit", n, dt_e, NAN, NAN, NAN))
        grid = [("explicit", f * dt_e) for f in ex_fracs] + [("genalpha", d) for d in ga_dts]
        for method, dt in grid:
            if method == "genalpha" and n == ref_N and math.isclose(dt, ref_dt):
                continue
            out, ok, wall, comp = one(method, n, dt)
            err = float(np.max(np.linalg.norm(out[0] - ref[0], axis=1))) / L if ok else NAN
            ferr = float(np.max(np.abs(out[1] - ref[1]))) / Fmax if ok else NAN
            recs.append(rec("feed_bend", method, n, dt, wall, comp, err, force_error=ferr, converged=ok,
                            steps=int(round(T / dt))))
            tips[f"{method} N={n} dt={dt:.3g}"] = out[0].tolist()
            forces[f"{method} N={n} dt={dt:.3g}"] = out[1].tolist()
            print(f"[a] {method:8s} N={n:3d} dt={dt:.3g}: ok={ok} tip error {err:.2e} L, force error {ferr:.2e}, "
                  f"wall {wall:.2f} s, compile {comp:.1f} s", flush=True)
    extra = dict(times=[(i + 1) * T / ns for i in range(ns)], tips=tips, forces=forces, shapes=shapes)
    return recs, extra


# ----------------------------------------------------------------------------------------------
# (b) PyElastica side by side: a rod on a plane with anisotropic friction
# ----------------------------------------------------------------------------------------------

PLANE = dict(n=10, L=0.05, E=5e6, nu=0.5, rho=2000.0, mu=0.3, vs=1e-4, T=0.06, v0=0.05,
             cases={"incline_slide": 0.5, "incline_stick": 0.2, "floor_stop": 0.0})


def plane_exact(case, p=PLANE):
    g, mu = 9.81, p["mu"]
    a = p["cases"][case]
    if case == "incline_slide":
        return g * (math.sin(a) - mu * math.cos(a))  # acceleration
    if case == "incline_stick":
        return 0.0  # displacement
    return p["v0"] ** 2 / (2 * mu * g)  # stopping distance


def plane_error(case, x, p=PLANE):
    """Error of the centroid path ``x`` at t = 0, T/3, 2T/3, T against the analytic answer."""
    T = p["T"]
    ex = plane_exact(case)
    if case == "incline_slide":
        return abs((x[3] - 2 * x[2] + x[1]) / (T / 3) ** 2 / ex - 1)
    if case == "incline_stick":
        return abs(x[3] - x[0]) / (0.5 * 9.81 * math.sin(p["cases"][case]) * T**2)
    return abs((x[3] - x[0]) / ex - 1)


def plane_gravity(case, p=PLANE):
    a = p["cases"][case]
    return 9.81 * np.array([math.sin(a), 0.0, -math.cos(a)])


def jb_plane_scene(case, p=PLANE):
    rod = jb.Rod.straight(p["L"], p["n"], jb.CircularSection(R), jb.Material(E=p["E"], nu=p["nu"], rho=p["rho"]))
    g = plane_gravity(case)
    c = Contact.for_rod(rod, (HalfSpace(),), R, friction=Friction(p["mu"], 2 * p["mu"], p["vs"]))
    pen = float(c.penetration(float(rod.rhoA[0]) * -g[2]))
    scene = jb.Scene(rod, left=jb.Free(), gravity=jnp.asarray(g), contact=c)
    v = jnp.zeros_like(rod.rest_phi)
    if case == "floor_stop":
        v = v.at[:, 0].set(p["v0"])
    return scene, scene.initial_state(phi=rod.rest_phi.at[:, 2].set(R - pen), v=v)


def centroid_probe(scene, s, t):
    return jnp.mean(s.phi[:, 0])


def pe_plane_run(case, dt, p=PLANE, k_per_length=None):
    """One PyElastica run: centroid x at 0, T/3, 2T/3, T, wall time of the ``integrate`` calls."""
    class Sim(ea.BaseSystemCollection, ea.Forcing, ea.Contact):
        pass

    n, L, T = p["n"], p["L"], p["T"]
    sim = Sim()
    rod = ea.CosseratRod.straight_rod(n, np.array([0.0, 0.0, R]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]),
                                      L, R, p["rho"], youngs_modulus=p["E"], shear_modulus=p["E"] / (2 * (1 + p["nu"])))
    plane = ea.Plane(plane_origin=np.zeros(3), plane_normal=np.array([0.0, 0.0, 1.0]))
    sim.append(rod)
    sim.append(plane)
    sim.add_forcing_to(rod).using(ea.GravityForces, acc_gravity=plane_gravity(case))  # before the contact
    h = L / n
    k = k_per_length * h
    m_el = p["rho"] * math.pi * R**2 * h
    mu = p["mu"]
    sim.detect_contact_between(rod, plane).using(
        ea.RodPlaneContactWithAnisotropicFriction, k=k, nu=2 * math.sqrt(k * m_el), slip_velocity_tol=p["vs"],
        static_mu_array=np.array([mu, mu, 2 * mu]), kinetic_mu_array=np.array([mu, mu, 2 * mu]))
    sim.finalize()
    if case == "floor_stop":
        rod.velocity_collection[0, :] = p["v0"]
    stepper = ea.PositionVerlet()
    nps = int(round(T / 3 / dt))
    xs, wall, t = [float(rod.position_collection[0].mean())], 0.0, 0.0
    for _ in range(3):
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()), np.errstate(all="ignore"):
            t = ea.integrate(stepper, sim, T / 3, nps, restart_time=t, progress_bar=False)
        wall += time.perf_counter() - t0
        xs.append(float(rod.position_collection[0].mean()))
    ok = bool(np.all(np.isfinite(rod.position_collection)))
    return np.array(xs), ok, wall


def plane_records(quick, pyelastica=True):
    p = PLANE
    T = p["T"]
    recs = []
    scene0, x00 = jb_plane_scene("incline_slide")
    dt_e = jb.explicit_stability_limit(scene0, x00).dt_max
    k_jb = float(scene0.contact.stiffness)
    recs.append(rec("plane_stable_step", "explicit", p["n"], dt_e, NAN, NAN, NAN))
    ex_dts = [0.9 * dt_e, 0.45 * dt_e] if quick else [0.9 * dt_e, 0.45 * dt_e, 0.225 * dt_e]
    ga_dts = [2e-3, 5e-4, 2e-4] if quick else [2e-3, 1e-3, 5e-4, 2e-4, 1e-4]
    pe_dts = [2e-5, 5e-6] if quick else [4e-5, 2e-5, 1e-5, 5e-6]
    compiled = set()
    for case in p["cases"]:
        scene, x0 = jb_plane_scene(case)
        for method, dts in (("explicit", ex_dts), ("genalpha", ga_dts)):
            for dt in dts:
                dt = T / 3 / round(T / 3 / dt)  # a whole number of steps per third
                out, ok, wall, comp = timed_rollout(scene, x0, method, dt, T, 3, centroid_probe, repeat=3)
                comp = 0.0 if method in compiled else comp
                compiled.add(method)
                x = np.concatenate([[float(jnp.mean(x0.phi[:, 0]))], out])
                err = plane_error(case, x) if ok else NAN
                recs.append(rec(case, f"jaxbeam_{method}", p["n"], dt, wall, comp, err, converged=ok,
                                exact=plane_exact(case), steps=3 * int(round(T / 3 / dt))))
                print(f"[b] {case:13s} jaxbeam {method:8s} dt={dt:.3g}: error {err:.2e}, wall {wall:.3f} s, "
                      f"compile {comp:.1f} s", flush=True)
    if not pyelastica or ea is None:
        recs.append(dict(case="pyelastica_skipped", method="pyelastica", n_elements=p["n"], dt=NAN, wall_s=NAN,
                         compile_s=NAN, error=NAN, reason="not installed" if ea is None else "--no-pyelastica"))
        return recs
    t0 = time.perf_counter()
    pe_plane_run("incline_slide", 1e-5, dict(p, T=3e-4), k_per_length=k_jb)  # numba compile / cache load
    warm = time.perf_counter() - t0
    for case in p["cases"]:
        for i, dt in enumerate(pe_dts):
            x, ok, wall = pe_plane_run(case, dt, k_per_length=k_jb)
            err = plane_error(case, x) if ok else NAN
            recs.append(rec(case, "pyelastica", p["n"], dt, wall, warm if case == "incline_slide" and i == 0 else 0.0,
                            err, converged=ok, exact=plane_exact(case), steps=3 * int(round(T / 3 / dt))))
            print(f"[b] {case:13s} PyElastica       dt={dt:.3g}: error {err:.2e}, wall {wall:.3f} s", flush=True)
    return recs


# ----------------------------------------------------------------------------------------------
# (c) cost per step: contact against free space, by element count and by primitive count
# ----------------------------------------------------------------------------------------------


def fixed_steps(scene, integ_of, x0):
    """A jitted ``(dt, n) -> (final state, all converged)`` of ``n`` steps of a traced size."""
    @jax.jit
    def run(dt, n):
        integ = integ_of(dt)
        aux = integ.init(scene, x0, jnp.zeros((), x0.phi.dtype))

        def body(i, c):
            s, a, ok = c
            s, a, st = integ.step(scene, s, a, i * dt, x0)
            return s, a, ok & st.converged & jnp.all(jnp.isfinite(s.phi))

        s, _, ok = jax.lax.fori_loop(0, n, body, (x0, aux, jnp.asarray(True)))
        return s, ok

    return run


def time_interleaved(runs, dts, n, rounds=5):
    """Compile every ``run`` (first call, less a warm call), then time them interleaved — a, b,
    a, b, … — keeping each one's best, so that drift on a shared machine moves them alike.
    Returns ``[(compile_s, best_s, converged), ...]``."""
    first, best, oks = [], [np.inf] * len(runs), []
    for run, dt in zip(runs, dts):
        t0 = time.perf_counter()
        _, ok = jax.block_until_ready(run(jnp.asarray(dt), n))
        first.append(time.perf_counter() - t0)
        oks.append(bool(ok))
    for _ in range(rounds):
        for i, (run, dt) in enumerate(zip(runs, dts)):
            t0 = time.perf_counter()
            jax.block_until_ready(run(jnp.asarray(dt), n))
            best[i] = min(best[i], time.perf_counter() - t0)
    return [(f - b, b, ok) for f, b, ok in zip(first, best, oks)]


METHODS = (("explicit", lambda d: jb.ExplicitLGVI(dt=d, check_stability=False)),
           ("genalpha", lambda d: jb.GeneralizedAlpha(dt=d)))


def _time_pair(label_scenes, x0, n, n_steps, case_of, extra=None):
    """Free-space and contact scenes timed interleaved per method; records with ``ratio``."""
    recs = []
    dt_e = 0.9 * min(jb.explicit_stability_limit(s, x0).dt_max for s in label_scenes.values())
    for method, make in METHODS:
        dt, steps = (dt_e, n_steps) if method == "explicit" else (1e-4, max(5, n_steps // 20))
        runs = [fixed_steps(s, make, x0) for s in label_scenes.values()]
        res = time_interleaved(runs, [dt, dt], steps)
        free = res[0][1] / steps
        for label, (comp, wall, ok) in zip(label_scenes, res):
            recs.append(rec(case_of(label), method, n, dt, wall / steps, comp, NAN, converged=ok,
                            ratio=wall / steps / free, **(extra or {})))
            print(f"[c] {case_of(label):10s} {method:8s} N={n:4d} dt={dt:.2e}: {1e6 * wall / steps:9.1f} µs/step, "
                  f"compile {comp:5.1f} s, ×{wall / steps / free:.2f} the free step", flush=True)
    return recs


def cost_records(sizes, n_steps):
    recs = []
    g = jnp.array([0.0, 0.0, -9.81])
    for n in sizes:
        rod = rod_of(n)
        c = Contact.for_rod(rod, (HalfSpace(),), R)
        p = float(c.penetration(float(rod.rhoA[0]) * 9.81))
        phi0 = rod.rest_phi.at[:, 2].set(R - p)
        scenes = {label: jb.Scene(rod, left=jb.Free(), gravity=g, contact=contact)
                  for label, contact in (("free", None), ("floor", c))}
        x0 = scenes["floor"].initial_state(phi=phi0)
        recs += _time_pair(scenes, x0, n, n_steps, lambda label: f"cost_{label}")
    return recs


def tree_cost_records(n, counts, n_steps):
    """A rod lying on the lower wall of a straight vessel of ``S`` collinear segments, against
    the free rod: the contact cost per primitive."""
    recs = []
    g = jnp.array([0.0, 0.0, -9.81])
    Rw = 2e-3
    rod = rod_of(n)
    for S in counts:
        pts = np.stack([np.linspace(-0.01, 0.06, S + 1), np.zeros(S + 1), np.zeros(S + 1)], 1)
        tree = VesselTree([pts], [np.full(S + 1, Rw)])
        c = Contact.for_rod(rod, (tree,), R)
        z0 = -(Rw - R) - float(c.penetration(float(rod.rhoA[0]) * 9.81))
        scenes = {"free": jb.Scene(rod, left=jb.Free(), gravity=g),
                  "tree": jb.Scene(rod, left=jb.Free(), gravity=g, contact=c)}
        x0 = scenes["tree"].initial_state(phi=rod.rest_phi.at[:, 2].set(z0))
        out = _time_pair(scenes, x0, n, n_steps, lambda label: "cost_free" if label == "free" else "cost_tree",
                         dict(primitives=S))
        recs += [r for r in out if r["case"] == "cost_tree"]
    return recs


# ----------------------------------------------------------------------------------------------
# (step) the largest generalized-α step on a fed rod
# ----------------------------------------------------------------------------------------------


def step_records(n, dts, T):
    mu, Rw, V = 0.1, 2e-3, 0.01
    rod = rod_of(n)
    q = float(rod.rhoA[0]) * 9.81
    c = Contact.for_rod(rod, (Tube((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), Rw),), R, friction=Friction(mu, mu, 1e-4))
    z0 = -(Rw - R) - float(c.penetration(q))

    def feed(t):
        ramp = jnp.where(t < 0.01, (t / 0.01) ** 2 * 0.005, t - 0.005)
        return jnp.array([V * ramp, 0.0, z0]), jnp.eye(3)

    scene = jb.Scene(rod, left=jb.Clamped(motion=feed), gravity=jnp.array([0.0, 0.0, -9.81]), contact=c,
                     damping=jb.KelvinVoigt.from_ratio(rod, 1e-3))
    x0 = scene.initial_state(phi=rod.rest_phi.at[:, 2].set(z0))
    dt_e = jb.explicit_stability_limit(scene, x0).dt_max
    dt_u = jb.explicit_stability_limit(eqx.tree_at(lambda s: s.damping, scene, None), x0).dt_max
    recs = [dict(case="feed_tube_stable_step", method="explicit", n_elements=n, dt=float(dt_e), wall_s=float("nan"),
                 compile_s=float("nan"), error=float("nan")),
            dict(case="feed_tube_undamped_stable_step", method="explicit", n_elements=n, dt=float(dt_u),
                 wall_s=float("nan"), compile_s=float("nan"), error=float("nan"))]
    print(f"explicit stable step (estimate) N={n}: {dt_e:.3g} s with the scene's Kelvin–Voigt damping, "
          f"{dt_u:.3g} s without it", flush=True)
    run = fixed_steps(scene, lambda d: jb.GeneralizedAlpha(dt=d, max_iter=40), x0)
    F_ref = mu * q * rod.length
    for k, dt in enumerate(dts):
        steps = int(round(T / dt))
        t0 = time.perf_counter()
        s, ok = jax.block_until_ready(run(jnp.asarray(dt), steps))
        wall = time.perf_counter() - t0
        F = float(feeder_reaction(scene, s, steps * dt)[0][0])
        err = abs(F / float(F_ref) - 1) if bool(ok) else float("nan")
        recs.append(dict(case="feed_tube", method="genalpha", n_elements=n, dt=float(dt), wall_s=wall,
                         compile_s=float("nan"), error=err))
        print(f"genalpha dt={dt:.1e}: converged={bool(ok)}, feeder force error {err:.2e}, wall {wall:.2f} s "
              f"({dt / dt_e:.0f}× the damped, {dt / dt_u:.0f}× the undamped explicit step)", flush=True)
    return recs


# ----------------------------------------------------------------------------------------------
# picture
# ----------------------------------------------------------------------------------------------


def picture(recs, extra, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=(11, 8.5))
    a = ax[0, 0]
    if extra:
        p = BEND
        th = np.linspace(0, np.pi / 2, 100)
        for rr in (p["Rb"] - p["Rw"], p["Rb"] + p["Rw"]):
            a.plot(1e3 * rr * np.sin(th), 1e3 * (p["Rb"] - rr * np.cos(th)), "k-", lw=1)
        for yy in (-p["Rw"], p["Rw"]):
            a.plot([-60, 0], [1e3 * yy, 1e3 * yy], "k-", lw=1)
        sh = np.asarray(extra["shapes"]["reference"])
        a.plot(1e3 * sh[:, 0], 1e3 * sh[:, 1], "-", color="C0", lw=2, label=f"rod at {extra['times'][-1]:.2g} s")
        tip = np.asarray(extra["tips"]["reference"])
        a.plot(1e3 * tip[:, 0], 1e3 * tip[:, 1], "o", color="C3", ms=4, label="tip (reference), every 20 ms")
        a.set_aspect("equal")
        a.set_xlabel("x (mm)")
        a.set_ylabel("y (mm)")
        a.set_title("(a) guidewire fed into a bend (μ_a 0.1, μ_t 0.2)")
        a.legend(fontsize=8, loc="upper left")
        ins = a.inset_axes([0.58, 0.08, 0.38, 0.35])
        t = np.asarray(extra["times"])
        for k, f in extra["forces"].items():
            if k == "reference" or "dt=0.004" in k or k.startswith("explicit"):
                ins.plot(t, 1e3 * np.asarray(f), "-" if k == "reference" else "--", lw=1.5 if k == "reference" else 1,
                         label=k.replace(" N=", "\nN="))
        ins.set_xlabel("t (s)", fontsize=7)
        ins.set_ylabel("feeder force (mN)", fontsize=7)
        ins.tick_params(labelsize=6)
        ins.legend(fontsize=5)
    a = ax[0, 1]
    for (method, n), m in (((k, n), mk) for k, mk in (("explicit", "s"), ("genalpha", "o"))
                           for n in sorted({r["n_elements"] for r in recs if r["case"] == "feed_bend"})):
        rs = sorted([r for r in recs if r["case"] == "feed_bend" and r["method"] == method and r["n_elements"] == n
                     and math.isfinite(r["error"])], key=lambda r: r["wall_s"])
        if rs:
            a.loglog([r["wall_s"] for r in rs], [r["error"] for r in rs], m + "-", label=f"{method} N={n} (tip)")
            a.loglog([r["wall_s"] for r in rs], [r["force_error"] for r in rs], m + ":", alpha=0.6,
                     label=f"{method} N={n} (force)")
            for r in rs:
                a.annotate(f"{r['dt']:.2g}", (r["wall_s"], r["error"]), fontsize=6)
    a.set_xlabel("wall time (s, compile apart)")
    a.set_ylabel("max tip error / L; max force error / max force")
    a.set_title("(a) work–precision against the reference (labels: Δt)")
    a.legend(fontsize=7)
    a = ax[1, 0]
    cases = [c for c in PLANE["cases"]]
    for ci, case in enumerate(cases):
        for method, m in (("jaxbeam_explicit", "s"), ("jaxbeam_genalpha", "o"), ("pyelastica", "^")):
            rs = [r for r in recs if r["case"] == case and r["method"] == method and math.isfinite(r["error"])]
            if rs:
                err = [max(r["error"], 1e-16) for r in rs]
                a.loglog([r["wall_s"] for r in rs], err, m, color=f"C{ci}", label=f"{case}: {method}")
    a.set_xlabel("wall time (s)")
    a.set_ylabel("error against the analytic answer (floored at 1e-16)")
    a.set_title("(b) rod on a plane with friction: jaxbeam and PyElastica")
    a.legend(fontsize=6, ncol=1)
    a = ax[1, 1]
    for method, m in (("explicit", "s"), ("genalpha", "o")):
        rs = sorted([r for r in recs if r["case"] == "cost_floor" and r["method"] == method], key=lambda r: r["n_elements"])
        if rs:
            a.semilogx([r["n_elements"] for r in rs], [r["ratio"] for r in rs], m + "-", label=f"floor, {method} (x: N)")
        rs = sorted([r for r in recs if r["case"] == "cost_tree" and r["method"] == method], key=lambda r: r["primitives"])
        if rs:
            a.semilogx([r["primitives"] for r in rs], [r["ratio"] for r in rs], m + "--",
                       label=f"vessel tree N={rs[0]['n_elements']}, {method} (x: segments)")
    a.axhline(1, color="k", lw=0.5)
    a.set_xlabel("N (floor) or number of vessel segments (tree)")
    a.set_ylabel("contact step / free-space step")
    a.set_title("(c) cost of contact per step")
    a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps and step sizes (a few minutes)")
    ap.add_argument("--json", default=None, help="write the records here instead of benchmarks/results/contact.json")
    ap.add_argument("--parts", default="a,b,c,step", help="comma-separated subset of a, b, c, step")
    ap.add_argument("--no-pyelastica", action="store_true", help="skip PyElastica in (b)")
    a = ap.parse_args()
    parts = set(a.parts.split(","))
    recs, extra = [], None
    t0 = time.perf_counter()
    if "a" in parts:
        r, extra = feed_bend_records(a.quick)
        recs += r
    if "b" in parts:
        recs += plane_records(a.quick, pyelastica=not a.no_pyelastica)
    if "c" in parts:
        recs += cost_records((20, 80, 320), 200 if a.quick else 1000)
        recs += tree_cost_records(80, (1, 4, 16), 200 if a.quick else 1000)
    if "step" in parts:
        recs += step_records(20, (2.5e-4, 5e-4, 1e-3, 2e-3, 4e-3, 8e-3, 1.6e-2, 3.2e-2), 0.064 if a.quick else 0.128)
    if extra is not None:  # the tip paths and forces (not shown in the tables) on the feed_bend records
        for r in recs:
            if r["case"] == "feed_bend":
                key = "reference" if r["method"] == "reference" else f"{r['method']} N={r['n_elements']} dt={r['dt']:.3g}"
                if key in extra["tips"]:
                    r["tip"] = extra["tips"][key]
                    r["detail"] = dict(times=extra["times"], feeder_force=extra["forces"][key])
    for r in recs:
        r["quick"] = bool(a.quick)
    out = Path(a.json) if a.json else ROOT / "benchmarks" / "results" / "contact.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(recs, indent=1))
    print(f"wrote {out} ({len(recs)} records, {time.perf_counter() - t0:.0f} s)")
    png = out.with_suffix(".png")
    picture(recs, extra, png)
    print(f"wrote {png}")


if __name__ == "__main__":
    main()
