"""The step map's touchdown interpolant (:func:`jaxwalk.step_map._hermite`), against closed forms."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxwalk.step_map import _hermite

H = 1e-4


def _dense_from(pos, e, t0):
    vel = jax.grad(pos)
    acc = jax.grad(vel)
    ends = jnp.array([t0, t0 + H])
    col = lambda f: jnp.stack([f(t)[None] for t in ends])  # noqa: E731
    return _hermite(
        col(pos), col(vel), col(acc), jnp.stack([e(t) for t in ends]), jax.vmap(jax.grad(e))(ends), H
    )


def test_hermite_reproduces_quintic_positions_and_cubic_velocities_exactly():
    # positions: the quintic Hermite of (q, v, a); velocities and dissipated energy: cubic Hermites
    e = lambda t: 1.0 + 2.0 * t - 3e3 * t**2 + 4e7 * t**3  # noqa: E731
    quintic = jnp.array([0.3, -1.2, 4.0, 2e3, -5e6, 7e9])
    quartic = quintic[:5]
    for c in (quintic, quartic):
        pos = lambda t, c=c: sum(ci * t**i for i, ci in enumerate(c))  # noqa: E731
        vel = jax.grad(pos)
        for t0 in (0.0, 0.37):
            dense = _dense_from(pos, e, t0)
            for tau in (0.0, 0.3 * H, 0.5 * H, 0.77 * H, H):
                q, v, d = dense(jnp.asarray(tau))
                np.testing.assert_allclose(q[0], pos(t0 + tau), rtol=1e-12)
                np.testing.assert_allclose(d, e(t0 + tau), rtol=1e-12)
                err = abs(float(v[0] - vel(t0 + tau)))
                if c.shape[0] == 5:  # a cubic velocity is reproduced (to round-off)
                    assert err <= 1e-10 * abs(float(vel(t0 + tau)))
                elif t0 == 0.0:  # else the cubic Hermite's bound h^4 / 384 max|v|, v = 120 c5
                    assert err <= H**4 / 384 * 120 * float(c[5]) * 1.001
                    assert tau in (0.0, H) or err >= 0.3 * H**4 / 384 * 120 * float(c[5])  # it is cubic


def test_hermite_end_derivatives_are_the_samples():
    # consecutive intervals join with C1 positions and velocities: at both ends dq/dtau = v, dv/dtau = a
    pos = lambda t: 0.3 - 1.2 * t + 4.0 * t**2 + 2e3 * t**3 - 5e6 * t**4 + 7e9 * t**5  # noqa: E731
    vel, t0 = jax.grad(pos), 0.37
    acc = jax.grad(vel)
    dense = _dense_from(pos, lambda t: t, t0)
    for tau, t in ((0.0, t0), (H, t0 + H)):
        _, (dq, dv, _) = jax.jvp(dense, (jnp.asarray(tau),), (jnp.asarray(1.0),))
        np.testing.assert_allclose(dq[0], vel(t), rtol=1e-9)
        np.testing.assert_allclose(dv[0], acc(t), rtol=1e-9)


def test_hermite_velocities_do_not_amplify_position_round_off():
    """Regression: velocities from the quintic's derivative contained (q[1] - q[0]) / h, so an error
    of 1e-12 in a position sample moved them by ~2e-8 (1.9e-12 / h at tau = h / 2): that is how the
    step map's Jacobian picked up ~3e-7 of noise from its sampled tangents."""
    q = jnp.array([[0.2], [0.2 + 5e-5]])
    v = jnp.array([[0.5], [0.5]])
    a = jnp.zeros((2, 1))
    z = jnp.zeros(2)
    tau = jnp.asarray(0.5 * H)
    base = _hermite(q, v, a, z, z, H)(tau)
    bumped = _hermite(q.at[1, 0].add(1e-12), v, a, z, z, H)(tau)
    assert abs(float(bumped[0][0] - base[0][0])) <= 1e-12  # positions move by at most the error
    assert abs(float(bumped[1][0] - base[1][0])) <= 1e-15  # velocities do not depend on the positions


def test_swing_clearance_is_a_soft_minimum_over_the_passing_window():
    from jaxwalk.step_map import CLEARANCE_TEMPERATURE as T
    from jaxwalk.step_map import swing_clearance

    n, step = 2001, 0.3
    s = np.linspace(0.0, 1.0, n)
    swing_x = -step + 2 * step * s  # from a step behind the stance foot (at 0) to a step ahead
    height = 4e-5 + 2e-3 * (s - 0.5) ** 2  # lowest (40 um) as it passes the stance foot
    height[:50] = height[-50:] = -1e-3  # lift-off / touchdown below it: outside the window
    lp = np.zeros((n, 2, 2))
    lp[:, 1, 0], lp[:, 1, 1] = swing_x, height
    before = np.ones(n, bool)
    c = float(swing_clearance(jnp.asarray(lp), jnp.asarray(before)))
    # soft minimum: below the sampled minimum by at most T log(#samples within a few T of it)
    near = np.abs(swing_x) <= 0.25 * step
    m = height[near].min()
    assert m - T * np.log(near.sum()) <= c <= m
    assert c > m - 5 * T
    # samples after the touchdown do not count
    lp2 = lp.copy()
    lp2[n // 2 + 1 :, 1, 1] = -1.0
    before2 = np.arange(n) <= n // 2
    assert float(swing_clearance(jnp.asarray(lp2), jnp.asarray(before2))) == pytest.approx(c, abs=2 * T)
    # and it is differentiable: d c / d (uniform lift) = 1
    g = jax.grad(lambda dy: swing_clearance(jnp.asarray(lp).at[:, 1, 1].add(dy), jnp.asarray(before)))(0.0)
    assert float(g) == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("accel", [-300.0, 0.0, 300.0])  # [rad/s^2] the knee speeding up or slowing
def test_align_strike_starts_the_strike_steps_on_the_level_whatever_their_phase(accel):
    """A knee closing at 3 rad/s: whatever the steps' phase before (12 starting angles), the step
    sequence of :func:`jaxwalk.step_map.align_strike` reaches the level ``ALIGN_WIDTHS`` widths
    above the kneecap without stepping past it, within 3 extra steps, and the steps from it on fall on
    ``t_a + k h`` (to 1e-12 s), so what the strike's steps see does not depend on that phase."""
    from jaxwalk.presets import default_params
    from jaxwalk.step_map import ALIGN_WIDTHS, align_strike

    p = default_params(-1.0)
    h = float(p.dt)
    level = ALIGN_WIDTHS * float(p.knee_width)
    v = 3.0

    def knee(t):  # swing knee closing; the stance knee rests in its kneecap
        th = level + 0.01 - v * t - 0.5 * accel * t * t
        return jnp.array([th, -1e-4]), jnp.array([-v - accel * t, 0.0])

    t_a = (-v + np.sqrt(v * v + 2 * accel * 0.01)) / accel if accel else 0.01 / v
    for phase in np.linspace(0.0, h, 12, endpoint=False):
        t, times = -phase, []
        while t < t_a + 3 * h:
            th, thd = knee(t)
            t = t + float(align_strike(jnp.asarray(h), th, thd, p))
            times.append(t)
        times = np.array(times)
        before, after = times[times < t_a - 1e-13], times[times >= t_a - 1e-13]
        n_regular = int(np.ceil((t_a + phase) / h))  # steps of h alone up to the level
        assert len(before) <= n_regular + 3, (phase, len(before), n_regular)
        k = np.round((after - t_a) / h)  # the step landing on the level may end 1e-14 s either side
        assert k[0] in (0.0, 1.0) and np.all(np.diff(k) == 1.0), (phase, after - t_a)
        np.testing.assert_allclose(after - t_a, h * k, atol=1e-12)


def test_align_strike_leaves_other_steps_alone():
    """Knees opening, slow, or already past the level keep the step they were given."""
    from jaxwalk.presets import default_params
    from jaxwalk.step_map import ALIGN_WIDTHS, STEP_MAX, align_strike

    p = default_params(-1.0)
    level = ALIGN_WIDTHS * float(p.knee_width)
    for th, thd in (
        ([0.01, -1e-4], [3.0, 0.0]),  # opening
        ([0.01, -1e-4], [-0.1, 0.0]),  # closing slower than KNEE_FAST
        ([0.5 * level, -1e-4], [-3.0, 0.0]),  # past the level: in the strike
        ([0.2, -1e-4], [-3.0, 0.0]),  # far: 66 ms from the level
    ):
        got = float(align_strike(jnp.asarray(STEP_MAX), jnp.array(th), jnp.array(thd), p))
        assert got == STEP_MAX, (th, thd, got)
