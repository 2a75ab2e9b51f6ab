"""jaxbeam's compiler options (jaxbeam.runtime.xla_options): applied to top-level programs only, the user's
XLA_FLAGS and explicit options win, results unchanged."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam.runtime import xla_options

YNN = "xla_cpu_experimental_ynn_fusion_type"


def _stacked_products(a, b):
    return jb.lie.mm(a, b) + jb.lie.mtm(b, a)


def _stack(n=256, seed=0):
    return jnp.asarray(np.random.default_rng(seed).normal(size=(n, 3, 3)))


def test_options_decided_from_the_environment(monkeypatch):
    decide = xla_options.compiler_options.__wrapped__  # the uncached decision
    monkeypatch.delenv("JAXBEAM_XLA_DEFAULTS", raising=False)
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_optimization_level=0")
    opts = decide()
    if YNN not in opts:
        pytest.skip("this jaxlib has no YNNPACK fusion option")
    assert opts[YNN] == "LIBRARY_FUSION_TYPE_DOT"
    assert opts.items() <= xla_options._OPTIONS.items()  # each one jaxbeam's, unless rejected
    monkeypatch.setenv("XLA_FLAGS", f"--{YNN}=-REDUCE --xla_cpu_use_fusion_emitters=true")
    left = decide()  # the user's own choices stand, the other options remain
    assert YNN not in left and "xla_cpu_use_fusion_emitters" not in left
    assert left == {k: v for k, v in opts.items() if k not in (YNN, "xla_cpu_use_fusion_emitters")}
    monkeypatch.setenv("XLA_FLAGS", "")
    monkeypatch.setenv("JAXBEAM_XLA_DEFAULTS", "1")
    assert decide() == {}


def test_top_level_program_keeps_stacked_products_in_xla_loops():
    if not jb.compiler_options():
        pytest.skip("compiled with XLA's defaults here")
    a, b = _stack(), _stack(seed=1)
    text = jb.jit(_stacked_products).lower(a, b).compile().as_text()
    assert "__ynn_fusion" not in text
    np.testing.assert_allclose(jb.jit(_stacked_products)(a, b), jnp.einsum("nij,njk->nik", a, b) + jnp.einsum("nji,njk->nik", b, a), rtol=1e-13, atol=1e-13)


def test_nested_in_a_users_program_and_under_transformations():
    """JAX refuses compiler options on a jit traced into another program: jaxbeam's jits are plain
    there, so they work under jit, grad and vmap and give the same values."""
    f = jb.jit(lambda a, b: jnp.sum(_stacked_products(a, b) ** 2))
    a, b = _stack(), _stack(seed=1)
    ref = f(a, b)
    np.testing.assert_allclose(jax.jit(f)(a, b), ref, rtol=1e-13)
    g_top = jb.jit(jax.grad(f))(a, b)
    np.testing.assert_allclose(jax.grad(f)(a, b), g_top, rtol=1e-13)
    np.testing.assert_allclose(jax.vmap(f)(a[None], b[None])[0], ref, rtol=1e-13)


def test_where_options_may_be_carried():
    """Top level and eager vmap (the batched jit is bound at the top level): yes; inside a jit or
    the tangent program of grad: no (JAX would refuse them)."""
    seen = {}

    def probe(tag):
        def f(x):
            seen[tag] = xla_options._top_level()
            return x

        return f

    x = jnp.ones((2, 3))
    probe("top")(x)
    jax.vmap(probe("vmap"))(x)
    jax.vmap(jax.vmap(probe("vmap of vmap")))(x)
    jax.jit(probe("jit"))(x)
    jax.grad(lambda y: jnp.sum(probe("grad")(y)))(x)
    jax.vmap(jax.jit(probe("jit in vmap")))(x)
    assert seen == {"top": True, "vmap": True, "vmap of vmap": True, "jit": False, "grad": False,
                    "jit in vmap": False}


def test_eager_vmap_of_simulate_equals_the_jitted_vmap():
    """Under an eager vmap jaxbeam's rollout is compiled with its options (see the test above), inside
    a user's jit without: the same tips."""
    n = 20
    scene0, _ = jb.case_scene("P1", n)
    integ = jb.ExplicitLGVI(dt=2e-5, check_stability=False)

    def tip(scale):
        return jb.simulate(jb.Scene(scene0.rod, gravity=scene0.gravity * scale), integ, t1=10 * integ.dt).tip[-1]

    g = jnp.linspace(1.0, 1.2, 16)
    np.testing.assert_allclose(jax.vmap(tip)(g), jax.jit(jax.vmap(tip))(g), rtol=0, atol=1e-15)


def test_jit_keywords_user_options_and_methods():
    @jb.jit(static_argnames="k")
    def scaled(x, k):
        return x * k

    assert float(scaled(jnp.ones(()), k=3)) == 3.0
    assert scaled.__name__ == "scaled"
    # the user's compiler options are merged over jaxbeam's (an -O0 compile, same result)
    lowered = jb.jit(_stacked_products, compiler_options={"xla_backend_optimization_level": 0})
    a = _stack()
    np.testing.assert_allclose(lowered(a, a), _stacked_products(a, a), rtol=1e-13)
    # ... and dropped where JAX refuses options: nested in another jit
    np.testing.assert_allclose(jax.jit(lowered)(a, a), _stacked_products(a, a), rtol=1e-13)

    class Holder:
        @jb.filter_jit
        def twice(self, x, n: int):
            return x * n

    assert float(Holder().twice(jnp.ones(()), 2)) == 2.0


@pytest.mark.parametrize("dtype, atol", [(jnp.float64, 1e-14), (jnp.float32, 1e-7)])
def test_rollout_same_whether_jaxbeam_compiles_it_or_the_user_does(dtype, atol):
    """A top-level `simulate` (jaxbeam's options) and the same rollout traced into a user's plain
    `jax.jit` agree to round-off (tips in m, rod 0.05 m), at a size where the options change the
    compiled program, in float64 and float32."""
    n = 160
    scene, _ = jb.case_scene("P3", n, dtype=dtype)
    integ = jb.ExplicitLGVI(dt=2e-5 * 10 / n, check_stability=False)
    t1 = 20 * integ.dt
    top = jb.simulate(scene, integ, t1=t1).tip
    users = jax.jit(lambda s: jb.simulate(s, integ, t1=t1, throw=False).tip)(scene)
    assert top.dtype == dtype
    np.testing.assert_allclose(top, users, rtol=0, atol=atol)


def test_without_options_one_jit_serves_top_level_and_nested(monkeypatch):
    """With no compiler options at all (JAXBEAM_XLA_DEFAULTS=1, or a jaxlib that rejects them) a
    function used at the top level and inside another program is traced once, not once per jit."""
    monkeypatch.setattr(xla_options, "compiler_options", lambda: {})
    traces = []

    @jb.jit
    def double(x):
        traces.append(1)
        return 2 * x

    x = jnp.ones(3)
    double(x)
    jax.jit(lambda y: double(y) + 1)(x)
    assert len(traces) == 1
    # the caller's own options still make a separate top-level jit
    own = jb.jit(lambda y: 3 * y, compiler_options={"xla_backend_optimization_level": 0})
    np.testing.assert_allclose(own(x), 3 * x)
    np.testing.assert_allclose(jax.jit(own)(x), 3 * x)
    assert own._options is not own._plain
