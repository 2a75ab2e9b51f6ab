"""Steer a magnetic catheter into a chosen branch of a bifurcating vessel by gradients through
a contact rollout.

The device is the distal part of case C1 (``cases/navigation/C1_magnetic_catheter.json`` beside
this script): its soft 34 mm tip with the two axially magnetised NdFeB rings (device magnets:
dipole Br·V/μ₀, mass and rotary inertia added, their section stiffened) and 6 mm of the stiff
shaft. The rest of the 0.5 m shaft stays in the sheath as a prescribed straight segment whose end
is the rod's clamped, moving base: the feeder, advancing along the sheath axis at 10 mm/s (a
moving-base formulation, so no element is spent on the part that only slides in the sheath). The
vessel is case V1 (``V1_vessel_bifurcation.json``: sheath, parent vessel and a symmetric Y
bifurcation) as one :class:`~jaxbeam.environment.obstacles.VesselTree`; walls rigid, friction 0.04
(lubricated device), blood drag and buoyancy, gravity along −z.

The field is uniform, 20 mT (C1 allows 30 mT) in the x–y plane, switched on over the first 0.1 s;
its direction is piecewise linear in time through ``--controls`` angles. The loss is the mean
squared distance of the tip, over the saved times, from where it should be: on the centreline of
the parent vessel and then of the chosen branch, at the length fed so far. Adam on the
angles through one jitted ``value_and_grad`` of a generalized-α rollout (implicit contact and
friction; ρ∞ = 0, which damps the unresolved stiff contact modes that an impact of the magnetic tip
on the wall excites), started from the field along the vessel axis; then the same for the other
branch.

    python examples/catheter_navigation.py [--branch left|right|both] [--iters 12] [--out out]

Prints the loss history and the compile and run time of one loss-and-gradient; writes
``catheter_navigation.json`` (loss histories, angles, tips, insertion force at the feeder,
largest penetration of the wall), a picture of the rod in the vessel with the walls drawn
(``catheter_navigation.png``) and an animation (``catheter_navigation.gif``).
``--step-study`` also runs the optimised scene at growing steps and reports the largest
generalized-α step that converges against the explicit LGVI's stable step.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import NamedTuple

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxbeam as jb  # noqa: E402
from jaxbeam.environment.contact import Contact, Friction, contact_gaps  # noqa: E402
from jaxbeam.environment.fluid import Fluid  # noqa: E402
from jaxbeam.environment.obstacles import VesselTree  # noqa: E402
from jaxbeam.model.diagnostics import feeder_reaction  # noqa: E402

CASES = Path(__file__).resolve().parent / "cases" / "navigation"
SHAFT = 0.006  # m of the stiff shaft modelled beyond the sheath's end
FEED = 0.01  # m/s, the task's feed rate
TIP_X0 = 0.036  # tip at t = 0, 4 mm before the bifurcation (x = 40 mm)
RAMP = 0.1  # s over which the field is switched on
B = 0.02  # T


def load_cases():
    c1 = json.loads((CASES / "C1_magnetic_catheter.json").read_text())
    v1 = json.loads((CASES / "V1_vessel_bifurcation.json").read_text())
    return c1, v1


def catheter(c1, n_tip):
    """The distal 40 mm of C1, straight along +x with its tip at ``TIP_X0``."""
    case = dict(c1, shaft=dict(c1["shaft"], length_m=SHAFT))
    length = SHAFT + c1["tip"]["length_m"]
    rod, magnets = jb.device_from_case(case, n_shaft=2, n_tip=n_tip, origin=(TIP_X0 - length, 0.0, 0.0))
    return rod, magnets


def vessel(v1):
    lines = [v1["sheath"]["centreline_m"]] + [v["centreline_m"] for v in v1["vessels"]]
    radii = [[v1["sheath"]["inner_radius_m"]] * len(v1["sheath"]["centreline_m"])] + [v["radius_m"] for v in v1["vessels"]]
    return VesselTree([jnp.asarray(p) for p in lines], [jnp.asarray(r) for r in radii]), lines, radii


def feeder(x_base0):
    def motion(t):
        return jnp.stack([x_base0 + FEED * t, 0.0 * t, 0.0 * t]), jnp.eye(3)

    return motion


def field_of(angles, t1):
    """Uniform field: zero at t = 0, magnitude B from ``RAMP`` on, its direction in the x–y plane
    linear in time between the control angles at equally spaced times in [RAMP, t1]."""
    times = jnp.concatenate([jnp.zeros(1), jnp.linspace(RAMP, t1, angles.shape[0])])
    b = B * jnp.stack([jnp.cos(angles), jnp.sin(angles), jnp.zeros_like(angles)], -1)
    return jb.PiecewiseLinearField(times, jnp.concatenate([jnp.zeros((1, 3)), b]))


def build(c1, v1, n_tip, t1):
    rod, _ = catheter(c1, n_tip)
    tree, lines, radii = vessel(v1)
    r_out = 0.5 * c1["outer_diameter_m"]
    fr = v1["friction"]
    contact = Contact.for_rod(rod, (tree,), r_out, friction=Friction(fr["axial"], fr["transverse"], 1e-3))
    fl = v1["fluid"]  # blood at rest
    fluid = Fluid(r_out, fl["density_kg_m3"], fl["dynamic_viscosity_Pa_s"])
    base = feeder(float(rod.rest_phi[0, 0]))

    def scene_of(angles):
        return jb.Scene(rod, left=jb.Clamped(motion=base), gravity=jnp.asarray(c1["gravity_m_s2"]),
                        field=field_of(angles, t1), contact=contact, fluid=fluid,
                        damping=jb.KelvinVoigt.from_ratio(rod, 2e-3))

    return rod, scene_of, (lines, radii)


def route(v1, name, depth):
    """Points (K, 3) at insertion ``depth`` (K,) along the centrelines of the parent vessel, then
    the branch ``name``: where the tip is to be when that much of the device has been fed."""
    parent = np.asarray(next(v for v in v1["vessels"] if v["name"] == "parent")["centreline_m"])
    branch = np.asarray(next(v for v in v1["vessels"] if v["name"] == name)["centreline_m"])
    pts = np.concatenate([parent, branch[1:]])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    return jnp.asarray(np.stack([np.interp(depth, s, pts[:, i]) for i in range(3)], -1))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--branch", default="both", choices=["left", "right", "both"])
    ap.add_argument("--iters", type=int, default=12)
    ap.add_argument("--lr", type=float, default=0.3)
    ap.add_argument("--n", type=int, default=12, help="elements in the soft tip (the shaft has 2)")
    ap.add_argument("--dt", type=float, default=5e-3)
    ap.add_argument("--t1", type=float, default=1.5, help="s of feeding (the tip advances FEED·t1)")
    ap.add_argument("--controls", type=int, default=4)
    ap.add_argument("--step-study", action="store_true")
    ap.add_argument("--out", default="out")
    a = ap.parse_args(argv)
    import optax

    c1, v1 = load_cases()
    rod, scene_of, walls = build(c1, v1, a.n, a.t1)
    integ = jb.GeneralizedAlpha(dt=a.dt, rho_inf=0.0)
    n_save = max(int(round(a.t1 / 0.05)), 1)
    ts = np.round(np.linspace(0.0, a.t1, n_save + 1) / a.dt) * a.dt

    def rollout(angles):
        return jb.simulate(scene_of(angles), integ, t1=float(ts[-1]), ts=ts)

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    record = {"n_elements": rod.n_elements, "dt": a.dt, "t1": float(ts[-1]), "field_T": B}
    sols = {}

    def loss(angles, path):
        """Mean squared distance (mm²) of the tip from where it should be on the route."""
        tip = rollout(angles).tip
        return jnp.mean(jnp.sum((tip - path) ** 2, -1)) / 1e-6

    vg = jax.jit(jax.value_and_grad(loss))  # one compilation for both branches (the route is an argument)
    for name in (["left", "right"] if a.branch == "both" else [a.branch]):
        path = route(v1, name, TIP_X0 + FEED * ts)
        angles = jnp.zeros(a.controls)  # field along the vessel axis
        t0 = time.perf_counter()
        jax.block_until_ready(vg(angles, path))
        t_first = time.perf_counter() - t0
        t0 = time.perf_counter()
        jax.block_until_ready(vg(angles, path))
        t_run = time.perf_counter() - t0
        print(f"[{name}] loss-and-gradient of a {float(ts[-1])} s rollout ({int(round(float(ts[-1]) / a.dt))} steps, "
              f"N = {rod.n_elements}): first call {t_first:.1f} s (compilation), then {t_run:.2f} s")
        opt = optax.adam(a.lr)
        st = opt.init(angles)
        hist = []
        for i in range(a.iters):
            val, g = vg(angles, path)
            hist.append(float(val))
            print(f"[{name}] iter {i:3d}  tip {np.sqrt(float(val)):6.3f} mm (rms) from the route into the {name} branch  "
                  f"angles {np.round(np.degrees(np.asarray(angles)), 1)} deg")
            upd, st = opt.update(g, st)
            angles = optax.apply_updates(angles, upd)
        sol = rollout(angles)
        final = float(jnp.mean(jnp.sum((sol.tip - path) ** 2, -1)) / 1e-6)
        miss = float(jnp.linalg.norm(sol.tip[-1] - path[-1]) * 1e3)
        print(f"[{name}] final: tip {np.sqrt(final):.3f} mm (rms) from the route, {miss:.3f} mm from its end, "
              f"in the {branch_of(sol.tip[-1])} branch")
        scene = scene_of(angles)
        states = [jax.tree_util.tree_map(lambda x, k=k: x[k], sol.states) for k in range(len(sol.ts))]
        # quasi-static insertion force at the feeder (from the first saved step on: the rest state at t = 0
        # has the base moving into a rod at rest, whose damping force is not a feeding force)
        force = [float(feeder_reaction(scene, s, t)[0] @ s.R[0][:, 0]) for s, t in zip(states[1:], np.asarray(sol.ts)[1:])]
        gaps = jax.vmap(lambda p, t: contact_gaps(scene.contact, p, t))(sol.states.phi, sol.ts)
        record[name] = {"loss_history_mm2": hist, "final_loss_mm2": final, "final_miss_mm": miss, "angles_rad": np.asarray(angles).tolist(),
                        "tip_m": np.asarray(sol.tip[-1]).tolist(), "entered": branch_of(sol.tip[-1]),
                        "first_call_s": t_first, "compile_s": t_first - t_run, "run_s": t_run, "ts": np.asarray(sol.ts).tolist(),
                        "insertion_force_N": force, "max_penetration_m": float(jnp.max(-gaps)),
                        "max_penetration_over_radius": float(jnp.max(-gaps) / scene.contact.radius),
                        "tip_path_m": np.asarray(sol.tip).tolist()}
        sols[name] = Run(sol.states, path)
        if a.step_study:
            record[name]["step_study"] = step_study(scene, integ, ts)
    (out / "catheter_navigation.json").write_text(json.dumps(record, indent=1))
    print(f"wrote {out / 'catheter_navigation.json'}")
    _pictures(sols, walls, v1, out)


class Run(NamedTuple):
    states: object
    route: jax.Array


def branch_of(tip):
    """Which lumen the point lies in: the branch whose centreline is nearest, past the bifurcation."""
    x, y = float(tip[0]), float(tip[1])
    if x < 0.04:
        return "parent"
    return "left" if y > 0 else "right"


def step_study(scene, integ, ts, divisions=(150, 75, 30)):
    """The largest generalized-α step that converges on ``scene`` (steps ``t1/n``), against the
    explicit stable step."""
    rows = []
    for dt in [float(ts[-1]) / n for n in divisions]:
        sol = jb.simulate(scene, jb.GeneralizedAlpha(dt=dt, rho_inf=integ.rho_inf), t1=float(ts[-1]), throw=False)
        ok = bool(np.all(np.asarray(sol.converged)))
        rows.append({"dt": dt, "converged": ok, "tip_m": np.asarray(sol.tip[-1]).tolist()})
        print(f"  generalized-alpha dt = {dt:g} s: {'converged' if ok else 'did not converge'}")
    limit = float(jb.explicit_stability_limit(scene).dt_max)
    largest = max([r["dt"] for r in rows if r["converged"]], default=None)
    print(f"  largest converged step {largest} s; explicit LGVI stable step {limit:.3g} s")
    return {"rows": rows, "largest_converged_dt": largest, "explicit_stable_dt": limit}


def _outline(lines, radii):
    """Wall outlines (x–y) of each straight lumen: polylines offset by ± the radius."""
    segs = []
    for pts, rr in zip(lines, radii):
        p, r = np.asarray(pts), np.asarray(rr)
        d = (p[-1] - p[0]) / np.linalg.norm(p[-1] - p[0])
        nrm = np.array([-d[1], d[0], 0.0])
        segs += [p + s * r[:, None] * nrm for s in (1, -1)]
    return segs


def _pictures(sols, walls, v1, out):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.animation import FuncAnimation, PillowWriter
    except ImportError:
        print("(matplotlib not installed: no picture)")
        return
    outline = _outline(*walls)
    names = list(sols)
    fig, axes = plt.subplots(1, len(names), figsize=(6 * len(names), 4), squeeze=False)
    for ax, name in zip(axes[0], names):
        phi = np.asarray(sols[name].states.phi)
        for w in outline:
            ax.plot(w[:, 0] * 1e3, w[:, 1] * 1e3, "k-", lw=1)
        for k in range(0, phi.shape[0], max(phi.shape[0] // 8, 1)):
            ax.plot(phi[k, :, 0] * 1e3, phi[k, :, 1] * 1e3, color=plt.cm.viridis(k / (phi.shape[0] - 1)), lw=1.5)
        ax.plot(phi[-1, :, 0] * 1e3, phi[-1, :, 1] * 1e3, color=plt.cm.viridis(1.0), lw=2.5)
        g = np.asarray(sols[name].route) * 1e3
        ax.plot(g[:, 0], g[:, 1], "r:", lw=1, label="route (tip target over time)")
        ax.set_xlim(-10, 75)
        ax.set_aspect("equal")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_title(f"steered into the {name} branch (colour: time)")
        ax.legend(loc="lower left")
    fig.savefig(out / "catheter_navigation.png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    fig, axes = plt.subplots(1, len(names), figsize=(6 * len(names), 4), squeeze=False)
    lines = []
    for ax, name in zip(axes[0], names):
        for w in outline:
            ax.plot(w[:, 0] * 1e3, w[:, 1] * 1e3, "k-", lw=1)
        ax.set_xlim(-10, 75)
        ax.set_ylim(-25, 25)
        ax.set_aspect("equal")
        ax.set_title(name)
        (ln,) = ax.plot([], [], "b-", lw=2)
        lines.append((ln, np.asarray(sols[name].states.phi)))
    n = lines[0][1].shape[0]

    def frame(k):
        for ln, phi in lines:
            ln.set_data(phi[k, :, 0] * 1e3, phi[k, :, 1] * 1e3)
        return [ln for ln, _ in lines]

    FuncAnimation(fig, frame, frames=n, blit=True).save(out / "catheter_navigation.gif", writer=PillowWriter(fps=10))
    plt.close(fig)
    print(f"wrote {out / 'catheter_navigation.png'} and {out / 'catheter_navigation.gif'}")


if __name__ == "__main__":
    main()
