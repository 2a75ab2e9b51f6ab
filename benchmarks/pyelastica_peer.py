"""PyElastica model of the benchmark cases P1 and P2 (peer comparison for work_precision.py).

PyElastica (``pip install 'jaxbeam[bench]'`` or ``pip install pyelastica``; imports as
``elastica``) discretises the same Cosserat-rod continuum as jaxbeam with its own scheme: nodes
carrying positions, elements carrying directors, lumped masses, explicit position-Verlet time
stepping. The model of a case here:

* ``CosseratRod.straight_rod`` along +x from the origin, ``n_elem`` elements, the case's radius,
  density and Young's modulus, ``shear_modulus`` G = E / (2 (1 + ν)) (so that the twist stiffness is
  G·J), undamped (no damping module added).
* Shear stiffness: PyElastica builds its shear matrix as diag(α_c·G·A, α_c·G·A, E·A) with a fixed
  α_c = 27/28 (Kaneko's factor for ν = 0.5). The case prescribes k·G·A with its own shear
  correction k, so the two shear entries are overwritten with k·G·A before ``finalize`` (the check
  after ``finalize`` reads them back from the memory block); the bend/twist matrix is PyElastica's
  own, diag(E·I, E·I, G·J).
* Clamp at x = 0: ``OneEndFixedBC`` on node 0 and element 0's directors.
* Gravity: ``GravityForces`` with the case's gravity vector.
* P2's magnetic torque: PyElastica 1.0 has no magnetics in its core, so :class:`MagneticTorque`
  (a ``NoForces`` subclass) adds, on each element, the torque of an axial magnetisation M in a
  uniform flux density B, A·M·l₀ (d₃ × B), where d₃ is the element's current tangent director and
  l₀ its rest length (torque per unit reference length A·(R M e_tangent) × B, integrated over the
  element). PyElastica stores external torques in the material frame, so it is added as
  Q (d₃ × B) = e₃ × (Q B) with Q the element's director matrix (rows d₁, d₂, d₃).
* Time stepping: ``PositionVerlet`` through ``elastica.integrate``, one call per output interval
  (0.1 s) so the tip (the last node) is recorded at the case's output times; a run whose state
  becomes non-finite or whose tip leaves a ball of radius 2ℓ is reported as unstable (NaN tips)
  and stopped at that interval.

Timing: :func:`run_case` reports ``wall_s`` (all ``integrate`` calls of the run, including
PyElastica's own Python loop) and ``setup_s`` (building and finalising the system);
:func:`numba_warmup` runs a tiny system for a few steps first, and its wall time is the numba
compile (and cache-load) time, reported separately as ``compile_s``.

    python benchmarks/pyelastica_peer.py [--case P1] [--n 10,20,40]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import time

import numpy as np

try:  # the package is optional (the ``bench`` extra)
    import elastica as ea
except ImportError:  # pragma: no cover - exercised only without the extra
    ea = None

from jaxbeam.io.cases import load_case

__all__ = ["available", "MagneticTorque", "build", "run_case", "numba_warmup", "largest_stable_dt"]


def available() -> bool:
    """Whether PyElastica can be imported."""
    return ea is not None


def _require():
    if ea is None:
        raise ImportError("PyElastica is not installed: pip install 'jaxbeam[bench]' (or pip install pyelastica)")


if ea is not None:

    class MagneticTorque(ea.NoForces):
        """Torque A·M·l₀ (d₃ × B) per element of an axially magnetised rod in a uniform field B.

        ``magnetisation`` M in A/m along the tangent director d₃, ``field`` B in T (world frame),
        ``area`` A in m². No force (uniform field). Added to ``external_torques`` in the material
        frame, as PyElastica expects.
        """

        def __init__(self, magnetisation: float, field, area: float):
            super().__init__()
            if not np.isfinite(magnetisation):
                raise ValueError(f"magnetisation must be finite, got {magnetisation!r}")
            field = np.asarray(field, dtype=np.float64)
            if field.shape != (3,):
                raise ValueError(f"field must have shape (3,), got {field.shape}")
            if not area > 0:
                raise ValueError(f"area must be positive, got {area!r}")
            self.mA = float(magnetisation) * float(area)
            self.field = field

        def apply_torques(self, system, time: np.float64 = np.float64(0.0)) -> None:
            """Add the magnetic torque of every element (material frame) to ``system``."""
            Q = system.director_collection  # (3, 3, n_elem): Q[i, :, k] = d_i of element k
            b_mat = np.einsum("ijk,j->ik", Q, self.field)  # Q B, material components
            e3 = np.zeros_like(b_mat)
            e3[2] = 1.0
            system.external_torques += (self.mA * system.rest_lengths) * np.cross(e3, b_mat, axis=0)

else:  # pragma: no cover

    class MagneticTorque:  # type: ignore[no-redef]
        """Placeholder: PyElastica is not installed."""

        def __init__(self, *a, **k):
            _require()


def _simulator_class():
    class _Sim(ea.BaseSystemCollection, ea.Constraints, ea.Forcing):
        pass

    return _Sim


def build(case: str | dict, n_elem: int):
    """``(simulator, rod, params)``: the finalised PyElastica system of a cantilever case.

    ``params`` holds the stiffnesses actually used (k·G·A, E·A, E·I, G·J, read back from the rod
    after ``finalize``) and the case dict.
    """
    _require()
    if int(n_elem) != n_elem or n_elem < 2:
        raise ValueError(f"n_elem must be an integer >= 2, got {n_elem!r}")
    c = load_case(case) if isinstance(case, str) else case
    L, r, E, nu, rho = (float(c[k]) for k in ("length_m", "radius_m", "youngs_modulus_Pa", "poisson_ratio", "density_kg_m3"))
    k_shear = float(c.get("shear_correction", 1.0))
    G = E / (2.0 * (1.0 + nu))
    A = math.pi * r**2
    sim = _simulator_class()()
    rod = ea.CosseratRod.straight_rod(
        int(n_elem), np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]),
        L, r, rho, youngs_modulus=E, shear_modulus=G,
    )
    # PyElastica's shear entries are (27/28)·G·A; the case prescribes k·G·A.
    rod.shear_matrix[0, 0, :] = k_shear * G * A
    rod.shear_matrix[1, 1, :] = k_shear * G * A
    sim.append(rod)
    sim.constrain(rod).using(ea.OneEndFixedBC, constrained_position_idx=(0,), constrained_director_idx=(0,))
    sim.add_forcing_to(rod).using(ea.GravityForces, acc_gravity=np.asarray(c["gravity_m_s2"], dtype=np.float64))
    if "magnetisation_A_m" in c and "field_T" in c:
        sim.add_forcing_to(rod).using(MagneticTorque, magnetisation=float(c["magnetisation_A_m"]),
                                      field=np.asarray(c["field_T"], dtype=np.float64), area=A)
    sim.finalize()
    S, B = rod.shear_matrix, rod.bend_matrix
    params = dict(kGA=float(S[0, 0, 0]), EA=float(S[2, 2, 0]), EI=float(B[0, 0, 0]), GJ=float(B[2, 2, 0]),
                  G=G, A=A, case=c)
    if not np.isclose(params["kGA"], k_shear * G * A, rtol=1e-12):
        raise RuntimeError(f"shear stiffness not applied: {params['kGA']} != {k_shear * G * A}")
    return sim, rod, params


def _integrate(stepper, sim, t_span, n_steps, t0):
    with contextlib.redirect_stdout(io.StringIO()):  # integrate prints the final time
        return ea.integrate(stepper, sim, t_span, n_steps, restart_time=t0, progress_bar=False)


def run_case(case: str, n_elem: int, dt: float, save_dt: float = 0.1, n_saves: int = 5) -> dict:
    """One PyElastica run of ``case``: tips at ``save_dt·(1..n_saves)``, wall time, stability.

    ``dt`` must divide ``save_dt`` (to 1e-9 relative). Returns a dict with ``tip`` (n_saves × 3,
    NaN from the first interval at which the run blew up), ``stable``, ``wall_s`` (the
    ``integrate`` calls), ``setup_s`` and the stiffnesses used.
    """
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt!r}")
    nps = int(round(save_dt / dt))
    if nps < 1 or abs(nps * dt - save_dt) > 1e-9 * save_dt:
        raise ValueError(f"dt must divide save_dt: dt={dt!r}, save_dt={save_dt!r}")
    t0 = time.perf_counter()
    sim, rod, params = build(case, n_elem)
    setup_s = time.perf_counter() - t0
    L = params["case"]["length_m"]
    stepper = ea.PositionVerlet()
    tips = np.full((n_saves, 3), np.nan)
    stable = True
    wall = 0.0
    t = 0.0
    for i in range(n_saves):
        t1 = time.perf_counter()
        with np.errstate(all="ignore"):
            t = _integrate(stepper, sim, save_dt, nps, t)
        wall += time.perf_counter() - t1
        x = rod.position_collection
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(rod.director_collection))
                and float(np.max(np.linalg.norm(x, axis=0))) < 2 * L):
            stable = False
            break
        tips[i] = x[:, -1]
    return dict(tip=tips, stable=stable, wall_s=wall, setup_s=setup_s, n_steps=nps * n_saves, dt=nps and save_dt / nps,
                **{k: params[k] for k in ("kGA", "EA", "EI", "GJ")})


def numba_warmup(case: str = "P2") -> float:
    """Wall time of a tiny run (4 elements, 10 steps; P2 exercises every kernel used): numba's
    compile/cache-load time, to report apart from the timed runs."""
    _require()
    t0 = time.perf_counter()
    sim, rod, _ = build(case, 4)
    _integrate(ea.PositionVerlet(), sim, 1e-6, 10, 0.0)
    return time.perf_counter() - t0


def largest_stable_dt(case: str, n_elem: int, save_dt: float = 0.1, n_saves: int = 5, dt_lo: float = 1e-6,
                      dt_hi: float = 1e-3, rtol: float = 0.03) -> tuple[float, float, list]:
    """Bisection (in log dt, on steps that divide ``save_dt``) for PyElastica's largest stable step.

    A step is stable when the whole run of ``n_saves`` output intervals stays finite and bounded
    (:func:`run_case`). Returns ``(dt_stable, dt_unstable, trials)`` with dt_unstable/dt_stable
    ≤ 1 + rtol or adjacent step counts; ``trials`` lists ``(dt, stable, wall_s)``.
    """

    def snap(dt):
        return save_dt / math.ceil(save_dt / dt - 1e-9)

    trials = []

    def ok(dt):
        r = run_case(case, n_elem, dt, save_dt, n_saves)
        trials.append((dt, r["stable"], r["wall_s"]))
        return r["stable"]

    lo, hi = snap(dt_lo), snap(dt_hi)
    if not ok(lo):
        raise RuntimeError(f"PyElastica unstable already at dt={lo:g} (N={n_elem})")
    if ok(hi):
        return hi, float("nan"), trials
    while hi / lo > 1 + rtol:
        mid = snap(math.sqrt(lo * hi))
        if mid <= lo or mid >= hi:
            break
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi, trials


def main():
    """Command line: stable step and tips of PyElastica on one case."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--case", default="P1")
    ap.add_argument("--n", default="10,20,40")
    a = ap.parse_args()
    _require()
    print(f"numba warm-up {numba_warmup():.2f} s")
    for n in (int(s) for s in a.n.split(",")):
        lo, hi, trials = largest_stable_dt(a.case, n)
        print(f"[{a.case}] N={n}: largest stable dt {lo:.4g} s (unstable at {hi:.4g}; {len(trials)} trials)")
        for f in (1, 2, 4):
            r = run_case(a.case, n, lo / f)
            print(f"   dt={lo / f:.4g} wall={r['wall_s']:.3g}s stable={r['stable']} tip(0.5s)={r['tip'][-1]}")


if __name__ == "__main__":
    main()
