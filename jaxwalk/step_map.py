"""The walker's step-to-step (Poincare) map on the touchdown section, for periodic gaits.

Section: the instant the swing foot's lowest point reaches the ground (y = 0, from above) with its
contact switched on (its knee extended below ``scuff_angle``) - the start of heel strike in the
compliant model. (The four-bar walker's swing foot passes a fraction of a millimetre below ground level
mid-swing, while its flexed knee keeps its contact off; that crossing is not a touchdown.) It is a
smooth event of a smooth vector field, unlike "the
normal force switches on" (a threshold of a steep function of the same quantity).

Reduced state on the section, legs relabelled so that leg 1 is the one touching down:
``x = [theta_1f, theta_1k, theta_2f, theta_2k, xd_h, yd_h, theta_1f', theta_1k', theta_2f', theta_2k']``.
x_h is removed (translation invariance: leg 1 touches down at x = 0) and y_h follows from the section
constraint (leg 1's lowest point at y = 0), so no trivial Floquet multiplier remains.

The map integrates with fixed steps (:func:`jaxwalk.simulate.simulate_states`), so it is a smooth
function of ``x`` and of the parameters (an adaptive step sequence would make it piecewise smooth and
cap Newton's residual near the tolerance), locates the next touchdown between output samples by
Newton on the length of one extra Radau step, and relabels the legs.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxwalk.integrator import newton_lu
from jaxwalk.kinematics import lowest_points
from jaxwalk.params import WalkerConfig, WalkerParams
from jaxwalk.simulate import _advance, make_state, prepare, simulate_states
from jaxwalk.walker import stiff_jacobian

N_REDUCED = 10
# Every integration step is a sample searched for the touchdown, so the final (event) step is at most
# two integration steps long: with 10 steps per sample it was up to 1 ms, and the map jumped by that
# step's local error whenever the touchdown moved into the next sample (measured: central differences
# of the period in the slope 4e-3 off the implicit derivative at h = 1e-4 rad, noisy below).
SAVE_EVERY = 1
N_SAMPLES = 9000  # samples searched: 0.9 s at dt = 1e-4 (default steps take 0.72-0.76 s)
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


def step_record(x, p: WalkerParams, config: WalkerConfig, n_samples: int = N_SAMPLES) -> dict:
    """One step on the touchdown section: ``x`` -> the next touchdown, legs relabelled.

    Args:
        x: reduced section state (10,).
        p: parameters (``p.dt`` is the fixed step).
        config: static configuration.
        n_samples: static; the longest step searched is n_samples * SAVE_EVERY * p.dt (0.9 s at the
            default dt = 1e-4).
    Returns:
        dict: ``x_next`` (10,) = P(x); ``period`` [s]; ``dissipated`` [J] energy dissipated during the
        step; ``advance`` [m] hip displacement along the slope; ``found`` (a touchdown happened in the
        horizon); ``status`` (integrator status bits, :mod:`jaxwalk.simulate`). If no touchdown is
        found, ``x_next`` is NaN (callers flag it; :func:`jaxwalk.limit_cycle.find_fixed_point` then
        reports non-convergence).

    The touchdown time inside the bracketing sample interval is the root of the swing foot's height
    after one extra Radau step of length tau, found by ``jax.lax.custom_root`` so that derivatives of
    the map (Floquet multipliers, implicit gradients) need first derivatives of the step only.
    """
    knee = config.knee
    p = prepare(p, config)
    q, qd = full_state(x, p, knee)
    traj = simulate_states(p, make_state(q, qd), config, n_samples, SAVE_EVERY)
    y = jax.vmap(lambda qq: lowest_points(qq, p, knee)[1, 1])(traj.q)
    # a touchdown needs the swing foot's contact switched on (its knee extended below scuff_angle):
    # the four-bar walker's swing foot dips below ground level mid-swing while its knee is flexed
    armed = traj.q[1:, 5] < p.scuff_angle
    cross = (traj.t[:-1] > T_MIN) & (y[:-1] > 0) & (y[1:] <= 0) & armed
    found = jnp.any(cross)
    k = jnp.argmax(cross)
    st = jax.tree.map(lambda a: a[k], traj)  # its stage guess is the acceleration at the sample
    h_sample = SAVE_EVERY * p.dt
    lu = jax.lax.stop_gradient(newton_lu(lambda a, b: stiff_jacobian(a, b, p, config), st.q, st.qd, h_sample))

    def advance(tau):
        return _advance(p, config, st, tau, lu, 3 * config.newton_iters)

    def height(tau):
        return lowest_points(advance(tau)[0], p, knee)[1, 1]

    def solve(f, tau_init):
        def newton(tau, _):
            g, dg = jax.jvp(f, (tau,), (jnp.ones_like(tau),))
            return jnp.clip(tau - g / dg, 0.0, 2.0 * h_sample), None

        return jax.lax.scan(newton, tau_init, None, length=EVENT_NEWTON)[0]

    def tangent_solve(g, r):
        return r / jax.jvp(g, (jnp.zeros_like(r),), (jnp.ones_like(r),))[1]

    tau0 = jax.lax.stop_gradient(h_sample * y[k] / (y[k] - y[k + 1]))
    tau = jax.lax.custom_root(height, tau0, solve, tangent_solve)
    q1, v1, _, diss, *_ = advance(tau)
    x_next = reduce(q1[_SWAP], v1[_SWAP])
    return dict(
        x_next=jnp.where(found, x_next, jnp.nan),
        period=st.t + tau,
        dissipated=diss,
        advance=q1[0] - q[0],
        found=found,
        status=traj.status[-1],
    )


def step_map(x, p: WalkerParams, config: WalkerConfig, n_samples: int = N_SAMPLES):
    """Touchdown to next touchdown, legs relabelled: ``(P(x), period [s])`` (see :func:`step_record`)."""
    r = step_record(x, p, config, n_samples)
    return r["x_next"], r["period"]
