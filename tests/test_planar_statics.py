"""Statics of the planar reduced model (``model="planar"``): 3 unknowns per node, the same
equilibria as the 3D solve, and the scenes it refuses. One scene structure (P2: clamped–free rod,
gravity and a uniform field, N = 16) serves every test, so the planar and the 3D solve compile once
each. (Buckling, the stable branch and IFT derivatives, checked for every layout:
``test_statics_layouts.py``.)"""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb

N = 16


def _scene(gravity=(0.0, 0.0, -9.81), field=(0.0, 0.0, 0.02)):
    base, _ = jb.case_scene("P2", N)
    dtype = base.rod.dtype
    return dataclasses.replace(base, gravity=jnp.asarray(gravity, dtype), field=jb.UniformField(jnp.asarray(field, dtype)))


def _curled_scene():
    """P2's rod pre-curved into three quarters of a circle in the x–z plane (rest angles about y
    run from 0 to −3π/2, past ±π), under P2's gravity and field."""
    c = jb.load_case("P2")
    L, r = c["length_m"], c["radius_m"]
    nodes = jb.arc_centreline(L / (1.5 * np.pi), 1.5 * np.pi, N, normal=(0.0, 0.0, 1.0))
    rod = jb.Rod.from_centreline(nodes, jb.CircularSection(r), jb.Material(E=c["youngs_modulus_Pa"], nu=c["poisson_ratio"],
                                 rho=c["density_kg_m3"]), mu=c["magnetisation_A_m"] * np.pi * r**2)
    return dataclasses.replace(_scene(), rod=rod)


def _assert_same_equilibrium(r2, r3, scene):
    assert bool(r2.converged) and bool(r3.converged)
    rest = scene.rod.rest_phi
    scale = float(jnp.max(jnp.abs(r3.state.phi - rest)))
    assert scale > 0.05 * float(scene.rod.length)  # a large deflection from the rest state
    np.testing.assert_allclose(r2.state.phi, r3.state.phi, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(r2.state.R, r3.state.R, rtol=0, atol=1e-9)
    for a, b in ((r2.n, r3.n), (r2.m, r3.m)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * float(jnp.max(jnp.abs(b))))
    # the planar solve stays in the plane exactly
    assert float(jnp.max(jnp.abs(r2.state.phi[:, 1]))) == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("load", ["gravity", "field", "curled"])
def test_planar_equilibrium_equals_3d(load):
    # a cantilever sagging under gravity alone; P2: the magnetic cantilever under a uniform field
    # along +z (magnetoelastic number 4: the tip section turns by about 60°) plus gravity; and a
    # rod curled through 270° at rest (the planar angles are unwrapped along the rod)
    scene = {"gravity": lambda: _scene(field=(0.0, 0.0, 0.0)), "field": _scene, "curled": _curled_scene}[load]()
    r3 = jb.solve_static(scene)
    r2 = jb.solve_static(scene, model="planar")
    _assert_same_equilibrium(r2, r3, scene)
    if load == "field":
        rod = scene.rod  # P2's magnetoelastic number m B ℓ²/EI is 4
        assert abs(float(rod.mu[0, 0]) * 0.02 * float(rod.length) ** 2 / float(rod.K[0, 1]) - 4.0) < 4e-3
        tangent = r2.state.R[-1, :, 0]
        assert float(tangent[2]) > 0.8  # the tip section has turned by more than 50° towards the field
    # in-plane stability only: positive, and not below the 3D value (which also has the
    # out-of-plane and torsional modes)
    assert float(r2.stability) > 0
    assert float(r2.stability) >= float(r3.stability) - 1e-9


def test_bad_model_and_non_planar_scenes():
    scene = _scene()
    with pytest.raises(ValueError, match="model"):
        jb.solve_static(scene, model="foo")
    with pytest.raises(ValueError, match="model"):
        jb.static_sweep(scene, load_factors=[0.5, 1.0], model="2d")
    with pytest.raises(ValueError, match="model"):
        jb.arclength_path(scene, model=None)
    with pytest.raises(ValueError, match="gravity"):
        jb.solve_static(_scene(gravity=(0.0, 1.0, -9.81)), model="planar")
    with pytest.raises(ValueError, match="field.b"):
        jb.arclength_path(_scene(field=(0.0, 0.01, 0.02)), model="planar")
    with pytest.raises(ValueError, match="loads"):
        jb.solve_static(dataclasses.replace(scene, loads=(jb.EndForce(jnp.array([0.0, 1e-4, 0.0])),)), model="planar")
    with pytest.raises(ValueError, match="constraint"):
        jb.solve_static(dataclasses.replace(scene, constraint=jb.Inextensible()), model="planar")
    st = scene.initial_state()
    with pytest.raises(ValueError, match="init"):
        jb.solve_static(scene, init=dataclasses.replace(st, phi=st.phi.at[:, 1].add(1e-3)), model="planar")
