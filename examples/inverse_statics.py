"""Inverse statics on the magnetic cantilever P2: three twin experiments by gradients of equilibria.

Every loss is a function of *static equilibria* (``jaxbeam.solve_static`` / ``static_sweep``, load
continuation from rest), differentiated by the implicit function theorem — one extra block
solve per equilibrium, never through the Newton iterations. Each target is made from a known
design, which is then recovered from a different initial guess with optax's L-BFGS (zoom line
search; the losses are smooth and deterministic, and the inverse problems are ill-conditioned —
the tip barely moves when the field turns about the rod's axis — so a quasi-Newton method is
far better suited than Adam here).

1. **Field for a tip target.** The uniform field ``b`` (direction and magnitude, 3 unknowns) that
   puts the tip of P2 (gravity along −z) at a target point.
2. **Field path for a tip curve.** K field vectors such that the quasi-static tip positions
   (a warm-started ``static_sweep`` through the K fields, one compiled scan) trace a target curve.
3. **Stiffness profile for a target shape.** ``EI(x) = EI0·(0.5 + 1.5·sigmoid(u(x)))`` (bounded
   to [0.5, 2]·EI0), ``u`` piecewise linear through 4 control values, so that the whole
   equilibrium centreline under a 20 mT field at 45° matches a target shape.

    python examples/inverse_statics.py [--out out] [--iters 150] [--n 10]
"""

import time

from _common import figure, jax, jb, jnp, np, optax, parse_args, rel_err, save, summary

B_TRUE = jnp.array([0.006, 0.012, 0.014])  # T: the field of experiment 1
PSI = np.linspace(0.0, 0.5 * np.pi, 8)  # experiment 2: the true path turns a 18 mT field from +z to +y
EI_TRUE = jnp.array([1.7, 1.2, 0.8, 0.6])  # experiment 3: EI/EI0 at x/ℓ = 0, 1/3, 2/3, 1


def optimise(loss, params, *, iters, log_every=10, floor=1e-26):
    """L-BFGS on ``loss(params) -> scalar``: one compiled step (value, gradient, update with a zoom
    line search that re-evaluates the loss). Stops early once the loss is below ``floor`` (the
    equilibria are solved to a scaled residual of 1e-11). Returns ``(params, loss history)``."""
    opt = optax.lbfgs(memory_size=10, linesearch=optax.scale_by_zoom_linesearch(max_linesearch_steps=25))
    vg = optax.value_and_grad_from_state(loss)

    @jb.jit  # jax.jit with jaxbeam's compiler options (docs/guide/performance.md)
    def step(p, s):
        v, g = vg(p, state=s)
        u, s = opt.update(g, s, p, value=v, grad=g, value_fn=loss)
        return optax.apply_updates(p, u), s, v

    state = opt.init(params)
    hist, t0 = [], time.perf_counter()
    for i in range(iters + 1):
        new, new_state, v = step(params, state)
        v = float(v)
        hist.append(v)
        if i == 0:
            print(f"compile + first step: {time.perf_counter() - t0:.1f} s")
        if i % log_every == 0 or i == iters or v < floor:
            print(f"iter {i:4d}  loss {v:.4e}   ({time.perf_counter() - t0:6.1f} s)", flush=True)
        if i == iters or v < floor or not np.isfinite(v):
            break
        params, state = new, new_state
    return params, np.array(hist)


def p2(n):
    scene, case = jb.case_scene("P2", n)
    return scene, case["length_m"]


def with_field(scene, b, rod=None):
    return jb.Scene(scene.rod if rod is None else rod, gravity=scene.gravity, field=jb.UniformField(b))


def solve(scene):
    return jb.solve_static(scene, tol=1e-11, stability=False, throw=False)


# ------------------------------------------------------------------ 1. field for a tip target
def field_for_tip(scene, ell, iters):
    tip = lambda p: solve(with_field(scene, 0.01 * p)).tip  # p: field in units of 10 mT
    target = tip(B_TRUE / 0.01)
    loss = lambda p: jnp.sum((tip(p) - target) ** 2) / ell**2
    p0 = jnp.array([0.0, 0.0, 2.0])  # P2's own field: 20 mT along +z
    p, hist = optimise(loss, p0, iters=iters)
    errs = {"field error |b - b_true| / |b_true|": rel_err(0.01 * p, B_TRUE),
            "tip error / length": float(jnp.sqrt(loss(p))),
            "initial field error": rel_err(0.01 * p0, B_TRUE)}
    print(f"recovered field {np.round(np.asarray(0.01 * p) * 1e3, 4)} mT; true {np.asarray(B_TRUE) * 1e3} mT")
    return p, hist, errs, target


# ------------------------------------------------------------------ 2. field path for a tip curve
def path_fields(psi, mag):
    return mag[:, None] * jnp.stack([0 * psi, jnp.sin(psi), jnp.cos(psi)], -1)


def field_path_for_curve(scene, ell, iters):
    def tips(b):  # b (K, 3) T: quasi-static tip positions, warm-started through the path
        scenes = jax.vmap(lambda bk: with_field(scene, bk))(b)
        return jb.static_sweep(scenes, tol=1e-11, stability=False, throw=False).tip

    b_true = path_fields(jnp.asarray(PSI), jnp.full(PSI.shape, 0.018))
    target = tips(b_true)
    loss = lambda p: jnp.sum((tips(0.01 * p) - target) ** 2) / (ell**2 * PSI.size)
    # initial guess: a 25 mT field turning only half as far
    p0 = path_fields(jnp.asarray(0.5 * PSI), jnp.full(PSI.shape, 0.025)) / 0.01
    p, hist = optimise(loss, p0, iters=iters)
    errs = {"field path error max_k |b_k - b_true,k| / 18 mT": float(jnp.max(jnp.linalg.norm(0.01 * p - b_true, axis=-1))) / 0.018,
            "tip curve RMS error / length": float(jnp.sqrt(loss(p))),
            "initial tip curve RMS error / length": float(jnp.sqrt(loss(p0)))}
    return p, hist, errs, target, tips(0.01 * p0), tips(0.01 * p)


# ------------------------------------------------------------------ 3. stiffness for a shape
def stiffness_for_shape(scene, ell, iters):
    rod0 = scene.rod
    xm = (jnp.arange(rod0.n_elements) + 0.5) / rod0.n_elements
    knots = jnp.linspace(0.0, 1.0, EI_TRUE.size)
    b = 0.02 * jnp.array([0.0, np.sqrt(0.5), np.sqrt(0.5)])
    ratio = lambda u: 0.5 + 1.5 * jax.nn.sigmoid(jnp.interp(xm, knots, u))
    u_of = lambda r: jnp.log((r - 0.5) / 1.5 / (1 - (r - 0.5) / 1.5))

    def shape(u):
        rod = rod0.with_(K=rod0.K.at[:, 1:].multiply(ratio(u)[:, None]))
        return solve(with_field(scene, b, rod)).state.phi

    target = shape(u_of(EI_TRUE))
    loss = lambda u: jnp.mean(jnp.sum((shape(u) - target) ** 2, -1)) / ell**2
    u0 = jnp.zeros(EI_TRUE.size)  # uniform 1.25·EI0
    u, hist = optimise(loss, u0, iters=iters)
    r_rec = 0.5 + 1.5 * jax.nn.sigmoid(u)
    errs = {"EI control values max |EI - EI_true| / EI0": float(jnp.max(jnp.abs(r_rec - EI_TRUE))),
            "shape RMS error / length": float(jnp.sqrt(loss(u))),
            "initial EI error max / EI0": float(jnp.max(jnp.abs(1.25 - EI_TRUE)))}
    print(f"recovered EI/EI0 at the knots {np.round(np.asarray(r_rec), 5)}; true {np.asarray(EI_TRUE)}")
    return u, hist, errs, target, shape(u0), shape(u)


def main():
    a = parse_args(__doc__, iters=150, lr=0.0, n=10)
    t_all = time.perf_counter()
    scene, ell = p2(a.n)
    results = []
    for name, fn in (("inverse_statics_field", field_for_tip), ("inverse_statics_path", field_path_for_curve),
                     ("inverse_statics_stiffness", stiffness_for_shape)):
        print(f"\n### {name}")
        t0 = time.perf_counter()
        out = fn(scene, ell, a.iters)
        summary(name, a.out, out[1], out[2], time.perf_counter() - t0)
        results.append(out)

    fig, ax = figure(4, "P2: inverse statics (twin experiments)")
    for (p, hist, *_), lab in zip(results, ("field → tip", "field path → curve", "EI(x) → shape")):
        ax[0].semilogy(np.asarray(hist), label=lab)
    ax[0].set_xlabel("iteration"), ax[0].set_ylabel("loss"), ax[0].legend(fontsize=8), ax[0].grid(True, which="both", alpha=0.3)
    _, _, _, target1 = results[0]
    p1 = results[0][0]
    tip1 = np.asarray(solve(with_field(scene, 0.01 * p1)).tip)
    tip0 = np.asarray(solve(with_field(scene, jnp.array([0.0, 0.0, 0.02]))).tip)
    ax[1].plot(*tip0[[1, 2]] * 1e3, "C3o", ms=8, mfc="none", label="initial field (P2)")
    ax[1].plot(*np.asarray(target1)[[1, 2]] * 1e3, "k+", ms=14, label="target")
    ax[1].plot(*tip1[[1, 2]] * 1e3, "C2x", ms=10, label="recovered field")
    ax[1].set_xlabel("tip y (mm)"), ax[1].set_ylabel("tip z (mm)"), ax[1].set_title("1. tip target", fontsize=9)
    ax[1].legend(fontsize=8)
    _, _, _, tgt2, init2, rec2 = results[1]
    for arr, st, lab in ((tgt2, "k+-", "target curve"), (init2, "C3:", "initial path"), (rec2, "C2x--", "recovered path")):
        ax[2].plot(np.asarray(arr)[:, 1] * 1e3, np.asarray(arr)[:, 2] * 1e3, st, label=lab)
    ax[2].set_xlabel("tip y (mm)"), ax[2].set_ylabel("tip z (mm)"), ax[2].set_title("2. quasi-static tip curve", fontsize=9)
    ax[2].legend(fontsize=8)
    _, _, _, tgt3, init3, rec3 = results[2]
    for arr, st, lab in ((tgt3, "k-", "target shape"), (init3, "C3:", "initial EI"), (rec3, "C2--", "recovered EI")):
        arr = np.asarray(arr) * 1e3
        ax[3].plot(arr[:, 0], np.hypot(arr[:, 1], arr[:, 2]) * np.sign(arr[:, 2] + 1e-30), st, label=lab)
    ax[3].set_xlabel("x (mm)"), ax[3].set_ylabel("deflection (mm)"), ax[3].set_title("3. shape by EI(x)", fontsize=9)
    ax[3].legend(fontsize=8)
    save(fig, a.out, "inverse_statics")
    print(f"\ntotal wall time {time.perf_counter() - t_all:.1f} s")


if __name__ == "__main__":
    main()
