"""``jaxwalk._trig.sincos``: exactly ``jnp.sin`` / ``jnp.cos`` unbatched, to 1 ulp under vmap (the
polynomial), and so are its derivatives."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxwalk._trig import polynomial_sincos, sincos

X = jnp.asarray(np.concatenate([np.linspace(-7.0, 7.0, 201), [0.0, 1e-300, 1e3, np.pi / 2]]))
ULP_TOL = 2.3e-16  # [-] the polynomial against libm: one ulp of a value of size ~1


def test_values_are_sin_and_cos_to_the_last_bit_compiled_and_not():
    for f in (sincos, jax.jit(sincos)):
        s, c = f(X)
        np.testing.assert_array_equal(s, jnp.sin(X))
        np.testing.assert_array_equal(c, jnp.cos(X))
    s, c = sincos(jnp.asarray([jnp.nan, jnp.inf]))
    assert np.all(np.isnan(s)) and np.all(np.isnan(c))  # as jnp.sin / jnp.cos


def test_under_vmap_the_polynomial_agrees_with_libm_to_one_ulp():
    """Every quadrant, tiny and large angles (the reduction holds well past any walker angle), and the
    relative error near zero; non-finite angles give NaN; the vmapped sincos is the polynomial."""
    rng = np.random.default_rng(1)
    x = np.concatenate([np.linspace(-100.0, 100.0, 200_001), rng.uniform(-1e5, 1e5, 20_000)])
    x = jnp.asarray(np.concatenate([x, np.pi / 4 * np.arange(-8, 9), [0.0, 1e-300, -1e-12]]))
    for f in (jax.jit(polynomial_sincos), jax.jit(jax.vmap(sincos))):
        s, c = f(x)
        np.testing.assert_allclose(s, jnp.sin(x), rtol=0, atol=ULP_TOL)
        np.testing.assert_allclose(c, jnp.cos(x), rtol=0, atol=ULP_TOL)
    small = x[jnp.abs(x) < 0.5]
    np.testing.assert_allclose(polynomial_sincos(small)[0], jnp.sin(small), rtol=ULP_TOL, atol=0)
    s, c = polynomial_sincos(jnp.asarray([jnp.nan, jnp.inf, -jnp.inf]))
    assert np.all(np.isnan(s)) and np.all(np.isnan(c))
    assert "sine" not in jax.jit(jax.vmap(sincos)).lower(x[:4]).as_text()


def test_derivatives_of_every_order_used_equal_those_of_sin_and_cos():
    ref = lambda x: jnp.sin(x) * 2.0 + jnp.cos(x) * jnp.sin(x)  # noqa: E731
    new = lambda x: sincos(x)[0] * 2.0 + sincos(x)[1] * sincos(x)[0]  # noqa: E731
    for order in range(1, 4):  # the walker differentiates its kinematics up to three times
        fr, fn = ref, new
        for _ in range(order):
            fr, fn = jax.grad(fr), jax.grad(fn)
        np.testing.assert_allclose(jax.vmap(fn)(X[:201]), jax.vmap(fr)(X[:201]), rtol=1e-14, atol=1e-14)
    # forward over reverse and a jacfwd through a vector function
    v = jnp.linspace(-1.0, 1.0, 5)
    jr = jax.jacfwd(jax.grad(lambda x: jnp.sum(jnp.sin(x) * jnp.cos(2 * x))))(v)
    jn = jax.jacfwd(jax.grad(lambda x: jnp.sum(sincos(x)[0] * sincos(2 * x)[1])))(v)
    np.testing.assert_allclose(jn, jr, rtol=1e-14, atol=1e-14)
