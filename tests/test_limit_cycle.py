"""Generic limit-cycle solver on the simplest walking model (Garcia et al. 1998)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxwalk import simplest_walker as sw
from jaxwalk.limit_cycle import find_fixed_point

FIXED_POINT_TOL = 1e-8  # issue requirement; the RK4 map (h = 1e-3) is accurate to ~1e-10
GRAD_RTOL = 1e-5  # IFT gradient vs central differences of re-solved fixed points (issue requirement)
GUESS = jnp.array([0.2, -0.2])


@pytest.fixture(scope="module")
def solve():
    return jax.jit(lambda gamma, guess=GUESS: find_fixed_point(sw.step_map, guess, gamma))


def test_published_fixed_point_and_stable(solve):
    fp = solve(sw.PUBLISHED_GAMMA)
    assert bool(fp.converged)
    np.testing.assert_allclose(fp.x, sw.PUBLISHED_FIXED_POINT, atol=FIXED_POINT_TOL, rtol=0)
    assert float(fp.spectral_radius) < 1.0  # Garcia et al.: the long-period gait is stable here


def test_period_one_gait_unstable_past_period_doubling(solve):
    """Stable period-one gaits exist only for slopes below ~0.015: at 0.017 a multiplier leaves the unit
    circle through -1 (period doubling)."""
    fp = solve(sw.PUBLISHED_GAMMA)
    for gamma in (0.011, 0.013, 0.015, 0.017):  # continuation: each start from the previous gait
        fp = solve(gamma, fp.x)
    assert bool(fp.converged) and float(fp.x[0]) > 0.1
    assert float(fp.spectral_radius) > 1.0
    lead = complex(fp.multipliers[0])
    assert lead.real < -1.0 and abs(lead.imag) < 1e-9


def test_fixed_point_gradient_by_implicit_function_theorem(solve):
    g = jax.jacfwd(lambda gamma: find_fixed_point(sw.step_map, GUESS, gamma).x)(0.009)
    eps = 1e-6
    fd = (solve(0.009 + eps).x - solve(0.009 - eps).x) / (2 * eps)
    np.testing.assert_allclose(g, fd, rtol=GRAD_RTOL)
    gr = jax.grad(lambda gamma: find_fixed_point(sw.step_map, GUESS, gamma).x[0])(0.009)
    np.testing.assert_allclose(gr, fd[0], rtol=GRAD_RTOL)


def test_a_closed_over_differentiated_value_is_an_error_not_a_wrong_derivative():
    """The IFT derivative is a custom_jvp in ``params``: a map closing over a differentiated value must
    fail loudly (a silently zero derivative in it would be wrong)."""

    def outer(a):
        return find_fixed_point(lambda x, p: jnp.cos(x) * a + p, jnp.array([0.5]), 0.1).x[0]

    with pytest.raises(jax.errors.UnexpectedTracerError):
        jax.grad(outer)(0.7)
    with pytest.raises(jax.errors.UnexpectedTracerError):
        jax.jvp(outer, (0.7,), (1.0,))
