"""Main example: the soft cantilever P1 under gravity and the magnetic cantilever P2.

Runs both cases of ``shared/cases`` with the explicit Lie-group variational integrator, prints
the tip positions at the case's output times and the energy error, and writes
``out/p1_p2_shapes.png`` (rod shapes over time) and ``out/p1_p2_energy.png``.

    python examples/cantilever_p1_p2.py [--n 50] [--dt 1e-5] [--out out]
"""

import argparse
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import jaxbeam as jb  # noqa: E402


def run_case(name, n, dt):
    scene, case = jb.case_scene(name, n)
    t_end = case["t_end_s"]
    ts = np.round(np.arange(0.0, t_end + 1e-12, 0.005), 10)
    t0 = time.perf_counter()
    sol = jb.simulate(scene, jb.ExplicitLGVI(dt=dt), t1=t_end, ts=ts)
    jax.block_until_ready(sol.states.phi)
    wall = time.perf_counter() - t0
    H = jax.vmap(lambda s, t: jb.energies(scene, s, t).total)(sol.states, sol.ts)
    mgl = float(jnp.sum(scene.rod.node_mass())) * 9.81 * case["length_m"]
    return scene, case, sol, np.asarray(H - H[0]) / mgl, wall


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=50, help="number of elements")
    ap.add_argument("--dt", type=float, default=1e-5, help="time step (s)")
    ap.add_argument("--out", default="out", help="output folder for the pictures")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    fig_e, ax_e = plt.subplots(figsize=(6, 3.5))
    for ax, name in zip(axes, ("P1", "P2")):
        scene, case, sol, dH, wall = run_case(name, args.n, args.dt)
        print(f"{case['name']}: N = {args.n}, dt = {args.dt:g} s, {wall:.2f} s wall (incl. compile)")
        for t in (0.1, 0.2, 0.3, 0.4, 0.5):
            i = int(np.argmin(np.abs(np.asarray(sol.ts) - t)))
            x, y, z = np.asarray(sol.tip[i])
            print(f"  t = {t:.1f} s  tip = ({x:+.6f}, {y:+.6f}, {z:+.6f}) m")
        print(f"  max |H - H0| / (m g l) = {np.max(np.abs(dH)):.2e}")
        phi = np.asarray(sol.states.phi)
        cmap = plt.get_cmap("viridis")
        for k in range(0, len(phi), 10):
            ax.plot(phi[k, :, 0] * 1e3, phi[k, :, 2] * 1e3, color=cmap(k / len(phi)), lw=1)
        ax.set_title(f"{name}: shapes 0–{case['t_end_s']} s (colour = time)")
        ax.set_xlabel("x (mm)")
        ax.set_aspect("equal")
        ax_e.plot(np.asarray(sol.ts), dH, label=name)
    axes[0].set_ylabel("z (mm)")
    fig.tight_layout()
    fig.savefig(out / "p1_p2_shapes.png", dpi=120)
    ax_e.set_xlabel("t (s)")
    ax_e.set_ylabel("(H − H₀) / (m g ℓ)")
    ax_e.set_title("energy error, explicit LGVI")
    ax_e.legend()
    fig_e.tight_layout()
    fig_e.savefig(out / "p1_p2_energy.png", dpi=120)
    print(f"wrote {out / 'p1_p2_shapes.png'} and {out / 'p1_p2_energy.png'}")


if __name__ == "__main__":
    main()
