"""The simplest walking model (Garcia, Chatterjee, Ruina, Coleman 1998, J. Biomech. Eng. 120:281).

A point-mass hip on two massless legs with point feet (foot/hip mass ratio -> 0), units g = l = 1,
slope ``gamma`` [rad]. Between heel strikes (stance angle theta, swing angle phi between the legs):

    theta'' = sin(theta - gamma)
    phi''   = sin(theta - gamma) + (theta'^2 - cos(theta - gamma)) sin(phi)

Heel strike when phi = 2 theta (scuffing near phi = 0 ignored, as in the paper), then

    theta+ = -theta-,  theta'+ = cos(2 theta-) theta'-,  phi+ = -2 theta-,
    phi'+ = cos(2 theta-) (1 - cos(2 theta-)) theta'-.

The state right after heel strike is fixed by (theta, theta') (phi = 2 theta,
phi' = (1 - cos 2 theta) theta'), so the step map is 2-D with no trivial multiplier. It is the test
bed of the generic limit-cycle solver (:mod:`jaxwalk.limit_cycle`): Garcia et al. publish its stable
period-one gait at gamma = 0.009 (theta = 0.20031090049483, theta' = -0.19983247291764) and the loss of
stability (period doubling) near gamma = 0.015.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

PUBLISHED_GAMMA = 0.009
PUBLISHED_FIXED_POINT = (0.20031090049483, -0.19983247291764)

H = 1e-3  # RK4 step (dimensionless time); the step period is about 3.9
N_STEPS = 6000  # horizon 6.0 > any step period on 0 < gamma < 0.02
T_MIN = 0.5  # ignore the phi = 2 theta crossing at the very start (and scuffing near phi = 0)


def vector_field(y, gamma):
    """d/dt (theta, theta', phi, phi')."""
    th, thd, ph, phd = y
    s = jnp.sin(th - gamma)
    return jnp.stack([thd, s, phd, s + (thd**2 - jnp.cos(th - gamma)) * jnp.sin(ph)])


def _rk4(y, h, gamma):
    k1 = vector_field(y, gamma)
    k2 = vector_field(y + 0.5 * h * k1, gamma)
    k3 = vector_field(y + 0.5 * h * k2, gamma)
    k4 = vector_field(y + h * k3, gamma)
    return y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def post_strike_state(x):
    """Full state (theta, theta', phi, phi') right after heel strike from x = (theta, theta')."""
    th, thd = x
    return jnp.stack([th, thd, 2.0 * th, (1.0 - jnp.cos(2.0 * th)) * thd])


def step_map(x, gamma):
    """Heel strike to heel strike: x = (theta, theta') after one strike -> after the next.

    Fixed RK4 steps; the strike (first sign change of phi - 2 theta after T_MIN) is located within its
    step by Newton on the sub-step length (each iterate one RK4 step from the grid point before it), so
    the map is smooth in x and gamma and accurate to the RK4 error (~1e-12 here).
    """
    y0 = post_strike_state(x)

    def body(y, _):
        y1 = _rk4(y, H, gamma)
        return y1, y1

    _, ys = jax.lax.scan(body, y0, None, length=N_STEPS)
    ys = jnp.concatenate([y0[None], ys])
    g = ys[:, 2] - 2.0 * ys[:, 0]
    t = jnp.arange(N_STEPS + 1) * H
    cross = (t[1:] > T_MIN) & (g[:-1] < 0) & (g[1:] >= 0)
    k = jnp.argmax(cross)  # first crossing: strike between grid points k and k+1
    yk = ys[k]

    def newton(tau, _):
        y = _rk4(yk, tau, gamma)
        gd = vector_field(y, gamma)
        gval = y[2] - 2.0 * y[0]
        return tau - gval / (gd[2] - 2.0 * gd[0]), None

    tau, _ = jax.lax.scan(newton, 0.5 * H, None, length=6)
    th, thd, _, _ = _rk4(yk, tau, gamma)
    c = jnp.cos(2.0 * th)
    return jnp.stack([-th, c * thd])
