"""The step map's touchdown interpolant (:func:`jaxwalk.step_map._hermite`), against closed forms."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxwalk.step_map import _hermite

H = 1e-4


def test_hermite_reproduces_quintics_and_cubics_exactly():
    # a quintic position (and its derivatives) and a cubic dissipated energy are interpolated exactly
    c = jnp.array([0.3, -1.2, 4.0, 2e3, -5e6, 7e9])
    pos = lambda t: sum(ci * t**i for i, ci in enumerate(c))  # noqa: E731
    vel = jax.grad(pos)
    acc = jax.grad(vel)
    e = lambda t: 1.0 + 2.0 * t - 3e3 * t**2 + 4e7 * t**3  # noqa: E731
    t0 = 0.37
    ends = jnp.array([t0, t0 + H])
    col = lambda f: jnp.stack([f(t)[None] for t in ends])  # noqa: E731
    dense = _hermite(
        col(pos), col(vel), col(acc), jnp.stack([e(t) for t in ends]), jax.vmap(jax.grad(e))(ends), H
    )
    for tau in (0.0, 0.3 * H, 0.77 * H, H):
        q, v, d = dense(jnp.asarray(tau))
        np.testing.assert_allclose(q[0], pos(t0 + tau), rtol=1e-12)
        np.testing.assert_allclose(v[0], vel(t0 + tau), rtol=1e-10)
        np.testing.assert_allclose(d, e(t0 + tau), rtol=1e-12)
    # the end derivatives are the samples': consecutive intervals join with C1 positions and velocities
    a0 = jax.jvp(lambda s: dense(s)[1], (jnp.asarray(0.0),), (jnp.asarray(1.0),))[1]
    np.testing.assert_allclose(a0[0], acc(t0), rtol=1e-9)
