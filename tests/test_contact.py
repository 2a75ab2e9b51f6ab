"""Contact with obstacles, friction, feeding and fluid forces, against known answers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam.environment.contact import Contact, Friction, contact_forces
from jaxbeam.environment.obstacles import (
    Capsule,
    Complement,
    Cylinder,
    HalfSpace,
    Intersection,
    Moving,
    Sphere,
    TorusSection,
    Tube,
    Union,
    VesselTree,
)
from jaxbeam.model.diagnostics import feeder_reaction

R_ROD = 1e-3


def rod_of(n, length=0.05, origin=(0.0, 0.0, 0.0), E=5e6):
    return jb.Rod.straight(length, n, jb.CircularSection(R_ROD), jb.Material(E=E, nu=0.5, rho=2000.0), origin=origin)


# --------------------------------------------------------------------------- obstacles
def _tree():
    return VesselTree([np.array([[0.0, 0, 0], [0.04, 0, 0]]), np.array([[0.04, 0, 0], [0.07, 0.02, 0]]),
                       np.array([[0.04, 0, 0], [0.07, -0.02, 0]])], [[3e-3, 3e-3], [2.5e-3, 2e-3], [2.5e-3, 2e-3]])


OBSTACLES = {
    "halfspace": HalfSpace((0.0, 0.0, 0.01), (0.0, 0.0, 1.0)),
    "sphere": Sphere((0.0, 0.0, 0.0), 0.02),
    "capsule": Capsule((0.0, 0.0, 0.0), (0.03, 0.0, 0.0), 0.01),
    "cylinder": Cylinder((0.0, 0.0, 0.0), (0.03, 0.0, 0.0), 0.01),
    "tube": Tube((0.0, 0.0, 0.0), (0.03, 0.0, 0.0), 0.01),
    "torus": TorusSection((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0), 0.03, 0.005, np.pi / 2),
    "tree": _tree(),
    "union": Union((Sphere((0.0, 0.0, 0.0), 0.01), Sphere((0.015, 0.0, 0.0), 0.01)), 2e-3),
    "bowl": Complement(Intersection((Sphere((0.0, 0.0, 0.0), 0.02), HalfSpace((0.0, 0.0, 0.0), (0.0, 0.0, -1.0))))),
}

# points where a careless norm is singular: centres, axes, segment ends, the bifurcation point
SINGULAR = np.array([[0.0, 0, 0], [0.03, 0, 0], [0.015, 0, 0], [0.04, 0, 0], [0.0, 0, 0.01]])


@pytest.mark.parametrize("name", sorted(OBSTACLES))
def test_obstacle_distance_is_a_distance(name):
    """|∇d| = 1 away from the medial axis (the defining property of a signed distance, checked at
    random points near the surface), and values and gradients are finite at the singular points."""
    o = OBSTACLES[name]
    d = jax.jit(jax.vmap(o.distance, in_axes=(0, None)))
    g = jax.jit(jax.vmap(o.gradient, in_axes=(0, None)))
    assert np.all(np.isfinite(d(jnp.asarray(SINGULAR), 0.0))) and np.all(np.isfinite(g(jnp.asarray(SINGULAR), 0.0)))
    x = jax.random.uniform(jax.random.PRNGKey(0), (400, 3), minval=-0.03, maxval=0.06) * jnp.array([1, 0.6, 0.6])
    dv, gv = d(x, 0.0), g(x, 0.0)
    near = np.abs(np.asarray(dv)) < 2e-3
    smooth = name in ("union", "tree")  # blended: |∇d| within the smooth-max's dip
    n = np.linalg.norm(np.asarray(gv)[near], axis=1)
    assert near.sum() > 5
    assert np.all(np.abs(n - 1) < (0.35 if smooth else 1e-9)), (n.min(), n.max())


def test_obstacle_values():
    """Distances against closed forms at chosen points."""
    p = jnp.array([0.01, 0.004, 0.003])
    assert np.isclose(OBSTACLES["sphere"](p), np.linalg.norm(p) - 0.02)
    assert np.isclose(OBSTACLES["tube"](p), 0.01 - 0.005)
    assert np.isclose(OBSTACLES["cylinder"](jnp.array([0.035, 0.013, 0.0])), np.hypot(0.005, 0.003))  # at the rim
    # torus: a point on the bend's centre arc at 30° is 5 mm inside the lumen's wall
    q = 0.03 * jnp.array([np.cos(np.pi / 6), np.sin(np.pi / 6), 0.0])
    assert np.isclose(OBSTACLES["torus"](q), 0.005)
    # vessel tree: on the parent's axis the lumen radius; on a child's axis, its interpolated radius
    tree = OBSTACLES["tree"]
    assert np.isclose(tree(jnp.array([0.02, 0.0, 0.0])), 3e-3)
    mid = jnp.array([0.055, 0.01, 0.0])
    assert np.isclose(tree(mid), 2.25e-3, atol=1e-12)
    # moving: a floor raised at 2 mm/s is 2 mm higher at t = 1 s and moves with that velocity
    mv = Moving(HalfSpace(), lambda t: (jnp.array([0.0, 0.0, 2e-3]) * t, jnp.eye(3)))
    assert np.isclose(mv(jnp.array([0.0, 0.0, 5e-3]), 1.0), 3e-3)
    assert np.allclose(mv.velocity(jnp.zeros(3), 1.0), [0.0, 0.0, 2e-3])


def test_vessel_tree_joins_without_gaps_or_ridges():
    """Along the parent's axis through the bifurcation and into a child, the lumen distance never
    drops below the smaller radius (no gap) and varies smoothly (no ridge: the second difference
    stays bounded as the sampling is refined)."""
    tree = OBSTACLES["tree"]
    e = np.array([0.03, 0.02, 0.0]) / np.hypot(0.03, 0.02)
    s = np.linspace(0.0, 0.03, 601)
    pts = np.concatenate([np.stack([np.linspace(0.0, 0.04, 401)[:-1], 0 * s[:400], 0 * s[:400]], 1),
                          np.array([0.04, 0, 0]) + s[:, None] * e], 0)
    d = np.asarray(jax.vmap(tree.distance, in_axes=(0, None))(jnp.asarray(pts), 0.0))
    assert d.min() >= 2e-3 - 1e-12
    assert np.all(np.isfinite(jax.vmap(tree.gradient, in_axes=(0, None))(jnp.asarray(pts), 0.0)))
    # the wall over the carina: seen from just above the parent's axis end, the lumen is open
    assert tree(jnp.array([0.0405, 0.0, 0.0])) > 2.4e-3


# --------------------------------------------------------------------------- statics
@pytest.mark.slow
def test_heavy_rod_touching_down_on_a_floor():
    """A heavy rod clamped horizontally at height H above a floor: the clamped span a touches down
    where the rod meets the floor tangentially with zero moment; small deflection theory gives
    a = (72 EI H/q)^¼ with a point reaction qa/3 at touchdown and 2qa/3 at the clamp, so the floor
    carries qL − 2qa/3 (the clamp's height over the floor is H plus the penalty's penetration p).
    The part lying flat sinks by exactly the penetration the penalty states, δ/2 + q/k."""
    H, N, L = 1e-3, 20, 0.1
    rod = rod_of(N, L, origin=(0.0, 0.0, R_ROD + H))
    c = Contact.for_rod(rod, (HalfSpace(),), R_ROD)
    q = float(rod.rhoA[0]) * 9.81
    p = float(c.penetration(q))
    assert p <= 2e-2 * R_ROD  # the default tolerance, 2 % of the radius
    scene = jb.Scene(rod, gravity=jnp.array([0.0, 0.0, -9.81]), contact=c)
    res = jb.solve_static(scene)
    fz = float(contact_forces(c, rod, res.state.phi, 0.0)[:, 2].sum())
    a = (72 * float(rod.K[0, 1]) * (H + p) / q) ** 0.25
    assert a < 0.6 * L
    assert abs(fz - (q * L - 2 * q * a / 3)) < 2e-3 * fz
    pen = R_ROD - np.asarray(res.state.phi[:, 2])
    # the design load q penetrates within the stated tolerance (2 % of the radius, above); the
    # touchdown's point reaction qa/3, spread over a foundation length, is a larger line load
    assert pen.max() <= 3e-2 * R_ROD
    # past touchdown the foundation's deflection decays over (4EI/k)^¼ = √2 h (k = EI/h⁴)
    assert np.allclose(pen[15:19], p, rtol=2e-2)  # x = 0.075-0.09 m: lying flat


# --------------------------------------------------------------------------- friction
ALPHA_SLIDE, ALPHA_STICK, MU = 0.5, 0.2, 0.3


def incline_scene(alpha, vs=1e-4, n=4):
    """A free rod lying along the slope of an incline (gravity tilted by α over the floor z = 0)
    at its equilibrium penetration; axial friction μ, transverse 2μ (the transverse one must not
    act on axial sliding)."""
    rod = rod_of(n)
    g = 9.81 * np.array([np.sin(alpha), 0.0, -np.cos(alpha)])
    c = Contact.for_rod(rod, (HalfSpace(),), R_ROD, friction=Friction(MU, 2 * MU, vs))
    p = float(c.penetration(float(rod.rhoA[0]) * 9.81 * np.cos(alpha)))
    scene = jb.Scene(rod, left=jb.Free(), gravity=jnp.asarray(g), contact=c)
    return scene, rod.rest_phi.at[:, 2].set(R_ROD - p)


@pytest.mark.slow
def test_incline_sliding_and_sticking():
    """Sliding (tan α > μ): acceleration g(sin α − μ cos α). Sticking (tan α < μ): the regularised
    law creeps at the velocity where μN v/√(v² + v_s'²) = mg sin α, v = v_s' ρ/√(1 − ρ²) with
    ρ = tan α/μ and the axial stick velocity v_s' = v_s μ̄/μ_a (measured from displacements, which
    the explicit step's friction sees)."""
    T = 0.05
    scene, phi0 = incline_scene(ALPHA_SLIDE)
    sol = jb.simulate(scene, jb.ExplicitLGVI(dt=2e-5), scene.initial_state(phi=phi0), t1=T, ts=[T / 2, T])
    v = np.asarray(sol.states.v[:, :, 0].mean(1))
    acc = (v[1] - v[0]) / (T / 2)
    expect = 9.81 * (np.sin(ALPHA_SLIDE) - MU * np.cos(ALPHA_SLIDE))
    assert abs(acc - expect) < 1e-4 * expect
    scene, phi0 = incline_scene(ALPHA_STICK)
    sol = jb.simulate(scene, jb.ExplicitLGVI(dt=2e-5), scene.initial_state(phi=phi0), t1=T, ts=[T / 2, T])
    x = np.asarray(sol.states.phi[:, :, 0].mean(1))
    creep = (x[1] - x[0]) / (T / 2)
    rho = np.tan(ALPHA_STICK) / MU
    vs_axial = 1e-4 * np.sqrt(0.5 * (MU**2 + (2 * MU) ** 2)) / MU  # v_s μ̄/μ_a (elliptic cone, μ_t = 2μ_a)
    assert abs(creep - vs_axial * rho / np.sqrt(1 - rho**2)) < 1e-2 * creep


@pytest.mark.slow
def test_friction_force_and_spin_torque_on_a_floor():
    """On a rod lying on a floor at its equilibrium penetration (normal force q per length):
    sliding axially gives −μ_a q L, spinning about its axis at ω (surface speed ωr ≫ v_s) gives
    the transverse force μ_t q L and the torque −μ_t q r L about the axis (it opposes the spin),
    and the friction power is negative for any velocities (a dissipative force)."""
    from jaxbeam.environment.contact import friction_forces

    n, L, mua, mut = 6, 0.05, 0.05, 0.3
    rod = rod_of(n, L)
    c = Contact.for_rod(rod, (HalfSpace(),), R_ROD, friction=Friction(mua, mut, 1e-6))
    q = float(rod.rhoA[0]) * 9.81
    phi = rod.rest_phi.at[:, 2].set(R_ROD - float(c.penetration(q)))
    z = jnp.zeros((n + 1, 3))
    f, tau = friction_forces(c, rod, phi, rod.rest_R, z.at[:, 0].set(0.01), z, 0.0)
    assert np.allclose(f.sum(0), [-mua * q * L, 0.0, 0.0], rtol=1e-6, atol=1e-12)
    f, tau = friction_forces(c, rod, phi, rod.rest_R, z, z.at[:, 0].set(10.0), 0.0)
    assert np.allclose(f.sum(0), [0.0, -mut * q * L, 0.0], rtol=1e-6, atol=1e-12)
    assert np.allclose(tau.sum(0), [-mut * q * R_ROD * L, 0.0, 0.0], rtol=1e-6, atol=1e-15)
    k1, k2 = jax.random.split(jax.random.PRNGKey(1))
    v, w = 0.01 * jax.random.normal(k1, (n + 1, 3)), 10.0 * jax.random.normal(k2, (n + 1, 3))
    f, tau = friction_forces(c, rod, phi, rod.rest_R, v, w, 0.0)
    assert float(jnp.sum(f * v) + jnp.sum(tau * w)) < 0


@pytest.mark.slow
def test_friction_derivatives_finite_on_a_lumen_axis():
    """A rod on a tube's axis (where the distance has no gradient): the friction forces and their
    derivatives along the configuration and the velocities, which a Newton Jacobian takes, are
    finite."""
    from jaxbeam.environment.contact import friction_forces

    rod = rod_of(4)
    c = Contact((Tube((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), 3e-3),), R_ROD, 1e4, 1e-5, friction=Friction(0.1, 0.1))
    v = 1e-3 * jax.random.normal(jax.random.PRNGKey(2), rod.rest_phi.shape)
    fn = lambda p, u: friction_forces(c, rod, p, rod.rest_R, u, u, 0.0)
    for u0 in (0 * v, v):
        out, tan = jax.jvp(fn, (rod.rest_phi, u0), (v, v))
        assert all(np.all(np.isfinite(x)) for x in (*out, *tan))


def _fixed_step_rollout(scene, x0):
    """``n`` generalized-α steps of a traced size ``dt``: one compilation for every step size."""
    @jax.jit
    def run(dt, n):
        integ = jb.GeneralizedAlpha(dt=dt)
        aux = integ.init(scene, x0, 0.0)

        def body(i, c):
            s, a, ok = c
            s, a, st = integ.step(scene, s, a, i * dt, x0)
            return s, a, ok & st.converged

        s, _, ok = jax.lax.fori_loop(0, n, body, (x0, aux, jnp.asarray(True)))
        return s.phi.mean(0), ok

    return run


@pytest.mark.slow
def test_friction_converges_with_the_step_generalized_alpha():
    """Generalized-α with friction inside its Newton solve (normal force of the step's end
    configuration, not lagged): a rod sliding down the incline with a transverse initial velocity
    (both coefficients act; stick velocity 2 cm/s so the friction law is resolved) converges at
    second order to the fine-step answer (measured orders 2.08, 2.06, 2.02)."""
    scene, phi0 = incline_scene(ALPHA_SLIDE, vs=0.02)
    x0 = scene.initial_state(phi=phi0, v=jnp.zeros((5, 3)).at[:, 1].set(0.02))
    run = _fixed_step_rollout(scene, x0)
    T = 0.04
    ref, ok = run(jnp.asarray(T / 320), 320)
    assert ok
    errs = []
    for n in (5, 10, 20):
        x, ok = run(jnp.asarray(T / n), n)
        assert ok
        errs.append(float(jnp.linalg.norm(x - ref)))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 1.8), orders
    assert errs[-1] < 3e-4 * float(jnp.linalg.norm(ref))  # 20 steps of 2 ms


# --------------------------------------------------------------------------- bad input
def test_bad_input_is_refused_by_name():
    rod = rod_of(4)
    # the first Gauss point of element 0, s = ½ − √(3/5)/2, is 1.4087 mm from the sphere's centre
    depth = 2e-3 - (0.5 - np.sqrt(0.15)) * 0.0125
    with pytest.raises(ValueError, match=rf"element 0 penetrates obstacle 1 \(Sphere\) by {depth:.4g} m"):
        c = Contact((HalfSpace((0.0, 0.0, -0.1)), Sphere((0.0, 0.0, 0.0), 1e-3)), R_ROD, 1.0, 1e-5)
        jb.Scene(rod, contact=c).initial_state()
    with pytest.raises(ValueError, match="Contact.radius"):
        Contact((HalfSpace(),), 0.0, 1.0, 1e-5)
    with pytest.raises(ValueError, match="Contact.stiffness"):
        Contact((HalfSpace(),), R_ROD, -1.0, 1e-5)
    with pytest.raises(ValueError, match="Friction.axial"):
        Friction(-0.1, 0.1)
    with pytest.raises(ValueError, match="Friction.transverse"):
        Friction(0.1, -0.1)
    with pytest.raises(ValueError, match=r"radii\[1\] \(radius along the centreline\)"):
        VesselTree([np.zeros((2, 3)) + [[0, 0, 0], [1, 0, 0]], np.array([[1.0, 0, 0], [2, 0, 0]])], [[1.0, 1.0], [1.0, 0.0]])
    with pytest.raises(ValueError, match="contact.radius must be a scalar or one per element"):
        jb.Scene(rod, contact=Contact((HalfSpace(),), jnp.full((3,), R_ROD), 1.0, 1e-5))


def test_no_contact_compiles_the_same_step():
    """A scene without obstacles compiles exactly today's step; with a floor the step is larger."""
    from test_scene_cost import n_eqns

    rod = rod_of(6)
    g = jnp.array([0.0, 0.0, -9.81])
    bare = n_eqns(jb.Scene(rod, gravity=g))
    assert n_eqns(jb.Scene(rod, gravity=g, contact=None)) == bare
    floor = Contact((HalfSpace((0.0, 0.0, -0.01)),), R_ROD, 1.0, 1e-5)
    assert n_eqns(jb.Scene(rod, gravity=g, contact=floor)) > bare


# --------------------------------------------------------------------------- feeding
@pytest.mark.slow
def test_feeding_through_a_tube_insertion_force():
    """A rod lying on the lower wall of a straight horizontal tube is pushed in by its clamped end
    (``Clamped(motion=...)``: a feeder advancing at 1 cm/s after a smooth 10 ms start) and then
    pulled back: once the rod slides steadily, the feeder force (the clamp's reaction,
    :func:`feeder_reaction`) is the wall's axial friction on the whole rod, ±μ_a q L. Kelvin–Voigt
    damping removes the axial waves of the start."""
    N, L, Rw, mu, V, T1 = 6, 0.05, 2e-3, 0.1, 0.01, 0.03
    rod = rod_of(N, L)
    q = float(rod.rhoA[0]) * 9.81
    c = Contact.for_rod(rod, (Tube((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), Rw),), R_ROD, friction=Friction(mu, mu, 1e-4))
    z0 = -(Rw - R_ROD) - float(c.penetration(q))  # resting on the wall

    def feed(t):
        ramp = lambda s: jnp.where(s < 0.01, (s / 0.01) ** 2 * 0.005, s - 0.005)
        x = V * jnp.where(t < T1, ramp(t), ramp(T1) - ramp(t - T1))
        return jnp.array([0.0, 0.0, z0]) + x * jnp.array([1.0, 0.0, 0.0]), jnp.eye(3)

    scene = jb.Scene(rod, left=jb.Clamped(motion=feed), gravity=jnp.array([0.0, 0.0, -9.81]), contact=c,
                     damping=jb.KelvinVoigt.from_ratio(rod, 1e-3))
    x0 = scene.initial_state(phi=rod.rest_phi.at[:, 2].set(z0))
    ts = [0.02, 0.025, 0.05, 0.055, 0.06]
    sol = jb.simulate(scene, jb.GeneralizedAlpha(dt=1e-3), x0, t1=2 * T1, ts=ts)
    F = np.array([float(feeder_reaction(scene, jax.tree.map(lambda a: a[i], sol.states), t)[0][0])
                  for i, t in enumerate(ts)])
    assert np.allclose(F / (mu * q * L), [1, 1, -1, -1, -1], atol=1e-2), F / (mu * q * L)


# --------------------------------------------------------------------------- derivatives
def _central(f, x, h):
    return (f(x + h) - f(x - h)) / (2 * h)


@pytest.mark.slow
def test_contact_equilibrium_gradient():
    """A magnetised cantilever clamped on the axis of a tube sags onto the wall under gravity
    while an upward field lifts its tip: the derivatives of the tip height with respect to the
    wall radius and the field (implicit function theorem through solve_static) agree with
    central differences."""
    N, L = 8, 0.05

    def tip_z(p):
        Rw, bz = p
        rod = jb.Rod.straight(L, N, jb.CircularSection(R_ROD), jb.Material(E=5e6, nu=0.5, rho=2000.0), mu=2e-3)
        c = Contact((Tube(jnp.zeros(3), jnp.array([1.0, 0.0, 0.0]), Rw),), R_ROD, 200.0, 1e-5)
        field = jb.UniformField(jnp.stack([0.0 * bz, 0.0 * bz, bz]))
        scene = jb.Scene(rod, gravity=jnp.array([0.0, 0.0, -9.81]), field=field, contact=c)
        res = jb.solve_static(scene)
        return res.state.phi[-1, 2]

    p0 = jnp.array([2e-3, 2e-3])
    f = jax.jit(tip_z)
    assert f(p0) < -(2e-3 - R_ROD) + 1e-4  # the tip lies on the lower wall
    g = jax.jit(jax.grad(tip_z))(p0)
    fd = [_central(lambda x: f(p0.at[i].set(x)), p0[i], 1e-3 * p0[i]) for i in range(2)]
    assert np.allclose(g, fd, rtol=1e-4), (g, fd)
    assert abs(float(g[0])) > 0.1  # the wall radius moves the tip


@pytest.mark.slow
def test_contact_rollout_gradient():
    """The distance a rod slides down the incline in 4 ms, differentiated through the explicit
    rollout with respect to the axial friction coefficient and the contact stiffness, against
    central differences; the friction derivative also against the analytic −½ g cos α t²."""
    T, dt = 4e-3, 2e-5

    def slide(p):
        mu, k = p
        rod = rod_of(4)
        alpha = ALPHA_SLIDE
        g = 9.81 * jnp.array([np.sin(alpha), 0.0, -np.cos(alpha)])
        c = Contact((HalfSpace(),), R_ROD, k, 1e-5, friction=Friction(mu, 0.6, 1e-4))
        scene = jb.Scene(rod, left=jb.Free(), gravity=g, contact=c)
        pen = c.penetration(rod.rhoA[0] * 9.81 * np.cos(alpha))
        x0 = jb.RodState(rod.rest_phi.at[:, 2].set(R_ROD - pen), rod.rest_R, jnp.zeros((5, 3)), jnp.zeros((5, 3)))
        sol = jb.simulate(scene, jb.ExplicitLGVI(dt=dt, check_stability=False), x0, t1=T)
        return jnp.mean(sol.states.phi[-1, :, 0])

    p0 = jnp.array([MU, 6000.0])
    f = jax.jit(slide)
    g = jax.jit(jax.grad(slide))(p0)
    fd = [_central(lambda x: f(p0.at[i].set(x)), p0[i], 1e-3 * p0[i]) for i in range(2)]
    assert np.allclose(g[0], fd[0], rtol=1e-5), (g, fd)
    assert abs(g[1] - fd[1]) < 1e-4 * abs(g[0]) * MU / 6000.0 + 1e-3 * abs(fd[1]), (g, fd)
    # Coulomb's −½ g cos α T² up to the start, which stays below the stick velocity (where the
    # friction is weaker than μN) for v_s/a ≈ 47 µs of the 4 ms: 3.7 % measured
    assert abs(g[0] + 0.5 * 9.81 * np.cos(ALPHA_SLIDE) * T**2) < 5e-2 * abs(g[0])


# --------------------------------------------------------------------------- fluid
@pytest.mark.slow
def test_terminal_velocity_broadside_and_end_on():
    """A free rod sinking in a viscous fluid (ρ_f = 1260 kg/m³, μ = 1 Pa·s: glycerol) reaches the
    terminal velocity where weight less buoyancy, (ρ − ρ_f) A g per length, balances the drag:
    broadside w/c_n, end-on w/c_t, with the slender-body coefficients (ratio c_n/c_t = 1.547
    here); velocities from displacements after more than 10 relaxation times ρA/c."""
    from jaxbeam.environment.fluid import Fluid, slender_body_coefficients

    rho_f, mu_f, T, dt = 1260.0, 1.0, 0.04, 2e-5
    g = jnp.array([0.0, 0.0, -9.81])
    out = {}
    for name, direction in (("broadside", (1.0, 0.0, 0.0)), ("end-on", (0.0, 0.0, 1.0))):
        rod = jb.Rod.straight(0.05, 4, jb.CircularSection(R_ROD), jb.Material(E=5e6, nu=0.5, rho=2000.0),
                              direction=direction)
        scene = jb.Scene(rod, left=jb.Free(), gravity=g, fluid=Fluid(R_ROD, rho_f, mu_f))
        sol = jb.simulate(scene, jb.ExplicitLGVI(dt=dt), t1=T, ts=[T - 0.004, T])
        z = np.asarray(sol.states.phi[:, :, 2].mean(1))
        out[name] = -(z[1] - z[0]) / 0.004
    ct, cn = (float(c) for c in slender_body_coefficients(mu_f, 0.05, R_ROD))
    w = (2000.0 - rho_f) * np.pi * R_ROD**2 * 9.81
    assert abs(out["broadside"] - w / cn) < 1e-4 * w / cn
    assert abs(out["end-on"] - w / ct) < 1e-4 * w / ct
    assert np.isclose(cn / ct, 1.5467, atol=1e-4)


# --------------------------------------------------------------------------- scene files
SCENE_TOML = """
[rod]
length = 0.05
n_elements = 4
section = { kind = "circular", radius = 0.001 }
material = { E = 5e6, nu = 0.5, rho = 2000.0 }

[contact]
radius = 0.001
tolerance = 2e-5

[contact.friction]
axial = 0.04
transverse = 0.1

[[contact.obstacles]]
kind = "half_space"
point = [0.0, 0.0, -0.01]
normal = [0.0, 0.0, 1.0]

[[contact.obstacles]]
kind = "vessel_tree"
vessels = [{ name = "parent", centreline = [[0.0, 0.0, 0.0], [0.04, 0.0, 0.0]], radius = [0.003, 0.003] },
           { centreline = [[0.04, 0.0, 0.0], [0.07, 0.02, 0.0]], radius = [0.0025, 0.002] }]

[fluid]
radius = 0.001

[integrator]
kind = "generalized_alpha"
dt = 1e-3

[output]
t_end = 0.01
"""


def test_scene_file_contact_and_fluid():
    """Obstacles, friction and fluid from a scene file (blood defaults filled in), the file
    written back and read again unchanged, and unknown keys and bad values refused by name."""
    from jaxbeam.environment.fluid import Fluid
    from jaxbeam.io.scenefile import SceneFileError, dumps_scene, loads_scene

    spec = loads_scene(SCENE_TOML)
    scene, _, _ = spec.build()
    assert isinstance(scene.contact.obstacles[1], VesselTree) and isinstance(scene.fluid, Fluid)
    assert float(scene.contact.friction.transverse) == 0.1 and float(scene.fluid.density) == 1060.0
    assert np.isclose(float(scene.contact.width), 1e-5)  # tolerance/2 (Contact.for_rod)
    assert loads_scene(dumps_scene(spec)) == spec
    bad = (SCENE_TOML.replace("axial = 0.04", "axial = -0.04\nspeed = 3")
           .replace("radius = [0.0025, 0.002]", "radius = [0.0025, 0.0]")
           .replace('kind = "half_space"', 'kind = "half_space"\nheight = 1'))
    with pytest.raises(SceneFileError) as e:
        loads_scene(bad)
    msg = str(e.value)
    for key in ("contact.friction.speed", "contact.friction.axial", "contact.obstacles[0].height",
                "contact.obstacles[1].vessels[1].radius"):
        assert key in msg


@pytest.mark.slow
def test_a_contact_failure_names_contact_and_the_remedy():
    """A generalized-α step that cannot converge on a scene with wall contact says the contact may
    be too stiff for the step and names the remedies (ρ∞ = 0, ramped loads, a softer penalty)."""
    rod = rod_of(6, 0.1, origin=(0.0, 0.0, 0.2 * R_ROD))  # starts 80 % of its radius into the floor
    c = Contact((HalfSpace(),), R_ROD, 1e9, 1e-6, max_initial_penetration=1.0)
    scene = jb.Scene(rod, gravity=jnp.array([0.0, 0.0, -9.81]), contact=c)
    with pytest.raises(jb.SimulationError, match=r"wall contact \(stiffness 1e\+09 N/m²\).*rho_inf=0\.0.*tolerance"):
        jb.simulate(scene, jb.GeneralizedAlpha(dt=1e-2, max_iter=2), t1=2e-2)
