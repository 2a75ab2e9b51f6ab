"""Coil currents that steer a magnetic catheter's tip through targets: statics, then dynamics.

The catheter is the navigation case C1 (``cases/navigation/C1_magnetic_catheter.json``: shaft
E = 170 MPa, soft tip E = 21 MPa over 34 mm, tube 1.33/0.8 mm, two NdFeB ring magnets of 4 mm, Br = 1.45 T, at the
start and at the end of the tip), built by :func:`jaxbeam.model.devices.device_from_case` with its ring
magnets as device magnets. Its last 10 cm of shaft and the tip leave an introducer sheath
(clamped) so that the tip rests at the centre of an eight-coil system
(:func:`jaxbeam.environment.coils.eight_coil_geometry`: OctoMag-like, four coils in the horizontal plane and
four at 45° elevation, 12 cm from the centre; air-core loops of radius 4 cm and 500 turns, exact
elliptic-integral fields), under gravity.

**Statics (fast).** For each target in turn the eight currents minimise
``|tip − target|²/tol² + w·P/P_max`` (``P = Σ R I²`` the coil power, a secondary objective) with
Adam, the currents kept inside the per-coil limit (20 A) and the power limit (``P_max``) by
:meth:`jaxbeam.environment.bounds.CurrentLimits.from_unconstrained`; each loss is a static equilibrium
(:func:`jaxbeam.solve_static`) differentiated by the implicit function theorem, warm-started
from the previous target's currents. The targets are the tips reached under known feasible
currents (so they are reachable).

**Dynamics.** The three current vectors become one schedule (keyframes, 0.6 s per target: a
0.15 s ramp to a first current vector, another to a second, then a hold; both start at the
target's static currents, the second gives the rollout room to shape the approach), played on
the catheter from its equilibrium at zero current, in a viscous fluid (drag 0.01 N·s/m², about
blood's on this tube), by a generalized-α rollout (dt = 20 ms, 90 steps). The rollout sees the
coils as an eMNS maker calibrates them: five point dipoles on each coil's axis
(:class:`jaxbeam.environment.coils.DipoleCoil`), fitted to the exact loop field over the workspace (the
largest error is printed, ~1e-4 of the field); the exact elliptic-integral field, evaluated with
its second derivatives in every Newton iteration and in the adjoint, would take most of the
step (``benchmarks/fields.py``, ``step_share``) and minutes of compilation. Played as it comes
from statics the tip swings about each target (the catheter's first mode, ~3 Hz, is lightly
damped); the schedule is then refined by Adam on the gradient through the rollout (the tip
scored over the last 0.2 s of every hold, the power term kept), warm-started from the static
currents and kept within the same limits. Compile and run times of one loss-and-gradient of
each phase are printed. Writes ``design_coil_currents.png`` (coils, field arrows in the
workspace, static and dynamic rod shapes, the tip's distance to its target over time) and
``design_coil_currents.json`` to ``--out``; ``--scene PATH`` also writes the refined schedule as
a scene file (``examples/scenes/C1_eight_coils.toml`` was written so, with the exact loops).

With the defaults (``--n 8``, 60 static iterations per target, 20 dynamic ones) the static tips
end within 0.65 mm of their targets (0.50, 0.64, 0.39 mm; the power limit active for two), the
field at most 23 mT at the rod (C1's limit: 30 mT). In the rollout, the RMS tip error over the
scored windows is 3.5, 5.7, 3.5 mm with the static schedule and 2.0, 3.6, 3.1 mm refined. One
loss-and-gradient compiled in 80 s (statics) and 84 s (the rollout) and ran in 0.36 s and 3.4 s
on a shared 2-core machine; the whole run took 3 CPU-minutes.

    python examples/design_coil_currents.py [--out out] [--iters 60] [--n 8] [--scene PATH]

``--iters`` sets the static iterations per target; the dynamic refinement takes a third of them.
"""

import json
import time
from pathlib import Path

from _common import jax, jb, jnp, np, optax, parse_args, save, summary  # noqa: F401

from jaxbeam.environment import bounds, coils
from jaxbeam.model import devices

# the navigation case C1 shipped beside the examples, with 10 cm of its shaft outside the sheath
_CASE = json.loads((Path(__file__).resolve().parent / "cases" / "navigation" / "C1_magnetic_catheter.json").read_text())
C1 = dict(_CASE, shaft=dict(_CASE["shaft"], length_m=0.10))
I_MAX, R_COIL, P_MAX = 20.0, 0.5, 800.0  # A, Ω, W (at most ~sqrt(800/(8·0.5)) = 14 A in all coils)
TOL = 1e-3  # m: target tolerance scale of the loss
W_POWER = 1e-2


def build(n_shaft, n_tip):
    rod, _ = devices.device_from_case(C1, n_shaft, n_tip)
    L = float(rod.length)
    rod = rod.with_(rest_phi=rod.rest_phi - jnp.array([L, 0.0, 0.0]))  # tip at the origin
    centres, axes = coils.eight_coil_geometry(0.12)
    cs = [coils.LoopCoil(0.04, centre=c, axis=a, turns=500) for c, a in zip(centres, axes)]
    return rod, coils.CoilSystem(cs, jnp.zeros(8)), centres, axes


T_HOLD, T_RAMP, SETTLE, DT = 0.6, 0.15, 0.2, 0.02  # s: per target, ramp, scored end of each hold, step
DRAG = 0.01  # N·s/m²: viscous drag per length (slender-body value of blood on the 1.33 mm tube)


def calibrated_model(system, centres, axes, radius=0.04, n_points=600):
    """The coils as an eMNS maker models them: each coil five point dipoles on its axis (at the
    centre, ±15 and ±30 mm) with moments per ampere fitted by least squares to the exact loop field
    at ``n_points`` random points of the workspace ball (``radius`` about the origin). Returns the
    :class:`~jaxbeam.environment.coils.CoilSystem` of :class:`~jaxbeam.environment.coils.DipoleCoil` and the largest error
    over the points relative to each coil's largest field there."""
    rng = np.random.default_rng(0)
    P = rng.normal(size=(n_points, 3))
    P *= radius * rng.uniform(size=(n_points, 1)) ** (1 / 3) / np.linalg.norm(P, axis=1, keepdims=True)
    B = np.asarray(jb.jit(jax.vmap(system.unit_fields))(jnp.asarray(P)))  # (P, 3, 8) T/A
    offsets = np.array([-0.03, -0.015, 0.0, 0.015, 0.03])
    model, err = [], 0.0
    for i, (c, d) in enumerate(zip(centres, axes)):
        pos = c + offsets[:, None] * d
        A = np.stack([np.asarray(jax.vmap(lambda x: coils.dipole_field(x - p, jnp.asarray(d)))(jnp.asarray(P))).ravel()
                      for p in pos], -1)
        m, *_ = np.linalg.lstsq(A, B[:, :, i].ravel(), rcond=None)
        fit = (A @ m).reshape(-1, 3)
        err = max(err, float(np.max(np.linalg.norm(fit - B[:, :, i], axis=1)) / np.max(np.linalg.norm(B[:, :, i], axis=1))))
        model.append(coils.DipoleCoil(pos, m[:, None] * d))
    return coils.CoilSystem(model, jnp.zeros(len(model))), err


def keyframes(I):
    """Current keyframes (times (2K+1,), values (2K+1, 8)) from zero through the 2K current vectors
    ``I`` (2K, 8): for target k, a ramp of ``T_RAMP`` to ``I[2k]``, another to ``I[2k+1]``, held
    to the end of its ``T_HOLD`` (two vectors per target leave the rollout room to shape the
    approach; both start at the static currents)."""
    K = I.shape[0] // 2
    times = [0.0] + [t for k in range(K) for t in (k * T_HOLD + T_RAMP, k * T_HOLD + 2 * T_RAMP, (k + 1) * T_HOLD)]
    vals = [I[0] * 0] + [v for k in range(K) for v in (I[2 * k], I[2 * k + 1], I[2 * k + 1])]
    return jnp.asarray(times), jnp.stack(vals)


def timed(f, *args):
    """(compile + first call seconds, second call seconds, value) of a jitted ``f``."""
    t0 = time.perf_counter()
    jax.block_until_ready(f(*args))
    c = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = jax.block_until_ready(f(*args))
    return c, time.perf_counter() - t0, out


def adam(vg, z, iters, lr, *extra):
    opt = optax.adam(lr)
    state, hist = opt.init(z), []
    for _ in range(iters):
        v, gr = vg(z, *extra)
        hist.append(float(v))
        u, state = opt.update(gr, state, z)
        z = optax.apply_updates(z, u)
    return z, hist


def scene_spec(times, values):
    """The catheter in the eight coils with the current schedule, as a scene-file description
    (2 mm elements; units written in the keys)."""
    n_shaft, n_tip = 50, 17
    L = C1["shaft"]["length_m"] + C1["tip"]["length_m"]
    centres, axes = coils.eight_coil_geometry(0.12)
    tip_start = C1["shaft"]["length_m"]
    ro, ri = 0.5 * C1["outer_diameter_m"], 0.5 * C1["inner_diameter_m"]
    return {
        "meta": {"name": "C1_eight_coils", "description": (
            "The C1 magnetic catheter (10 cm of shaft out of a clamped sheath, soft 34 mm tip, two NdFeB ring "
            "magnets) with its tip at the centre of an OctoMag-like eight-coil system, steered through three "
            "targets by the current schedule optimised in examples/design_coil_currents.py; blood-like drag.")},
        "rod": {"length": L, "n_elements": n_shaft + n_tip, "origin": [-L, 0.0, 0.0],
                "section": {"kind": "tube", "outer_radius": ro, "inner_radius": ri},
                "material": {"E": [C1["shaft"]["youngs_modulus_Pa"]] * n_shaft + [C1["tip"]["youngs_modulus_Pa"]] * n_tip,
                             "nu": 0.45, "rho": 1100.0}},
        "gravity": {"g": [0.0, 0.0, -9.81]},
        "drag": {"c": DRAG},
        "coil_system": {
            "coils": [{"kind": "loop", "radius_mm": 40.0, "turns": 500.0, "centre_mm": (1e3 * c).tolist(),
                       "axis": d.tolist()} for c, d in zip(centres, axes)],
            "currents": {"kind": "keyframes", "times_s": np.asarray(times).tolist(),
                         "values_A": np.asarray(values).tolist()},
            "limits": {"max_current_A": I_MAX, "resistance_ohm": R_COIL, "max_power_W": P_MAX},
        },
        "device": {"stiffening": 100.0, "magnets": [
            {"kind": "ring", "start_m": tip_start + m["at_arclength_from_tip_start_m"], "length_m": m["length_m"],
             "outer_diameter_m": m["outer_diameter_m"], "inner_diameter_m": m["inner_diameter_m"],
             "remanence_T": m["remanence_T"], "density_kg_m3": m["density_kg_m3"]} for m in C1["magnets"]]},
        "integrator": {"kind": "generalized_alpha", "dt": DT},
        "output": {"t_end": float(times[-1]), "save_interval": 0.04},
    }


def main():
    a = parse_args(__doc__, iters=60, lr=0.15, n=8, scene="")
    t_all = time.perf_counter()
    rod, system, centres, axes = build(a.n, a.n)
    lim = bounds.CurrentLimits(I_MAX, 8, resistance=R_COIL, max_power=P_MAX)
    g = jnp.array([0.0, 0.0, -9.81])

    def equilibrium(I):
        scene = jb.Scene(rod, gravity=g, field=system.with_currents(I))
        return jb.solve_static(scene, tol=1e-10, stability=False, throw=False)

    rng = np.random.default_rng(3)
    I_true = [lim.project(jnp.asarray(rng.uniform(-I_MAX, I_MAX, 8))) for _ in range(3)]
    targets = [equilibrium(I).tip for I in I_true]
    K = len(targets)

    # ------------------------------------------------------------------ statics, target by target
    def loss(z, target):
        I = lim.from_unconstrained(z)
        tip = equilibrium(I).tip
        return jnp.sum((tip - target) ** 2) / TOL**2 + W_POWER * lim.power(I) / P_MAX

    vg = jb.jit(jax.value_and_grad(loss))
    compile_s, run_s, _ = timed(vg, jnp.zeros(8), targets[0])
    print(f"statics: one loss-and-gradient: compile {compile_s:.1f} s, run {run_s * 1e3:.1f} ms")

    z = jnp.zeros(8)
    results, shapes, hist_all, Z = [], [], [], []
    for k, target in enumerate(targets):
        z, hist = adam(vg, z, a.iters, a.lr, target)
        Z.append(z)
        I = lim.from_unconstrained(z)
        res = equilibrium(I)
        lim.check(I)
        err = float(jnp.linalg.norm(res.tip - target))
        bmax = bounds.check_field_magnitude(system.with_currents(I), res.state.phi, limit=0.03)
        results.append(dict(target=np.asarray(target).tolist(), tip_error_m=err, currents_A=np.asarray(I).tolist(),
                            power_W=float(lim.power(I)), max_field_T=bmax, converged=bool(res.converged)))
        shapes.append(np.asarray(res.state.phi))
        hist_all += hist
        print(f"target {k}: tip error {err * 1e3:.3f} mm, power {float(lim.power(I)):.1f} W, "
              f"max |I| {float(jnp.max(jnp.abs(I))):.2f} A, |b| ≤ {bmax * 1e3:.1f} mT")

    # ------------------------------------------------------------------ dynamics: the schedule rolled out
    state0 = equilibrium(jnp.zeros(8)).state  # hanging in the sheath, coils off
    model, fit_err = calibrated_model(system, centres, axes)
    print(f"calibrated five-dipole model of each coil: largest field error {fit_err:.1e} of its field in the workspace")
    integ = jb.GeneralizedAlpha(dt=DT)
    t_end = K * T_HOLD
    ts = np.round(np.arange(0.0, t_end + 1e-9, 0.04), 10)
    scored = [np.flatnonzero((ts > (k + 1) * T_HOLD - SETTLE - 1e-9) & (ts < (k + 1) * T_HOLD + 1e-9)) for k in range(K)]
    target_of = np.stack([np.asarray(targets[min(max(int(np.ceil(t / T_HOLD - 1e-9)) - 1, 0), K - 1)]) for t in ts])
    drag = jb.Drag(c=DRAG)

    def rollout(Zs):
        I = jax.vmap(lim.from_unconstrained)(Zs)
        field = model.with_currents(coils.KeyframeCurrents(*keyframes(I)))
        scene = jb.Scene(rod, gravity=g, field=field, drag=drag)
        sol = jb.simulate(scene, integ, state0, t1=t_end, ts=ts, throw=False, checkpoint=jb.StepCheckpoint())
        return sol, I

    ends = [int(np.argmin(np.abs(ts - (k + 1) * T_HOLD))) for k in range(K)]

    def dyn_loss(Zs):
        sol, I = rollout(Zs)
        tip = sol.states.phi[:, -1]
        err = sum(jnp.mean(jnp.sum((tip[idx] - targets[k]) ** 2, -1)) for k, idx in enumerate(scored))
        aux = dict(tip=tip, shapes=sol.states.phi[jnp.asarray(ends)], converged=jnp.all(sol.converged), I=I,
                   iterations=jnp.sum(sol.iterations))
        return err / TOL**2 + W_POWER * jnp.mean(lim.power(I)) / P_MAX, aux

    # one program: the rollout's records come out beside the loss (no second compilation)
    dvg = jb.jit(jax.value_and_grad(dyn_loss, has_aux=True))
    Z0 = jnp.repeat(jnp.stack(Z), 2, axis=0)  # (2K, 8): warm start at the static currents
    dyn_compile_s, dyn_run_s, ((v, aux0), gr) = timed(dvg, Z0)
    n_steps = int(round(t_end / DT))
    print(f"dynamics ({n_steps} generalized-α steps, {float(aux0['iterations']) / n_steps:.1f} Newton iterations "
          f"per step): one loss-and-gradient: compile {dyn_compile_s:.1f} s, run {dyn_run_s:.2f} s")
    opt = optax.adam(optax.exponential_decay(0.1 * a.lr, max(a.iters // 3, 1), 0.3))
    Zd, state, dhist = Z0, opt.init(Z0), []
    aux1 = aux0
    for _ in range(a.iters // 3):
        dhist.append(float(v))
        u, state = opt.update(gr, state, Zd)
        Zd = optax.apply_updates(Zd, u)
        (v, aux1), gr = dvg(Zd)
    dhist.append(float(v))

    dyn = {}
    for name, aux in (("static schedule", aux0), ("refined schedule", aux1)):
        I = np.asarray(aux["I"])
        lim.check(I)
        dist = np.linalg.norm(np.asarray(aux["tip"]) - target_of, axis=1)
        dyn[name] = dict(
            tip_error_end_of_hold_m=[float(dist[i]) for i in ends],
            rms_error_scored_m=[float(np.sqrt(np.mean(dist[idx] ** 2))) for idx in scored],
            max_power_W=float(np.max(np.asarray(lim.power(I)))), currents_A=I.tolist(), distance_m=dist.tolist(),
            shapes=np.asarray(aux["shapes"]).tolist(), converged=bool(aux["converged"]))
        print(f"dynamics, {name}: tip error at the end of each hold "
              + ", ".join(f"{e * 1e3:.2f}" for e in dyn[name]["tip_error_end_of_hold_m"])
              + " mm; RMS over the scored windows " + ", ".join(f"{e * 1e3:.2f}" for e in dyn[name]["rms_error_scored_m"])
              + f" mm; max power {dyn[name]['max_power_W']:.0f} W")

    if a.scene:
        from jaxbeam.io.scenefile import SceneSpec, save_scene

        times, values = keyframes(jnp.asarray(dyn["refined schedule"]["currents_A"]))
        print("wrote", save_scene(SceneSpec.from_dict(scene_spec(times, values)), a.scene))

    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(16, 5))
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    for c, d in zip(centres, axes):
        ax.quiver(*c, *(0.03 * d), color="k")
    ax.scatter(*centres.T, s=60, c="tab:orange", label="coils")
    for k, s in enumerate(shapes):
        ax.plot(*s.T, lw=2, color=f"C{k}")
        ax.plot(*np.asarray(dyn["refined schedule"]["shapes"][k]).T, "--", lw=1, color=f"C{k}")
    ax.scatter(*np.asarray(targets).T, c="r", marker="x", label="targets")
    ax.set_title("eight coils; static (—) and dynamic (--) shapes")
    ax.legend()
    ax2 = fig.add_subplot(1, 3, 2)
    xs = np.linspace(-0.04, 0.02, 13)
    ys = np.linspace(-0.03, 0.03, 11)
    X, Y = np.meshgrid(xs, ys)
    P = jnp.asarray(np.stack([X.ravel(), Y.ravel(), 0 * X.ravel()], -1))
    B = np.asarray(jax.vmap(lambda x: system.with_currents(jnp.asarray(results[0]["currents_A"]))(x, 0.0))(P))
    ax2.quiver(X.ravel(), Y.ravel(), B[:, 0], B[:, 1])
    for k, s in enumerate(shapes):
        ax2.plot(s[:, 0], s[:, 1], color=f"C{k}")
    ax2.plot(*np.asarray(targets)[:, :2].T, "rx")
    ax2.set_aspect("equal")
    ax2.set_title("field in z = 0 for target 0 (arrows), static shapes (x-y)")
    ax3 = fig.add_subplot(1, 3, 3)
    for name, st in (("static schedule", ":"), ("refined schedule", "-")):
        ax3.semilogy(ts, np.maximum(np.asarray(dyn[name]["distance_m"]) * 1e3, 1e-3), st, label=name)
    for k in range(K):
        ax3.axvspan((k + 1) * T_HOLD - SETTLE, (k + 1) * T_HOLD, color="0.9")
    ax3.set_xlabel("t (s)")
    ax3.set_ylabel("|tip − current target| (mm)")
    ax3.set_title("generalized-α rollout (scored windows shaded)")
    ax3.legend()
    save(fig, a.out, "design_coil_currents")
    summary("design_coil_currents", a.out, np.asarray(hist_all),
            {**{f"target {k} static tip error (m)": r["tip_error_m"] for k, r in enumerate(results)},
             **{f"target {k} dynamic tip error, refined, end of hold (m)": e
                for k, e in enumerate(dyn["refined schedule"]["tip_error_end_of_hold_m"])}},
            time.perf_counter() - t_all,
            extra=dict(results=results, compile_s=compile_s, run_s=run_s, dynamic_compile_s=dyn_compile_s,
                       dynamic_run_s=dyn_run_s, dynamic_steps=int(round(t_end / DT)), dynamic=dyn,
                       dynamic_history=dhist, calibrated_model_error=fit_err))


if __name__ == "__main__":
    main()
