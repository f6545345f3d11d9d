"""Step events from a trajectory (host side): heel strike, toe-off and knee strike, per leg.

- **heel strike**: a foot's normal force rising through :data:`CONTACT_THRESHOLD` after being below it;
- **toe-off**: a foot's normal force falling through the threshold (the trailing foot unloading);
- **knee strike**: a kneecap engaging, the knee angle theta_k falling through 0 (the stop) from above.

Times are interpolated linearly between the two output samples that bracket the crossing (error of
second order in the output interval for a smooth signal, one interval at worst for a kink). Crossings
closer than ``min_gap`` seconds to the previous event of the same kind and leg (contact chatter, a knee
rattling on its stop) are merged into the first.
"""

from __future__ import annotations

import numpy as np

#: a foot counts as loaded above this normal force [N] (0.5 % of the default walker's weight)
CONTACT_THRESHOLD = 0.3
#: coordinates of the knee angles theta_1k, theta_2k in q
KNEE_INDEX = (3, 5)


def _crossings(t, y, level: float, rising: bool, min_gap: float):
    """Interpolated times where ``y`` crosses ``level`` upwards (``rising``) or downwards."""
    above = y > level
    idx = np.nonzero((~above[:-1] & above[1:]) if rising else (above[:-1] & ~above[1:]))[0]
    out, last = [], -np.inf
    for i in idx:
        a, b = y[i], y[i + 1]
        ts = t[i] + (level - a) / (b - a) * (t[i + 1] - t[i])
        if ts - last >= min_gap:
            out.append(ts)
        last = ts
    return out


def _merge(per_leg):
    times = [x for leg in per_leg for x in leg]
    legs = [f for f, leg in enumerate(per_leg) for _ in leg]
    order = np.argsort(times, kind="stable")
    return np.asarray(times, dtype=float)[order], np.asarray(legs, dtype=int)[order]


def heel_strikes(traj, threshold: float = CONTACT_THRESHOLD, min_gap: float = 0.2):
    """Heel strikes of an unbatched trajectory: (times [s], foot index 0 or 1), sorted by time."""
    t, fn = np.asarray(traj.t), np.asarray(traj.grf)[:, :, 1]
    return _merge([_crossings(t, fn[:, f], threshold, True, min_gap) for f in (0, 1)])


def toe_offs(traj, threshold: float = CONTACT_THRESHOLD, min_gap: float = 0.2):
    """Toe-offs (a foot's normal force falling through ``threshold``): (times [s], foot index)."""
    t, fn = np.asarray(traj.t), np.asarray(traj.grf)[:, :, 1]
    return _merge([_crossings(t, fn[:, f], threshold, False, min_gap) for f in (0, 1)])


def knee_strikes(traj, min_gap: float = 0.2):
    """Knee strikes (theta_k falling through 0, the kneecap engaging): (times [s], leg index)."""
    t, q = np.asarray(traj.t), np.asarray(traj.q)
    return _merge([_crossings(t, q[:, KNEE_INDEX[f]], 0.0, False, min_gap) for f in (0, 1)])


def step_events(traj, threshold: float = CONTACT_THRESHOLD) -> list[dict]:
    """A record per complete step (heel strike to the next heel strike of the other foot).

    Each record: ``start``, ``end`` [s]; ``stance`` (the foot that struck at ``start``) and ``swing``;
    ``toe_off`` (the swing foot's last toe-off at or after ``start - 0.2 s``, i.e. its lift-off that
    begins this swing, or NaN), ``knee_strike`` (the swing knee's first knee strike in the step, or NaN);
    ``contact_start`` / ``contact_end`` (x, y) [m] of the striking feet's lowest points at the strikes.
    """
    t = np.asarray(traj.t)
    cp = np.asarray(traj.contact_pos)
    hs, hf = heel_strikes(traj, threshold)
    to, tf = toe_offs(traj, threshold)
    ks, kf = knee_strikes(traj)
    out = []
    for k in range(len(hs) - 1):
        a, b, f = hs[k], hs[k + 1], int(hf[k])
        if int(hf[k + 1]) == f:  # the same foot struck twice: no step (a stumble); skip it
            continue
        s = 1 - f
        lift = to[(tf == s) & (to >= a - 0.2) & (to < b)]
        knee = ks[(kf == s) & (ks >= a) & (ks < b)]
        out.append(
            dict(
                start=float(a),
                end=float(b),
                stance=f,
                swing=s,
                toe_off=float(lift[-1]) if len(lift) else np.nan,
                knee_strike=float(knee[0]) if len(knee) else np.nan,
                contact_start=np.array([np.interp(a, t, cp[:, f, i]) for i in (0, 1)]),
                contact_end=np.array([np.interp(b, t, cp[:, s, i]) for i in (0, 1)]),
            )
        )
    return out


def count_steps(traj) -> int:
    """Number of steps walked: heel strikes that alternate feet."""
    _, foot = heel_strikes(traj)
    if len(foot) == 0:
        return 0
    return 1 + int(np.sum(foot[1:] != foot[:-1]))
