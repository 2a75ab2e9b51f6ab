"""Design a magnetisation profile μ(x) (axial and transverse, per element) for a target shape.

Twin experiment on the damped magnetic cantilever P3. Each element carries a dipole per length
``μ = μ0·(a_j, 0, c_j)`` in its material frame (axial ``a`` and transverse ``c`` in the bending
plane; μ0 is P3's uniform axial magnetisation), 2N design variables. The target is the shape
(all node positions) the rod takes under two uniform fields, 20 mT along +z and 20 mT along +x,
each ramped smoothly over 0.12 s and held to 0.25 s; two fields are used because one field
determines only one torque per element and so cannot separate the axial from the transverse
component. The shapes are made by a known profile; from a uniform axial initial profile the
design is recovered by Adam on the mean squared node error (in units of ℓ).

    python examples/design_magnetisation.py [--out out] [--iters 120] [--lr 0.06] [--n 8]
"""

import time

from _common import (
    figure,
    jax,
    jb,
    jnp,
    np,
    optimise,
    p3,
    parse_args,
    plot_loss,
    ramp_field,
    rel_err,
    rollout,
    save,
    summary,
)

T1, T_RAMP = 0.25, 0.12
FIELDS = jnp.array([[0.0, 0.0, 0.02], [0.02, 0.0, 0.0]])


def main():
    a = parse_args(__doc__, iters=120, lr=0.06)
    t_start = time.perf_counter()
    scene0 = p3(a.n)
    rod0, ell = scene0.rod, float(scene0.rod.length)
    mu0 = float(rod0.mu[0, 0])
    x = (np.arange(a.n) + 0.5) / a.n
    design_true = jnp.asarray(np.stack([0.6 + 0.8 * x, 0.4 * np.cos(np.pi * x)]))  # (2, N): a, c

    def shapes(d):
        mu = mu0 * jnp.stack([d[0], jnp.zeros_like(d[0]), d[1]], -1)
        rod = rod0.with_(mu=mu)

        def one(b):
            scene = jb.Scene(rod, gravity=scene0.gravity, field=ramp_field(b, T_RAMP), drag=scene0.drag)
            return rollout(scene, T1, [T1]).states.phi[-1]

        return jax.vmap(one)(FIELDS)  # (2, N+1, 3)

    target = shapes(design_true)
    print("target tips (mm):", np.round(np.asarray(target[:, -1]) * 1e3, 2).tolist())

    def loss(d):
        return jnp.mean(jnp.sum((shapes(d) - target) ** 2, -1)) / ell**2

    d0 = jnp.stack([jnp.ones(a.n), jnp.zeros(a.n)])  # guess: P3's uniform axial magnetisation
    d, hist, _ = optimise(loss, d0, iters=a.iters, lr=a.lr)

    dr, dt_, di = (np.asarray(v) for v in (d, design_true, d0))
    shp = np.asarray(shapes(d))
    errors = {
        "design error |mu - mu_true| / |mu_true| (all 2N components)": rel_err(dr, dt_),
        "design error, max |mu - mu_true| / mu0": float(np.max(np.abs(dr - dt_))),
        "design error, elements 1..N-1 (without the tip element), relative": rel_err(dr[:, :-1], dt_[:, :-1]),
        "initial guess error, relative": rel_err(di, dt_),
        "shape error, max node distance (mm)": float(np.max(np.linalg.norm(shp - np.asarray(target), axis=-1))) * 1e3,
    }
    print("recovered a:", np.round(dr[0], 3).tolist(), "\ntrue      a:", np.round(dt_[0], 3).tolist())
    print("recovered c:", np.round(dr[1], 3).tolist(), "\ntrue      c:", np.round(dt_[1], 3).tolist())
    summary("design_magnetisation", a.out, hist, errors, time.perf_counter() - t_start)

    fig, ax = figure(3, "P3: magnetisation profile design (twin experiment)")
    plot_loss(ax[0], hist)
    for k, lab in enumerate(("axial a", "transverse c")):
        ax[1].step(x, dt_[k], f"C{k}-", where="mid", label=f"{lab} true")
        ax[1].plot(x, dr[k], f"C{k}o", label=f"{lab} recovered")
    ax[1].set_xlabel("x / ℓ"), ax[1].set_ylabel("μ / μ0"), ax[1].legend(fontsize=7)
    tg, init = np.asarray(target), np.asarray(shapes(d0))
    for f in range(2):
        ax[2].plot(tg[f, :, 0] * 1e3, tg[f, :, 2] * 1e3, "k-", label="target" if f == 0 else None)
        ax[2].plot(init[f, :, 0] * 1e3, init[f, :, 2] * 1e3, "C3:", label="initial" if f == 0 else None)
        ax[2].plot(shp[f, :, 0] * 1e3, shp[f, :, 2] * 1e3, "C2o", ms=3, label="recovered" if f == 0 else None)
    ax[2].set_xlabel("x (mm)"), ax[2].set_ylabel("z (mm)"), ax[2].set_aspect("equal"), ax[2].legend(fontsize=7)
    ax[2].set_title("shapes under b ∥ z and b ∥ x", fontsize=9)
    save(fig, a.out, "design_magnetisation")


if __name__ == "__main__":
    main()
