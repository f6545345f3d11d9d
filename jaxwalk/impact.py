"""The heel-strike force that a rigid model reports, and its compliant counterpart.

The paper's (the lab's) model has a rigid, perfectly plastic heel strike, and its "GRF peak" is the normal
multiplier of the new stance foot after the impact: a finite force, not the impulse. A compliant contact
approaches that model as it stiffens only if its impact is plastic too. The Hunt-Crossley law
(``contact.py``: F = k d^1.5 max(1 + c d', 0)) gives a mass hitting the ground at speed v0 a restitution
that depends on c v0 alone (:func:`hc_restitution`), whatever k: the stiff limit of a Hunt-Crossley
contact is a rigid impact with that restitution. The default contact (c = 10 s/m) meets the heel at
v0 ~ 0.39 m/s: e = 0.25, so as it stiffens the new stance foot rebounds and lands again, and no force
after the impact settles (benchmarks/README.md, Heel-strike force). With c = :data:`PLASTIC_C` the
restitution is below 0.01 and the force history after the impact converges as k grows:
:func:`post_impact_force` reads it at fixed delays after the strike, and :func:`rigid_limit` is the
study (both knees, the last decade of stiffness) that ``jaxwalk reproduce`` reports.

Two ways to read it on a periodic gait: :func:`gait_rigid_force` (host side, the reference) walks the
gait from mid-swing on the plastic stiff contact through the next heel strike; :func:`section_rigid_force`
(pure, traceable, differentiable: the design objective of :mod:`optimize.objectives`) starts the plastic
contact at the touchdown section itself, 3-5 ms before the force is read, in fixed steps.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxwalk.contact import ground_penetration
from jaxwalk.events import CONTACT_THRESHOLD, heel_strikes
from jaxwalk.kinematics import lowest_points
from jaxwalk.simulate import FATAL, make_state, prepare, simulate, simulate_state_steps, status_summary
from jaxwalk.step_map import N_REDUCED, full_state, land_on_level, smooth_config
from jaxwalk.walker import acceleration

#: Hunt-Crossley damping of the plastic stiff-limit study [s/m]: restitution 0.003 at the heel's 0.39 m/s
PLASTIC_C = 1000.0
#: stiffnesses of that study [N/m^1.5], up to where it is judged: the last decade (at 1e10 the walk
#: still runs, 2-5 s for 3.2 s simulated)
PLASTIC_KS = (1e7, 1e8, 1e9, 1e10)
#: delays after the heel strike at which the post-impact force is read [s]
DELAYS = (1e-3, 2e-3, 3e-3, 5e-3, 10e-3)
#: delay after the heel strike of the rigid-comparable force [s]: the earliest of ``DELAYS`` at which both
#: knees' plastic stiff-limit forces change by < 5 % over the last decade (``jaxwalk reproduce``)
RIGID_DELAY = 2e-3
#: Newton iterations of the stiff-limit walks (at the default 6, the first heel strike at 1e9-1e10 is
#: flagged as not converged; 10 give the same forces to 0.4 % at 1 ms and identical ones from 2 ms on)
STIFF_NEWTON_ITERS = 10
#: level of the striking foot's lowest point [pen widths] on which :func:`section_rigid_force`'s steps
#: through the strike start (the stiff plastic contact's force there is ~1e-5 N)
STRIKE_LEVEL_WIDTHS = 15.0
#: fixed step [s] and number of steps of :func:`section_rigid_force` (5 ms: the strike comes 1.9-2.1 ms
#: after the section on the designs seen, its force is read 2 ms later). Measured on Table I and the two
#: ends of the compliant-peak front at -0.4 deg: steps of 2e-5, 1e-5 and 5e-6 s give the same 2 ms force
#: to 1e-4 of it; with the phase lock the force agrees with :func:`gait_rigid_force`'s within 0.09 % on
#: the nine designs of docs/optimize_front (Table I: 107.35 against 107.37 N)
SECTION_STEP = 2e-5
SECTION_STEPS = 260  # 5 ms and the alignment's few extra steps


def hc_restitution(cv0: float) -> float:
    """Restitution of a mass hitting a Hunt-Crossley ground (F = k d^1.5 max(1 + c d', 0)) at speed v0.

    ``m v dv/dd = -k d^1.5 (1 + c v)`` separates: with u = c v, ``u - ln(1 + u)`` takes the same value at
    touchdown (u0 = c v0) and at lift-off (u = -w, w = e c v0 < 1: the foot leaves when the damping
    factor vanishes), whatever k, m and the exponent. Solved for w by bisection; e = w / (c v0), which
    tends to 1 / (c v0) for large c v0 (the linearised ``1 - (2/3) c v0`` holds only for c v0 << 1).

    Args:
        cv0: the product of the damping c [s/m] and the impact speed v0 [m/s] (>= 0).
    """
    cv0 = float(cv0)
    if not np.isfinite(cv0) or cv0 < 0.0:
        raise ValueError(f"hc_restitution: c * v0 must be finite and >= 0, got {cv0}")
    if cv0 == 0.0:
        return 1.0
    g0 = cv0 - np.log1p(cv0)
    lo, hi = 0.0, 1.0
    for _ in range(200):  # -w - ln(1 - w) rises from 0 to infinity on [0, 1)
        mid = min(0.5 * (lo + hi), 1.0 - 1e-16)
        lo, hi = (mid, hi) if -mid - np.log1p(-mid) < g0 else (lo, mid)
    return 0.5 * (lo + hi) / cv0


def post_impact_force(traj, delays=DELAYS, threshold: float = CONTACT_THRESHOLD) -> dict:
    """The striking foot's normal force at ``delays`` after each heel strike of an unbatched trajectory.

    The strike time is the normal force's crossing of ``threshold`` (``events.heel_strikes``), the force
    at a delay is interpolated linearly between output samples, which must be at most a quarter of the
    shortest delay apart (the samples are the integrator's Hermite interpolant, not step ends).

    Returns:
        ``strikes`` (n,) [s], ``foot`` (n,), ``force`` (n, len(delays)) [N] (NaN past the trajectory's
        end), ``v0`` (n,): the foot's normal approach speed at the last sample before it touched [m/s].

    Raises:
        ValueError: no delays or a delay <= 0, samples too coarse for the delays, or no heel strike.
    """
    t, fn = np.asarray(traj.t), np.asarray(traj.grf)[:, :, 1]
    delays = np.atleast_1d(np.asarray(delays, dtype=float))
    if delays.size == 0 or not np.all(np.isfinite(delays) & (delays > 0)):
        raise ValueError(f"post_impact_force: delays must be positive and finite, got {delays.tolist()}")
    spacing = float(np.max(np.diff(t))) if len(t) > 1 else np.inf
    if not spacing <= 0.25 * float(delays.min()) * (1 + 1e-6):  # (float spacing of the samples)
        raise ValueError(
            f"post_impact_force: samples {spacing:.3g} s apart are too coarse for a {delays.min():.3g} s "
            "delay (at most a quarter of it; simulate with a smaller out_dt)"
        )
    ts, feet = heel_strikes(traj, threshold)
    if len(ts) == 0:
        raise ValueError("post_impact_force: no heel strike in the trajectory")
    vn = np.asarray(traj.contact_vel)[:, :, 1]
    y = np.asarray(traj.contact_pos)[:, :, 1]
    force, v0 = [], []
    for a, f in zip(ts, feet, strict=True):
        force.append(np.interp(a + delays, t, fn[:, f], right=np.nan))
        before = np.nonzero((t <= a) & (y[:, f] > 0.0))[0]
        v0.append(-vn[before[-1], f] if len(before) else np.nan)
    return dict(strikes=np.asarray(ts), foot=np.asarray(feet), force=np.asarray(force), v0=np.asarray(v0))


def rigid_limit(
    p=None,
    config=None,
    *,
    c_ground: float = PLASTIC_C,
    ks=PLASTIC_KS,
    t_final: float = 3.2,
    out_dt: float = 2e-5,
    delays=DELAYS,
    stream=None,
) -> dict:
    """The post-impact force of both knees in the plastic stiff limit, against stiffness.

    Walks each knee for ``t_final`` from ``initial_state`` with the contact damping ``c_ground`` at each
    stiffness of ``ks`` (one compilation per knee: both are traced leaves) and reads
    :func:`post_impact_force` at the last heel strike.

    Returns:
        ``ks``, ``delays``, ``c_ground``; per knee (``pin``, ``fourbar``): ``force`` (len(ks),
        len(delays)) [N], ``peak`` (len(ks),): the raw impact peak over all stages [N], ``v0``
        (len(ks),) [m/s], ``restitution`` (len(ks),) (:func:`hc_restitution`), ``status`` (status
        summaries); ``change`` per knee: the relative change of each delay's force over the last two
        stiffnesses; ``ratio``: 4B / JK at each delay at the stiffest contact; ``default_c``
        (``p.c_ground``) and ``default_restitution``: what that damping gives the same heel; ``wall_s``.
    """
    import time

    start = time.perf_counter()
    from jaxwalk import presets
    from jaxwalk.initial import initial_state
    from jaxwalk.params import WalkerConfig

    ks = [float(k) for k in ks]
    if not ks or not all(np.isfinite(k) and k > 0 for k in ks):
        raise ValueError(f"rigid_limit: ks must be positive stiffnesses, got {ks}")
    if not (np.isfinite(c_ground) and c_ground >= 0):
        raise ValueError(f"rigid_limit: c_ground must be finite and >= 0, got {c_ground}")
    p = presets.default_params(-1.0) if p is None else p
    out = dict(ks=list(ks), delays=list(delays), c_ground=float(c_ground), change={})
    for knee in ("pin", "fourbar"):
        cfg = WalkerConfig(knee=knee) if config is None else dataclasses.replace(config, knee=knee)
        cfg = dataclasses.replace(cfg, newton_iters=max(cfg.newton_iters, STIFF_NEWTON_ITERS))
        rec = dict(force=[], peak=[], v0=[], restitution=[], status=[])
        for k in ks:
            t0 = time.perf_counter()
            pk = p.replace(k_ground=float(k), c_ground=float(c_ground))
            tr = simulate(pk, initial_state(pk, knee), cfg, t_final=t_final, out_dt=out_dt)
            try:
                h = post_impact_force(tr, delays)
                force, v0 = h["force"][-1], float(h["v0"][-1])
                t, a, f = np.asarray(tr.t), h["strikes"][-1], h["foot"][-1]
                near = (t >= a - 1e-3) & (t <= a + 0.02)
                peak = float(np.asarray(tr.grf_max)[near, f].max())
            except ValueError:  # no heel strike (a fall): NaN, with the status saying why
                force, v0, peak = np.full(len(delays), np.nan), np.nan, np.nan
            rec["force"].append(force)
            rec["peak"].append(peak)
            rec["v0"].append(v0)
            rec["restitution"].append(hc_restitution(c_ground * v0) if np.isfinite(v0) else np.nan)
            rec["status"].append(status_summary(tr))
            if stream is not None:
                print(
                    f"[stiff limit] {knee} k_ground {k:.0e}: peak {peak:.0f} N, F at "
                    + ", ".join(f"{1e3 * d:g} ms {x:.1f} N" for d, x in zip(delays, force, strict=True))
                    + f" ({time.perf_counter() - t0:.0f} s, {rec['status'][-1]})",
                    file=stream,
                    flush=True,
                )
        rec = {key: np.asarray(v) if key != "status" else v for key, v in rec.items()}
        out[knee] = rec
        f = rec["force"]
        nan = np.full(len(delays), np.nan)
        out["change"][knee] = np.abs(f[-1] - f[-2]) / np.abs(f[-1]) if len(ks) > 1 else nan
    out["ratio"] = out["fourbar"]["force"][-1] / out["pin"]["force"][-1]
    # the restitution the walker's own damping gives the same heel (its approach speed hardly depends
    # on the contact: 0.38-0.39 m/s from 1e7 to 1e10 N/m^1.5)
    out["default_c"] = float(p.c_ground)
    v0 = float(np.nanmean([out[k]["v0"][-1] for k in ("pin", "fourbar")]))
    out["default_restitution"] = hc_restitution(out["default_c"] * v0) if np.isfinite(v0) else np.nan
    out["wall_s"] = time.perf_counter() - start
    return out


def gait_rigid_force(
    p,
    config,
    x,
    period,
    *,
    k_ground: float = PLASTIC_KS[-1],
    c_ground: float = PLASTIC_C,
    delays=DELAYS,
    t_mid: float = 0.3,
    out_dt: float = 2e-5,
) -> dict:
    """The rigid-comparable heel-strike force of a periodic gait (host side; not differentiable).

    From the gait's touchdown-section state ``x`` (:mod:`jaxwalk.step_map`'s reduced state, e.g.
    ``periodic_gait(...).x``), the walker of ``p`` is walked ``t_mid`` into the step (leg 1 the only
    stance foot), its stance foot is set at the stiff contact's static penetration (``initial_state``
    adjusts y_h alone: the compliant contact's penetration would be a ~1e3x overload there), and it is
    walked on the plastic stiff contact (``k_ground``, ``c_ground``) to ``max(delays) + 20 ms`` past the
    gait's ``period``; :func:`post_impact_force` reads the force after the heel strike nearest to the
    period (the next touchdown). The gait is the compliant walker's, so this is the force a plastic
    stiff contact gives *that* gait's heel strike; the heel's approach speed hardly depends on the
    contact (0.38-0.39 m/s from 1e7 to 1e10 N/m^1.5 in :func:`rigid_limit`'s walks at -1 deg).

    Args:
        p: parameters of the walker whose gait ``x`` is.
        config: its static configuration (``knee`` selects the knee; Newton iterations are raised to
            ``STIFF_NEWTON_ITERS``).
        x: (10,) section state of the periodic gait.
        period: its period [s] (section to section).
    Returns:
        ``force`` (len(delays),) [N] after the heel strike, ``delays``, ``v0`` [m/s] the heel's approach
        speed, ``k_ground``, ``c_ground``, ``status`` (the plastic walk's status summary).
    Raises:
        ValueError: ``x`` is not a finite (10,) state, ``period`` not above ``t_mid``, or the plastic
            walk has no heel strike within 50 ms of the period (a fall; the message carries the walk's
            status).
    """
    from jaxwalk.initial import initial_state

    x = np.asarray(x, dtype=float)
    if x.shape != (N_REDUCED,) or not np.all(np.isfinite(x)):
        raise ValueError(f"gait_rigid_force: x must be a finite ({N_REDUCED},) section state, got {x!r}")
    period = float(period)
    if not (0.0 < t_mid < period < 5.0):
        raise ValueError(f"gait_rigid_force: need 0 < t_mid < period < 5 s, got {t_mid}, {period}")
    t_final = period + float(np.max(delays)) + 0.02
    knee = config.knee
    q, qd = full_state(x, p, knee)
    mid = simulate(p, make_state(q, qd), config, t_final=t_mid, out_dt=t_mid / 10)
    pk = p.replace(k_ground=float(k_ground), c_ground=float(c_ground))
    stiff = dataclasses.replace(config, newton_iters=max(config.newton_iters, STIFF_NEWTON_ITERS))
    st = initial_state(pk, knee, q=np.asarray(mid.q[-1]), qd=np.asarray(mid.qd[-1]))
    tr = simulate(pk, st, stiff, t_final=t_final - t_mid, out_dt=out_dt)
    try:
        h = post_impact_force(tr, delays)
        i = int(np.argmin(np.abs(h["strikes"] + t_mid - period)))
        if abs(h["strikes"][i] + t_mid - period) > 0.05:
            raise ValueError(f"no heel strike within 50 ms of the period ({period:.4f} s)")
    except ValueError as err:
        raise ValueError(f"gait_rigid_force: {err} (plastic walk: {status_summary(tr)})") from None
    return dict(
        force=np.asarray(h["force"][i]),
        delays=[float(d) for d in np.atleast_1d(delays)],
        v0=float(h["v0"][i]),
        k_ground=float(k_ground),
        c_ground=float(c_ground),
        status=status_summary(tr),
    )


def _stiff_height(force, p_stiff):
    """Height [m] of a foot point at which the contact of ``p_stiff`` carries the elastic ``force``
    (the inverse of ``k s^1.5`` with ``s = w softplus(-y / w)``); floored like the penetration."""
    w = p_stiff.pen_width
    s = jnp.maximum((force / p_stiff.k_ground) ** (2.0 / 3.0), 1e-30)
    return -w * jnp.log(jnp.expm1(s / w))


def section_rigid_force(
    x,
    p,
    config,
    *,
    delay=RIGID_DELAY,
    k_ground=PLASTIC_KS[-1],
    c_ground=PLASTIC_C,
    step=SECTION_STEP,
    n_steps: int = SECTION_STEPS,
):
    """The rigid-comparable heel-strike force of a gait, from its touchdown section state (traceable).

    The differentiable counterpart of :func:`gait_rigid_force`: the walker of ``p`` at the section state
    ``x`` (:func:`jaxwalk.step_map.full_state`: leg 1 descending at the section height, leg 2 the
    trailing stance foot) is put on the plastic stiff contact (``k_ground``, ``c_ground``) there, and
    walked ``n_steps`` fixed Radau steps of ``step``; the force is the striking foot's normal force
    ``delay`` after its strike (the crossing of ``CONTACT_THRESHOLD``, located log-linearly between
    steps: the force rises exponentially there), interpolated linearly between steps. The steps are
    phase-locked to the strike: they land on the striking foot's level ``STRIKE_LEVEL_WIDTHS``
    ground-smoothing widths above the ground and run on from it (as :func:`jaxwalk.step_map.align_strike`
    does for the knees), so the discretisation error and the interpolation are smooth functions of the
    design; on a fixed grid, central differences at 1e-5 and 1e-4 missed the jvp by up to 7 % and 100 %.
    At the section the trailing foot carries the compliant contact's load at the compliant penetration, a
    ~1e3x overload on the stiff contact; the walker is lifted (y_h alone) so that the trailing foot's
    stiff contact carries the same elastic force, which lifts the striking foot as much (~0.3 mm: its
    strike comes 1.9-2.1 ms after the section on the designs seen, not ~0.6 ms). Shifting the trailing
    foot's normal velocity to zero as well changed the force by < 1e-4 of it (measured), so the velocity
    is left alone.

    Pure and smooth in ``(x, p)`` (central differences at 1e-5 equal the jvp to ~1e-6, measured):
    ``jax.jvp`` gives its design derivatives. Kinks remain where the strike or the read time crosses a
    step of the locked grid, i.e. where the strike's delay after the level changes by a whole step
    (2e-5 s), far apart in the design.

    Args:
        x: (10,) section state. p: parameters (of the compliant gait; its contact is replaced).
        config: static configuration (Newton iterations raised to ``STIFF_NEWTON_ITERS``).
        delay: [s] after the strike. k_ground, c_ground: the stiff contact. step, n_steps: the steps.
    Returns:
        dict: ``force`` [N] (NaN if no strike, or its delay past the horizon, or a fatal status),
        ``strike_t`` [s] after the section, ``status`` (integrator status bits), ``found``.
    """
    knee = config.knee
    iters = max(config.newton_iters, STIFF_NEWTON_ITERS)
    cfg = dataclasses.replace(smooth_config(config), newton_iters=iters)
    p = prepare(p, cfg)
    pk = p.replace(k_ground=jnp.asarray(k_ground, jnp.float64), c_ground=jnp.asarray(c_ground, jnp.float64))
    q, qd = full_state(x, p, knee)
    y_tr = lowest_points(q, p, knee)[1, 1]
    carried = p.k_ground * ground_penetration(y_tr, p) ** 1.5  # the trailing foot's elastic force
    q = q.at[1].add(_stiff_height(carried, pk) - y_tr)
    y_level = STRIKE_LEVEL_WIDTHS * p.pen_width
    h = jnp.asarray(step, q.dtype)

    def step_size(s):
        # the strike's steps start on a fixed level of the striking foot (``step_map.align_strike``'s
        # landing rule for the knees), so the grid's phase against the strike is locked and the
        # discretisation error is a smooth function of the design
        y, vy = jax.jvp(lambda qq: lowest_points(qq, pk, knee)[0, 1], (s.q,), (s.qd,))
        falling = (vy < -1e-3) & (y > y_level)
        ahead = jnp.where(falling, (y - y_level) / jnp.where(falling, -vy, 1.0), 1.0)
        return jnp.where(falling, land_on_level(h, ahead, h), h)

    st = simulate_state_steps(pk, make_state(q, qd), cfg, n_steps, step_size, lambda a, b: jnp.asarray(False))
    f = jax.vmap(lambda qq, vv: acceleration(qq, vv, pk, cfg)[1]["grf"][0, 1])(st.q, st.qd)
    t = st.t
    up = (f[:-1] < CONTACT_THRESHOLD) & (f[1:] >= CONTACT_THRESHOLD)
    i = jnp.argmax(up)
    f0, f1 = jnp.maximum(f[i], 1e-300), jnp.maximum(f[i + 1], CONTACT_THRESHOLD)
    strike = t[i] + (t[i + 1] - t[i]) * jnp.log(CONTACT_THRESHOLD / f0) / jnp.log(f1 / f0)
    found = jnp.any(up) & (strike + delay <= t[-1]) & ((st.status[-1] & FATAL) == 0)
    force = jnp.interp(strike + delay, t, f)
    return dict(
        force=jnp.where(found, force, jnp.nan),
        strike_t=jnp.where(found, strike, jnp.nan),
        status=st.status[-1],
        found=found,
    )
