"""Identify Young's modulus and the drag coefficient of P3 from a noisy tip trajectory.

Twin experiment on the damped magnetic cantilever P3: the 20 mT field along +z is switched on at
t = 0 and the tip swings up, oscillates and settles (ζ₁ ≈ 0.1). The synthetic measurement is
the tip trajectory of the true rod (E = 5 MPa, c_d = 0.04418 N·s/m²) every 5 ms over 0.3 s,
with Gaussian noise of 0.1 mm per coordinate. The unknowns are log-parametrised,
``E = E_ref·exp(u₀)``, ``c_d = c_ref·exp(u₁)`` (E scales every stiffness, G = E/3 as ν = 0.5),
and recovered by Adam on the mean squared tip misfit (units of ℓ) from a guess 40 % too soft
with 2.5× the drag. The loss cannot fall below the noise floor 3σ²/ℓ², which is printed.

    python examples/identify_material.py [--out out] [--iters 60] [--lr 0.05] [--n 8] [--noise 1e-4]
"""

import time

from _common import figure, jax, jb, jnp, np, optimise, p3, parse_args, plot_loss, rollout, save, save_times, summary

T1 = 0.3
DT_ID = 2e-5  # stable up to E ≈ 2.4·E_true (the explicit limit scales like 1/sqrt(E))
TS = save_times(0.005, T1, 0.005)


def main():
    a = parse_args(__doc__, iters=60, lr=0.05, noise=1e-4, seed=0)
    t_start = time.perf_counter()
    scene0 = p3(a.n)
    rod0, ell = scene0.rod, float(scene0.rod.length)
    E_ref, c_ref = 5e6, float(scene0.drag.c)  # P3's values are the truth: u_true = 0

    def tips(u):
        s = jnp.exp(u[0])
        rod = rod0.with_(C=rod0.C * s, K=rod0.K * s)
        scene = jb.Scene(rod, gravity=scene0.gravity, field=scene0.field, drag=jb.Drag(c=c_ref * jnp.exp(u[1])))
        return rollout(scene, T1, TS, DT_ID).tip

    u_true = jnp.zeros(2)
    clean = tips(u_true)
    meas = clean + a.noise * jax.random.normal(jax.random.PRNGKey(a.seed), clean.shape)
    floor = 3 * a.noise**2 / ell**2

    def loss(u):
        return jnp.mean(jnp.sum((tips(u) - meas) ** 2, -1)) / ell**2

    u0 = jnp.array([np.log(0.6), np.log(2.5)])
    u, hist, _ = optimise(loss, u0, iters=a.iters, lr=a.lr)

    E, c = E_ref * float(jnp.exp(u[0])), c_ref * float(jnp.exp(u[1]))
    errors = {
        "E recovered (Pa)": E,
        "E relative error": abs(E / E_ref - 1),
        "c_d recovered (N s/m^2)": c,
        "c_d relative error": abs(c / c_ref - 1),
        "noise floor 3 sigma^2 / l^2": floor,
        "loss at the true parameters": float(loss(u_true)),
    }
    summary("identify_material", a.out, hist, errors, time.perf_counter() - t_start)

    fig, ax = figure(2, "P3: identification of E and drag (twin experiment)")
    plot_loss(ax[0], hist)
    ax[0].axhline(floor, color="0.5", ls="--", lw=0.8, label="noise floor")
    ax[0].legend(fontsize=8)
    ax[1].plot(TS, np.asarray(meas[:, 2]) * 1e3, "k.", ms=3, label="measured (noisy)")
    ax[1].plot(TS, np.asarray(tips(u0)[:, 2]) * 1e3, "C3:", label="initial guess")
    ax[1].plot(TS, np.asarray(tips(u)[:, 2]) * 1e3, "C2-", label="identified")
    ax[1].set_xlabel("t (s)"), ax[1].set_ylabel("tip z (mm)"), ax[1].legend(fontsize=8)
    save(fig, a.out, "identify_material")


if __name__ == "__main__":
    main()
