"""Coil currents that steer a magnetic catheter's tip through targets, in statics.

The catheter is the navigation case C1 (its numbers written out below: shaft E = 170 MPa, soft tip E = 21 MPa over 34 mm, tube 1.33/0.8 mm, two NdFeB ring
magnets of 4 mm, Br = 1.45 T, at the start and at the end of the tip), built by
:func:`jaxbeam.devices.device_from_case` with its ring magnets as device magnets. Its last
10 cm of shaft and the tip leave an introducer sheath (clamped) so that the tip rests at the
centre of an eight-coil system (:func:`jaxbeam.coils.eight_coil_geometry`: OctoMag-like, four
coils in the horizontal plane and four at 45° elevation, 12 cm from the centre; air-core loops
of radius 4 cm and 500 turns, exact elliptic-integral fields), under gravity.

For each target in turn the eight currents minimise ``|tip − target|²/tol² + w·P/P_max``
(``P = Σ R I²`` the coil power, a secondary objective) with Adam, the currents kept inside the
per-coil limit (20 A) and the power limit (``P_max``) by
:meth:`jaxbeam.bounds.CurrentLimits.from_unconstrained`; each loss is a static equilibrium
(:func:`jaxbeam.solve_static`) differentiated by the implicit function theorem, warm-started
from the previous target's currents. The targets are the tips reached under known feasible
currents (so they are reachable). Writes ``design_coil_currents.png`` (coils, field arrows in
the workspace, rod shapes and targets) and ``design_coil_currents.json`` to ``--out``.

With ``--n 4`` (4 + 4 elements) and 40 iterations per target the tips end within 2 mm of
their targets (0.5, 1.7, 1.1 mm; the power limit active for two of the three), the field
below C1's 30 mT limit at the rod. Statics only: the dynamic rollout of the schedule is not
part of this example yet.

    python examples/design_coil_currents.py [--out out] [--iters 60] [--n 8]
"""

import time

from _common import jax, jb, jnp, np, optax, parse_args, save, summary  # noqa: F401

from jaxbeam import bounds, coils, devices

C1 = {
    "shaft": {"length_m": 0.10, "youngs_modulus_Pa": 1.7e8, "poisson_ratio": 0.45, "density_kg_m3": 1100.0},
    "tip": {"length_m": 0.034, "youngs_modulus_Pa": 2.1e7, "poisson_ratio": 0.45, "density_kg_m3": 1100.0},
    "outer_diameter_m": 0.00133, "inner_diameter_m": 0.0008,
    "magnets": [{"at_arclength_from_tip_start_m": s, "length_m": 0.004, "outer_diameter_m": 0.00133,
                 "inner_diameter_m": 0.00086, "remanence_T": 1.45, "density_kg_m3": 7500.0,
                 "magnetisation_direction": "along the rod axis, towards the tip"} for s in (0.0, 0.03)],
}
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


def main():
    a = parse_args(__doc__, iters=60, lr=0.15, n=8)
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

    def loss(z, target):
        I = lim.from_unconstrained(z)
        tip = equilibrium(I).tip
        return jnp.sum((tip - target) ** 2) / TOL**2 + W_POWER * lim.power(I) / P_MAX

    vg = jb.jit(jax.value_and_grad(loss))
    t0 = time.perf_counter()
    jax.block_until_ready(vg(jnp.zeros(8), targets[0]))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(vg(jnp.zeros(8), targets[0]))
    run_s = time.perf_counter() - t0
    print(f"one loss-and-gradient: compile {compile_s:.1f} s, run {run_s * 1e3:.1f} ms")

    z = jnp.zeros(8)
    results, shapes, hist_all = [], [], []
    for k, target in enumerate(targets):
        opt = optax.adam(a.lr)
        state = opt.init(z)
        hist = []
        for i in range(a.iters):
            v, gr = vg(z, target)
            hist.append(float(v))
            u, state = opt.update(gr, state, z)
            z = optax.apply_updates(z, u)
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

    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    for c, d in zip(centres, axes):
        ax.quiver(*c, *(0.03 * d), color="k")
    ax.scatter(*centres.T, s=60, c="tab:orange", label="coils")
    for s in shapes:
        ax.plot(*s.T, lw=2)
    ax.scatter(*np.asarray(targets).T, c="r", marker="x", label="targets")
    ax.set_title("eight-coil system, catheter shapes")
    ax.legend()
    ax2 = fig.add_subplot(1, 2, 2)
    xs = np.linspace(-0.04, 0.02, 13)
    ys = np.linspace(-0.03, 0.03, 11)
    X, Y = np.meshgrid(xs, ys)
    P = jnp.asarray(np.stack([X.ravel(), Y.ravel(), 0 * X.ravel()], -1))
    B = np.asarray(jax.vmap(lambda x: system.with_currents(jnp.asarray(results[0]["currents_A"]))(x, 0.0))(P))
    ax2.quiver(X.ravel(), Y.ravel(), B[:, 0], B[:, 1])
    for s in shapes:
        ax2.plot(s[:, 0], s[:, 1])
    ax2.plot(*np.asarray(targets)[:, :2].T, "rx")
    ax2.set_aspect("equal")
    ax2.set_title("field in z = 0 for target 0 (arrows), shapes (x-y)")
    save(fig, a.out, "design_coil_currents")
    summary("design_coil_currents", a.out, np.asarray(hist_all),
            {f"target {k} tip error (m)": r["tip_error_m"] for k, r in enumerate(results)},
            time.perf_counter() - t_all, extra=dict(results=results, compile_s=compile_s, run_s=run_s))


if __name__ == "__main__":
    main()
