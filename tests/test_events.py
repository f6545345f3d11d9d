"""Step events on hand-made signals with known crossing times (to one output interval: the load
ramps have kinks where they leave zero, so linear interpolation is exact only to one sample)."""

from types import SimpleNamespace

import numpy as np

from jaxwalk.events import heel_strikes, knee_strikes, step_events, toe_offs

DT = 1e-3
PERIOD = 0.75  # [s]
OVERLAP = 0.05  # [s] both feet loaded after each strike
KNEE_STRIKE_PHASE = 0.6  # swing knee reaches its stop at this fraction of the step
T0 = 0.1  # [s] first heel strike
RAMP = 0.02  # [s] load ramps (several samples long)


def _signals(n_steps=4):
    """Foot f is loaded on [k P, (k + 1) P + OVERLAP) for its steps k (alternating), with linear ramps
    of RAMP seconds at both ends; the swing knee angle is a half sine that returns to 0 at
    KNEE_STRIKE_PHASE."""
    t = np.arange(0.0, T0 + n_steps * PERIOD + 1e-9, DT) + 0.0003  # off-grid events
    fn = np.zeros((len(t), 2))
    q = np.zeros((len(t), 6))
    cp = np.zeros((len(t), 2, 2))
    for k in range(n_steps):
        f = k % 2
        on, off = T0 + k * PERIOD, T0 + (k + 1) * PERIOD + OVERLAP
        ramp = np.clip((t - on) / RAMP, 0, 1) * np.clip((off - t) / RAMP, 0, 1)
        fn[:, f] = np.maximum(fn[:, f], 100.0 * ramp)
        s = 1 - f
        ph = (t - on) / PERIOD
        swing = (ph >= 0) & (ph < 1)
        q[swing, 3 + 2 * s] = np.where(
            ph[swing] < KNEE_STRIKE_PHASE, 0.5 * np.sin(np.pi * ph[swing] / KNEE_STRIKE_PHASE), -0.01
        )
        cp[t >= on - RAMP, f, 0] = k * 0.3  # the foot is in place before it strikes
    grf = np.stack([np.zeros_like(fn), fn], axis=-1)
    return SimpleNamespace(t=t, grf=grf, q=q, contact_pos=cp)


def test_heel_strikes_and_toe_offs_at_known_times():
    tr = _signals()
    ts, feet = heel_strikes(tr)
    # the threshold 0.3 N is reached 0.3 % of the ramp after the nominal time
    np.testing.assert_allclose(ts, T0 + np.arange(4) * PERIOD + 0.003 * RAMP, atol=DT)
    np.testing.assert_array_equal(feet, [0, 1, 0, 1])
    to, tf = toe_offs(tr)
    # the 4th toe-off is past the end of the signal
    np.testing.assert_allclose(to, T0 + (np.arange(3) + 1) * PERIOD + OVERLAP - 0.003 * RAMP, atol=DT)
    np.testing.assert_array_equal(tf, [0, 1, 0])


def test_knee_strikes_and_step_records():
    tr = _signals()
    ks, legs = knee_strikes(tr)
    assert len(ks) == 4
    np.testing.assert_allclose(ks, T0 + (np.arange(4) + KNEE_STRIKE_PHASE) * PERIOD, atol=DT)
    np.testing.assert_array_equal(legs, [1, 0, 1, 0])  # the swing leg of each step
    steps = step_events(tr)
    assert len(steps) == 3
    for k, s in enumerate(steps):
        assert s["stance"] == k % 2 and s["swing"] == 1 - k % 2
        assert abs(s["end"] - s["start"] - PERIOD) < 1e-9
        np.testing.assert_allclose(s["knee_strike"] - s["start"], KNEE_STRIKE_PHASE * PERIOD, atol=DT)
        # the swing foot lifted off at the end of the previous double stance, OVERLAP after the strike
        if k > 0:
            np.testing.assert_allclose(s["toe_off"] - s["start"], OVERLAP, atol=DT)
        np.testing.assert_allclose(s["contact_start"][0], k * 0.3)


def test_chatter_is_merged():
    tr = _signals(2)
    fn = tr.grf[:, :, 1]
    i = np.searchsorted(tr.t, T0 + 0.01)
    fn[i : i + 3, 0] = 0.0  # the loaded foot bounces off for 3 ms right after its strike
    ts, _ = heel_strikes(tr)
    assert len(ts) == 2
