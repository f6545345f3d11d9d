"""The walker's step-to-step map and its periodic gait (slow: ~5 min of compilation on 2 cores)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxwalk import step_map as sm
from jaxwalk.initial import initial_state
from jaxwalk.limit_cycle import find_fixed_point
from jaxwalk.params import WalkerConfig
from jaxwalk.presets import default_params
from jaxwalk.simulate import simulate_steps

RESIDUAL_TOL = 1e-9  # issue requirement for the walker's fixed point


def _touchdown_state(p, cfg):
    tr = simulate_steps(p, initial_state(p, cfg.knee), cfg, 300, 100)
    y, t = np.asarray(tr.contact_pos[:, :, 1]), np.asarray(tr.t)
    i, f = min((i, f) for f in (0, 1) for i in range(len(t) - 1) if y[i, f] > 0 >= y[i + 1, f] and t[i] > 1.5)
    return sm.section_state(tr, i, f)


@pytest.mark.slow
def test_pin_walker_periodic_gait_is_stable_and_self_consistent():
    p = default_params()
    cfg = WalkerConfig(knee="pin")
    x0 = _touchdown_state(p, cfg)
    fp = jax.jit(
        lambda x: find_fixed_point(lambda z, pp: sm.step_map(z, pp, cfg)[0], x, p, iters=8, tol=1e-9)
    )(x0)
    assert bool(fp.converged) and float(fp.residual) <= RESIDUAL_TOL
    assert float(fp.spectral_radius) < 1.0
    # the section constraint is eliminated: the stance foot of the reconstructed state is on the ground
    q, _ = sm.full_state(fp.x, p, "pin")
    from jaxwalk.kinematics import lowest_points

    np.testing.assert_allclose(lowest_points(q, p, "pin")[0], 0.0, atol=1e-12)
    x1, period = jax.jit(lambda x: sm.step_map(x, p, cfg))(fp.x)
    assert float(jnp.max(jnp.abs(x1 - fp.x))) <= 10 * RESIDUAL_TOL
    assert 0.6 < float(period) < 0.9
