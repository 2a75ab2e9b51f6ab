"""Shared test helpers: small scenes and configurations."""

import jax
import jax.numpy as jnp
import numpy as np

import jaxbeam as jb
from jaxbeam import lie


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
