"""The walker's step-to-step (Poincare) map on the touchdown section, for periodic gaits.

Section: the instant the swing foot's lowest point reaches the ground (y = 0, from above) - the start
of heel strike in the compliant model. It is a smooth event of a smooth vector field, unlike "the
normal force switches on" (a threshold of a steep function of the same quantity).

Reduced state on the section, legs relabelled so that leg 1 is the one touching down:
``x = [theta_1f, theta_1k, theta_2f, theta_2k, xd_h, yd_h, theta_1f', theta_1k', theta_2f', theta_2k']``.
x_h is removed (translation invariance: leg 1 touches down at x = 0) and y_h follows from the section
constraint (leg 1's lowest point at y = 0), so no trivial Floquet multiplier remains.

The map integrates with fixed steps (:func:`jaxwalk.simulate.simulate_steps`), so it is a smooth
function of ``x`` and of the parameters (an adaptive step sequence would make it piecewise smooth and
cap Newton's residual near the tolerance), locates the next touchdown between output samples by
Newton on the length of one extra Radau step, and relabels the legs.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxwalk.integrator import newton_lu, radau_step
from jaxwalk.kinematics import lowest_points
from jaxwalk.params import WalkerConfig, WalkerParams
from jaxwalk.simulate import make_state, simulate_steps
from jaxwalk.walker import acceleration, stiff_jacobian

N_REDUCED = 10
SAVE_EVERY = 10  # integration steps per sample searched for the touchdown
T_MIN = 0.3  # [s] the swing foot leaves the ground and flexes first: ignore earlier crossings
EVENT_NEWTON = 6  # Newton iterations on the sub-step length locating the touchdown
_SWAP = jnp.array([0, 1, 4, 5, 2, 3])


def section_state(traj, i, foot: int):
    """Reduced section state from sample ``i`` of a trajectory, relabelled so ``foot`` is leg 1."""
    q, qd = traj.q[i], traj.qd[i]
    if foot == 1:
        q, qd = q[_SWAP], qd[_SWAP]
    return reduce(q, qd)


def full_state(x, p: WalkerParams, knee: str):
    """(q, qd) on the section from the reduced state x (leg 1 touching down at the origin)."""
    q0 = jnp.concatenate([jnp.zeros(2), x[:4]])
    lp = lowest_points(q0, p, knee)[0]
    return q0.at[0].set(-lp[0]).at[1].set(-lp[1]), x[4:]


def reduce(q, qd):
    """Reduced section state from (q, qd) (drops x_h and y_h)."""
    return jnp.concatenate([q[2:], qd])


def step_map(x, p: WalkerParams, config: WalkerConfig, n_samples: int = 1000):
    """Touchdown to next touchdown, legs relabelled: x -> P(x), and the step period [s].

    Args:
        x: reduced section state (10,).
        p: parameters (``p.dt`` is the fixed step).
        config: static configuration.
        n_samples: static; the longest step searched is n_samples * SAVE_EVERY * p.dt (1 s at the
            default dt = 1e-4).
    Returns:
        (P(x) (10,), period [s]). If no touchdown happens within the horizon the result is NaN
        (callers flag it; :func:`jaxwalk.limit_cycle.find_fixed_point` then reports non-convergence).
    """
    knee = config.knee
    q, qd = full_state(x, p, knee)
    traj = simulate_steps(p, make_state(q, qd), config, n_samples, SAVE_EVERY)
    y = traj.contact_pos[:, 1, 1]
    cross = (traj.t[:-1] > T_MIN) & (y[:-1] > 0) & (y[1:] <= 0)
    found = jnp.any(cross)
    k = jnp.argmax(cross)
    qk, qdk, tk = traj.q[k], traj.qd[k], traj.t[k]
    acc = lambda a, b: acceleration(a, b, p, config)[0]  # noqa: E731
    a0 = acc(qk, qdk)
    guess = jnp.stack([a0, a0])
    h_sample = SAVE_EVERY * p.dt
    lu = jax.lax.stop_gradient(newton_lu(lambda a, b: stiff_jacobian(a, b, p, config), qk, qdk, h_sample))

    def advance(tau):
        q1, v1, *_ = radau_step(acc, qk, qdk, tau, guess, lu, 3 * config.newton_iters)
        return q1, v1

    def height(tau):
        return lowest_points(advance(tau)[0], p, knee)[1, 1]

    def newton(tau, _):
        g, dg = jax.jvp(height, (tau,), (jnp.ones_like(tau),))
        return jnp.clip(tau - g / dg, 0.0, 2.0 * h_sample), None

    tau0 = h_sample * y[k] / (y[k] - y[k + 1])
    tau, _ = jax.lax.scan(newton, tau0, None, length=EVENT_NEWTON)
    q1, v1 = advance(tau)
    x_next = reduce(q1[_SWAP], v1[_SWAP])
    return jnp.where(found, x_next, jnp.nan), tk + tau
