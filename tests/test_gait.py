"""Gait descriptors on a hand-made trajectory with known answers, and on a real walk."""

from types import SimpleNamespace

import numpy as np
import pytest

from jaxwalk.gait import steady_state, step_descriptors

DT = 1e-3
PERIOD, LENGTH, SPEED = 0.75, 0.33, 0.44  # [s], [m], [m/s] of the synthetic gait
WEIGHT = 58.8  # [N]
DAMPED = 0.2  # [J] per step


def _synthetic(n_steps=5):
    """Feet alternately loaded for exactly one period (a plateau of 60 N with a 400 N spike right
    after each strike), hip moving at SPEED, stance contact fixed, swing foot on a parabola of 20 mm."""
    t = np.arange(0.0, n_steps * PERIOD + 1e-9, DT) + 0.02
    n = len(t)
    k = np.floor((t - 0.0) / PERIOD).astype(int)  # step index, strikes at k * PERIOD
    phase = (t - k * PERIOD) / PERIOD
    stance = k % 2
    fn = np.zeros((n, 2))
    fn[np.arange(n), stance] = 60.0
    spike = phase < 0.01
    fn[spike, stance[spike]] = 400.0
    cp = np.zeros((n, 2, 2))
    cv = np.zeros((n, 2, 2))
    for f in (0, 1):
        own = stance == f
        cp[own, f, 0] = k[own] * LENGTH
        swing = ~own
        start = (k[swing] - 1) * LENGTH  # where it was in stance, to where it lands
        cp[swing, f, 0] = start + 2 * LENGTH * phase[swing]
        cp[swing, f, 1] = 0.08 * phase[swing] * (1 - phase[swing]) + 0.005  # min 5 mm while passing
    cv[:, :, 1] = np.where(spike[:, None], -0.1, 0.0)
    q = np.zeros((n, 6))
    q[:, 0] = SPEED * t
    return SimpleNamespace(
        t=t,
        q=q,
        grf=np.stack([np.zeros_like(fn), fn], axis=-1),
        grf_max=fn * 1.5,
        contact_pos=cp,
        contact_vel=cv,
        dissipated=DAMPED / PERIOD * t,
        elastic_knee=np.full(n, 0.01),
        status=np.zeros(n, int),
    )


def test_descriptors_of_a_synthetic_gait():
    d = step_descriptors(_synthetic(), WEIGHT)
    assert len(d["period"]) == 4
    np.testing.assert_allclose(d["period"], PERIOD, atol=2 * DT)
    np.testing.assert_allclose(d["length"], LENGTH, atol=1e-9)
    np.testing.assert_allclose(d["speed"], SPEED, rtol=1e-6)
    np.testing.assert_allclose(d["damped"], DAMPED, rtol=1e-3)
    np.testing.assert_allclose(d["cot"], DAMPED / (WEIGHT * SPEED * PERIOD), rtol=1e-3)
    # passing window: |x_swing - x_stance| <= L/4 <=> phase in [3/8, 5/8]: min at its edges
    np.testing.assert_allclose(d["clearance"], 0.08 * 0.375 * 0.625 + 0.005, atol=2e-4)
    np.testing.assert_allclose(d["grf_raw"], 600.0)
    np.testing.assert_allclose(d["grf_loading"], 60.0)
    np.testing.assert_allclose(d["elastic"], 0.01)
    np.testing.assert_allclose(d["double_stance"], 0.0)
    np.testing.assert_allclose(d["slip"], 0.0)
    ss = steady_state(d, last=3)
    assert ss["period"][0] == pytest.approx(PERIOD, abs=2 * DT)
    assert np.isnan(steady_state(d, last=10)["period"][0])


def test_no_steps_gives_empty_descriptors_not_nan():
    tr = _synthetic(1)
    tr.grf[:] = 0.0
    d = step_descriptors(tr, WEIGHT)
    assert all(len(d[k]) == 0 for k in ("period", "cot", "clearance"))


COT_RTOL = 2e-3  # steady state after 8 s (10 steps); on an exactly periodic gait it would be exact


def test_cost_of_transport_equals_sin_slope_on_the_settled_pin_gait():
    """Energy dissipated per step / (weight x distance) = sin|slope| (energy identity of passive gait):
    an independent check of the dissipated-power bookkeeping against the potential energy released."""
    from jaxwalk.initial import initial_state
    from jaxwalk.params import WalkerConfig
    from jaxwalk.presets import default_params
    from jaxwalk.simulate import simulate

    p = default_params(slope_deg=-1.0)
    tr = simulate(p, initial_state(p, "pin"), WalkerConfig(knee="pin"), t_final=8.0, out_dt=0.002)
    weight = float(p.M + 2 * (p.m_f + p.m_t)) * float(p.g)
    cot, spread = steady_state(step_descriptors(tr, weight))["cot"]
    assert spread < 1e-4  # settled
    assert abs(cot - np.sin(abs(float(p.slope)))) < COT_RTOL * np.sin(abs(float(p.slope)))
