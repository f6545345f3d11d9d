"""Kneecap and ground contact laws: push-only, never negative, resting penetration, rolling."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxwalk import contact, feet
from jaxwalk.fourbar import rot
from jaxwalk.integrator import exact_jacobian, newton_lu, radau_step
from jaxwalk.presets import default_params

REST_RTOL = 0.01  # settled penetration vs (m g / k)^(2/3): issue requirement (1 %)
LEAK_TOL = 1e-6  # [N m] / [N]: kneecap torque with the knee flexed, contact force above the ground


def test_push_only_kneecap_never_pulls_and_is_off_when_flexed():
    p = default_params()
    th, thd = jnp.meshgrid(jnp.linspace(-0.1, 0.1, 81), jnp.linspace(-50.0, 50.0, 81))
    tau, _ = contact.kneecap_torque(th, thd, p, pull=False)
    assert float(tau.min()) >= 0.0
    assert float(jnp.max(jnp.where(th > 0.005, tau, 0.0))) < LEAK_TOL
    # engaged and at rest: the linear spring k * |theta_k|
    t, _ = contact.kneecap_torque(jnp.array(-0.01), jnp.array(0.0), p, pull=False)
    np.testing.assert_allclose(t, float(p.k_knee) * 0.01, rtol=1e-3)


def test_paper_kneecap_law_is_the_default_and_its_damper_pulls():
    """The paper's law (the default): tau = k pen - c theta_k_dot once engaged, < 0 when leaving fast."""
    from jaxwalk.params import WalkerConfig

    assert WalkerConfig().kneecap_pull is True and WalkerConfig().scuff_gate is False
    p = default_params()
    th, thd = jnp.array(-0.01), jnp.array(5.0)  # engaged (1e-2 rad >> knee_width), leaving the stop
    tau, el = contact.kneecap_torque(th, thd, p)
    np.testing.assert_allclose(tau, float(p.k_knee) * 0.01 - float(p.c_knee) * 5.0, rtol=1e-3)
    assert float(tau) < 0.0 < float(el)
    th, thd = jnp.meshgrid(jnp.linspace(0.005, 0.1, 20), jnp.linspace(-50.0, 50.0, 21))
    assert float(jnp.max(jnp.abs(contact.kneecap_torque(th, thd, p)[0]))) < LEAK_TOL  # off when flexed


def test_ground_force_never_negative_and_zero_above_ground():
    p = default_params()
    ys = jnp.linspace(-5e-3, 5e-3, 41)
    vs = jnp.linspace(-5.0, 5.0, 21)
    y, vt, vn = jnp.meshgrid(ys, vs, vs, indexing="ij")
    f, _ = jax.vmap(lambda a, b, c: contact.ground_force(a, jnp.stack([b, c]), p))(
        y.ravel(), vt.ravel(), vn.ravel()
    )
    assert float(f[:, 1].min()) >= 0.0
    above = y.ravel() > 1e-3
    assert float(jnp.abs(f[above]).max()) < LEAK_TOL
    # friction opposes sliding and never exceeds mu * F_n
    assert bool(jnp.all(f[:, 0] * vt.ravel() <= 0.0))
    assert bool(jnp.all(jnp.abs(f[:, 0]) <= float(p.mu) * f[:, 1] + 1e-12))


def test_gradients_finite_where_softplus_underflows():
    p = default_params()
    g = jax.grad(lambda y: contact.ground_force(y, jnp.zeros(2), p)[0][1])
    gg = jax.grad(g)
    for y in (0.05, 1e-3, 0.0, -1e-3):
        assert np.isfinite(float(g(y))) and np.isfinite(float(gg(y)))


def test_resting_contact_settles_at_predicted_penetration():
    """A 6 kg point mass on the ground settles at (m g / k)^(2/3) (k s^1.5 = m g)."""
    p = default_params()
    m, g = 6.0, float(p.g)

    def acc(q, v):
        f, _ = contact.ground_force(q[0], jnp.stack([0.0, v[0]]), p)
        return jnp.stack([f[1] / m - g])

    h = 2e-4
    jac = exact_jacobian(acc)

    def body(c, _):
        q, v, a = c
        q1, v1, a1, *_ = radau_step(acc, q, v, h, a, newton_lu(jac, q, v, h), 6)
        return (q1, v1, jnp.stack([a1[-1], a1[-1]])), None

    (q, v, _), _ = jax.jit(lambda c: jax.lax.scan(body, c, None, length=10000))(
        (jnp.array([0.002]), jnp.zeros(1), jnp.zeros((2, 1)))
    )
    predicted = (m * g / float(p.k_ground)) ** (2.0 / 3.0)
    assert abs(-float(q[0]) - predicted) < REST_RTOL * predicted
    assert abs(float(v[0])) < 1e-6


def test_arc_foot_rolls_by_radius_times_angle():
    """Rolling the arc foot without slip: its centre advances by R * angle, the contact stays at y = 0,
    and the contact material point has zero velocity (no slip) along the motion."""
    p = default_params()
    R = float(p.foot_a)
    ankle_rel = -feet.origin(p)  # ankle relative to the arc centre, tibia frame

    def ankle_of(theta):  # centre at (x0 - R theta, R): rolling on y = 0
        centre = jnp.stack([0.1 - R * theta, R])
        return centre + rot(theta, ankle_rel)

    for theta in (0.2, 0.0, -0.25):
        cp = feet.lowest_point(ankle_of(theta), theta, p)
        np.testing.assert_allclose(cp, [0.1 - R * theta, 0.0], atol=1e-12)
        psi = feet.contact_psi(theta, p)
        vel = jax.jacfwd(lambda t, s=psi: feet.foot_point(ankle_of(t), t, s, p))(theta)
        np.testing.assert_allclose(vel, [0.0, 0.0], atol=1e-12)
    c0 = ankle_of(0.2) - rot(0.2, ankle_rel)
    c1 = ankle_of(-0.25) - rot(-0.25, ankle_rel)
    np.testing.assert_allclose(c1[0] - c0[0], R * 0.45, rtol=1e-12)
