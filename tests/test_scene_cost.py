"""A scene pays only for what it uses: absent terms are not in the compiled step."""

import jax
import jax.numpy as jnp
from helpers import soft_rod

import jaxbeam as jb


def n_eqns(scene):
    integ = jb.ExplicitLGVI(dt=1e-5)
    x0 = scene.initial_state()
    aux = integ.init(scene, x0, 0.0)
    jaxpr = jax.make_jaxpr(lambda s, a: integ.step(scene, s, a, jnp.asarray(0.0), x0))(x0, aux)

    def count(j):
        n = 0
        for e in j.eqns:
            n += 1
            for p in e.params.values():
                for sub in p if isinstance(p, (list, tuple)) else [p]:
                    if hasattr(sub, "jaxpr") and hasattr(sub.jaxpr, "eqns"):
                        n += count(sub.jaxpr)
                    elif hasattr(sub, "eqns"):
                        n += count(sub)
        return n

    return count(jaxpr.jaxpr)


def test_absent_terms_cost_nothing():
    rod = soft_rod(6, mu=0.3)
    bare = n_eqns(jb.Scene(rod))
    grav = n_eqns(jb.Scene(rod, gravity=jnp.array([0.0, 0.0, -9.81])))
    field = n_eqns(jb.Scene(rod, gravity=jnp.array([0.0, 0.0, -9.81]), field=jb.UniformField(jnp.array([0.0, 0.0, 0.01]))))
    damp = n_eqns(jb.Scene(rod, gravity=jnp.array([0.0, 0.0, -9.81]), drag=jb.Drag(c=0.1)))
    load = n_eqns(jb.Scene(rod, loads=(jb.EndForce(jnp.array([0.0, 0.0, 1e-3])),)))
    assert bare < grav < field
    assert grav < damp and bare < load
    # an explicitly empty scene compiles to the same program as the default one
    assert n_eqns(jb.Scene(rod, gravity=None, field=None, loads=(), damping=None, drag=None)) == bare
