"""Multi-start search: loss and gradient of 64 candidate designs in one jitted, vmapped call.

The stiffness-profile problem of ``design_stiffness.py`` (EI(x) = EI0·(0.5 + 1.5·sigmoid(u(x))),
u linear from root to tip; target: the tip under a 20 mT field along +y, made by a known profile)
on a short horizon (field ramped over 50 ms, tip at 0.08 s, still swinging). 64 starting designs on an 8×8 grid
of u ∈ [−3, 3]² are optimised together: one compiled ``value_and_grad`` of the vmapped loss
returns all 64 losses and gradients per call, and Adam (elementwise) updates all candidates at
once. The best candidate is printed with its distance to the true design.

    python examples/multistart_search.py [--out out] [--iters 30] [--lr 0.25] [--n 8] [--grid 8]
"""

import time

from _common import figure, jax, jnp, np, optimise, p3, parse_args, plot_loss, rel_err, save, summary
from design_stiffness import EI_TRUE, make_tip, ratio_of, u_of_ratio

T1, T_RAMP = 0.08, 0.05


def main():
    a = parse_args(__doc__, iters=30, lr=0.25, grid=8)
    t_start = time.perf_counter()
    scene0 = p3(a.n)
    ell = float(scene0.rod.length)
    tip, _ = make_tip(scene0, (T1,), t1=T1, t_ramp=T_RAMP)
    u_true = u_of_ratio(EI_TRUE)
    target = tip(u_true)[-1]

    def loss_one(u):
        return jnp.sum((tip(u)[-1] - target) ** 2) / ell**2

    g = np.linspace(-3.0, 3.0, a.grid)
    U0 = jnp.asarray(np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2))
    print(f"{U0.shape[0]} candidates, one jitted vmapped loss-and-gradient per iteration")
    U, hist, first = optimise(jax.vmap(loss_one), U0, iters=a.iters, lr=a.lr, log_every=5)

    final = hist[-1]
    best = int(np.nanargmin(np.nanmin(hist, 0)))
    ub = U[best]
    r_best = np.asarray(ratio_of(ub, jnp.array([0.0, 1.0])))
    r_starts = np.asarray(jax.vmap(lambda u: ratio_of(u, jnp.array([0.0, 1.0])))(U))
    dist = np.linalg.norm(r_starts - np.asarray(EI_TRUE), axis=1)
    errors = {
        "candidates": U0.shape[0],
        "best candidate index": best,
        "best candidate start u0": float(np.linalg.norm(U0[best])),
        "best design EI/EI0 root": float(r_best[0]),
        "best design EI/EI0 tip": float(r_best[1]),
        "best design error (root, tip) relative": rel_err(r_best, EI_TRUE),
        "candidates within 1e-2 EI0 of the truth": int(np.sum(dist < 1e-2)),
        "median final loss / median initial loss": float(np.median(final) / np.median(hist[0])),
    }
    print(f"best candidate {best}: start u = {np.asarray(U0[best]).round(2)}, EI/EI0 (root, tip) = "
          f"{r_best.round(4)}, true {np.asarray(EI_TRUE)}")
    summary("multistart_search", a.out, hist[:, best], errors, time.perf_counter() - t_start,
            extra={"all_final_losses": final.tolist(), "first_call_s": first})

    fig, ax = figure(2, f"P3: multi-start stiffness search ({U0.shape[0]} candidates, one vmapped call)")
    plot_loss(ax[0], hist)
    ax[0].set_title("loss of every candidate", fontsize=9)
    r0 = np.asarray(jax.vmap(lambda u: ratio_of(u, jnp.array([0.0, 1.0])))(U0))
    for i in range(U0.shape[0]):
        ax[1].plot([r0[i, 0], r_starts[i, 0]], [r0[i, 1], r_starts[i, 1]], "-", color="0.75", lw=0.6)
    ax[1].plot(r0[:, 0], r0[:, 1], ".", color="0.5", label="starts")
    ax[1].plot(r_starts[:, 0], r_starts[:, 1], "C0.", label="after search")
    ax[1].plot(*np.asarray(EI_TRUE), "k*", ms=12, label="true design")
    ax[1].plot(*r_best, "C2x", ms=10, label="best")
    ax[1].set_xlabel("EI/EI0 at the root"), ax[1].set_ylabel("EI/EI0 at the tip"), ax[1].legend(fontsize=7)
    save(fig, a.out, "multistart_search")


if __name__ == "__main__":
    main()
