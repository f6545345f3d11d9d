"""The walker's step-to-step (Poincare) map on the touchdown section, for periodic gaits.

Section: the instant the swing foot's lowest point descends through the section height ``SECTION_WIDTHS
* pen_width`` (0.2 mm for the defaults) with its contact switched on (with ``WalkerConfig.scuff_gate``:
its knee extended below ``scuff_angle``): just before heel strike, where the smoothed ground force is
still 3e-14 N, so the section is a smooth event of the smooth free-swing motion. At y = 0 the softplus
ramp of the force is already steep (0.2 N and rising e-fold per 7 um): a section there made the map
rough in the parameters at the 1e-9 s level (measured: cubic fits of the swing knee's velocity at the
touchdown over slopes 2e-6 rad apart left 6.7e-6 rad/s residuals, against 5e-13 rad/s ten samples
earlier), too rough for central differences. The push-only four-bar walker's swing foot passes a
fraction of a millimetre below ground level mid-swing, while its flexed knee keeps its contact off (the
scuffing gate): that crossing is not a touchdown.

Reduced state on the section, legs relabelled so that leg 1 is the one touching down:
``x = [theta_1f, theta_1k, theta_2f, theta_2k, xd_h, yd_h, theta_1f', theta_1k', theta_2f', theta_2k']``.
x_h is removed (translation invariance: leg 1 touches down at x = 0) and y_h follows from the section
constraint (leg 1's lowest point at the section height), so no trivial Floquet multiplier remains.

The map integrates with steps whose size is a function of the time and the state (:func:`step_size`,
:func:`jaxwalk.simulate.simulate_state_steps`), smooth but for the landing on a knee strike's level
(:func:`align_strike`, where the step sequences on either side of a switch join), so the map is a
smooth function of ``x`` and of the parameters (an error-controlled step sequence would make it
piecewise smooth and cap Newton's residual near the tolerance), while its steps follow the motion:
``p.dt`` (0.1 ms) where a foot meets or leaves the ground or a knee strikes or unlocks, a knee strike's
steps starting on a level just above its kneecap, ``STEP_CREEP`` (0.5 ms) while a knee creeps out of
its kneecap, up to ``STEP_MAX`` (2 ms) in free swing. It stops integrating at the
next touchdown, locates it between two samples by Newton on a Hermite interpolant of the samples
(:func:`_hermite`: C1 when the touchdown moves to the next sample), and relabels the legs.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from jaxwalk.kinematics import lowest_points
from jaxwalk.params import WalkerConfig, WalkerParams
from jaxwalk.simulate import make_state, prepare, simulate_state_steps
from jaxwalk.walker import acceleration

N_REDUCED = 10
# Every integration step is a sample searched for the touchdown, and the touchdown is interpolated
# within one integration step (with 10 steps per sample and a Radau event step the map jumped by that
# step's local error whenever the touchdown moved into the next sample: central differences of the
# period in the slope were 4e-3 off the implicit derivative at h = 1e-4 rad).
N_STEPS = 4000  # integration steps (samples) at most; the default gaits at -1 deg take 1146 (pin) and 1288
FIXED_STEPS = 12000  # fixed steps of p.dt covering T_MAX (the reference, ``graded=False``)
T_MAX = 1.2  # [s] no touchdown by then: none found (default steps take 0.72-0.78 s)
STEP_MAX = 2e-3  # [s] longest integration step (free swing)
#: [s] steps of p.dt until this long after the section (the heel strike and the trailing foot's
#: lift-off), then a smooth ramp of width IMPACT_RAMP to the steps of :func:`step_size`
IMPACT_WINDOW, IMPACT_RAMP = 30e-3, 1e-3
LOOK_AHEAD = 10e-3  # [s] a foot's gap or a knee's angle is predicted this far ahead
#: [m] the swing foot's predicted gap below which steps are p.dt, and the width of that gate
GAP_NEAR, GAP_WIDTH = 2e-3, 2.5e-4
#: [rad] a knee's predicted angle below which it is near its kneecap, and the gate's width
KNEE_NEAR, KNEE_WIDTH = 3e-2, 5e-3
#: [rad/s] a knee near its kneecap moving faster than this is striking or unlocking (steps p.dt), and
#: the gate's width
KNEE_FAST, KNEE_FAST_WIDTH = 0.3, 0.05
#: [rad/s] a knee near its kneecap moving faster than this is creeping out of it (steps STEP_CREEP)
KNEE_CREEP, KNEE_CREEP_WIDTH = 0.02, 5e-3
STEP_CREEP = 5e-4  # [s]
#: a knee closing on its kneecap faster than KNEE_FAST lands a step on the level ALIGN_WIDTHS kneecap
#: smoothing widths (``p.knee_width``) above it (:func:`align_strike`), aiming this fraction of a
#: ``p.dt``-long step short (the linear prediction's error is ~1e-3 of such a step); it is landed when
#: the predicted time to it is below ALIGN_DONE [s]
ALIGN_WIDTHS, ALIGN_SHORT, ALIGN_DONE = 15.0, 0.02, 1e-9
T_MIN = 0.3  # [s] the swing foot leaves the ground and flexes first: ignore earlier crossings
EVENT_NEWTON = 8  # Newton iterations on the time within the sample interval locating the touchdown
SECTION_WIDTHS = 20.0  # section height in ground-smoothing widths (the force scales as exp(-1.5 y / w))
#: [m] temperature of the swing-foot clearance's soft minimum (:func:`swing_clearance`)
CLEARANCE_TEMPERATURE = 1e-6
#: the clearance window: the swing foot within this fraction of the step length of the stance foot
CLEARANCE_WINDOW = 0.25
_SWAP = jnp.array([0, 1, 4, 5, 2, 3])


def smooth_config(config: WalkerConfig) -> WalkerConfig:
    """``config`` with the same-step Newton retry (``retry_same_step``): fixed-step results then stay
    smooth in the parameters (used by the step map and by objectives built on its section)."""
    return dataclasses.replace(config, retry_same_step=True)


def section_height(p: WalkerParams):
    """Height of the section [m]: the swing foot's lowest point there, descending, is a touchdown."""
    return SECTION_WIDTHS * p.pen_width


def _hermite(q, v, a, d, pd, h):
    """Dense output on one sample interval [0, h] from its two end samples (leading axis 2).

    Positions: the quintic Hermite interpolant of (q, v, a) at both ends; velocities: the cubic
    Hermite interpolant of (v, a); dissipated energy: the cubic Hermite of (d, pd). Matching values
    *and* derivatives at the samples, consecutive intervals join with continuous first derivatives, so
    the map is C1 in the state and the parameters when the touchdown moves from one interval to the
    next (a Radau step of the touchdown's length is not: its derivative in the length differs from the
    vector field by the step's O(h^3) error, and the map had kinks that broke central differences at
    the 1e-4 level).

    *Why not the quintic's derivative for the velocities*: it contains (q[1] - q[0]) / h, which
    multiplies the round-off of the position samples by 1 / h = 1e4. The sampled position tangents
    carry ~1.5e-11 of round-off after the 7200 steps of a four-bar step (3e-13 of their size), so the
    step map's Jacobian J had ~3e-7 of noise in its velocity rows, and the spectral radius jumped by
    ~5e-8 when x moved by 1e-14 (measured; the map itself stayed smooth to 2e-13). The cubic of (v, a)
    divides by nothing: the same accuracy order as the Radau steps (O(h^4) locally against their
    O(h^3)).
    Returns ``tau -> (q, v, dissipated)``.
    """

    def pos(tau):
        s = tau / h
        s2, s3 = s * s, s * s * s
        s4, s5 = s3 * s, s3 * s2
        w = (
            1 - 10 * s3 + 15 * s4 - 6 * s5,
            h * (s - 6 * s3 + 8 * s4 - 3 * s5),
            h * h * (s2 - 3 * s3 + 3 * s4 - s5) / 2,
            10 * s3 - 15 * s4 + 6 * s5,
            h * (-4 * s3 + 7 * s4 - 3 * s5),
            h * h * (s3 - 2 * s4 + s5) / 2,
        )
        return w[0] * q[0] + w[1] * v[0] + w[2] * a[0] + w[3] * q[1] + w[4] * v[1] + w[5] * a[1]

    def cubic(tau, y, dy):
        s = tau / h
        s2, s3 = s * s, s * s * s
        return (
            (1 - 3 * s2 + 2 * s3) * y[0]
            + h * (s - 2 * s2 + s3) * dy[0]
            + (3 * s2 - 2 * s3) * y[1]
            + h * (s3 - s2) * dy[1]
        )

    def dense(tau):
        return pos(tau), cubic(tau, v, a), cubic(tau, d, pd)

    return dense


def step_size(t, q, qd, p: WalkerParams, knee: str):
    """Integration step [s] of the step map at time ``t`` after the section and state (q, qd).

    ``p.dt`` (the fixed step of the rollouts, 0.1 ms) through every event, ``STEP_CREEP`` (0.5 ms)
    while a knee creeps slowly out of its kneecap, ``STEP_MAX`` (2 ms) in free swing, switched by
    smooth gates in [0, 1]: the event gate closes before ``IMPACT_WINDOW`` (the heel strike's
    transient: the foot's stick-slip under the regularised friction makes larger steps' Newton
    iterations diverge; and the trailing foot's lift-off), while the swing foot's gap predicted
    ``LOOK_AHEAD`` ahead is below ``GAP_NEAR`` (the touchdown; a low mid-swing clearance), and while a
    knee near its kneecap (predicted angle below ``KNEE_NEAR``) moves faster than ``KNEE_FAST`` (a knee
    strike or unlock); the creep gate while such a knee moves faster than ``KNEE_CREEP`` (a locked
    knee is slower).

    Smooth in (t, q, qd) and the parameters (then shortened by :func:`align_strike` so that a knee
    strike's steps start on a fixed level), so the map stays smooth. Through an event the gates are
    saturated (``h - p.dt`` ~1e-6 of ``STEP_MAX``), so the map's derivative carries almost no term
    from the step sizes' dependence on the state: a step size that varied during events (e.g. with a
    knee's angle on the kneecap's 1e-4 rad smoothing width) moved the map's spectral radius by 3 %.
    Measured on the default gaits at -1 deg (``benchmarks/step_map.py``): 1146 (pin) and 1288
    (four-bar) steps to the touchdown, against 7768 and 7730 fixed steps of 0.1 ms, which move the
    graded map's fixed points by 2.1e-6 and 5.4e-7 in one step.
    """
    lp, lv = jax.jvp(lambda qq: lowest_points(qq, p, knee), (q,), (qd,))
    gap = lp[1, 1] + LOOK_AHEAD * lv[1, 1]
    quiet = jax.nn.sigmoid((t - IMPACT_WINDOW) / IMPACT_RAMP) * jax.nn.sigmoid((gap - GAP_NEAR) / GAP_WIDTH)
    th, thd = q[jnp.array([3, 5])], qd[jnp.array([3, 5])]
    near = jax.nn.sigmoid((KNEE_NEAR - th - LOOK_AHEAD * thd) / KNEE_WIDTH)
    speed = jnp.sqrt(thd**2 + 1e-6)  # |theta_k'| smoothed at 1e-3 rad/s
    fast = jax.nn.sigmoid((speed - KNEE_FAST) / KNEE_FAST_WIDTH)
    creep = jax.nn.sigmoid((speed - KNEE_CREEP) / KNEE_CREEP_WIDTH)
    quiet = quiet * jnp.prod(1.0 - near * fast)
    calm = jnp.prod(1.0 - near * creep)
    h = p.dt + (STEP_CREEP - p.dt) * quiet + (STEP_MAX - STEP_CREEP) * quiet * calm
    return align_strike(h, th, thd, p)


def align_strike(h, th, thd, p: WalkerParams):
    """Step ``h`` [s] shortened so that a knee strike's steps have a fixed phase to its kneecap.

    A knee closing on its kneecap (``theta_k' < -KNEE_FAST``) at ``theta_k`` above the level
    ``theta_a = ALIGN_WIDTHS * p.knee_width`` (15 widths, 1.5e-3 rad: the kneecap's force there is
    e^-15 of its engaged value) takes at most the predicted time to reach that level,
    ``s = (theta_k - theta_a) / -theta_k'``, less ``ALIGN_SHORT * s^2 / p.dt`` (aiming short, so that
    the linear prediction does not step past the level: its error is ~0.5 |theta_k''| s^2 /
    |theta_k'|); the next steps' predictions converge on the level quadratically (~2 extra steps per
    strike), and once it is less than ``ALIGN_DONE`` (1e-9 s) away the step is ``s + h``, i.e. the
    steps through the strike start on the level: ``t_a + h, t_a + 2 h, ...``.

    *Why*: the kneecap engages across its 1e-4 rad width in 0.02-0.04 ms, shorter than the 0.1 ms
    steps through it, so the step map's discretisation error there depends on where the steps fall
    against the engagement. With steps of a smooth size only, that phase rotates with the design and
    the map's spectral radius carried a wrinkle of period ~0.02 in the link lengths' log (peak to peak
    4e-3 at -0.4 deg); a finer grid shrinks the wrinkle but not its slope. Landing on the level
    locks the phase: what the steps see then depends on the knee's speed at the strike, a smooth
    function of the design. The rules switch where their steps join (a step of length s reaches the
    level, one of ``s + h`` from it ends where the level's first step ends), so the map stays
    continuous; its steps before the level are in free motion, where their placement costs only the
    free motion's small discretisation error.
    """
    theta_a = ALIGN_WIDTHS * p.knee_width
    closing = (thd < -KNEE_FAST) & (th > theta_a)
    # finite stand-ins off the closing branch: an inf there makes its tangents NaN (inf * 0)
    s = jnp.where(closing, (th - theta_a) / jnp.where(closing, -thd, 1.0), 1.0)
    h_k = land_on_level(h, s, p.dt)
    return jnp.where(jnp.any(closing), jnp.min(jnp.where(closing, h_k, 1.0)), h)


def land_on_level(h, s, dt):
    """Step ``h`` [s] shortened to land on a level predicted ``s`` [s] ahead (the landing rule of
    :func:`align_strike`, shared with :func:`jaxwalk.impact.section_rigid_force`): at most ``s`` less
    ``ALIGN_SHORT * s^2 / dt`` (aimed short), and ``s + h`` once the level is within ``ALIGN_DONE``."""
    aim = s * (1.0 - ALIGN_SHORT * jnp.minimum(s / dt, 1.0))
    return jnp.where(s < ALIGN_DONE, s + h, jnp.minimum(h, aim))


def section_state(traj, i, foot: int):
    """Reduced section state from sample ``i`` of a trajectory, relabelled so ``foot`` is leg 1."""
    q, qd = traj.q[i], traj.qd[i]
    if foot == 1:
        q, qd = q[_SWAP], qd[_SWAP]
    return reduce(q, qd)


def full_state(x, p: WalkerParams, knee: str):
    """(q, qd) on the section from the reduced state x (leg 1 touching down above the origin)."""
    q0 = jnp.concatenate([jnp.zeros(2), x[:4]])
    lp = lowest_points(q0, p, knee)[0]
    return q0.at[0].set(-lp[0]).at[1].set(section_height(p) - lp[1]), x[4:]


def reduce(q, qd):
    """Reduced section state from (q, qd) (drops x_h and y_h)."""
    return jnp.concatenate([q[2:], qd])


def swing_clearance(lp, before):
    """Smooth minimum [m] of the swing foot's lowest point while it passes the stance foot.

    The soft minimum ``-T log sum exp(-y_k / T)`` (T = ``CLEARANCE_TEMPERATURE``, 1 um) of the swing
    foot's height (leg 2) over the samples ``before`` the touchdown at which its lowest point lies
    within ``CLEARANCE_WINDOW`` (a quarter) of the step length of the stance foot's (leg 1), the step
    length being the feet's distance on the section (sample 0): the window of
    :func:`jaxwalk.gait.step_descriptors`' ``clearance``, which excludes lift-off and touchdown. The
    minimum lies mid-window, so samples entering or leaving it change the sum by exp(-(mm / um)) only,
    and the value is a smooth function of the state and the parameters (the sampled minimum is not:
    it moves from sample to sample). It lies a few T below the sampled minimum. That holds where
    neighbouring samples differ by less than T: the step map samples every p.dt (0.1 ms) while the
    swing foot is predicted within ``GAP_NEAR`` (2 mm) of the ground (:func:`step_size`), and up to
    ``STEP_MAX`` (2 ms, ~10 um of height) apart above that, where the soft minimum follows the lowest
    sample (a clearance of millimetres, which no objective penalises). The four-bar
    walker's foot may pass below ground level there (negative clearance) while its flexed knee keeps
    its contact off.

    Args:
        lp: lowest points of both feet at every sample, (n, 2, 2) (leg, (x, y)).
        before: (n,) bool, the samples before the touchdown.
    """
    gap = jnp.abs(lp[:, 1, 0] - lp[:, 0, 0])
    near = before & (gap <= CLEARANCE_WINDOW * gap[0])
    y = jnp.where(near, -lp[:, 1, 1] / CLEARANCE_TEMPERATURE, -jnp.inf)
    return -CLEARANCE_TEMPERATURE * jax.nn.logsumexp(y)


def step_record(
    x,
    p: WalkerParams,
    config: WalkerConfig,
    n_steps: int = N_STEPS,
    graded: bool = True,
    strike_samples: int = 0,
) -> dict:
    """One step on the touchdown section: ``x`` -> the next touchdown, legs relabelled.

    Args:
        x: reduced section state (10,).
        p: parameters (``p.dt`` is the shortest integration step, :func:`step_size`).
        config: static configuration.
        n_steps: static; integration steps at most (a touchdown later than that, or than ``T_MAX``,
            is not found).
        graded: static; steps of :func:`step_size` (default), or fixed steps of ``p.dt`` (the
            reference of ``benchmarks/step_map.py``; pass ``n_steps=FIXED_STEPS``).
        strike_samples: static; also return the striking foot's (leg 1's) normal force at the
            first ``strike_samples + 1`` integration states (``strike_t``, ``strike_force`` [s, N]):
            the heel strike follows the section, at steps of ``p.dt`` (:func:`step_size`).
    Returns:
        dict: ``x_next`` (10,) = P(x); ``period`` [s]; ``dissipated`` [J] energy dissipated during the
        step; ``advance`` [m] hip displacement along the slope; ``found`` (a touchdown happened in the
        horizon); ``status`` (integrator status bits, :mod:`jaxwalk.simulate`); ``clearance`` [m]
        the swing foot's smooth minimum height mid-swing (:func:`swing_clearance`); ``steps`` the
        integration steps taken (to the sample after the touchdown). If no touchdown is
        found, ``x_next`` is NaN (callers flag it; :func:`jaxwalk.limit_cycle.find_fixed_point` then
        reports non-convergence).

    The touchdown time inside the bracketing sample interval is the root of the swing foot's height
    on the samples' Hermite interpolant (:func:`_hermite`), found by ``jax.lax.custom_root`` so that
    derivatives of the map (Floquet multipliers, implicit gradients) do not unroll its Newton.
    """
    knee = config.knee
    config = smooth_config(config)
    p = prepare(p, config)
    q, qd = full_state(x, p, knee)
    y_sec = section_height(p)

    def swing_height(st):
        return lowest_points(st.q, p, knee)[1, 1] - y_sec

    def touchdown(t0, y0, y1, q1):
        # the swing foot descends through the section between two samples (heights y0, y1 above it);
        # with the scuffing gate, its contact must be switched on (knee extended below scuff_angle):
        # the push-only four-bar walker's swing foot dips below ground level mid-swing while its
        # knee is flexed
        armed = q1[..., 5] < p.scuff_angle if config.scuff_gate else True
        return (t0 > T_MIN) & (y0 > 0) & (y1 <= 0) & armed

    def stop(before, after):
        crossed = touchdown(before.t, swing_height(before), swing_height(after), after.q)
        return crossed | (after.t > T_MAX)

    traj = simulate_state_steps(
        p,
        make_state(q, qd),
        config,
        n_steps,
        (lambda st: step_size(st.t, st.q, st.qd, p, knee)) if graded else (lambda st: p.dt),
        stop,
    )
    lp = jax.vmap(lambda qq: lowest_points(qq, p, knee))(traj.q)  # (n + 1, 2, 2)
    y = lp[:, 1, 1] - y_sec
    cross = touchdown(traj.t[:-1], y[:-1], y[1:], traj.q[1:])
    found = jnp.any(cross)
    k = jnp.argmax(cross)
    ends = jax.tree.map(lambda a: a[jnp.stack([k, k + 1])], traj)
    h = ends.t[1] - ends.t[0]
    acc, aux = jax.vmap(lambda qq, vv: acceleration(qq, vv, p, config))(ends.q, ends.qd)
    dense = _hermite(ends.q, ends.qd, acc, ends.dissipated, aux["p_diss"], h)

    def height(tau):
        return lowest_points(dense(tau)[0], p, knee)[1, 1] - y_sec

    def solve(f, tau_init):
        def newton(tau, _):
            g, dg = jax.jvp(f, (tau,), (jnp.ones_like(tau),))
            return jnp.clip(tau - g / dg, 0.0, h), None

        return jax.lax.scan(newton, tau_init, None, length=EVENT_NEWTON)[0]

    def tangent_solve(g, r):
        return r / jax.jvp(g, (jnp.zeros_like(r),), (jnp.ones_like(r),))[1]

    tau0 = jax.lax.stop_gradient(h * y[k] / (y[k] - y[k + 1]))
    tau = jax.lax.custom_root(height, tau0, solve, tangent_solve)
    q1, v1, diss = dense(tau)
    st_t = traj.t[k]
    x_next = reduce(q1[_SWAP], v1[_SWAP])
    extra = {}
    if strike_samples:
        head = jax.tree.map(lambda a: a[: strike_samples + 1], traj)
        grf = jax.vmap(lambda qq, vv: acceleration(qq, vv, p, config)[1]["grf"])(head.q, head.qd)
        extra = dict(strike_t=head.t, strike_force=grf[:, 0, 1])
    return dict(
        **extra,
        x_next=jnp.where(found, x_next, jnp.nan),
        period=st_t + tau,
        dissipated=diss,
        advance=q1[0] - q[0],
        found=found,
        status=traj.status[-1],
        clearance=swing_clearance(lp, jnp.arange(lp.shape[0]) <= k),
        steps=jnp.sum(traj.t[1:] > traj.t[:-1]),
    )


def step_map(x, p: WalkerParams, config: WalkerConfig, n_steps: int = N_STEPS):
    """Touchdown to next touchdown, legs relabelled: ``(P(x), period [s])`` (see :func:`step_record`)."""
    r = step_record(x, p, config, n_steps)
    return r["x_next"], r["period"]
