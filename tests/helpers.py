"""Shared test helpers: small scenes and configurations."""

import copy
import zlib

import jax
import jax.numpy as jnp
import numpy as np

import jaxbeam as jb
from jaxbeam.geometry import lie


def soft_rod(n=10, length=0.05, radius=1e-3, E=5e6, nu=0.5, rho=2000.0, mu=0.0, dtype=None):
    return jb.Rod.straight(length, n, jb.CircularSection(radius), jb.Material(E=E, nu=nu, rho=rho), mu=mu, dtype=dtype)


def helix(n, radius=0.02, pitch=0.01, turns=1.0):
    """Nodes and Frenet-like frames (tangent first) of a helix, plus exact strains."""
    c = pitch / (2 * np.pi)
    L = turns * 2 * np.pi * np.sqrt(radius**2 + c**2)
    s = np.linspace(0, L, n + 1)
    a = np.sqrt(radius**2 + c**2)
    u = s / a
    phi = np.stack([radius * np.cos(u), radius * np.sin(u), c * u], -1)
    t = np.stack([-radius * np.sin(u), radius * np.cos(u), c * np.ones_like(u)], -1) / a
    nrm = np.stack([-np.cos(u), -np.sin(u), 0 * u], -1)
    b = np.cross(t, nrm)
    R = np.stack([t, nrm, b], -1)
    kappa_exact = np.array([c / a**2, 0.0, radius / a**2])  # (twist = torsion, bend about binormal)
    return phi, R, kappa_exact


def random_config(rod, key, scale=0.05):
    k1, k2 = jax.random.split(key)
    phi = rod.rest_phi + scale * rod.length * jax.random.normal(k1, rod.rest_phi.shape)
    dth = 0.5 * jax.random.normal(k2, rod.rest_phi.shape)
    R = rod.rest_R @ jax.vmap(lie.exp_so3)(dth)
    return phi, R


def rk4(rhs, y, h, steps, each=None):
    """``steps`` classical Runge–Kutta steps of ``y' = rhs(y)`` (numpy; for reference solutions
    independent of jaxbeam); ``each(y)`` is called after every step."""
    for _ in range(steps):
        k1 = rhs(y)
        k2 = rhs(y + h / 2 * k1)
        k3 = rhs(y + h / 2 * k2)
        k4 = rhs(y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if each is not None:
            each(y)
    return y


# ---------------------------------------------------------------------------------------------
# One scene carrying every family of design parameters (gradient tests of every integrator)
# ---------------------------------------------------------------------------------------------

DESIGN_N = 6
DESIGN_MU = 1e5 * np.pi * 1e-6
_X = jnp.linspace(0, 1, DESIGN_N)
DESIGN_P0 = {
    "field_linear": jnp.array([[0.0, 0.0, 0.01], [0.005, 0.0, 0.02], [0.0, 0.01, 0.015], [-0.01, 0.0, 0.02]]),
    "field_spline": jnp.array([[0.0, 0.002, 0.0], [0.004, 0.0, 0.003], [0.0, -0.003, 0.002], [0.001, 0.0, 0.0]]),
    "dipole_position": jnp.array([[0.03, 0.0, 0.03], [0.05, 0.002, 0.03]]),
    "dipole_moment": jnp.array([0.0, 0.1, 0.8]),
    "magnetisation": 1.0 + 0.3 * _X,
    "EI": 1.0 + 0.5 * _X,
    "GJ": 1.0 - 0.3 * _X,
    "EA": 1.0 + 0.2 * _X**2,
    "kappa0": 5.0 * jnp.sin(3 * _X),
    "damping": jnp.array([0.05, 1.0, 1e-6]),
}
DESIGN_V0 = 0.01 * jnp.ones((DESIGN_N + 1, 3)) * jnp.array([0.1, 0.5, 1.0])
_W = jnp.array([0.3, -0.7, 1.1])


def design_scene(p, t1):
    """Soft magnetic rod (N = 6) whose field (piecewise linear + spline + a moving dipole source,
    control times over [0, t1]), magnetisation, EI/GJ/EA and rest-curvature profiles and damping
    (drag, rotational drag, Kelvin–Voigt ratio) are set by ``p`` (keys of ``DESIGN_P0``)."""
    X, MU = _X, DESIGN_MU
    rod = soft_rod(DESIGN_N, mu=MU)
    rod = rod.with_(
        mu=jnp.stack([p["magnetisation"] * MU, 0.2 * p["magnetisation"] * MU, 0 * X], -1),
        K=jnp.stack([p["GJ"] * rod.K[0, 0], p["EI"] * rod.K[0, 1], p["EI"] * rod.K[0, 2]], -1),
        C=rod.C.at[:, 0].set(p["EA"] * rod.C[0, 0]),
        kappa0=jnp.stack([0 * X, p["kappa0"], 0.3 * p["kappa0"]], -1),
    )
    ts = jnp.linspace(0.0, t1, 4)
    field = jb.SumField(
        jb.PiecewiseLinearField(ts, p["field_linear"]),
        jb.SplineField(ts, p["field_spline"]),
        jb.DipoleSource(position=p["dipole_position"], moment=p["dipole_moment"], times=jnp.array([0.0, t1])),
    )
    c, c_rot, alpha = p["damping"]
    return jb.Scene(
        rod, gravity=jnp.array([0.0, 0.0, -9.81]), field=field,
        loads=(jb.EndMoment(jnp.array([1e-5, 0.0, 0.0]), follower=True),),
        drag=jb.Drag(c=c, c_rot=c_rot * 1e-6), damping=jb.KelvinVoigt.from_ratio(rod, alpha),
    )


def design_loss(p, v0, integ, t1, checkpoint=None):
    """Scalar of a rollout from rest shape with initial velocity ``v0`` (node 0 clamped): tip
    position, a rotation entry and the tip's angular velocity, at t1."""
    scene = design_scene(p, t1)
    x0 = scene.initial_state()
    x0 = jb.RodState(x0.phi, x0.R, x0.v.at[1:].set(v0[1:]), x0.omega)
    sol = jb.simulate(scene, integ, x0, t1=t1, ts=[t1 / 3, t1],
                      checkpoint=jb.checkpointing.NoCheckpoint() if checkpoint is None else checkpoint)
    twist = sol.states.R[-1, -1, 1, 2]
    return jnp.sum(sol.tip[-1] * _W) / 0.05 + twist + 10 * jnp.sum(sol.states.omega[-1, -1] ** 2) * 2e-5


#: LLVM optimisation for programs a test runs many times (``tests/conftest.py`` compiles the rest
#: at -O0, which is faster for programs run once or twice)
OPTIMISED = {"xla_backend_optimization_level": 2}


def forward_and_reverse(loss):
    """One compiled program for ``loss(p, v)``: ``(value, jvp along (dp, dv), gradient)``. Forward
    mode is the linearisation's tangent, reverse mode its transpose (what ``jax.grad`` computes),
    so both modes are checked from one compilation (a rollout's derivatives are expensive to
    compile). The tests call it about 50 times (a derivative and four difference-quotient values
    per family), so it is compiled with LLVM's optimisations: the implicit rollouts' programs then
    run several times faster a call, for a little more compile time."""

    def both(p, v, dp, dv):
        y, lin = jax.linearize(loss, p, v)
        return y, lin(dp, dv), jax.linear_transpose(lin, p, v)(jnp.ones_like(y))

    return jax.jit(both, compiler_options=OPTIMISED)


def fd_directional(f, p0, v0, dp, dv, rel_step=2e-3):
    """Fourth-order central difference of ``f(p, v)`` along ``(dp, dv)`` (Richardson of two
    central quotients). The step: the implicit rollouts' losses carry ~1e-11 of solver round-off,
    which a quotient amplifies by 1/step; at 2e-3 that is ~1e-7 relative and the fourth-order
    truncation error is smaller still."""
    c = lambda e: (f(jax.tree.map(lambda a, b: a + e * b, p0, dp), v0 + e * dv)
                   - f(jax.tree.map(lambda a, b: a - e * b, p0, dp), v0 - e * dv)) / (2 * e)
    return float((4 * c(rel_step / 2) - c(rel_step)) / 3)


def design_direction(family, key):
    """A random direction in one parameter family (steps relative to each parameter's magnitude;
    a tenth of the family's largest where it is zero), or in the initial velocity."""
    if family == "initial_velocity":
        return jax.tree.map(jnp.zeros_like, DESIGN_P0), jax.random.normal(key, DESIGN_V0.shape) * 0.01
    scale = lambda p: jnp.where(p != 0, jnp.abs(p), 0.1 * jnp.max(jnp.abs(p)))
    d = {k: (jax.random.normal(key, v.shape) * scale(v) if k == family else jnp.zeros_like(v))
         for k, v in DESIGN_P0.items()}
    return d, jnp.zeros_like(DESIGN_V0)


def check_design_derivatives(both, family, seed):
    """Reverse (gradient · direction) and forward (jvp) derivative of a :func:`forward_and_reverse`
    program along a random direction in one design family (:func:`design_direction`, key from
    ``seed``) against a fourth-order central difference of its value: relative error ≤ 1e-6."""
    dp, dv = design_direction(family, jax.random.PRNGKey(zlib.crc32(seed.encode())))
    _, fwd, (gp, gv) = both(DESIGN_P0, DESIGN_V0, dp, dv)
    rev = float(sum(jnp.vdot(gp[k], dp[k]) for k in DESIGN_P0) + jnp.vdot(gv, dv))
    fd = fd_directional(lambda p, v: both(p, v, dp, dv)[0], DESIGN_P0, DESIGN_V0, dp, dv)
    assert abs(fd) > 1e-8, (seed, fd)
    assert abs(rev - fd) <= 1e-6 * abs(fd), (seed, rev, fd)
    assert abs(float(fwd) - fd) <= 1e-6 * abs(fd), (seed, float(fwd), fd)


# ---------------------------------------------------------------------------------------------
# Statics: the unit rod (EI = ℓ = 1), scenes of every load kind, the three layouts
# ---------------------------------------------------------------------------------------------

UNIT_RADIUS = 0.01


def unit_rod(n, mu=0.0, length=1.0):
    """Straight rod along +x of ``n`` elements, round section of radius 0.01 and E = 1/I, so that
    EI = 1 (EA = 4·10⁴: nearly inextensible, but not constrained), ν = 0.3, ρ = 1000."""
    I = np.pi * UNIT_RADIUS**4 / 4
    return jb.Rod.straight(length, n, jb.CircularSection(UNIT_RADIUS), jb.Material(E=1.0 / I, nu=0.3, rho=1000.0),
                           mu=mu)


def loads_scene(rod, F=(0, 0, 0), F_follower=(0, 0, 0), M=(0, 0, 0), g=(0, 0, 0), B=(0, 0, 0)):
    """Clamped–free rod with every kind of load (zeros where unused): gravity, a uniform field, a
    dead and a follower end force and a dead end moment. One scene structure per rod size, so
    every solve of it compiles once."""
    v = lambda x: jnp.asarray(x, rod.dtype)
    return jb.Scene(rod, gravity=v(g), field=jb.UniformField(v(B)),
                    loads=(jb.EndForce(v(F)), jb.EndForce(v(F_follower), follower=True), jb.EndMoment(v(M))))


def field_scene(rod, B, g=(0, 0, 0)):
    """Clamped–free rod in a uniform field (conservative: the stability index is the inertia)."""
    return jb.Scene(rod, gravity=jnp.asarray(g, rod.dtype), field=jb.UniformField(jnp.asarray(B, rod.dtype)))


#: the static layouts of :mod:`jaxbeam.statics`: the 3D Cosserat rod, the Kirchhoff (inextensible)
#: rod of a scene with ``constraint=Inextensible()``, the planar reduced model (``model="planar"``)
LAYOUTS = ("cosserat", "kirchhoff", "planar")


def layout_scene(layout, rod, F=(0, 0, 0), F_follower=(0, 0, 0), B=(0, 0, 0)):
    """Clamped–free rod in a uniform field with a dead and a follower end force (one structure
    per layout and rod size); the Kirchhoff layout carries the constraint. Loads in the x–z plane
    keep the scene planar."""
    v = lambda x: jnp.asarray(x, rod.dtype)
    return jb.Scene(rod, field=jb.UniformField(v(B)), loads=(jb.EndForce(v(F)), jb.EndForce(v(F_follower), follower=True)),
                    constraint=jb.Inextensible() if layout == "kirchhoff" else None)


def solve_layout(layout, scene, **kw):
    """``solve_static`` of ``scene`` (from :func:`layout_scene`) with the layout's model."""
    return jb.solve_static(scene, **({"model": "planar"} if layout == "planar" else {}), **kw)


def convergence_order(e1, e2):
    """Observed order of two errors at meshes h and h/2."""
    return float(np.log2(e1 / e2))


def central_differences(f, x0, h):
    """Jacobian of ``f`` (array → array) at the 1-D array ``x0`` by second-order central
    differences with steps ``h`` (scalar or one per component): shape ``f(x0).shape + (n,)``."""
    x0 = np.asarray(x0, float)
    h = np.broadcast_to(np.asarray(h, float), x0.shape)
    cols = []
    for k in range(x0.size):
        e = np.zeros_like(x0)
        e[k] = h[k]
        cols.append((np.asarray(f(jnp.asarray(x0 + e))) - np.asarray(f(jnp.asarray(x0 - e)))) / (2 * h[k]))
    return np.stack(cols, -1)


#: a value for :func:`mutate` that deletes the key
DELETE = object()


def mutate(d, path, value):
    """A deep copy of the nested dict/list ``d`` with the dotted ``path`` set to ``value`` (list
    items by index; :data:`DELETE` removes the key): the bad-input cases of the scene-file tests."""
    d = copy.deepcopy(d)
    *head, last = path.split(".")
    node = d
    for k in head:
        node = node[int(k)] if isinstance(node, list) else node.setdefault(k, {})
    if value is DELETE:
        del node[last]
    else:
        node[last] = value
    return d
