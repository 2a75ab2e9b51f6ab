"""Shared helpers of the design and identification examples (twin experiments on case P3).

Each example builds a target from a known design, then recovers the design from a different
initial guess with optax, through jitted ``value_and_grad`` of an explicit rollout. Helpers here:
argument parsing, the P3 scene, the rollout, the optimisation loop (Adam, one compiled
loss-and-gradient reused across iterations), the summary printout and the figure.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402

import jaxbeam as jb  # noqa: E402

#: Explicit step for P3 at N = 8..10 (stable limit ≈ 3.1e-5 s, the rotary shear mode).
DT = 2.5e-5


def parse_args(doc, *, iters, lr, n=8, **extra):
    """Common command line: ``--out`` (figure folder), ``--iters``, ``--lr``, ``--n`` and extras."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out", help="folder for the figure and the result record")
    ap.add_argument("--iters", type=int, default=iters, help="optimiser iterations")
    ap.add_argument("--lr", type=float, default=lr, help="Adam learning rate (decays 10x over the run)")
    ap.add_argument("--n", type=int, default=n, help="number of elements")
    for k, v in extra.items():
        ap.add_argument(f"--{k.replace('_', '-')}", type=type(v), default=v)
    a = ap.parse_args()
    Path(a.out).mkdir(parents=True, exist_ok=True)
    return a


def p3(n):
    """The damped magnetic cantilever P3 (clamped at x = 0 along +x, ℓ = 5 cm, drag ζ₁ ≈ 0.1)."""
    return jb.case_scene("P3", n)[0]


def rollout(scene, t1, ts, dt=DT, checkpoint=None):
    """Explicit rollout from rest, saved at ``ts`` (non-finite states give a NaN loss, no raise).
    Reverse mode stores every step's input (``checkpoint=None``: ``StepCheckpoint()``, a few MB for
    these rods and horizons, and the fastest gradient; pass ``RecursiveCheckpoint()`` for
    √-memory). The stability check runs on
    the concrete scenes (the targets); inside the optimiser's gradient the scene is traced and
    the check is skipped (``Solution.stability_check`` says so)."""
    checkpoint = jb.checkpointing.StepCheckpoint() if checkpoint is None else checkpoint
    return jb.simulate(scene, jb.ExplicitLGVI(dt=dt), t1=t1, ts=ts, throw=False, checkpoint=checkpoint)


def save_times(t_from, t_to, dt_save):
    """Save times on a grid of ``dt_save`` (rounded so they sit on the step grid)."""
    return np.round(np.arange(t_from, t_to + 1e-12, dt_save), 10)


def optimise(loss, params, *, iters, lr, log_every=10, decay=0.1):
    """Adam on ``loss(params) -> scalar`` with an exponentially decaying rate.

    The loss-and-gradient is compiled once and reused. Works unchanged for a batch of
    independent problems whose loss returns one value per candidate (Adam is elementwise): pass
    ``loss`` returning shape ``(B,)``, then the summed loss is differentiated. Returns
    ``(best params, loss history (iters+1,) or (iters+1, B), compile+first-call seconds)``."""
    opt = optax.adam(optax.exponential_decay(lr, max(iters, 1), decay))

    def vg(p):
        out = loss(p)
        return jnp.sum(out), out

    # jb.jit: jax.jit with jaxbeam's compiler options (see jaxbeam.runtime.xla_options): the batched
    # multi-start losses run 2-3x faster on CPU than under a plain jax.jit
    vg = jb.jit(jax.value_and_grad(vg, has_aux=True))

    @jax.jit
    def step(p, s, g):
        u, s = opt.update(g, s, p)
        return optax.apply_updates(p, u), s

    state = opt.init(params)
    hist, best, best_v = [], params, None
    t0 = time.perf_counter()
    first = None
    for i in range(iters + 1):
        (_, per), g = vg(params)
        per = np.asarray(per)
        if first is None:
            first = time.perf_counter() - t0
            print(f"compile + first loss-and-gradient: {first:.1f} s")
        hist.append(per)
        tot = float(np.nansum(per)) if per.ndim else float(per)
        if per.ndim:
            best = params if best_v is None else jax.tree.map(
                lambda b, p: jnp.where(jnp.reshape(jnp.asarray(per < best_v), (-1,) + (1,) * (p.ndim - 1)), p, b),
                best, params)
            best_v = per if best_v is None else np.minimum(best_v, np.where(np.isfinite(per), per, np.inf))
        elif np.isfinite(tot) and (best_v is None or tot < best_v):
            best, best_v = params, tot
        if i % log_every == 0 or i == iters:
            msg = f"min {np.nanmin(per):.3e}  median {np.nanmedian(per):.3e}" if per.ndim else f"{tot:.4e}"
            print(f"iter {i:4d}  loss {msg}   ({time.perf_counter() - t0:6.1f} s)", flush=True)
        if i == iters:
            break
        params, state = step(params, state, g)
    return best, np.array(hist), first


def summary(name, out, hist, errors, wall, extra=None):
    """Print initial/final loss, their ratio and the design errors; write ``out/<name>.json``."""
    h = np.asarray(hist)
    l0, l1 = float(h[0]), float(np.nanmin(h))
    print(f"\n== {name} ==")
    print(f"loss initial {l0:.4e} -> final {l1:.4e}  (ratio {l0 / l1:.3g}, {np.log10(l0 / l1):.1f} orders)")
    for k, v in errors.items():
        print(f"{k}: {v:.4g}")
    print(f"wall time {wall:.1f} s")
    rec = {"name": name, "loss_initial": l0, "loss_final": l1, "ratio": l0 / l1, "wall_s": wall,
           "errors": {k: float(v) for k, v in errors.items()}, "history": h.tolist(), **(extra or {})}
    Path(out, f"{name}.json").write_text(json.dumps(rec, indent=1))


def figure(n_panels, title):
    """A row of panels; the first shows the loss history (use :func:`plot_loss`)."""
    fig, axes = plt.subplots(1, n_panels, figsize=(4.6 * n_panels, 3.8))
    fig.suptitle(title)
    return fig, np.atleast_1d(axes)


def plot_loss(ax, hist):
    h = np.asarray(hist)
    ax.semilogy(h if h.ndim == 1 else h, lw=1.0 if h.ndim == 1 else 0.4)
    ax.set_xlabel("iteration")
    ax.set_ylabel("loss")
    ax.grid(True, which="both", alpha=0.3)


def save(fig, out, name):
    fig.tight_layout()
    path = Path(out, f"{name}.png")
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


def rel_err(a, b):
    """Relative error ‖a − b‖ / ‖b‖."""
    a, b = np.asarray(a), np.asarray(b)
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def ramp_field(b, t_ramp, n=6):
    """Uniform field ramped from 0 to ``b`` over ``t_ramp`` (a smoothstep sampled at ``n`` control
    points, piecewise linear between them) and held after."""
    s = np.linspace(0.0, 1.0, n)
    return jb.PiecewiseLinearField(jnp.asarray(s * t_ramp), jnp.asarray((3 * s**2 - 2 * s**3)[:, None]) * jnp.asarray(b))
