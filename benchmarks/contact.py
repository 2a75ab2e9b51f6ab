"""Contact benchmarks: the cost of contact per step, and the step sizes a contact scene allows.

(c) *Cost*: a rod lying on a floor under gravity (every element in contact, 3 Gauss points each)
against the same rod in free space, per step of the explicit LGVI and of generalized-α, at
N = 20, 80, 320: ``wall_s`` is the best time per step over a fixed-step rollout (compiled once,
``compile_s`` apart; the free and the contact program timed interleaved), ``error`` is unused
(NaN) for these records. Both scenes step at the same ``dt`` (the explicit one at 0.9 × the
smaller stable step of the two).

(step) *Largest step*: a rod lying in a tube (radial clearance 1 mm), fed at 1 cm/s through its
clamped end with axial friction μ = 0.1; generalized-α at growing steps (one compilation: the
step size is traced) against the explicit LGVI's estimated stable step on the same scene
(:func:`jaxbeam.explicit_stability_limit` at the start, contact stiffness included; with the
scene's Kelvin–Voigt damping, which sets the explicit limit, and without it).
``error``: the feeder force at the end (64 ms, ``--quick``; 128 ms) relative to its steady value
μ q L (the friction of the whole rod); NaN where a step did not converge; ``wall_s`` of the first
step size includes the compilation.

Records: ``case, method, n_elements, dt, wall_s, compile_s, error``.

    python benchmarks/contact.py [--quick] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

import jaxbeam as jb  # noqa: E402
from jaxbeam.contact import Contact, Friction  # noqa: E402
from jaxbeam.diagnostics import feeder_reaction  # noqa: E402
from jaxbeam.obstacles import HalfSpace, Tube  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
R = 1e-3


def rod_of(n, length=0.05):
    return jb.Rod.straight(length, n, jb.CircularSection(R), jb.Material(E=5e6, nu=0.5, rho=2000.0))


def fixed_steps(scene, integ_of, x0):
    """A jitted ``(dt, n) -> (final state, all converged)`` of ``n`` steps of a traced size."""
    @jax.jit
    def run(dt, n):
        integ = integ_of(dt)
        aux = integ.init(scene, x0, jnp.zeros((), x0.phi.dtype))

        def body(i, c):
            s, a, ok = c
            s, a, st = integ.step(scene, s, a, i * dt, x0)
            return s, a, ok & st.converged & jnp.all(jnp.isfinite(s.phi))

        s, _, ok = jax.lax.fori_loop(0, n, body, (x0, aux, jnp.asarray(True)))
        return s, ok

    return run


def time_interleaved(runs, dts, n, rounds=5):
    """Compile every ``run`` (first call, less a warm call), then time them interleaved — a, b,
    a, b, … — keeping each one's best, so that drift on a shared machine moves them alike.
    Returns ``[(compile_s, best_s), ...]``."""
    first, best = [], [np.inf] * len(runs)
    for run, dt in zip(runs, dts):
        t0 = time.perf_counter()
        jax.block_until_ready(run(jnp.asarray(dt), n))
        first.append(time.perf_counter() - t0)
    for _ in range(rounds):
        for i, (run, dt) in enumerate(zip(runs, dts)):
            t0 = time.perf_counter()
            jax.block_until_ready(run(jnp.asarray(dt), n))
            best[i] = min(best[i], time.perf_counter() - t0)
    return [(f - b, b) for f, b in zip(first, best)]


def cost_records(sizes, n_steps):
    recs = []
    g = jnp.array([0.0, 0.0, -9.81])
    for n in sizes:
        rod = rod_of(n)
        c = Contact.for_rod(rod, (HalfSpace(),), R)
        p = float(c.penetration(float(rod.rhoA[0]) * 9.81))
        phi0 = rod.rest_phi.at[:, 2].set(R - p)
        scenes = {label: jb.Scene(rod, left=jb.Free(), gravity=g, contact=contact)
                  for label, contact in (("free", None), ("floor", c))}
        x0 = scenes["floor"].initial_state(phi=phi0)
        dt_e = 0.9 * min(jb.explicit_stability_limit(s, x0).dt_max for s in scenes.values())
        for method, make, dt, steps in (
                ("explicit", lambda d: jb.ExplicitLGVI(dt=d, check_stability=False), dt_e, n_steps),
                ("genalpha", lambda d: jb.GeneralizedAlpha(dt=d), 1e-4, max(5, n_steps // 20))):
            runs = [fixed_steps(s, make, x0) for s in scenes.values()]
            for label, (comp, wall) in zip(scenes, time_interleaved(runs, [dt, dt], steps)):
                recs.append(dict(case=f"cost_{label}", method=method, n_elements=n, dt=float(dt),
                                 wall_s=wall / steps, compile_s=comp, error=float("nan")))
                print(f"cost {label:5s} {method:8s} N={n:4d} dt={dt:.2e}: {1e6 * wall / steps:9.1f} µs/step, "
                      f"compile {comp:5.1f} s", flush=True)
            ratio = recs[-1]["wall_s"] / recs[-2]["wall_s"]
            print(f"     contact / free-space cost per step: {ratio:.2f}", flush=True)
    return recs


def step_records(n, dts, T):
    mu, Rw, V = 0.1, 2e-3, 0.01
    rod = rod_of(n)
    q = float(rod.rhoA[0]) * 9.81
    c = Contact.for_rod(rod, (Tube((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), Rw),), R, friction=Friction(mu, mu, 1e-4))
    z0 = -(Rw - R) - float(c.penetration(q))

    def feed(t):
        ramp = jnp.where(t < 0.01, (t / 0.01) ** 2 * 0.005, t - 0.005)
        return jnp.array([V * ramp, 0.0, z0]), jnp.eye(3)

    scene = jb.Scene(rod, left=jb.Clamped(motion=feed), gravity=jnp.array([0.0, 0.0, -9.81]), contact=c,
                     damping=jb.KelvinVoigt.from_ratio(rod, 1e-3))
    x0 = scene.initial_state(phi=rod.rest_phi.at[:, 2].set(z0))
    dt_e = jb.explicit_stability_limit(scene, x0).dt_max
    dt_u = jb.explicit_stability_limit(eqx.tree_at(lambda s: s.damping, scene, None), x0).dt_max
    recs = [dict(case="feed_tube_stable_step", method="explicit", n_elements=n, dt=float(dt_e), wall_s=float("nan"),
                 compile_s=float("nan"), error=float("nan")),
            dict(case="feed_tube_undamped_stable_step", method="explicit", n_elements=n, dt=float(dt_u),
                 wall_s=float("nan"), compile_s=float("nan"), error=float("nan"))]
    print(f"explicit stable step (estimate) N={n}: {dt_e:.3g} s with the scene's Kelvin–Voigt damping, "
          f"{dt_u:.3g} s without it", flush=True)
    run = fixed_steps(scene, lambda d: jb.GeneralizedAlpha(dt=d, max_iter=40), x0)
    F_ref = mu * q * rod.length
    for k, dt in enumerate(dts):
        steps = int(round(T / dt))
        t0 = time.perf_counter()
        s, ok = jax.block_until_ready(run(jnp.asarray(dt), steps))
        wall = time.perf_counter() - t0
        F = float(feeder_reaction(scene, s, steps * dt)[0][0])
        err = abs(F / float(F_ref) - 1) if bool(ok) else float("nan")
        recs.append(dict(case="feed_tube", method="genalpha", n_elements=n, dt=float(dt), wall_s=wall,
                         compile_s=float("nan"), error=err))
        print(f"genalpha dt={dt:.1e}: converged={bool(ok)}, feeder force error {err:.2e}, wall {wall:.2f} s "
              f"({dt / dt_e:.0f}× the damped, {dt / dt_u:.0f}× the undamped explicit step)", flush=True)
    return recs


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps (about a minute)")
    ap.add_argument("--json", default=None, help="write the records here instead of benchmarks/results/contact.json")
    a = ap.parse_args()
    recs = cost_records((20, 80, 320), 200 if a.quick else 1000)
    recs += step_records(20, (2.5e-4, 5e-4, 1e-3, 2e-3, 4e-3, 8e-3, 1.6e-2, 3.2e-2), 0.064 if a.quick else 0.128)
    out = Path(a.json) if a.json else ROOT / "benchmarks" / "results" / "contact.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(recs, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
