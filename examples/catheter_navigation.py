"""Steer a magnetic catheter into a chosen branch of a bifurcating vessel by gradients through
a contact rollout.

The device is the distal part of case C1 (``cases/navigation/C1_magnetic_catheter.json`` of the
project's shared cases): the soft 34 mm tip with its two axially magnetised NdFeB rings (dipole
3.73e-3 A·m² each, lumped on the elements they cover) and 6 mm of the stiff shaft — the rest of
the 0.5 m shaft stays in the sheath, a prescribed straight segment whose end is the clamped,
moving base (the feeder: ``Clamped(motion=...)`` advancing along the sheath axis at 10 mm/s).
The vessel is case V1 (sheath, parent and a symmetric Y bifurcation) as one
:class:`~jaxbeam.obstacles.VesselTree`; walls rigid, friction 0.04 (lubricated), blood drag and
buoyancy, gravity along −z. The field is uniform, 20 mT in the x–y plane, its direction
piecewise linear in time over a few control points; the loss is the squared distance of the tip
at the end from a point 10 mm down the chosen branch's centreline. Adam on the control angles through jitted
``value_and_grad`` of a generalized-α rollout (implicit contact and friction).

    python examples/catheter_navigation.py [--branch left|right|both] [--iters 15] [--out out]

Prints the loss history and the compile and run time of one loss-and-gradient; writes a picture
of the rod in the vessel (walls drawn) when matplotlib is installed.

Limitation: at the symmetric carina the branch the tip takes depends on small differences (the
rollout is nearly chaotic there), and with these few control points at 20 mT a handful of Adam
iterations moves the tip only slightly; a stronger field (C1 allows 30 mT), more iterations or a
loss along the tip's path are the next things to try. No animation is written yet.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxbeam as jb  # noqa: E402
from jaxbeam.contact import Contact, Friction  # noqa: E402
from jaxbeam.fluid import Fluid  # noqa: E402
from jaxbeam.obstacles import VesselTree  # noqa: E402

# C1 (distal part) and V1, in SI units
R_OUT, R_IN = 0.665e-3, 0.4e-3
E_TIP, E_SHAFT, RHO = 21e6, 170e6, 1100.0
L_TIP, L_SHAFT = 0.034, 0.006
DIPOLE, MAGNET_LEN = 3.7312e-3, 0.004
B = 0.02  # T (C1's limit is 30 mT)
SHEATH = ([[-0.1, 0.0, 0.0], [0.0, 0.0, 0.0]], [1e-3, 1e-3])
VESSELS = {
    "parent": ([[0.0, 0.0, 0.0], [0.04, 0.0, 0.0]], [3e-3, 3e-3]),
    "left": ([[0.04, 0.0, 0.0], [0.07276608177155967, 0.02294305745404184, 0.0]], [2.5e-3, 2e-3]),
    "right": ([[0.04, 0.0, 0.0], [0.07276608177155967, -0.02294305745404184, 0.0]], [2.5e-3, 2e-3]),
}
N = 20
X_START = -0.005  # base of the modelled part at t = 0 (the tip 35 mm into the parent vessel)
FEED = 0.01  # m/s
T1, DT = 1.5, 2.5e-3  # the tip advances 15 mm: 10 mm past the bifurcation
CTRL = np.linspace(0.0, T1, 5)


def catheter():
    L = L_SHAFT + L_TIP
    s = (np.arange(N) + 0.5) * L / N  # element midpoints from the base
    E = np.where(s < L_SHAFT, E_SHAFT, E_TIP)
    rod = jb.Rod.straight(L, N, jb.TubeSection(R_OUT, R_IN), jb.Material(E=jnp.asarray(E), nu=0.45, rho=RHO),
                          origin=(X_START, 0.0, 0.0))
    # ring magnets at the tip segment's start and 30 mm along it (C1), as dipole per length
    mu = np.zeros((N, 3))
    for start in (L_SHAFT, L_SHAFT + 0.03):
        on = (s > start) & (s < start + MAGNET_LEN)
        mu[on, 0] = DIPOLE / (on.sum() * L / N)
    return rod.with_(mu=jnp.asarray(mu))


def feed(t):
    return jnp.array([X_START + FEED * t, 0.0, 0.0]), jnp.eye(3)


def scene_of(rod, angles):
    b = B * jnp.stack([jnp.cos(angles), jnp.sin(angles), 0.0 * angles], -1)
    tree = VesselTree([jnp.asarray(SHEATH[0])] + [jnp.asarray(v[0]) for v in VESSELS.values()],
                      [jnp.asarray(SHEATH[1])] + [jnp.asarray(v[1]) for v in VESSELS.values()])
    contact = Contact.for_rod(rod, (tree,), R_OUT, tolerance=5e-5, load=5e-2, friction=Friction(0.04, 0.04, 1e-3))
    return jb.Scene(rod, left=jb.Clamped(motion=feed), gravity=jnp.array([0.0, 0.0, -9.81]),
                    field=jb.PiecewiseLinearField(jnp.asarray(CTRL), b), contact=contact, fluid=Fluid.blood(R_OUT),
                    damping=jb.KelvinVoigt.from_ratio(rod, 2e-3))


def target(name):
    """The point 10 mm down the branch's centreline from the bifurcation."""
    a, b = (np.asarray(x) for x in VESSELS[name][0])
    return jnp.asarray(a + 0.01 * (b - a) / np.linalg.norm(b - a))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--branch", default="both", choices=["left", "right", "both"])
    ap.add_argument("--iters", type=int, default=15)
    ap.add_argument("--lr", type=float, default=0.3)
    ap.add_argument("--out", default="out")
    a = ap.parse_args()
    import optax

    rod = catheter()
    integ = jb.GeneralizedAlpha(dt=DT, max_iter=60, ls_steps=6, line_search="residual")
    n_save = 10
    ts = np.linspace(0.0, T1, n_save + 1)

    def rollout(angles):
        return jb.simulate(scene_of(rod, angles), integ, t1=T1, ts=ts)

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    record = {}
    for name in (["left", "right"] if a.branch == "both" else [a.branch]):
        def loss(angles):
            tip = rollout(angles).tip[-1]
            return jnp.sum((tip - target(name)) ** 2) / 1e-6  # mm²

        vg = jax.jit(jax.value_and_grad(loss))
        angles = jnp.zeros(len(CTRL))  # field along the vessel axis
        t0 = time.perf_counter()
        jax.block_until_ready(vg(angles))
        t_first = time.perf_counter() - t0
        t0 = time.perf_counter()
        jax.block_until_ready(vg(angles))
        t_run = time.perf_counter() - t0
        print(f"[{name}] loss-and-gradient of a {T1} s rollout ({int(T1 / DT)} steps): compile {t_first - t_run:.1f} s, "
              f"run {t_run:.2f} s")
        opt = optax.adam(a.lr)
        st = opt.init(angles)
        hist = []
        for i in range(a.iters):
            val, g = vg(angles)
            hist.append(float(val))
            print(f"[{name}] iter {i:3d}  tip distance from the target in the {name} branch {np.sqrt(float(val)):.3f} mm")
            upd, st = opt.update(g, st)
            angles = optax.apply_updates(angles, upd)
        sol = rollout(angles)
        record[name] = {"loss_history_mm2": hist, "angles_rad": np.asarray(angles).tolist(),
                        "tip_m": np.asarray(sol.tip[-1]).tolist(), "compile_s": t_first - t_run, "run_s": t_run}
        _picture(sol, name, out)
    (out / "catheter_navigation.json").write_text(json.dumps(record, indent=1))
    print(f"wrote {out / 'catheter_navigation.json'}")


def _picture(sol, name, out):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("(matplotlib not installed: no picture)")
        return
    fig, ax = plt.subplots(figsize=(8, 4))
    for (pts, rr) in [SHEATH] + list(VESSELS.values()):
        p, r = np.asarray(pts), np.asarray(rr)
        d = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
        nrm = np.array([-d[1], d[0], 0.0])
        for sgn in (1, -1):
            w = p + sgn * r[:, None] * nrm
            ax.plot(w[:, 0] * 1e3, w[:, 1] * 1e3, "k-", lw=1)
    phi = np.asarray(sol.states.phi)
    for k in range(phi.shape[0]):
        ax.plot(phi[k, :, 0] * 1e3, phi[k, :, 1] * 1e3, color=plt.cm.viridis(k / (phi.shape[0] - 1)), lw=1.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(f"catheter steered into the {name} branch (colour: time)")
    fig.savefig(out / f"catheter_navigation_{name}.png", dpi=120, bbox_inches="tight")
    plt.close(fig)


if __name__ == "__main__":
    main()
