"""Slope continuation bookkeeping on hand-made records (the solves themselves: test_periodic)."""

import math

import pytest

from jaxwalk.continuation import last_stable, loss_of_stability


def _gait(slope, rho, converged=True, stability=None):
    text = stability or ("stable" if rho < 1 else "unstable: a complex pair outside the unit circle")
    return dict(slope_deg=slope, spectral_radius=rho, converged=converged, stability=text)


def test_loss_of_stability_interpolates_the_crossing_and_names_it():
    gaits = [_gait(-1.0, 0.4), _gait(-0.8, 0.7), _gait(-0.6, 0.9), _gait(-0.4, 1.1), _gait(-0.2, 1.5)]
    lo = loss_of_stability(gaits)
    assert math.isclose(lo["slope_deg"], -0.5) and lo["last_stable_deg"] == -0.6
    assert "complex pair" in lo["how"]
    assert math.isclose(lo["cot"], math.sin(math.radians(0.5)))


def test_loss_of_stability_edge_cases():
    assert loss_of_stability([_gait(-1.0, 0.5), _gait(-0.5, 0.6)])["how"] == "stable over the whole range"
    assert loss_of_stability([_gait(-1.0, 1.2)])["slope_deg"] is None
    # a failed solve ends the branch: the crossing is not extrapolated past it
    lo = loss_of_stability([_gait(-1.0, 0.5), _gait(-0.8, 0.6, converged=False), _gait(-0.6, 1.2)])
    assert lo["slope_deg"] is None and lo["last_stable_deg"] == -1.0 and "did not converge" in lo["how"]


def test_last_stable_walk_is_before_the_first_failure():
    walks = [
        dict(slope_deg=s, stable=ok) for s, ok in ((-1.0, True), (-0.8, True), (-0.6, False), (-0.4, True))
    ]
    assert last_stable(walks)["slope_deg"] == -0.8
    assert last_stable([dict(slope_deg=-1.0, stable=False)]) is None


def test_walk_slopes_members_equal_single_walks():
    """The map over slopes runs each member as its own walk: its states equal a single call's."""

    import jax.numpy as jnp
    import numpy as np

    from jaxwalk import continuation as c
    from jaxwalk.initial import initial_state
    from jaxwalk.params import WalkerConfig
    from jaxwalk.presets import default_params
    from jaxwalk.simulate import make_state, simulate_adaptive

    p, cfg = default_params(-1.0), WalkerConfig(knee="pin")
    s0 = initial_state(p, "pin")
    slopes = np.array([-1.0, -0.6])
    q0, qd0 = np.tile(np.asarray(s0.q), (2, 1)), np.tile(np.asarray(s0.qd), (2, 1))
    recs = c.walk_slopes(p, cfg, slopes, q0, qd0, n_steps=2)
    assert [r["steps"] for r in recs] == [2, 2] and all(r["stable"] for r in recs), recs
    n_out = int(math.ceil(2 * c.SECONDS_PER_STEP / c.WALK_OUT_DT))
    many = c._walker(cfg, n_out)(p, jnp.deg2rad(jnp.asarray(slopes)), jnp.asarray(q0), jnp.asarray(qd0))
    for i, s in enumerate(slopes):
        one = simulate_adaptive(
            p.replace(slope=math.radians(s)), make_state(q0[i], qd0[i]), cfg, n_out, c.WALK_OUT_DT
        )
        np.testing.assert_allclose(np.asarray(many.q[i]), np.asarray(one.q), rtol=0, atol=1e-12)


@pytest.mark.slow
def test_follow_gait_secant_predictor_finds_the_same_gaits():
    """The secant guess changes where Newton starts, not where it ends: the same fixed points (to the
    solve's tolerance) and multipliers as starting each slope from the last gait."""
    import numpy as np

    from jaxwalk import continuation as c
    from jaxwalk import periodic
    from jaxwalk.params import WalkerConfig
    from jaxwalk.presets import default_params

    p, cfg = default_params(-1.0), WalkerConfig(knee="pin")
    g0 = periodic.solve(p, cfg)
    slopes = [-0.95, -0.9, -0.85, -0.8]
    a = c.follow_gait(p, cfg, slopes, x0=g0.x, stream=False, predictor=False)
    b = c.follow_gait(p, cfg, slopes, x0=g0.x, stream=False, predictor=True)
    for ra, rb in zip(a, b, strict=True):
        assert ra["converged"] and rb["converged"]
        np.testing.assert_allclose(rb["x"], ra["x"], rtol=0, atol=1e-9)
        assert abs(rb["spectral_radius"] - ra["spectral_radius"]) < 1e-7
