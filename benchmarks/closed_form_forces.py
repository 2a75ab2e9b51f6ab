"""Closed-form forces against forces by automatic differentiation of the energy (jaxbeam's
implementation before ``jaxbeam/geometry/strain_map.py``), side by side in one process.

    python benchmarks/closed_form_forces.py [--quick] [--json PATH] [--n 10,40,160]

For each element count: the explicit rollout (forward and loss-and-gradient with checkpointing, as
in ``benchmarks/gradients.py``, P3 with a piecewise-linear field) and a generalized-α rollout
(whose Newton Jacobian is the linearisation of the forces), each compiled for both force
implementations; timings are the best of ``--repeat`` interleaved runs. Records (n_elements, case,
closed_s, autodiff_s, speedup, max_diff, compile_closed_s, compile_autodiff_s) go to
``benchmarks/results/closed_form_forces.json``;
``max_diff`` is the largest difference of the results (tip position, or loss and gradient),
relative to their size, which must be round-off."""

import argparse
import json
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxbeam as jb  # noqa: E402
import jaxbeam.integrators.explicit as X  # noqa: E402
import jaxbeam.integrators.genalpha as GA  # noqa: E402
import jaxbeam.model.dissipation as D  # noqa: E402
import jaxbeam.model.energy as E  # noqa: E402
from jaxbeam.geometry.lie import exp_so3, log_so3  # noqa: E402

_closed = dict(applied=E.applied_forces, dissipative=D.dissipative_forces)


def _perturbed(fn, phi, R):
    """Automatic gradient w.r.t. φ and the right rotation increments at zero (the old route)."""
    return jax.grad(lambda p, th: fn(p, R @ jax.vmap(exp_so3)(th)), argnums=(0, 1))(phi, jnp.zeros_like(phi))


def ad_applied_forces(scene, phi, R, t):
    g_phi, g_th = _perturbed(lambda p, r: E.potential_energy(scene, p, r, t), phi, R)
    fl, tl = E.load_forces(scene, phi, R, t)
    return fl - g_phi, tl - g_th


def ad_dissipative_forces(scene, phi, R, phi_prev, R_prev, dt):
    if scene.damping is None and scene.drag is None:
        return jnp.zeros_like(phi), jnp.zeros_like(phi)
    rod = scene.rod
    eps_p, kap_p = jb.element_strains(phi_prev, R_prev, rod.h)

    def pseudo(p, r):
        D = 0.0
        if scene.damping is not None:
            eps, kap = jb.element_strains(p, r, rod.h)
            de, dk = eps - eps_p, kap - kap_p
            D = D + 0.5 * jnp.sum(rod.h * (jnp.sum(scene.damping.F * de * de, -1) + jnp.sum(scene.damping.G * dk * dk, -1))) / dt
        if scene.drag is not None:
            w = rod.node_weights()
            D = D + 0.5 * jnp.sum(scene.drag.c * w * jnp.sum((p - phi_prev) ** 2, -1)) / dt
            if not D._static_zero(scene.drag.c_rot):  # skipped by both implementations
                dth = jax.vmap(log_so3)(jnp.einsum("nji,njk->nik", R_prev, r))
                D = D + 0.5 * jnp.sum(scene.drag.c_rot * w * jnp.sum(dth * dth, -1)) / dt
        return D

    g_phi, g_th = _perturbed(pseudo, phi, R)
    return -g_phi, -g_th


def use(kind):
    """Point the integrators at one force implementation and drop compiled programs."""
    a, d = (_closed["applied"], _closed["dissipative"]) if kind == "closed" else (ad_applied_forces, ad_dissipative_forces)
    for mod in (E, X, GA):
        if hasattr(mod, "applied_forces"):
            mod.applied_forces = a
    X.dissipative_forces = d
    jax.clear_caches()


def cases(n):
    scene0, _ = jb.case_scene("P3", n)
    B = jnp.array([[0.0, 0.0, 0.02], [0.01, 0.0, 0.02], [0.0, 0.01, 0.02], [0.0, 0.0, 0.01]])
    explicit = jb.ExplicitLGVI(dt=2e-5 * 10 / n, check_stability=False)
    steps = 1600

    def loss(B, integ=explicit, steps=steps):
        ts = jnp.linspace(0.0, steps * integ.dt, B.shape[0])
        scene = jb.Scene(scene0.rod, gravity=scene0.gravity, field=jb.PiecewiseLinearField(ts, B), drag=scene0.drag)
        sol = jb.simulate(scene, integ, t1=steps * integ.dt, throw=False)
        return jnp.sum(sol.tip[-1] ** 2)

    ga = jb.GeneralizedAlpha(1e-3, rho_inf=0.8)
    return B, {
        "explicit_forward": loss,
        "explicit_grad": jax.value_and_grad(loss),
        "genalpha_forward": lambda B: loss(B, ga, 100),
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", default=str(Path(__file__).parent / "results" / "closed_form_forces.json"))
    ap.add_argument("--n", default=None, help="element counts (default 10,40,160; --quick: 10,40)")
    ap.add_argument("--repeat", type=int, default=7)
    a = ap.parse_args()
    ns = [int(x) for x in (a.n or ("10,40" if a.quick else "10,40,160")).split(",")]
    records = []
    for n in ns:
        B, fns = cases(n)
        for name, fn in fns.items():
            compiled, outs, comp = {}, {}, {}
            for kind in ("closed", "autodiff"):
                use(kind)
                t0 = time.perf_counter()
                compiled[kind] = jax.jit(fn).lower(B).compile()
                comp[kind] = time.perf_counter() - t0
                outs[kind] = jax.block_until_ready(compiled[kind](B))
            use("closed")
            best = {k: np.inf for k in compiled}
            for _ in range(a.repeat):
                for kind, c in compiled.items():
                    t0 = time.perf_counter()
                    jax.block_until_ready(c(B))
                    best[kind] = min(best[kind], time.perf_counter() - t0)
            x, y = jax.tree.leaves(outs["closed"]), jax.tree.leaves(outs["autodiff"])
            diff = max(float(jnp.max(jnp.abs(u - v)) / jnp.maximum(jnp.max(jnp.abs(v)), 1e-300)) for u, v in zip(x, y))
            rec = dict(n_elements=n, case=name, closed_s=best["closed"], autodiff_s=best["autodiff"],
                       speedup=best["autodiff"] / best["closed"], max_diff=diff,
                       compile_closed_s=comp["closed"], compile_autodiff_s=comp["autodiff"])
            records.append(rec)
            print(f"N {n:4d} {name:17s} closed {rec['closed_s']:.4f} s  autodiff {rec['autodiff_s']:.4f} s  "
                  f"speed-up {rec['speedup']:.2f}  max rel diff {diff:.1e}  compile {comp['closed']:.1f} / {comp['autodiff']:.1f} s")
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps(records, indent=1))
    print(f"wrote {a.json}")


if __name__ == "__main__":
    main()
