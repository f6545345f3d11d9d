"""The rigid-comparable heel-strike force (jaxwalk.impact): the Hunt-Crossley restitution, the force read
at delays after a strike, and its convergence in the plastic stiff limit (slow)."""

from types import SimpleNamespace

import numpy as np
import pytest

from jaxwalk import impact


def _bounce(cv0: float, dt: float = 1e-4) -> float:
    """Restitution of m x'' = -k x^1.5 max(1 + c x', 0) by RK4 in units m = k = v0 = 1 (x: penetration)."""

    def acc(x, v):
        return -(max(x, 0.0) ** 1.5) * max(1.0 + cv0 * v, 0.0)

    x, v = 0.0, 1.0
    for _ in range(2_000_000):
        k1 = (v, acc(x, v))
        k2 = (v + 0.5 * dt * k1[1], acc(x + 0.5 * dt * k1[0], v + 0.5 * dt * k1[1]))
        k3 = (v + 0.5 * dt * k2[1], acc(x + 0.5 * dt * k2[0], v + 0.5 * dt * k2[1]))
        k4 = (v + dt * k3[1], acc(x + dt * k3[0], v + dt * k3[1]))
        x += dt * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]) / 6
        v += dt * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]) / 6
        if x < 0.0:
            return -v
    raise AssertionError("the mass did not leave the ground")


@pytest.mark.parametrize("cv0", [0.1, 1.5, 3.9, 30.0])
def test_hunt_crossley_restitution_equals_a_direct_integration(cv0):
    # 3.9: the default walker's heel (c_ground 10 s/m, v0 0.39 m/s); the integration stops one step
    # after lift-off, so it agrees to its step's order, not better
    assert impact.hc_restitution(cv0) == pytest.approx(_bounce(cv0), abs=2e-4)


def test_hunt_crossley_restitution_limits_and_bad_input():
    # small damping: the linearised law e = 1 - (2/3) c v0 (Hunt and Crossley 1975)
    assert impact.hc_restitution(1e-4) == pytest.approx(1 - 2e-4 / 3, abs=1e-8)
    # large damping: e c v0 -> 1 (the foot leaves when the damping factor 1 - c v vanishes)
    assert impact.hc_restitution(1e4) * 1e4 == pytest.approx(1.0, abs=1e-3)
    assert impact.hc_restitution(0.0) == 1.0
    with pytest.raises(ValueError, match="c \\* v0"):
        impact.hc_restitution(float("nan"))


def _strike(dt=1e-5, t_end=0.05):
    """A trajectory-like record: foot 0 touches at t = 10 ms (approach 0.4 m/s), its force then rises
    linearly at 1e4 N/s; foot 1 stays off."""
    t = np.arange(0.0, t_end, dt)
    fn = np.where(t > 0.01, 1e4 * (t - 0.01), 0.0)
    grf = np.zeros((len(t), 2, 2))
    grf[:, 0, 1] = fn
    pos = np.zeros((len(t), 2, 2))
    pos[:, 0, 1] = np.where(t < 0.01, 0.4 * (0.01 - t), -1e-5)
    pos[:, 1, 1] = 0.05
    vel = np.zeros((len(t), 2, 2))
    vel[:, 0, 1] = np.where(t < 0.01, -0.4, 0.0)
    return SimpleNamespace(t=t, grf=grf, contact_pos=pos, contact_vel=vel)


def test_post_impact_force_reads_the_force_at_the_delays_after_the_strike():
    tr = _strike()
    h = impact.post_impact_force(tr, delays=(1e-3, 2e-3, 0.1))
    # the strike is the force's crossing of the events threshold (0.3 N): 0.01 + 3e-5 s
    assert h["strikes"] == pytest.approx([0.01003], abs=1e-9) and list(h["foot"]) == [0]
    assert h["force"][0, :2] == pytest.approx([10.3, 20.3], abs=1e-6)
    assert np.isnan(h["force"][0, 2])  # past the trajectory's end
    assert h["v0"] == pytest.approx([0.4])


def test_post_impact_force_refuses_coarse_samples_bad_delays_and_no_strike():
    with pytest.raises(ValueError, match="too coarse"):
        impact.post_impact_force(_strike(dt=1e-3), delays=(1e-3,))
    tr = _strike()
    for bad in ((), (0.0,), (-1e-3,), (float("nan"),)):
        with pytest.raises(ValueError, match="delays must be positive"):
            impact.post_impact_force(tr, delays=bad)
    tr.grf[:] = 0.0
    with pytest.raises(ValueError, match="no heel strike"):
        impact.post_impact_force(tr)


def test_rigid_limit_refuses_bad_stiffnesses_and_damping():
    with pytest.raises(ValueError, match="ks must be positive"):
        impact.rigid_limit(ks=())
    with pytest.raises(ValueError, match="ks must be positive"):
        impact.rigid_limit(ks=(1e9, -1.0))
    with pytest.raises(ValueError, match="c_ground must be"):
        impact.rigid_limit(c_ground=float("nan"))


@pytest.mark.slow
def test_post_impact_force_converges_in_the_plastic_stiff_limit():
    """From 2 ms after the strike on, the plastic stiff contact's force changes by < 5 % over its last
    decade of stiffness (1e9 -> 1e10 N/m^1.5), both knees (measured: 0.3 % / 2.7 % at 2 ms, 0.1 % / 1.0 %
    at 3 ms; at 1 ms 13 % / 4 %, the impact's own tail): the rigid-comparable force exists there.
    The default damping's stiff limit is no plastic impact: restitution 0.25 at the heel's 0.39 m/s."""
    r = impact.rigid_limit()
    d = list(r["delays"])
    late = [d.index(x) for x in (2e-3, 3e-3, 5e-3)]
    for knee in ("pin", "fourbar"):
        assert all(s == "ok" for s in r[knee]["status"]), r[knee]["status"]
        assert np.all(r["change"][knee][late] < 0.05), (knee, r["change"][knee])
        assert np.all(r[knee]["restitution"] < 0.01)
        # a stance foot carries about the walker's weight (6 kg: 58.9 N) once the impact is over
        assert 45.0 < r[knee]["force"][-1][d.index(10e-3)] < 60.0
    assert 0.2 < r["default_restitution"] < 0.3


def test_gait_rigid_force_refuses_a_bad_state_and_times():
    from jaxwalk.params import WalkerConfig
    from jaxwalk.presets import default_params

    p, cfg = default_params(-1.0), WalkerConfig(knee="fourbar")
    with pytest.raises(ValueError, match=r"x must be a finite \(10,\)"):
        impact.gait_rigid_force(p, cfg, np.zeros(9), 0.7)
    with pytest.raises(ValueError, match="x must be a finite"):
        impact.gait_rigid_force(p, cfg, np.full(10, np.nan), 0.7)
    with pytest.raises(ValueError, match="period"):
        impact.gait_rigid_force(p, cfg, np.zeros(10), 0.2)  # not after t_mid (0.3 s)


@pytest.mark.slow
def test_gait_rigid_force_of_the_periodic_gait_converges_and_carries_the_weight():
    """The rigid-comparable force of the four-bar's periodic gait at -1 deg (the heel strike after its
    touchdown section, on the plastic stiff contact): from 2 ms on it changes by < 5 % from 1e9 to
    1e10 N/m^1.5, and 10 ms after the strike the new stance foot carries about the walker's weight
    (58.9 N), as in :func:`rigid_limit`'s walks from rest."""
    from jaxwalk import periodic
    from jaxwalk.params import WalkerConfig
    from jaxwalk.presets import default_params

    p, cfg = default_params(-1.0), WalkerConfig(knee="fourbar")
    g = periodic.solve(p, cfg)
    assert bool(g.converged)
    r9, r10 = (impact.gait_rigid_force(p, cfg, g.x, g.period, k_ground=k) for k in (1e9, 1e10))
    d = r10["delays"]
    late = [d.index(x) for x in (2e-3, 3e-3, 5e-3, 10e-3)]
    change = np.abs(r10["force"] - r9["force"]) / np.abs(r10["force"])
    assert np.all(change[late] < 0.05), change
    assert 45.0 < r10["force"][d.index(10e-3)] < 60.0, r10["force"]
    assert r10["force"][d.index(impact.RIGID_DELAY)] > r10["force"][d.index(10e-3)]  # the impact's tail
    assert 0.3 < r10["v0"] < 0.5 and r10["status"] == "ok", r10


@pytest.mark.slow
def test_section_rigid_force_is_the_walk_from_mid_swing_and_smooth_in_the_state():
    """The differentiable rigid-comparable force (a 5 ms plastic walk from the touchdown section,
    steps phase-locked to the strike) against the reference walk from mid-swing
    (:func:`gait_rigid_force`) on the four-bar's periodic gait at -1 deg: within 0.2 % at 2 ms
    (measured 5e-4 at -0.4 deg on three designs); its jvp along a state and parameter direction
    equals central differences at 1e-5 within 1e-4 (the phase lock is what makes it smooth: with the
    steps on a fixed grid, the differences at 1e-5 and 1e-4 missed the jvp by up to 7 % and 100 %);
    a NaN state is flagged (NaN force, not found), not passed on as a number."""
    import jax
    import jax.numpy as jnp

    from jaxwalk import periodic
    from jaxwalk.params import WalkerConfig
    from jaxwalk.presets import default_params

    p, cfg = default_params(-1.0), WalkerConfig(knee="fourbar")
    g = periodic.solve(p, cfg)
    assert bool(g.converged)
    ref = impact.gait_rigid_force(p, cfg, g.x, g.period)
    f = jax.jit(lambda x, slope: impact.section_rigid_force(x, p.replace(slope=slope), cfg))
    r = f(g.x, jnp.asarray(p.slope, jnp.float64))
    assert bool(r["found"]) and int(r["status"]) == 0
    assert 1e-3 < float(r["strike_t"]) < 3e-3
    want = ref["force"][ref["delays"].index(impact.RIGID_DELAY)]
    assert float(r["force"]) == pytest.approx(want, rel=2e-3)
    dx = jnp.asarray(np.random.default_rng(0).normal(size=10) * 0.1)
    s0 = jnp.asarray(p.slope, jnp.float64)
    force = lambda x, s: f(x, s)["force"]  # noqa: E731
    _, d = jax.jit(lambda x, s: jax.jvp(force, (x, s), (dx, jnp.ones_like(s))))(g.x, s0)
    h = 1e-5
    fd = (float(force(g.x + h * dx, s0 + h)) - float(force(g.x - h * dx, s0 - h))) / (2 * h)
    assert abs(fd) > 1.0 and float(d) == pytest.approx(fd, rel=1e-4)
    bad = f(jnp.full(10, jnp.nan), s0)
    assert not bool(bad["found"]) and np.isnan(float(bad["force"]))
