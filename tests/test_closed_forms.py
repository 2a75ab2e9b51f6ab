"""Closed-form derivatives against automatic differentiation of what they are derived from: the
strain map's linearisation and transpose, the forces (gradients of the energies and of the
dissipation pseudo-potentials) and the Jacobian of the explicit integrator's Cayley equation."""

from functools import partial

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import DESIGN_P0, design_scene

from jaxbeam import CircularSection, Material, Rod
from jaxbeam.geometry.lie import exp_so3, log_so3
from jaxbeam.geometry.strain_map import strain_geometry, strain_pullback, strain_pullback_tangent, strain_pushforward
from jaxbeam.integrators.explicit import _cayley_jacobian, _cayley_residual
from jaxbeam.model.dissipation import dissipative_forces, kv_force
from jaxbeam.model.energy import (
    _bending_stress,
    _elastic_stress,
    applied_forces,
    elastic_energy,
    elastic_forces,
    load_forces,
    potential_energy,
    pullback_forces,
)
from jaxbeam.model.rod import element_strains

_vexp = jax.vmap(exp_so3)


def _perturbed_grad(fn, phi, R):
    """Automatic gradient of ``fn(φ, R)`` w.r.t. ``φ`` and right rotation increments at zero."""
    return jax.grad(lambda p, th: fn(p, R @ _vexp(th)), argnums=(0, 1))(phi, jnp.zeros_like(phi))


@partial(jax.jit, static_argnums=1)
def _config(key, n, scale):
    """A bent, twisted, stretched configuration: nodal rotations whose neighbours differ by up to
    ``scale`` rad (0: all equal — the straight rod, where every series branch is taken)."""
    k1, k2 = jax.random.split(key)
    steps = jax.random.normal(k1, (n + 1, 3)) * scale / np.sqrt(3)
    R = jax.lax.scan(lambda r, s: (lambda q: (q, q))(r @ exp_so3(s)), jnp.eye(3), steps[1:])[1]
    R = jnp.concatenate([jnp.eye(3)[None], R])
    phi = jnp.cumsum(0.01 * (jnp.array([1.0, 0.0, 0.0]) + 0.2 * jax.random.normal(k2, (n + 1, 3))), 0)
    return phi, R


@jax.jit
def _strain_derivatives(phi, R, h, dphi, dth, nu, mu):
    fn = lambda p, t: element_strains(p, R @ _vexp(t), h)
    (e, kap), (de, dk) = jax.jvp(fn, (phi, jnp.zeros_like(phi)), (dphi, dth))
    gp, gt = jax.vjp(fn, phi, jnp.zeros_like(phi))[1]((nu, mu))
    g = strain_geometry(phi, R, h)
    return (e, kap, de, dk, gp, gt), (g, strain_pushforward(g, dphi, dth) + strain_pullback(g, nu, mu))


# element rotations: none, tiny (series branch), moderate, and close to a half turn (0.95π)
SCALES = [0.0, 1e-9, 0.7, 0.95 * np.pi]


@pytest.mark.slow
@pytest.mark.parametrize("scale", SCALES)
def test_pushforward_and_pullback_equal_automatic_derivatives(scale):
    n = 6
    phi, R = _config(jax.random.PRNGKey(1), n, scale)
    if scale == SCALES[-1]:  # set the half-turn element explicitly
        R = R.at[3].set(R[2] @ exp_so3(jnp.array([0.0, 0.95 * np.pi, 0.0])))
        R = R.at[4:].set(R[3] @ R[2].T @ R[4:])
    th = jax.vmap(log_so3)(jnp.einsum("nji,njk->nik", R[:-1], R[1:]))
    assert float(jnp.max(jnp.linalg.norm(th, axis=-1))) <= np.pi
    h = jnp.linspace(0.008, 0.012, n)
    k = jax.random.split(jax.random.PRNGKey(2), 4)
    dphi, dth = jax.random.normal(k[0], (n + 1, 3)), jax.random.normal(k[1], (n + 1, 3))
    nu, mu = jax.random.normal(k[2], (n, 3)), jax.random.normal(k[3], (n, 3))
    (e, kap, de, dk, gp, gt), (g, closed) = _strain_derivatives(phi, R, h, dphi, dth, nu, mu)
    np.testing.assert_allclose(g.eps, e, atol=1e-13)
    np.testing.assert_allclose(g.kappa, kap, atol=1e-10)
    for a, b in zip(closed, (de, dk, gp, gt)):
        np.testing.assert_allclose(a, b, atol=1e-10 * float(jnp.max(jnp.abs(b))))


@eqx.filter_jit
def _force_pairs(scene, phi, R, phi_p, R_p, t, dt, v, om):
    """(closed form, autodiff reference) pairs of every force and strain-rate term."""
    pairs = []
    f, tau = applied_forces(scene, phi, R, t)
    gp, gt = _perturbed_grad(lambda p, r: potential_energy(scene, p, r, t), phi, R)
    fl, tl = load_forces(scene, phi, R, t)  # loads are not potential forces: add them to the reference
    pairs += [(f, fl - gp), (tau, tl - gt)]

    rod = scene.rod
    w = rod.node_weights()
    eps_p, kap_p = element_strains(phi_p, R_p, rod.h)
    F, G = scene.damping.F, scene.damping.G
    c, cr = scene.drag.c * w, scene.drag.c_rot * w

    def pseudo(p, r):
        eps, kap = element_strains(p, r, rod.h)
        de, dk = eps - eps_p, kap - kap_p
        D = jnp.sum(rod.h * (jnp.sum(F * de * de, -1) + jnp.sum(G * dk * dk, -1)))
        dth = jax.vmap(log_so3)(jnp.einsum("nji,njk->nik", R_p, r))
        D = D + jnp.sum(c * jnp.sum((p - phi_p) ** 2, -1)) + jnp.sum(cr * jnp.sum(dth * dth, -1))
        return 0.5 * D / dt

    gp, gt = _perturbed_grad(pseudo, phi, R)
    fd, taud = dissipative_forces(scene, phi, R, phi_p, R_p, dt)
    pairs += [(fd, -gp), (taud, -gt)]

    # the implicit integrators' Kelvin–Voigt force of the exact strain rates
    g = strain_geometry(phi, R, rod.h)
    de, dk = strain_pushforward(g, v, om)
    fn = lambda p, th: element_strains(p, R @ _vexp(th), rod.h)
    _, (de2, dk2) = jax.jvp(fn, (phi, jnp.zeros_like(phi)), (v, om))
    fk, tk = kv_force(scene, g, de, dk)
    gp, gt = jax.vjp(fn, phi, jnp.zeros_like(phi))[1]((rod.h[:, None] * F * de, rod.h[:, None] * G * dk))
    return pairs + [(de, de2), (dk, dk2), (fk, -gp), (tk, -gt)]


@pytest.mark.slow
def test_closed_form_forces_equal_energy_gradients():
    """Every force term (elastic with rest curvature, gravity, the field and field-gradient terms
    of a moving dipole plus uniform fields, Kelvin–Voigt damping and drag) against the automatic
    gradient of its energy or pseudo-potential, and the strain rates against the strains' jvp."""
    t1 = 0.01
    scene = design_scene(DESIGN_P0, t1)
    n = scene.rod.n_elements
    phi, R = _config(jax.random.PRNGKey(3), n, 0.4)
    phi_p, R_p = _config(jax.random.PRNGKey(4), n, 0.35)
    phi_p = phi + 1e-3 * (phi_p - phi)
    R_p = R @ _vexp(1e-2 * jax.vmap(log_so3)(jnp.einsum("nji,njk->nik", R, R_p)))
    v, om = 1e-2 * jax.random.normal(jax.random.PRNGKey(5), (2, n + 1, 3))
    pairs = _force_pairs(scene, phi, R, phi_p, R_p, jnp.asarray(0.4 * t1), jnp.asarray(1e-3), v, om)
    for closed, ref in pairs:
        assert float(jnp.max(jnp.abs(ref))) > 0
        np.testing.assert_allclose(closed, ref, atol=1e-12 * float(jnp.max(jnp.abs(ref))))


def test_cayley_jacobian_equals_automatic_jacobian():
    a, J = jnp.array([0.1, 0.2, -0.3]), jnp.array([2.0, 1.0, 1.5])
    for f in (jnp.zeros(3), jnp.array([1e-9, 0.0, 2e-9]), jnp.array([0.3, -0.2, 0.5]), jnp.array([4.0, 1.0, -3.0])):
        np.testing.assert_allclose(_cayley_jacobian(f, (a, J)), jax.jacfwd(_cayley_residual)(f, (a, J)), atol=1e-14)


def _bent_config(n, scale):
    phi, R = _config(jax.random.PRNGKey(1), n, scale)
    if scale == SCALES[-1]:  # one element close to a half turn
        R = R.at[3].set(R[2] @ exp_so3(jnp.array([0.0, 0.95 * np.pi, 0.0])))
        R = R.at[4:].set(R[3] @ R[2].T @ R[4:])
    return phi, R


def _design_rod(n):
    k = jax.random.split(jax.random.PRNGKey(7), 4)
    rod = Rod.straight(0.06, n, CircularSection(5e-4), Material(E=3e6, nu=0.5, rho=1e3))
    return rod.with_(C=rod.C * (1 + 0.3 * jax.random.uniform(k[0], (n, 3))),
                     K=rod.K * (1 + 0.3 * jax.random.uniform(k[1], (n, 3))),
                     eps0=rod.eps0 + 0.05 * jax.random.normal(k[2], (n, 3)),
                     kappa0=rod.kappa0 + 3.0 * jax.random.normal(k[3], (n, 3)))


@pytest.mark.slow
@pytest.mark.parametrize("stretch", [True, False])
@pytest.mark.parametrize("scale", SCALES)
def test_tangent_stiffness_equals_energy_second_derivative(scale, stretch):
    """The closed-form tangent stiffness (the forces' jvp) and its transpose by formula (their vjp)
    against the energy's automatic second derivative along right rotation increments, from the
    straight rod (series branches) to an element turned by 0.95π, with and without stretch."""
    n = 6
    phi, R = _bent_config(n, scale)
    rod = _design_rod(n).with_(h=jnp.linspace(0.008, 0.012, n))
    k = jax.random.split(jax.random.PRNGKey(2), 4)
    dphi, dth = jax.random.normal(k[0], (n + 1, 3)), jax.random.normal(k[1], (n + 1, 3))
    cp, ct = jax.random.normal(k[2], (n + 1, 3)), jax.random.normal(k[3], (n + 1, 3))
    forces = lambda p, th: elastic_forces(rod, p, R @ _vexp(th), stretch)
    # minus the right-trivialised gradient at (p, R exp(th)): the increment is taken at zero there
    minus_grad = lambda p, th: jax.tree.map(jnp.negative, _perturbed_grad(
        lambda p_, r: elastic_energy(rod, p_, r, stretch), p, R @ _vexp(th)))
    z = jnp.zeros_like(phi)
    got = jax.jit(lambda: jax.jvp(forces, (phi, z), (dphi, dth))[1])()
    ref = jax.jit(lambda: jax.jvp(minus_grad, (phi, z), (dphi, dth))[1])()
    got_t = jax.jit(lambda: jax.vjp(forces, phi, z)[1]((cp, ct)))()
    ref_t = jax.jit(lambda: jax.vjp(minus_grad, phi, z)[1]((cp, ct)))()
    for a, b in zip(got + got_t, ref + ref_t):
        scale_b = float(jnp.max(jnp.abs(b)))
        assert scale_b > 0 or not stretch
        np.testing.assert_allclose(a, b, atol=1e-11 * max(scale_b, float(jnp.max(jnp.abs(jnp.stack(ref))))))


@pytest.mark.slow
def test_strain_pullback_tangent_with_nonlinear_stress():
    """``strain_pullback_tangent`` with a stress that is not linear in the strains (so the stress
    increment is not the stress formula itself) against automatic differentiation."""
    n = 5
    phi, R = _bent_config(n, 0.7)
    h = jnp.linspace(0.008, 0.012, n)
    stress = lambda e, k: (h[:, None] * jnp.sinh(e), h[:, None] * (k + 0.1 * k ** 3))

    def pulled(p, th):
        g = strain_geometry(p, R @ _vexp(th), h)
        return strain_pullback(g, *stress(g.eps, g.kappa))

    k = jax.random.split(jax.random.PRNGKey(4), 2)
    dphi, dth = jax.random.normal(k[0], (n + 1, 3)), jax.random.normal(k[1], (n + 1, 3))
    ref = jax.jvp(pulled, (phi, jnp.zeros_like(phi)), (dphi, dth))[1]
    g = strain_geometry(phi, R, h)
    inc = lambda de, dk: jax.jvp(stress, (g.eps, g.kappa), (de, dk))[1]
    got = strain_pullback_tangent(g, *stress(g.eps, g.kappa), dphi, dth, inc)
    for a, b in zip(got, ref):
        np.testing.assert_allclose(a, b, atol=1e-12 * float(jnp.max(jnp.abs(b))))


@pytest.mark.slow
def test_tangent_stiffness_design_derivatives_and_second_order():
    """Derivatives of the forces along the design variables (C, K, rest strains, h) in forward and
    reverse mode, second derivatives in both nestings (reverse over forward and forward over
    reverse), and vmap of grad, all against the same computations on the formula without the
    custom rule."""
    n = 5
    phi, R = _bent_config(n, 0.7)
    rod = _design_rod(n)
    for stress in (_elastic_stress, _bending_stress):
        custom = lambda p, th, h, prm: pullback_forces(stress, p, R @ _vexp(th), h, prm)
        reference = lambda p, th, h, prm: pullback_forces.fun(stress, p, R @ _vexp(th), h, prm)
        args = (phi, jnp.zeros_like(phi), rod.h, (rod.C, rod.K, rod.eps0, rod.kappa0))
        leaves, tdef = jax.tree.flatten(args)
        keys = jax.random.split(jax.random.PRNGKey(9), len(leaves))
        tans = jax.tree.unflatten(tdef, [jax.random.normal(k_, x.shape) * jnp.abs(x).mean() for k_, x in zip(keys, leaves)])
        scalar = lambda f: lambda *a: jnp.sum(jnp.sin(1e3 * f(*a)[0])) + jnp.sum(jnp.cos(1e3 * f(*a)[1]))
        grad = lambda f: jax.grad(scalar(f), argnums=(0, 1, 2, 3))
        checks = [
            (lambda f: jax.jvp(f, args, tans)[1]),
            (lambda f: grad(f)(*args)),
            # Hessian-vector products: forward over reverse, and reverse over forward
            (lambda f: jax.jvp(grad(f), args, tans)[1]),
            (lambda f: jax.grad(lambda *a: jax.jvp(scalar(f), a, tans)[1], argnums=(0, 1, 2, 3))(*args)),
            (lambda f: jax.vmap(jax.grad(scalar(f), argnums=(0, 3)), in_axes=(0, None, None, None))(
                jnp.stack([phi, 1.001 * phi]), *args[1:])),
        ]
        if stress is _bending_stress:  # second order once is enough (it costs 10 s a nesting to compile)
            checks = checks[:2] + checks[4:]
        for check in checks:
            a, b = jax.jit(lambda: check(custom))(), jax.jit(lambda: check(reference))()
            for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
                np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-10 * float(jnp.max(jnp.abs(y))) + 1e-300)
