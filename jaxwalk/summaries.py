"""Host-side, JSON-ready summaries: a walk's per-step table and a periodic gait's numbers.

Used by ``jaxwalk walk`` / ``jaxwalk gait`` (which print them) and by ``jaxwalk reproduce``.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np


def step_table(traj: dict, newton_tol: float = 1e-6) -> dict:
    """Per-step summary of a walk: steps between consecutive heel strikes, and the fall if any.

    The initial state is right after a heel strike, so the first step starts at t = 0 with the foot
    loaded there. Steps are numbered from 1.

    Args:
        traj: dict of trajectory arrays (see :func:`jaxwalk.runner.simulate_chunked`).
        newton_tol: the config's ``newton_tol``, to count the samples with an unconverged step.
    Returns:
        dict with ``rows`` (list of dicts: step, stance (1 or 2), t_start, period [s], length [m],
        peak_grf [N], status), ``steps_walked`` (complete steps before any fall), ``fell`` (bool),
        ``fell_at_step``, ``fall_time`` [s], ``fall_status`` (text) and ``status`` (one-line text).
    """
    from jaxwalk import events
    from jaxwalk.simulate import FATAL, describe_status

    t, status = traj["t"], traj["status"].astype(int)
    fn0, fmax, cpos = traj["grf"][0, :, 1], traj["grf_max"], traj["contact_pos"]
    fatal = (status & FATAL) != 0
    i_fall = int(np.argmax(fatal)) if fatal.any() else None
    t_end = t[-1] if i_fall is None else t[i_fall]
    times, feet_ = events.heel_strikes(SimpleNamespace(**traj))
    keep = times <= t_end
    starts, foot = [float(x) for x in times[keep]], [int(x) for x in feet_[keep]]
    if np.max(fn0) > events.CONTACT_THRESHOLD:
        starts, foot = [float(t[0]), *starts], [int(np.argmax(fn0)), *foot]

    def x_contact(f, ts):
        return float(np.interp(ts, t, cpos[:, f, 0]))

    def peak(f, a, b):
        sel = (t > a) & (t <= b)
        return float(np.max(fmax[sel, f])) if sel.any() else float("nan")

    rows = []
    for i in range(len(starts) - 1):
        a, b = starts[i], starts[i + 1]
        rows.append(
            dict(
                step=i + 1,
                stance=foot[i] + 1,
                t_start=a,
                period=b - a,
                length=x_contact(foot[i + 1], b) - x_contact(foot[i], a),
                peak_grf=peak(foot[i], a, b),
                status="walking" if foot[i + 1] != foot[i] else "walking (same foot struck again)",
            )
        )
    steps_walked = len(rows)
    out = dict(rows=rows, steps_walked=steps_walked, fell=i_fall is not None)
    if i_fall is not None:
        k = steps_walked + 1
        text = describe_status(status[i_fall] & FATAL)
        a = starts[-1] if starts else float(t[0])
        f = foot[-1] if foot else 0
        rows.append(
            dict(
                step=k,
                stance=f + 1,
                t_start=a,
                period=None,
                length=None,
                peak_grf=peak(f, a, t[i_fall]),
                status=f"fell at step {k}: {text}",
            )
        )
        out.update(fell_at_step=k, fall_time=float(t[i_fall]), fall_status=text)
        out["status"] = f"fell at step {k} ({text}, t = {float(t[i_fall]):.3f} s)"
    elif status[-1] == 0:
        out["status"] = "ok"
    else:
        flagged = status != 0
        n_bad = int(np.sum(traj["newton_err"] > newton_tol))
        out["status"] = (
            f"ok with warnings: {describe_status(status[-1])} at {n_bad} samples (first at t = "
            f"{float(t[np.argmax(flagged)]):.3f} s, largest relative Newton update "
            f"{float(np.max(traj['newton_err'])):.1e})"
        )
    return out


def gait_summary(gait, p, config, with_descriptors: bool = True) -> dict:
    """Host-side dict of a :class:`~jaxwalk.periodic.PeriodicGait` (JSON-ready)."""
    from jaxwalk.periodic import X_NAMES, gait_descriptors

    lam = np.asarray(gait.multipliers)
    out = dict(
        knee=config.knee,
        slope_deg=math.degrees(float(p.slope)),
        converged=bool(gait.converged),
        residual=float(gait.residual),
        x={n: float(v) for n, v in zip(X_NAMES, np.asarray(gait.x), strict=True)},
        multipliers=[[float(z.real), float(z.imag)] for z in lam],
        multiplier_abs=[float(abs(z)) for z in lam],
        spectral_radius=float(np.max(np.abs(lam))),
        stability=gait.stability(),
        period=float(gait.period),
        step_length=float(gait.advance),
        speed=float(gait.speed),
        dissipated=float(gait.dissipated),
        cot=float(gait.cot),
        sin_slope=abs(math.sin(float(p.slope))),
    )
    if with_descriptors and out["converged"]:
        out["descriptors"] = gait_descriptors(gait, p, config)
    return out
