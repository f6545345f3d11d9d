"""``jaxwalk._trig.sincos``: exactly ``jnp.sin`` / ``jnp.cos``, and so are its derivatives."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxwalk._trig import sincos

X = jnp.asarray(np.concatenate([np.linspace(-7.0, 7.0, 201), [0.0, 1e-300, 1e3, np.pi / 2]]))


def test_values_are_sin_and_cos_to_the_last_bit_compiled_and_not():
    for f in (sincos, jax.jit(sincos), jax.vmap(sincos)):
        s, c = f(X)
        np.testing.assert_array_equal(s, jnp.sin(X))
        np.testing.assert_array_equal(c, jnp.cos(X))
    s, c = sincos(jnp.asarray([jnp.nan, jnp.inf]))
    assert np.all(np.isnan(s)) and np.all(np.isnan(c))  # as jnp.sin / jnp.cos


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
