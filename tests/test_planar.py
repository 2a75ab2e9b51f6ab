"""The planar model is the 3D model restricted to in-plane motion: same energy, same steps."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam.integrators.planar import PlanarLGVI, check_planar, embed_planar, planar_elastic_energy


def test_planar_energy_equals_3d():
    scene, _ = jb.case_scene("P1", 8)
    rod = scene.rod
    key = jax.random.PRNGKey(0)
    xz = rod.rest_phi[:, (0, 2)] + 0.003 * jax.random.normal(key, (9, 2))
    th = 0.4 * jax.random.normal(jax.random.PRNGKey(1), (9,))
    phi, R = embed_planar(xz, th)
    np.testing.assert_allclose(planar_elastic_energy(rod, xz, th), jb.elastic_energy(rod, phi, R), rtol=1e-12)


@pytest.mark.parametrize("case", ["P2", "P3", "P3+KV"])
def test_planar_run_matches_3d_to_roundoff(case):
    """Same steps to round-off: elasticity, gravity and field (P2), drag (P3), and Kelvin–Voigt
    damping on top, whose previous strains both integrators carry from step to step."""
    scene, _ = jb.case_scene(case.split("+")[0], 10)
    if case.endswith("+KV"):
        scene = jb.Scene(scene.rod, gravity=scene.gravity, field=scene.field, drag=scene.drag,
                         damping=jb.KelvinVoigt.from_ratio(scene.rod, 1e-5))
    kw = dict(t1=0.02, ts=[0.01, 0.02])
    s3 = jb.simulate(scene, jb.ExplicitLGVI(dt=2e-5), **kw)
    s2 = jb.simulate(scene, PlanarLGVI(dt=2e-5), **kw)
    scale = float(jnp.max(jnp.abs(s3.states.phi[-1] - scene.rod.rest_phi)))
    assert scale > 1e-3
    np.testing.assert_allclose(s2.states.phi, s3.states.phi, atol=1e-11 * scale)
    np.testing.assert_allclose(s2.states.R, s3.states.R, atol=1e-9)
    np.testing.assert_allclose(s2.states.omega, s3.states.omega, rtol=1e-8, atol=1e-9 * float(jnp.max(jnp.abs(s3.states.omega))))


def test_non_planar_scene_is_refused():
    scene, _ = jb.case_scene("P1", 4)
    bad = jb.Scene(scene.rod, gravity=jnp.array([0.0, 1.0, -9.81]))
    with pytest.raises(ValueError, match="gravity"):
        check_planar(bad)
    with pytest.raises(ValueError, match="not planar"):
        jb.simulate(bad, PlanarLGVI(dt=2e-5), t1=2e-4)


def test_contact_and_fluid_are_refused_by_the_planar_model():
    """The planar model has no contact or fluid terms: a scene with them is refused, not run
    without them."""
    from jaxbeam.environment.contact import Contact
    from jaxbeam.environment.fluid import Fluid
    from jaxbeam.environment.obstacles import HalfSpace

    rod = jb.Rod.straight(0.1, 4, jb.CircularSection(1e-3), jb.Material(E=1e6, rho=1e3, nu=0.5))
    floor = Contact.for_rod(rod, (HalfSpace((0.0, 0.0, -0.01), (0.0, 0.0, 1.0)),), 1e-3)
    for kw, name in (({"contact": floor}, "scene.contact"), ({"fluid": Fluid.blood(1e-3)}, "scene.fluid")):
        with pytest.raises(ValueError, match=name.replace(".", r"\.")):
            check_planar(jb.Scene(rod, left=jb.Clamped(), **kw))
        with pytest.raises(ValueError, match=name.replace(".", r"\.")):
            jb.solve_static(jb.Scene(rod, left=jb.Clamped(), **kw), model="planar")
