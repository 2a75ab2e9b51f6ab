"""Planar reduced model against the full 3D model on the same in-plane scene (P2): run time of
the compiled rollout, compile time, and the difference of the results.

    python benchmarks/planar_speed.py [--quick] [--json PATH]
"""

import argparse
import json
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import numpy as np  # noqa: E402

import jaxbeam as jb  # noqa: E402
from jaxbeam.planar import PlanarLGVI  # noqa: E402
from _timing import compile_and_time  # noqa: E402


def run(scene, integ, steps):
    x0 = scene.initial_state()
    f = lambda s: jb.simulate(s, integ, x0, t1=steps * integ.dt, checkpoint=False, throw=False).tip[-1]
    comp, best, tip, _ = compile_and_time(f, scene)
    return comp, best, np.asarray(tip)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", default=str(Path(__file__).parent / "results" / "planar_speed.json"))
    a = ap.parse_args()
    steps = 2000 if a.quick else 10000
    recs = []
    for n in (20, 50) if a.quick else (20, 50, 200):
        scene, _ = jb.case_scene("P2", n)
        c3, r3, t3 = run(scene, jb.ExplicitLGVI(dt=1e-5, check_stability=False), steps)
        c2, r2, t2 = run(scene, PlanarLGVI(dt=1e-5, check_stability=False), steps)
        rec = dict(case="P2", n_elements=n, steps=steps, wall_3d_s=r3, wall_planar_s=r2, compile_3d_s=c3,
                   compile_planar_s=c2, speedup=r3 / r2, tip_difference_over_l=float(np.linalg.norm(t3 - t2)) / 0.05)
        recs.append(rec)
        print(f"N = {n:4d}: 3D {r3:.3f} s, planar {r2:.3f} s -> speed-up {r3 / r2:.2f}x; "
              f"compile {c3:.1f} / {c2:.1f} s; |tip diff|/l = {rec['tip_difference_over_l']:.1e}")
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps(recs, indent=1))
    print(f"wrote {a.json}")


if __name__ == "__main__":
    main()
