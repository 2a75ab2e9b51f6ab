"""Design a bounded, time-varying uniform field that brings the tip of P3 to a target and holds it.

Twin experiment on the damped magnetic cantilever P3. The field is piecewise linear in time
(``PiecewiseLinearField``), switched on from zero at t = 0, with free control points at
0.05, 0.10, ... s. The field lies in the plane normal to the rod, ``b = (0, b_y, b_z)``, each
component bounded by 30 mT through the smooth squashing ``b = 0.03·tanh(u)``: the tip has two
degrees of freedom, and a third (axial) field component would make the design non-unique. A known field ("true design") makes the target: the tip positions it
produces over the hold window [0.15, 0.25] s, where it holds the tip near one point. From a
different initial field the design is recovered by Adam on the mean squared tip error over the
window (in units of the rod length ℓ).

    python examples/design_steering.py [--out out] [--iters 120] [--lr 0.1] [--n 8]
"""

import time

from _common import (
    DT,
    figure,
    jb,
    jnp,
    np,
    optimise,
    p3,
    parse_args,
    plot_loss,
    rel_err,
    rollout,
    save,
    save_times,
    summary,
)

B_MAX = 0.03  # T, per component
T1 = 0.25
WINDOW = save_times(0.15, T1, 0.01)
CTRL = np.linspace(0.0, T1, 6)  # control times; the first value is pinned at zero

# the known design (T), components (b_y, b_z): swing up and sideways, then hold
B_TRUE = jnp.array([[0.010, 0.016], [0.016, 0.020], [0.012, 0.016], [0.012, 0.016], [0.012, 0.016]])
U_TRUE = jnp.arctanh(B_TRUE / B_MAX)


def field_of(u):
    b = B_MAX * jnp.tanh(u)
    b = jnp.concatenate([jnp.zeros((b.shape[0], 1)), b], 1)  # (0, b_y, b_z)
    return jb.PiecewiseLinearField(jnp.asarray(CTRL), jnp.concatenate([jnp.zeros((1, 3)), b]))


def main():
    a = parse_args(__doc__, iters=120, lr=0.1)
    t_start = time.perf_counter()
    scene0 = p3(a.n)
    ell = float(scene0.rod.length)

    def tips(u):
        scene = jb.Scene(scene0.rod, gravity=scene0.gravity, field=field_of(u), drag=scene0.drag)
        return rollout(scene, T1, WINDOW, DT).tip

    target = tips(U_TRUE)
    print(f"target window: mean tip {np.round(np.asarray(target.mean(0)) * 1e3, 2)} mm, "
          f"spread (max distance from mean) {float(jnp.max(jnp.linalg.norm(target - target.mean(0), axis=1))) * 1e3:.2f} mm")

    def loss(u):
        return jnp.mean(jnp.sum((tips(u) - target) ** 2, -1)) / ell**2

    u0 = jnp.zeros_like(U_TRUE).at[:, 1].set(jnp.arctanh(0.01 / B_MAX))  # guess: 10 mT along z
    u, hist, _ = optimise(loss, u0, iters=a.iters, lr=a.lr)

    b_rec, b_true, b_init = (np.asarray(B_MAX * jnp.tanh(x)) for x in (u, U_TRUE, u0))
    tip_rec, tip_init = np.asarray(tips(u)), np.asarray(tips(u0))
    errors = {
        "design error |b - b_true| / |b_true| (all control points)": rel_err(b_rec, b_true),
        "design error, control points up to the window start (t <= 0.15 s)": rel_err(b_rec[:3], b_true[:3]),
        "max |b - b_true| per component (mT)": float(np.max(np.abs(b_rec - b_true))) * 1e3,
        "initial guess error |b0 - b_true| / |b_true|": rel_err(b_init, b_true),
        "tip error over the window, max (mm)": float(np.max(np.linalg.norm(tip_rec - target, axis=1))) * 1e3,
        "max |b| component of the recovered design (mT, bound 30)": float(np.max(np.abs(b_rec))) * 1e3,
    }
    print("recovered control points (mT):\n", np.round(b_rec * 1e3, 2))
    print("true control points (mT):\n", np.round(b_true * 1e3, 2))
    summary("design_steering", a.out, hist, errors, time.perf_counter() - t_start)

    fig, ax = figure(3, "P3: steering field design (twin experiment)")
    plot_loss(ax[0], hist)
    for k, c in enumerate("yz"):
        ax[1].plot(CTRL, np.r_[0, b_true[:, k]] * 1e3, f"C{k}-", label=f"b{c} true")
        ax[1].plot(CTRL, np.r_[0, b_rec[:, k]] * 1e3, f"C{k}o--", label=f"b{c} recovered")
    ax[1].set_xlabel("t (s)"), ax[1].set_ylabel("b (mT)"), ax[1].legend(fontsize=7)
    tg = np.asarray(target)
    for arr, lab, st in ((tg, "target", "k-"), (tip_init, "initial", "C3:"), (tip_rec, "recovered", "C2o")):
        ax[2].plot(arr[:, 1] * 1e3, arr[:, 2] * 1e3, st, label=lab, ms=3)
    ax[2].set_xlabel("tip y (mm)"), ax[2].set_ylabel("tip z (mm)"), ax[2].legend(fontsize=7)
    ax[2].set_title("tip over the hold window", fontsize=9)
    save(fig, a.out, "design_steering")


if __name__ == "__main__":
    main()
