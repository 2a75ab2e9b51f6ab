"""Discrete energies of a scene and the generalised forces they produce.

Energy first: elastic (2.8) with rest strains, gravity and magnetic potential (2.10), kinetic
(2.7). Forces are minus the gradient of the discrete potential with rotations perturbed on the
right, ``R_j exp(hat(δθ_j))``, so torques come out as physical body-frame vectors. They are
written out in closed form (the elastic and Kelvin–Voigt ones through the transpose of the
strain map, :mod:`jaxbeam.geometry.strain_map`, in :func:`pullback_forces`), and so are the elastic and
Kelvin–Voigt forces' derivatives — the tangent stiffness and its transpose, which every Newton
Jacobian and every gradient through a rollout applies; tests check the forces against the
automatic gradient of the energies and the stiffness against their second derivatives. The
magnetic torque ``μ × Rᵀb`` and force ``(∂φb)ᵀRμ`` follow from the energy with the correct sign
(the seed's (2.43)/(3.1) print the couple with the opposite sign; its power balance (3.6) has it
right).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax.extend.core import Primitive
from jax.interpreters import ad, batching, mlir

from ..environment.contact import contact_energy, contact_forces
from ..environment.fluid import buoyancy_energy, buoyancy_forces
from ..geometry.lie import mtv, mv, vee
from ..geometry.strain_map import strain_geometry, strain_pullback, strain_pullback_tangent
from ..runtime.xla_options import filter_jit, jit
from .rod import Rod, element_strains

__all__ = [
    "elastic_energy",
    "gravity_energy",
    "magnetic_energy",
    "potential_energy",
    "kinetic_energy",
    "applied_forces",
    "load_forces",
    "elastic_forces",
    "magnetic_forces",
    "internal_forces",
    "pullback_forces",
]


@jit(static_argnames="stretch")
def elastic_energy(rod: Rod, phi, R, stretch=True):
    """Σ_j h_j [½(ε−ε₀)ᵀC(ε−ε₀) + ½(κ−κ₀)ᵀK(κ−κ₀)]; ``stretch=False`` leaves out the axial and
    shear term (the Kirchhoff rod, whose stretch and shear are constrained instead)."""
    eps, kappa = element_strains(phi, R, rod.h)
    de, dk = eps - rod.eps0, kappa - rod.kappa0
    e = jnp.sum(rod.K * dk * dk, -1)
    if stretch:
        e = e + jnp.sum(rod.C * de * de, -1)
    return 0.5 * jnp.sum(rod.h * e)


def gravity_energy(rod: Rod, gravity, phi):
    """−Σ_j m_j gᵀφ_j (``gravity`` is the acceleration vector, e.g. (0, 0, −9.81))."""
    return -jnp.sum(rod.node_mass() * (phi @ jnp.asarray(gravity, phi.dtype)))


def magnetic_energy(rod: Rod, field, phi, R, t):
    """−Σ_j b(φ_j, t)ᵀ R_j μ_j with the lumped nodal dipoles μ_j (material frame)."""
    b = jax.vmap(field, in_axes=(0, None))(phi, t)
    m_space = mv(R, rod.node_dipole())
    return -jnp.sum(b * m_space)


def potential_energy(scene, phi, R, t):
    """Elastic + gravity + magnetic potential of the scene; absent terms are not traced."""
    V = elastic_energy(scene.rod, phi, R, stretch=scene.constraint is None)
    if scene.gravity is not None:
        V = V + gravity_energy(scene.rod, scene.gravity, phi)
    if scene.field is not None:
        V = V + magnetic_energy(scene.rod, scene.field, phi, R, t)
    if scene.contact is not None:
        V = V + contact_energy(scene.contact, scene.rod, phi, t)
    if scene.fluid is not None and scene.gravity is not None:
        V = V + buoyancy_energy(scene.fluid, scene.rod, scene.gravity, phi)
    return V


@jit
def kinetic_energy(rod: Rod, v, omega):
    """Σ_j ½ m_j|v_j|² + ½ ω_jᵀ J_j ω_j (lumped; ``omega`` in the body frame)."""
    return 0.5 * jnp.sum(rod.node_mass() * jnp.sum(v * v, -1)) + 0.5 * jnp.sum(
        rod.node_inertia() * omega * omega
    )


def elastic_forces(rod: Rod, phi, R, stretch=True):
    """Minus the gradient of :func:`elastic_energy`: nodal spatial forces and body torques
    (N+1, 3), in closed form (:func:`jaxbeam.geometry.strain_map.strain_pullback` of the section stresses
    ``h C(ε−ε₀)``, ``h K(κ−κ₀)``), with the closed-form tangent stiffness as their derivative
    (:func:`pullback_forces`)."""
    stress = _elastic_stress if stretch else _bending_stress
    return pullback_forces(stress, phi, R, rod.h, (rod.C, rod.K, rod.eps0, rod.kappa0))


def _elastic_stress(eps, kappa, h, p):
    C, K, eps0, kappa0 = p
    return h[:, None] * C * (eps - eps0), h[:, None] * K * (kappa - kappa0)


def _bending_stress(eps, kappa, h, p):
    _, K, _, kappa0 = p
    return jnp.zeros_like(eps), h[:, None] * K * (kappa - kappa0)


def _pullback_forces(stress, phi, R, h, params):
    g = strain_geometry(phi, R, h)
    gp, gt = strain_pullback(g, *stress(g.eps, g.kappa, h, params))
    return -gp, -gt


@partial(jax.custom_jvp, nondiff_argnums=(0,))
def pullback_forces(stress, phi, R, h, params):
    """Nodal forces ``−(∂ε/∂q)ᵀν − (∂κ/∂q)ᵀμ`` (spatial forces and body torques, (N+1, 3)) of
    section stresses ``(ν, μ) = stress(ε, κ, h, params)`` that depend on the strains of ``(φ, R)``
    and on ``params`` (a pytree of arrays), through :func:`jaxbeam.geometry.strain_map.strain_pullback`.

    ``stress`` must be the gradient of a strain energy density (a symmetric stress increment),
    as the elastic (``h C(ε−ε₀)``, ``h K(κ−κ₀)``) and Kelvin–Voigt stresses are: reverse mode uses
    it. Its derivative along the configuration is the closed-form tangent stiffness
    (:func:`jaxbeam.geometry.strain_map.strain_pullback_tangent`, geometric terms included; rotation
    tangents ``dR`` are read as ``R hat(vee(Rᵀ dR))``, as :func:`jaxbeam.geometry.lie.log_so3` does), and
    reverse mode applies its transpose by the same formula plus a cross product (instead of
    transposing the formula's expression), so a Newton Jacobian or a gradient through a rollout
    evaluates a short first-order formula instead of differentiating the strain map's log/exp
    maps. Derivatives along ``h`` and ``params`` (design variables) are automatic, and only
    computed when asked for. Second derivatives work in any nesting of forward and reverse
    mode."""
    return _pullback_forces(stress, phi, R, h, params)


def _pullback_forces_jvp(stress, primals, tangents):
    phi, R, h, params = primals
    dphi, dR, dh, dparams = tangents
    g = strain_geometry(phi, R, h)
    nu, mu = stress(g.eps, g.kappa, h, params)
    gp, gt = strain_pullback(g, nu, mu)
    tp, tt = jnp.zeros_like(gp), jnp.zeros_like(gt)
    if not (_is_zero(dphi) and _is_zero(dR)):
        dphi = jnp.zeros_like(phi) if _is_zero(dphi) else dphi
        alpha = jnp.zeros_like(phi) if _is_zero(dR) else vee(jnp.einsum("nji,njk->nik", R, dR))
        tp, tt = _apply_stiffness(stress, (g, nu, mu, -gt, h, params), (dphi, alpha))
    # design variables (h, params): automatic derivatives of the forces at the fixed configuration
    leaves, tdef = jax.tree.flatten((h, params))
    dleaves = tdef.flatten_up_to((dh, dparams))
    live = [i for i, d in enumerate(dleaves) if not _is_zero(d)]
    if live:
        def at(*xs):
            ls = list(leaves)
            for i, x in zip(live, xs):
                ls[i] = x
            hh, pp = jax.tree.unflatten(tdef, ls)
            return _pullback_forces(stress, phi, R, hh, pp)

        _, (ap, at_) = jax.jvp(at, tuple(leaves[i] for i in live), tuple(dleaves[i] for i in live))
        tp, tt = tp + ap, tt + at_
    return (-gp, -gt), (tp, tt)


pullback_forces.defjvp(_pullback_forces_jvp, symbolic_zeros=True)


def _stiffness(stress, res, t, broadcast=False):
    """The tangent stiffness ``K`` applied to ``t = (δφ, α)`` (the forces' derivative);
    ``broadcast`` as in :func:`jaxbeam.geometry.strain_map.strain_pullback_tangent`."""
    g, nu, mu, _, h, params = res
    inc = lambda de, dk: jax.jvp(lambda e, k: stress(e, k, h, params), (g.eps, g.kappa), (de, dk))[1]
    kp, kt = strain_pullback_tangent(g, nu, mu, *t, inc, broadcast=broadcast)
    return -kp, -kt


def _stiffness_transpose(stress, res, c):
    """``Kᵀ c = K c − (0, τ × c_τ)``. For forces that are minus a right-trivialised gradient the
    stiffness is the symmetric Hessian plus, on each node's rotation block, the antisymmetric part
    ``−½ hat(τ)`` of the second derivative along ``R exp(α) exp(β)`` (the stress increment must be
    symmetric, as that of a strain energy is), so the transpose costs one more stiffness product.
    Reverse mode applies it to one cotangent at a time, so its products are the broadcast forms
    (which fuse with their neighbours, where ``einsum`` would be a kernel of its own)."""
    kp, kt = _stiffness(stress, res, c, broadcast=True)
    return kp, kt - jnp.cross(res[3], c[1])


# The stiffness product as a primitive of its own. Its transpose (reverse mode) is the closed
# form above, not JAX's transpose of the formula's expression; its derivative along the
# configuration is the automatic derivative of the formula; it is traced only where it is
# lowered, once per use, so a jaxpr holds one equation per product, and a vmapped bundle of
# tangents (a Newton Jacobian's colours) is one product of batched tangents.


def _stiffness_fn(stress, treedef, transpose, layers):
    """``K t`` (``transpose``: ``Kᵀ t``) as a function of the flat residuals and ``t = (δφ, α)``,
    vmapped once per batching layer (a layer's flags say which residuals carry its batch axis,
    at 0; the tangents always do)."""
    def f(*xs):
        res, t = jax.tree.unflatten(treedef, xs[:-2]), xs[-2:]
        kp, kt = _stiffness_transpose(stress, res, t) if transpose else _stiffness(stress, res, t)
        return [kp.astype(t[0].dtype), kt.astype(t[1].dtype)]

    for flags in layers:
        f = jax.vmap(f, in_axes=tuple(0 if b else None for b in flags) + (0, 0))
    return f


def _stiffness_impl(*xs, stress, treedef, transpose, layers):
    return _stiffness_fn(stress, treedef, transpose, layers)(*xs)


def _stiffness_abstract(*avals, stress, treedef, transpose, layers):
    return [jax.core.ShapedArray(a.shape, a.dtype) for a in avals[-2:]]


def _stiffness_batch(args, dims, *, stress, treedef, transpose, layers):
    size = next(a.shape[d] for a, d in zip(args, dims) if d is not None)
    nres = len(args) - 2
    moved = [jnp.moveaxis(a, d, 0) if d is not None else
             (jnp.broadcast_to(a, (size,) + a.shape) if i >= nres else a) for i, (a, d) in enumerate(zip(args, dims))]
    flags = tuple(d is not None for d in dims[:nres])
    out = _stiffness_p.bind(*moved, stress=stress, treedef=treedef, transpose=transpose, layers=layers + (flags,))
    return out, [0, 0]


def _stiffness_jvp(primals, tangents, *, stress, treedef, transpose, layers):
    nres = len(primals) - 2
    kw = dict(stress=stress, treedef=treedef, transpose=transpose, layers=layers)
    out = _stiffness_p.bind(*primals, **kw)
    res, t = primals[:nres], primals[nres:]
    dres, dt = tangents[:nres], tangents[nres:]
    tan = None
    if not all(type(d) is ad.Zero for d in dt):  # linear in t: the same product
        tan = _stiffness_p.bind(*res, *(ad.instantiate_zeros(d) for d in dt), **kw)
    live = [i for i, d in enumerate(dres) if type(d) is not ad.Zero]
    if live:  # along the residuals: the automatic derivative of the formula
        f = _stiffness_fn(**kw)

        def at(*xs):
            r = list(res)
            for i, x in zip(live, xs):
                r[i] = x
            return f(*r, *t)

        _, dk = jax.jvp(at, tuple(res[i] for i in live), tuple(dres[i] for i in live))
        tan = dk if tan is None else [a + b for a, b in zip(tan, dk)]
    if tan is None:
        tan = [ad.Zero.from_primal_value(o) for o in out]
    return out, tan


def _stiffness_transpose_rule(cts, *args, stress, treedef, transpose, layers):
    nres = len(args) - 2
    if any(ad.is_undefined_primal(a) for a in args[:nres]):
        raise NotImplementedError("the tangent stiffness product is linear in its vector, not in its residuals")
    t = args[nres:]
    if all(type(c) is ad.Zero for c in cts):
        return [None] * nres + [ad.Zero(x.aval) if ad.is_undefined_primal(x) else None for x in t]
    out = _stiffness_p.bind(*args[:nres], *(ad.instantiate_zeros(c) for c in cts), stress=stress, treedef=treedef,
                            transpose=not transpose, layers=layers)
    return [None] * nres + [o if ad.is_undefined_primal(x) else None for o, x in zip(out, t)]


_stiffness_p = Primitive("jaxbeam_tangent_stiffness")
_stiffness_p.multiple_results = True
_stiffness_p.def_impl(_stiffness_impl)
_stiffness_p.def_abstract_eval(_stiffness_abstract)
batching.primitive_batchers[_stiffness_p] = _stiffness_batch
ad.primitive_jvps[_stiffness_p] = _stiffness_jvp
ad.primitive_transposes[_stiffness_p] = _stiffness_transpose_rule
mlir.register_lowering(_stiffness_p, mlir.lower_fun(_stiffness_impl, multiple_results=True))


def _apply_stiffness(stress, res, t):
    """``K t`` for ``t = (δφ, α)`` (:func:`_stiffness`), through the primitive above: reverse mode
    applies ``Kᵀ`` by :func:`_stiffness_transpose` (one more stiffness product and a cross
    product, where JAX's transpose of the formula's cross products and slices would cost more
    than ``K`` itself), forward mode and vmap apply ``K`` again, and a derivative along the
    residuals (a Newton Jacobian differentiated in the design, second derivatives) is the
    automatic derivative of the formula."""
    leaves, treedef = jax.tree.flatten(res)
    leaves = [jnp.asarray(x) for x in leaves]
    kp, kt = _stiffness_p.bind(*leaves, *t, stress=stress, treedef=treedef, transpose=False, layers=())
    return kp, kt


def _is_zero(t):
    return isinstance(t, jax.custom_derivatives.SymbolicZero)


def magnetic_forces(rod: Rod, field, phi, R, t):
    """Minus the gradient of :func:`magnetic_energy`: the field-gradient force ``(∂φb)ᵀRμ`` and
    the body torque ``μ × Rᵀb`` of the nodal dipoles."""
    mu = rod.node_dipole()
    b, pull = jax.vjp(lambda p: jax.vmap(field, in_axes=(0, None))(p, t), phi)
    (f,) = pull(mv(R, mu))
    return f, jnp.cross(mu, mtv(R, b))


@filter_jit
def applied_forces(scene, phi, R, t, contact=None):
    """Nodal spatial forces ``f`` (N+1, 3) and body torques ``tau`` (N+1, 3) from the potential
    (minus its gradient with rotations perturbed on the right, in closed form) and the external
    loads, at time ``t``. Constrained nodes are not masked here. ``contact``: the scene's contact
    forces at ``(φ, t)`` when the caller has them (computed with the friction from one
    evaluation of the obstacles, :func:`jaxbeam.environment.contact.contact_and_friction_forces`)."""
    f, tau = elastic_forces(scene.rod, phi, R, stretch=scene.constraint is None)
    if scene.gravity is not None:
        f = f + scene.rod.node_mass()[:, None] * jnp.asarray(scene.gravity, phi.dtype)
    if scene.field is not None:
        fm, tm = magnetic_forces(scene.rod, scene.field, phi, R, t)
        f, tau = f + fm, tau + tm
    if scene.contact is not None:
        f = f + (contact_forces(scene.contact, scene.rod, phi, t) if contact is None else contact)
    if scene.fluid is not None and scene.gravity is not None:
        f = f + buoyancy_forces(scene.fluid, scene.rod, scene.gravity, phi)
    fl, tl = load_forces(scene, phi, R, t)
    return f + fl, tau + tl


def load_forces(scene, phi, R, t):
    """Sum of the external loads' nodal forces and body torques (N+1, 3) at ``(φ, R)``, time
    ``t`` (zeros when the scene has none)."""
    f, tau = jnp.zeros_like(phi), jnp.zeros_like(phi)
    w = scene.rod.node_weights()
    for load in scene.loads:
        fl, tl = load.nodal(phi, R, t, w)
        f, tau = f + fl, tau + tl
    return f, tau


def internal_forces(rod: Rod, phi, R):
    """Internal force ``n = C(ε−ε₀)`` and moment ``m = K(κ−κ₀)`` per element (N, 3), physical
    vectors in the element's material frame (the seed's M of (2.16) is ``½ hat(m)``)."""
    eps, kappa = element_strains(phi, R, rod.h)
    return rod.C * (eps - rod.eps0), rod.K * (kappa - rod.kappa0)
