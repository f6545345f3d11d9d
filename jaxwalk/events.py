"""Step events from a trajectory: heel strikes (a foot's normal force switching on)."""

from __future__ import annotations

import numpy as np

#: a foot counts as loaded above this normal force [N] (0.5 % of the default walker's weight)
CONTACT_THRESHOLD = 0.3


def heel_strikes(traj, threshold: float = CONTACT_THRESHOLD, min_gap: float = 0.2):
    """Heel strikes of an unbatched trajectory: times [s] and foot index (0 or 1).

    A heel strike is a foot's normal force rising through ``threshold`` after being below it; the
    time is interpolated linearly between output samples. Rises closer than ``min_gap`` seconds to the
    previous strike of the same foot (contact chatter) are merged.
    """
    t = np.asarray(traj.t)
    fn = np.asarray(traj.grf)[:, :, 1]
    times, feet_ = [], []
    for f in (0, 1):
        on = fn[:, f] > threshold
        idx = np.nonzero(~on[:-1] & on[1:])[0]
        last = -np.inf
        for i in idx:
            a, b = fn[i, f], fn[i + 1, f]
            ts = t[i] + (threshold - a) / (b - a) * (t[i + 1] - t[i])
            if ts - last >= min_gap:
                times.append(ts)
                feet_.append(f)
            last = ts
    order = np.argsort(times)
    return np.asarray(times)[order], np.asarray(feet_, dtype=int)[order]


def count_steps(traj) -> int:
    """Number of steps walked: heel strikes that alternate feet."""
    _, foot = heel_strikes(traj)
    if len(foot) == 0:
        return 0
    return 1 + int(np.sum(foot[1:] != foot[:-1]))
