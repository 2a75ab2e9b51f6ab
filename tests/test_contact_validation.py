"""Contact and friction against closed forms: the capstan law for a flexible rod pulled around a
fixed cylinder, and the insertion force of a rod fed through a bent tube."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam.environment.contact import Contact, Friction, contact_energy, friction_forces
from jaxbeam.environment.obstacles import Cylinder, Intersection, TorusSection, Tube
from jaxbeam.geometry.lie import exp_so3
from jaxbeam.model.diagnostics import feeder_reaction


def _stack(scenes):
    """One scene whose floating-point leaves carry a leading axis (for :func:`jb.static_sweep`)."""
    import equinox as eqx

    parts = [eqx.partition(s, eqx.is_inexact_array) for s in scenes]
    return eqx.combine(jax.tree.map(lambda *x: jnp.stack(x), *[d for d, _ in parts]), parts[0][1])


# --------------------------------------------------------------------------- capstan
RC, R_ROD, T0, MU, LEG, N_CAP = 0.01, 5e-4, 1.0, 0.2, 0.02, 64


class SlidingFriction(jb.AbstractLoad):
    """The friction of the contact when every point of the rod slides backwards along the rod
    (at 1 m/s, far above the stick velocity): Coulomb's limiting friction μ f_n opposing a pull
    of the left end, as a load of the static equilibrium (statics is otherwise frictionless)."""

    contact: Contact
    rod: jb.Rod

    def nodal(self, phi, R, t, weights):
        e = phi[1:] - phi[:-1]
        tangent = jnp.concatenate([e[:1], e[:-1] + e[1:], e[-1:]])
        v = -tangent / jnp.linalg.norm(tangent, axis=1, keepdims=True)
        return friction_forces(self.contact, self.rod, phi, R, v, jnp.zeros_like(phi), t)


def capstan_setup(k_scale, friction_load=True, motion=None):
    """A rod wrapped over the top of a cylinder (radius RC, axis y) by θ = π, in the x–z plane:
    its left end clamped at the bottom of the left leg, its right end pulled down by the dead
    force T0; bending and twisting stiffness scaled by ``k_scale`` (EA = 1000 N throughout)."""
    Rw = RC + R_ROD  # centreline radius on the cylinder
    L = 2 * LEG + np.pi * Rw
    rod = jb.Rod.straight(L, N_CAP, jb.CircularSection(R_ROD), jb.Material(E=1e3 / (np.pi * R_ROD**2), nu=0.5, rho=1000.0))
    rod = rod.with_(K=rod.K * k_scale)
    s = np.asarray(rod.arc_length())
    al = np.pi - np.clip(s - LEG, 0.0, np.pi * Rw) / Rw  # angle on the cylinder, π → 0
    x = np.where(s <= LEG, -Rw, np.where(al > 0, Rw * np.cos(al), Rw))
    z = np.where(s <= LEG, s - LEG, np.where(s < LEG + np.pi * Rw, Rw * np.sin(al), LEG + np.pi * Rw - s))
    psi = al - np.pi / 2  # direction of the tangent in the x–z plane
    phi = jnp.asarray(np.stack([x, 0 * x, z], 1))
    R = jax.vmap(lambda a: exp_so3(jnp.array([0.0, -a, 0.0])))(jnp.asarray(psi))  # e_x ↦ (cos ψ, 0, sin ψ)
    cyl = (Cylinder((0.0, -1.0, 0.0), (0.0, 1.0, 0.0), RC),)
    load = 1.1 * T0 * np.exp(MU * np.pi) / Rw  # the largest line load, at the pulled end
    fr = Friction(MU, MU, 1e-6 if friction_load else 1e-4)
    c = Contact.for_rod(rod, cyl, R_ROD, load=load, friction=None if friction_load else fr)
    loads = (jb.EndForce(jnp.array([0.0, 0.0, -T0])),)
    if friction_load:
        loads = loads + (SlidingFriction(Contact.for_rod(rod, cyl, R_ROD, load=load, friction=fr), rod),)
    left = jb.Clamped() if motion is None else jb.Clamped(motion=motion(phi[0], R[0]))
    damping = None if motion is None else jb.KelvinVoigt.from_ratio(rod, 1e-5)
    scene = jb.Scene(rod, left=left, loads=loads, contact=c, damping=damping)
    return scene, jb.RodState(phi, R, jnp.zeros_like(phi), jnp.zeros_like(phi))


def capstan_ratio():
    """Capstan ratio of a rod of radius r on a cylinder of radius R_c: the friction acts on the rod's
    surface, at R_c, and the tension at its centreline, at R_c + r, so moment balance about the axis
    gives dT/dθ = μ T R_c/(R_c + r): e^{μθ R_c/(R_c+r)} → e^{μθ} for a thin rod."""
    return np.exp(MU * np.pi * RC / (RC + R_ROD))


@pytest.mark.slow
def test_capstan_law_bending_correction_vanishes():
    """Limiting friction on a rod pulled around a fixed cylinder (θ = π, μ = 0.2): the clamp's
    holding force over the tail tension T0 tends to the capstan ratio as the bending stiffness
    decreases — λ = √(EI/T0)/R_c = 0.79, 0.25, 0.079 — the error shrinking each time, to within
    0.5 % (the remainder is the O(h) discretisation error of 64 elements: 0.36 % at 32, 0.26 % at
    64, 0.20 % at 128 elements). Equilibria of the frictionless contact plus the sliding friction
    load, continued from the most flexible rod to the stiffest (one static sweep)."""
    scales = [1e-2, 1e-1, 1.0]
    built = [capstan_setup(k) for k in scales]
    res = jb.static_sweep(_stack([s for s, _ in built]), built[0][1], stability=False)
    ratio = np.array([-float(feeder_reaction(s, jax.tree.map(lambda a: a[i], res.state), 0.0)[0][2]) / T0
                      for i, (s, _) in enumerate(built)])
    err = np.abs(ratio / capstan_ratio() - 1)
    assert err[0] < 5e-3, (ratio, err)
    assert err[0] < err[1] < err[2], err  # the bending correction vanishes as EI → 0
    assert err[2] > 10 * err[0]
    # the thin-rod law e^{μθ} differs by the surface offset r/R_c = 5 % (3 % in the ratio)
    assert not np.isclose(ratio[0], np.exp(MU * np.pi), rtol=2e-2)


@pytest.mark.slow
def test_capstan_slow_pull_dynamic():
    """The same rod (λ = 0.079) pulled at 5 cm/s (500 × the stick velocity) from its frictionless
    equilibrium by a feeder clamp, with friction in generalized-α's Newton solve: once the whole
    wrap slides, the feeder force over T0 is the capstan ratio (within 0.5 %) and the static
    limiting-friction state of the previous test (within 0.1 %)."""
    V, ramp, dt, T = 0.05, 2e-3, 2e-4, 0.012

    def motion(p0, R0):
        return lambda t: (p0 + jnp.array([0.0, 0.0, -V]) * jnp.where(t < ramp, 0.5 * t * t / ramp, t - 0.5 * ramp), R0)

    scene, x0 = capstan_setup(1e-2, friction_load=False, motion=motion)
    rest = jb.solve_static(jb.Scene(scene.rod, left=jb.Clamped(), loads=scene.loads, contact=scene.contact), x0,
                           stability=False)
    ts = [T - 2e-3, T - 1e-3, T]
    sol = jb.simulate(scene, jb.GeneralizedAlpha(dt=dt, rho_inf=0.5), rest.state, t1=T, ts=ts)
    ratio = np.array([-float(feeder_reaction(scene, jax.tree.map(lambda a: a[i], sol.states), t)[0][2]) / T0
                      for i, t in enumerate(ts)])
    assert np.ptp(ratio) < 1e-3 * ratio.mean(), ratio  # steady sliding
    assert abs(ratio[-1] / capstan_ratio() - 1) < 5e-3, ratio
    static, x0s = capstan_setup(1e-2)
    limit = -float(feeder_reaction(static, jb.solve_static(static, x0s, stability=False).state, 0.0)[0][2]) / T0
    assert abs(ratio[-1] / limit - 1) < 1e-3, (ratio, limit)


# --------------------------------------------------------------------------- bent tube
R_B, R_T, R_W, BEND = 0.03, 1.25e-3, 1e-3, np.pi / 2  # bend radius, lumen radius, rod radius, angle


def bent_lumen(shift):
    """A straight lumen along x up to the origin, a quarter bend of radius R_B towards +y, and a
    straight lumen after it, all moved back by ``shift`` along x."""
    o = np.array([-shift, 0.0, 0.0])
    centre = np.array([0.0, R_B, 0.0])
    end = centre + R_B * np.array([np.sin(BEND), -np.cos(BEND), 0.0])
    out = np.array([np.cos(BEND), np.sin(BEND), 0.0])
    return Intersection((Tube(o + (-0.2, 0.0, 0.0), o, R_T, capped=True),
                         TorusSection(centre + o, (0.0, 0.0, 1.0), (0.0, -1.0, 0.0), R_B, R_T, BEND),
                         Tube(end + o, end + o + 0.1 * out, R_T, capped=True)))


@pytest.mark.slow
def test_insertion_force_through_a_bend():
    """A rod (EI = 3.9·10⁻⁶ N·m²) fed by its clamped end through a frictionless lumen with a
    quarter bend of radius R_B (clearance c = R_T − r = 0.25 mm, c/R_B = 0.8 %), quasi-statically:
    the feeder advances in 1 mm steps (in the feeder's frame the lumen moves back; one static sweep
    continues each equilibrium from the last). While the tip runs through the bend each millimetre
    fed adds a millimetre of rod bent to κ ≈ 1/R_B, so the insertion force is EIκ²/2 (within 3 %:
    the rod's curvature lies between 1/(R_B ± c), ±1.7 % in κ²); once the tip is 1 cm past the bend,
    the bent length no longer grows and the force falls to zero (below 3 % of the plateau); the
    feeder's work ∫F ds (trapezoidal) equals the gain of elastic and contact energy (the kinetic
    energy is zero in a quasi-static feed) to 10⁻³."""
    N, L, tip0, ds = 60, 0.09, -5e-3, 1e-3
    rod = jb.Rod.straight(L, N, jb.CircularSection(R_W), jb.Material(E=5e6, nu=0.5, rho=2000.0),
                          origin=(tip0 - L, 0.0, 0.0))
    s = np.arange(0.0, 0.07 + 1e-12, ds)
    scenes = [jb.Scene(rod, contact=Contact.for_rod(rod, (bent_lumen(si),), R_W)) for si in s]
    res = jb.static_sweep(_stack(scenes), stability=False)
    states = [jax.tree.map(lambda a: a[i], res.state) for i in range(len(s))]
    F = np.array([float(feeder_reaction(sc, st, 0.0)[0][0]) for sc, st in zip(scenes, states)])
    E = np.array([float(jb.elastic_energy(rod, st.phi, st.R) + contact_energy(sc.contact, rod, st.phi, 0.0))
                  for sc, st in zip(scenes, states)])
    plateau = 0.5 * float(rod.K[0, 1]) / R_B**2
    arc = s + tip0  # how far the tip is along the lumen past the start of the bend
    inside = (arc > 0.02) & (arc < R_B * BEND - 2e-3)
    past = arc > R_B * BEND + 1e-2
    assert inside.sum() >= 20 and past.sum() >= 7
    assert np.all(np.abs(F[inside] / plateau - 1) < 3e-2), F[inside] / plateau
    assert np.all(np.abs(F[past]) < 3e-2 * plateau), F[past] / plateau
    assert np.all(np.abs(F[arc < -2e-3]) < 1e-9 * plateau)  # before the tip reaches the bend the rod is free
    W = np.trapezoid(F, s)
    assert abs(W - (E[-1] - E[0])) < 1e-3 * W, (W, E[-1] - E[0])
    assert W > 0.8 * plateau * R_B * BEND  # most of EIκ²/2 × the bend's arc (less its transitions)
