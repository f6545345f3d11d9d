"""Gait descriptors per step and over the steady state (paper Fig. 7), from a trajectory (host side).

A *step* runs from one heel strike to the next (:func:`jaxwalk.events.heel_strikes`); its stance foot
is the one that struck at its start, the swing foot the other. Only complete forward steps count (the
hip advanced), so a fallen run's descriptors cover the steps before the fall and are never NaN.
Every descriptor is computed from the output samples (times interpolated linearly where stated), so
its resolution is the output interval.

Definitions (units SI):

- ``period``: time between the two heel strikes [s].
- ``length``: distance along the slope between the two striking feet's contact points at their strikes
  [m].
- ``speed``: hip displacement along the slope over the step divided by its period [m/s].
- ``damped``: energy dissipated during the step (kneecap damping + contact damping + friction),
  the increase of ``Trajectory.dissipated`` [J].
- ``cot``: cost of transport, ``damped / (total weight * hip displacement along the slope)`` [-]; on a
  periodic passive gait it equals sin|slope| (the energy released by the descent).
- ``clearance``: the smallest height of the swing foot's lowest point while it passes the stance foot,
  i.e. while its contact point is within a quarter of the step length of the stance foot's contact
  point along the slope [m] (excludes lift-off and touch-down, where the height is ~0 by definition;
  over the whole step if the feet never pass each other, e.g. a stumble).
- ``grf_raw``: largest normal force of the stance foot during the step, over all integration stages
  (``Trajectory.grf_max``) [N]: the heel-strike impact, which grows without bound as the contact
  stiffens.
- ``grf_loading``: largest sampled normal force of the stance foot after the end of the impact
  compression (the first sample after the strike at which the foot's material normal velocity is >= 0;
  the whole step if there is none) [N]: the compliant model's counterpart of the rigid model's
  post-impact normal force.
- ``elastic``: time-mean of the elastic energy stored in both kneecaps over the step [J].
- ``double_stance``: fraction of the step with both feet loaded (normal force above the events
  threshold) [-].
- ``slip``: tangential displacement of the stance foot's material point at contact over the step,
  integral of its tangential velocity while loaded [m]; ``penetration``: largest depth of the stance
  foot's lowest point below the ground [m].
"""

from __future__ import annotations

import numpy as np

from jaxwalk.events import CONTACT_THRESHOLD, heel_strikes

DESCRIPTORS = (
    "period",
    "length",
    "speed",
    "damped",
    "cot",
    "clearance",
    "grf_raw",
    "grf_loading",
    "elastic",
    "double_stance",
    "slip",
    "penetration",
)


def _interp(t, y, ts):
    return np.interp(ts, t, y)


def step_descriptors(traj, weight: float, threshold: float = CONTACT_THRESHOLD) -> dict:
    """Descriptors of every complete step of an unbatched trajectory.

    Args:
        traj: a :class:`~jaxwalk.simulate.Trajectory` or anything with its fields (numpy arrays).
        weight: total weight of the walker [N] (``(M + 2 (m_f + m_t)) g``).
        threshold: normal force above which a foot counts as loaded [N].
    Returns:
        dict: ``strikes`` (times [s]), ``stance_foot`` (0/1 per step), and one array per name in
        :data:`DESCRIPTORS` (one entry per complete step; empty if fewer than two strikes).
    """
    t = np.asarray(traj.t)
    q = np.asarray(traj.q)
    fn = np.asarray(traj.grf)[:, :, 1]
    fmax = np.asarray(traj.grf_max)
    cp = np.asarray(traj.contact_pos)
    cv = np.asarray(traj.contact_vel)
    diss = np.asarray(traj.dissipated)
    elastic = np.asarray(traj.elastic_knee)
    ts, feet = heel_strikes(traj, threshold)
    out = {name: [] for name in DESCRIPTORS}
    for k in range(len(ts) - 1):
        a, b, f = ts[k], ts[k + 1], int(feet[k])
        s = 1 - f
        inside = (t >= a) & (t <= b)
        if inside.sum() < 3:
            continue
        period = b - a
        x_a = _interp(t, cp[:, f, 0], a)
        x_b = _interp(t, cp[:, int(feet[k + 1]), 0], b)
        length = x_b - x_a
        hip = _interp(t, q[:, 0], b) - _interp(t, q[:, 0], a)
        damped = _interp(t, diss, b) - _interp(t, diss, a)
        if hip <= 0.0:  # not a forward step (a stumble before a fall): no descriptors
            continue
        near = inside & (np.abs(cp[:, s, 0] - cp[:, f, 0]) <= 0.25 * abs(length))
        clearance = float(cp[near if near.any() else inside, s, 1].min())
        idx = np.nonzero(inside)[0]
        up = np.nonzero(cv[idx, f, 1] >= 0.0)[0]
        loading = float(fn[idx[up[0] if len(up) else 0 :], f].max())
        loaded = inside & (fn[:, f] > threshold)
        dt = np.gradient(t)
        out["period"].append(period)
        out["length"].append(length)
        out["speed"].append(hip / period)
        out["damped"].append(damped)
        out["cot"].append(damped / (weight * hip))
        out["clearance"].append(clearance)
        out["grf_raw"].append(float(fmax[idx, f].max()))
        out["grf_loading"].append(loading)
        out["elastic"].append(float(np.mean(elastic[inside])))
        out["double_stance"].append(float(np.mean((fn[inside] > threshold).all(axis=1))))
        out["slip"].append(float(np.sum(cv[loaded, f, 0] * dt[loaded])))
        out["penetration"].append(float(-cp[inside, f, 1].min()))
    res = {k: np.asarray(v, dtype=float) for k, v in out.items()}
    n = len(res["period"])
    res["strikes"] = np.asarray(ts)
    res["stance_foot"] = np.asarray(feet[:n], dtype=int)
    return res


def steady_state(descriptors: dict, last: int = 4) -> dict:
    """Mean and standard deviation of each descriptor over the ``last`` complete steps.

    Returns:
        dict name -> (mean, std); NaN when there are fewer than ``last`` steps.
    """
    out = {}
    for name in DESCRIPTORS:
        v = descriptors[name]
        out[name] = (float(np.mean(v[-last:])), float(np.std(v[-last:]))) if len(v) >= last else (np.nan,) * 2
    return out
