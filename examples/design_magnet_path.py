"""Design the path of a moving permanent magnet that steers the tip of P3 along a target curve.

Twin experiment on the damped magnetic cantilever P3 (its uniform field replaced by the magnet).
A point dipole (``DipoleSource``, moment 20 A·m² along +z, roughly a 25 mm NdFeB cube) moves
about 8 cm above the rod (≈ 9 mT at the tip; closer, the rod snaps up to the magnet) along a path interpolated linearly between control positions at 0, 0.1, 0.2 and
0.3 s. A known path makes the target curve (the tip positions every 10 ms); from a different
initial path (a magnet parked above the tip) the control positions are recovered by Adam on the
mean squared tip error along the curve. Positions are parametrised in centimetres about a
reference point.

    python examples/design_magnet_path.py [--out out] [--iters 80] [--lr 0.2] [--n 8]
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

T1 = 0.3
CTRL = jnp.linspace(0.0, T1, 4)
TS = save_times(0.01, T1, 0.01)
MOMENT = jnp.array([0.0, 0.0, 20.0])  # A·m²
REF = jnp.array([0.045, 0.0, 0.08])  # m; positions = REF + 0.01·u
P_TRUE = jnp.array([[0.040, -0.03, 0.08], [0.05, -0.01, 0.075], [0.055, 0.02, 0.075], [0.045, 0.035, 0.08]])
U_TRUE = (P_TRUE - REF) / 0.01


def path_of(u):
    return REF + 0.01 * u


def main():
    a = parse_args(__doc__, iters=80, lr=0.2)
    t_start = time.perf_counter()
    scene0 = p3(a.n)
    ell = float(scene0.rod.length)

    def run(u):
        magnet = jb.DipoleSource(position=path_of(u), moment=MOMENT, times=CTRL)
        scene = jb.Scene(scene0.rod, gravity=scene0.gravity, field=magnet, drag=scene0.drag)
        return rollout(scene, T1, TS, DT)

    sol_true = run(U_TRUE)
    target = sol_true.tip

    def loss(u):
        return jnp.mean(jnp.sum((run(u).tip - target) ** 2, -1)) / ell**2

    u0 = jnp.zeros_like(U_TRUE)  # guess: magnet parked at REF, above the tip
    u, hist, _ = optimise(loss, u0, iters=a.iters, lr=a.lr)

    p_rec, p_true, p_init = (np.asarray(path_of(x)) for x in (u, U_TRUE, u0))
    sol_rec, tip_init = run(u), np.asarray(run(u0).tip)
    tip_rec = np.asarray(sol_rec.tip)
    # closest approach rod-magnet along the recovered run (the dipole field is singular at the source)
    pos_t = np.stack([np.interp(TS, np.asarray(CTRL), p_rec[:, k]) for k in range(3)], -1)
    dmin = float(np.min(np.linalg.norm(np.asarray(sol_rec.states.phi) - pos_t[:, None], axis=-1)))
    errors = {
        "design error, max |p - p_true| over control points (mm)": float(np.max(np.linalg.norm(p_rec - p_true, axis=1))) * 1e3,
        "design error, RMS |p - p_true| (mm)": float(np.sqrt(np.mean(np.sum((p_rec - p_true) ** 2, 1)))) * 1e3,
        "design error, control points at t < 0.3 s, max (mm)": float(np.max(np.linalg.norm(p_rec[:3] - p_true[:3], axis=1))) * 1e3,
        "initial guess error, max (mm)": float(np.max(np.linalg.norm(p_init - p_true, axis=1))) * 1e3,
        "relative design error (positions)": rel_err(p_rec, p_true),
        "tip error along the curve, max (mm)": float(np.max(np.linalg.norm(tip_rec - np.asarray(target), axis=1))) * 1e3,
        "closest rod-magnet distance (mm)": dmin * 1e3,
    }
    print("recovered control positions (mm):\n", np.round(p_rec * 1e3, 2))
    print("true control positions (mm):\n", np.round(p_true * 1e3, 2))
    summary("design_magnet_path", a.out, hist, errors, time.perf_counter() - t_start)

    fig, ax = figure(3, "P3: magnet path design (twin experiment)")
    plot_loss(ax[0], hist)
    tg = np.asarray(target)
    for i, (j, k, lab) in enumerate(((1, 2, "y-z"), (0, 1, "x-y"))):
        axx = ax[1 + i]
        axx.plot(tg[:, j] * 1e3, tg[:, k] * 1e3, "k-", label="target tip curve")
        axx.plot(tip_init[:, j] * 1e3, tip_init[:, k] * 1e3, "C3:", label="initial tip")
        axx.plot(tip_rec[:, j] * 1e3, tip_rec[:, k] * 1e3, "C2o", ms=3, label="recovered tip")
        axx.plot(p_true[:, j] * 1e3, p_true[:, k] * 1e3, "ks-", mfc="none", label="magnet path, true")
        axx.plot(p_rec[:, j] * 1e3, p_rec[:, k] * 1e3, "C0x--", label="magnet path, recovered")
        axx.set_xlabel(f"{'xyz'[j]} (mm)"), axx.set_ylabel(f"{'xyz'[k]} (mm)"), axx.set_title(lab, fontsize=9)
    ax[1].legend(fontsize=6)
    save(fig, a.out, "design_magnet_path")


if __name__ == "__main__":
    main()
