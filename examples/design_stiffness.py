"""Design a bounded bending-stiffness profile EI(x) so that P3 under a given field reaches a target.

Twin experiment on the damped magnetic cantilever P3. The bending stiffness of every element is
``EI = EI0·(0.5 + 1.5·sigmoid(u(x)))`` (bounded to [0.5, 2]·EI0, both bending axes), with
``u`` linear along the rod between a root and a tip value. The field is ramped smoothly to
20 mT along +y over 0.15 s and held; the rod bends sideways under the field and down under
gravity, and the tip position at t = 0.3 s is the target, made by a known profile. (With ζ₁ ≈ 0.1
the rod still drifts ≈ 3 mm in the last 20 ms: a quasi-static target, not an equilibrium; a
static version would differentiate ``solve_static`` instead.) From a uniform initial profile the design is recovered by
Adam on the squared tip error (in units of ℓ).

    python examples/design_stiffness.py [--out out] [--iters 150] [--lr 0.3] [--n 8]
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

T1, T_RAMP = 0.3, 0.15
B_LOAD = jnp.array([0.0, 0.02, 0.0])
EI_TRUE = jnp.array([1.6, 0.7])  # EI/EI0 at root and tip (x = 0 and x = ℓ)


def ratio_of(u, x):
    """EI/EI0 at arc positions x/ℓ for the root/tip parameters u (2,)."""
    return 0.5 + 1.5 * jax.nn.sigmoid(u[0] + (u[1] - u[0]) * x)


def u_of_ratio(r):
    q = (jnp.asarray(r) - 0.5) / 1.5
    return jnp.log(q / (1 - q))


def make_tip(scene0, t_save=(T1,), t1=T1, t_ramp=T_RAMP):
    """``tip(u)``: tip positions at ``t_save`` for the profile parameters ``u`` (2,)."""
    rod0 = scene0.rod
    xm = (jnp.arange(rod0.n_elements) + 0.5) / rod0.n_elements  # element midpoints / ℓ
    field = ramp_field(B_LOAD, t_ramp)

    def tip(u):
        r = ratio_of(u, xm)
        rod = rod0.with_(K=rod0.K.at[:, 1:].multiply(r[:, None]))
        scene = jb.Scene(rod, gravity=scene0.gravity, field=field, drag=scene0.drag)
        return rollout(scene, t1, list(t_save)).tip

    return tip, xm


def main():
    a = parse_args(__doc__, iters=150, lr=0.3)
    t_start = time.perf_counter()
    scene0 = p3(a.n)
    ell = float(scene0.rod.length)
    tip, xm = make_tip(scene0, (T1 - 0.02, T1))
    u_true = u_of_ratio(EI_TRUE)
    tips_true = tip(u_true)
    target = tips_true[-1]
    print(f"target tip {np.round(np.asarray(target) * 1e3, 3)} mm; moved "
          f"{float(jnp.linalg.norm(tips_true[1] - tips_true[0])) * 1e3:.3f} mm over the last 20 ms")

    def loss(u):
        return jnp.sum((tip(u)[-1] - target) ** 2) / ell**2

    u0 = jnp.zeros(2)  # guess: uniform EI = 1.25 EI0
    u, hist, _ = optimise(loss, u0, iters=a.iters, lr=a.lr)

    xs = np.linspace(0, 1, 101)
    r_rec, r_true, r_init = (np.asarray(ratio_of(v, xs)) for v in (u, u_true, u0))
    errors = {
        "design error max |EI - EI_true| / EI0 along the rod": float(np.max(np.abs(r_rec - r_true))),
        "design error (root, tip) relative": rel_err(ratio_of(u, jnp.array([0.0, 1.0])), EI_TRUE),
        "initial guess error max |EI0_guess - EI_true| / EI0": float(np.max(np.abs(r_init - r_true))),
        "tip error (mm)": float(jnp.linalg.norm(tip(u)[-1] - target)) * 1e3,
    }
    print(f"recovered EI/EI0 root {r_rec[0]:.4f} tip {r_rec[-1]:.4f}; true {r_true[0]:.4f} {r_true[-1]:.4f}")
    summary("design_stiffness", a.out, hist, errors, time.perf_counter() - t_start)

    fig, ax = figure(2, "P3: stiffness profile design (twin experiment)")
    plot_loss(ax[0], hist)
    ax[1].plot(xs, r_true, "k-", label="true")
    ax[1].plot(xs, r_init, "C3:", label="initial")
    ax[1].plot(xs, r_rec, "C2--", label="recovered")
    ax[1].axhline(0.5, color="0.7", lw=0.8), ax[1].axhline(2.0, color="0.7", lw=0.8)
    ax[1].set_xlabel("x / ℓ"), ax[1].set_ylabel("EI / EI0"), ax[1].legend(fontsize=8)
    save(fig, a.out, "design_stiffness")


if __name__ == "__main__":
    main()
