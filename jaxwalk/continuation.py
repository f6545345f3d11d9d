"""Slope continuation (paper Fig. 8): where the passive gait stops being stable as the slope flattens.

Two complementary views, both from -1 deg towards 0:

- **the paper's protocol** (:func:`walk_slopes`): walk ``n_steps`` steps on each slope and count the
  steps walked (``n_steps`` walked = stable). Every slope starts from the periodic gait of the previous
  (steeper) slope, and all slopes run in one compiled call (``jax.vmap`` over the slope leaf and the
  start state, split over the host devices; ``batched="map"`` runs them one after the other instead).
- **beyond the paper** (:func:`follow_gait`): the periodic gait itself, followed by natural-parameter
  continuation (Newton on the step map from the previous slope's fixed point), with its Floquet
  multipliers, so the loss of stability is located where the largest multiplier leaves the unit
  circle, and how (through -1, +1 or as a complex pair).

COT = sin|slope| on every periodic gait (the energy identity), so the last stable slope gives the
smallest COT of passive walking.
"""

from __future__ import annotations

import functools
import math
import sys
import time
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np

from jaxwalk import periodic
from jaxwalk import step_map as sm
from jaxwalk.events import count_steps
from jaxwalk.params import WalkerConfig, WalkerParams
from jaxwalk.simulate import FATAL, describe_status, make_state, simulate_adaptive

SECONDS_PER_STEP = 0.9  # horizon per requested step [s] (default periods 0.72-0.76 s at -1 deg)
WALK_OUT_DT = 0.01  # [s] output interval of the batched walks (enough to count heel strikes)


def follow_gait(
    p: WalkerParams,
    config: WalkerConfig,
    slopes_deg,
    x0=None,
    stream=None,
    predictor: bool = True,
    until=None,
) -> list[dict]:
    """Periodic gaits along ``slopes_deg`` (ordered as given), each solved from the previous ones.

    Args:
        p: parameters (its slope is replaced); config: static configuration.
        slopes_deg: slopes [deg], paper sign (e.g. ``np.linspace(-1, -0.3, 15)``).
        x0: guess for the first slope (default :func:`jaxwalk.periodic.gait_guess`).
        stream: progress output (default stderr; ``False`` for none).
        predictor: once two consecutive slopes have converged, guess the next gait on the secant
            through them (linear extrapolation in the slope), and fall back to the last gait itself if
            Newton does not converge from there; False: always start from the last converged gait.
        until: a predicate on a slope's record (the dict below): the follow ends after the first
            record for which it is true (e.g. the first slope without a stable gait), leaving the
            remaining slopes unsolved and out of the list. None: every slope.
    Returns:
        one dict per slope: ``slope_deg``, ``converged``, ``residual``, ``spectral_radius``,
        ``multipliers`` (complex array), ``stability`` (text), ``period``, ``advance``, ``cot``,
        ``x`` (the fixed point). After a failed solve the next slope restarts from the last converged
        gait.
    """
    stream = sys.stderr if stream is None else stream
    x = periodic.gait_guess(p.replace(slope=math.radians(slopes_deg[0])), config) if x0 is None else x0
    out = []
    start = _clock()
    done_at = []  # _clock() after each slope
    run = []  # (slope, x) of the gaits converged on consecutive slopes since the last failure
    for k, s in enumerate(slopes_deg):
        q = p.replace(slope=math.radians(float(s)))
        if predictor and len(run) >= 2:
            (s0, x0_), (s1, x1) = run[-2:]
            g = periodic.solve(q, config, x1 + (x1 - x0_) * (float(s) - s1) / (s1 - s0))
            if not bool(g.converged):
                g = periodic.solve(q, config, x)
        else:
            g = periodic.solve(q, config, x)
        rec = dict(
            slope_deg=float(s),
            converged=bool(g.converged),
            residual=float(g.residual),
            spectral_radius=float(g.spectral_radius),
            multipliers=np.asarray(g.multipliers),
            stability=g.stability() if bool(g.converged) else "not converged",
            period=float(g.period),
            advance=float(g.advance),
            cot=float(g.cot),
            x=np.asarray(g.x),
        )
        out.append(rec)
        if rec["converged"]:
            x = g.x
            run.append((float(s), rec["x"]))
        else:
            run = []
        done_at.append(_clock())
        if stream:
            # an unconverged solve's multipliers and COT belong to no gait: not printed as if they did
            what = (
                f"converged, |lambda|max {rec['spectral_radius']:.4f}, COT {rec['cot']:.5f}"
                if rec["converged"]
                else f"NOT converged (residual {rec['residual']:.1e})"
            )
            print(
                f"[{config.knee} gait {k + 1}/{len(slopes_deg)}] slope {s:+.3f} deg: {what} "
                f"({_pace(start, done_at, len(slopes_deg))})",
                file=stream,
                flush=True,
            )
        if until is not None and until(rec):
            break
    return out


_clock = time.perf_counter  # the progress lines' clock


def _pace(start: float, done_at: list, n: int) -> str:
    """Progress text after ``len(done_at)`` of ``n`` slopes: elapsed time, seconds per gait and an ETA.

    The first slope includes the solver's compilation, so the rate and the ETA come from the later
    slopes once there are any (an ``until`` may end the follow before the ETA is reached).
    """
    k, el = len(done_at), done_at[-1] - start
    if k == n:
        return f"{el:.0f} s, done"
    if k == 1:
        return f"{el:.0f} s, ETA ? (the first gait includes the compilation)"
    per = (done_at[-1] - done_at[0]) / (k - 1)
    return f"{el:.0f} s, {per:.1f} s per gait, ETA {per * (n - k):.0f} s"


@functools.cache
def _walker(config: WalkerConfig, n_out: int, batched: str = "vmap", devices: tuple = ()):
    """One compiled program of adaptive walks over (slope, q0, qd0), per (config, n_out, batched, devices).

    ``batched="vmap"`` (the default) runs the members in lockstep: each keeps its own step sizes, and
    each of the batch's loops (one per window of samples) runs until its slowest member is done.
    ``"map"`` runs them one after the other inside the program (``lax.map``): each takes only the
    steps it needs, at a single walk's cost per step. The paper's protocol (40 slopes from the
    continuation's periodic gaits, 100 steps, split over 2 cores; two alternating rounds in one process
    at 3162255): pin 37.0 / 43.1 s with vmap against 59.7 / 63.8 s with the map, four-bar 59.5 / 60.5 s
    against 72.5 / 80.7 s; the same steps walked; compile 13.6 / 26.4 s against 12.3 / 23.1 s.
    Several ``devices``: ``shard_map`` over a 1-D mesh, each device running its contiguous block of
    members (the member count must be a multiple of the device count: :func:`walk_slopes` pads).
    """

    def one(p, slope, q, qd):
        return simulate_adaptive(p.replace(slope=slope), make_state(q, qd), config, n_out, WALK_OUT_DT)

    if batched == "vmap":
        f = jax.vmap(one, in_axes=(None, 0, 0, 0))
    elif batched == "map":

        def f(p, slopes, q, qd):
            return jax.lax.map(lambda a: one(p, *a), (slopes, q, qd))
    else:
        raise ValueError(f"batched must be 'map' or 'vmap', got {batched!r}")
    if len(devices) > 1:
        P = jax.sharding.PartitionSpec
        mesh = jax.sharding.Mesh(np.asarray(devices), ("batch",))
        spec = P("batch")
        # check_vma=False: p is replicated while the loop carries vary per device (each device's block
        # is independent, so there is nothing for the check to protect)
        f = jax.shard_map(f, mesh=mesh, in_specs=(P(), spec, spec, spec), out_specs=spec, check_vma=False)
    return jax.jit(f)


def device_order(n: int, n_devices: int) -> np.ndarray:
    """Member order for a device split: ``n`` members padded to a multiple of ``n_devices``, dealt out.

    Returns the (padded) indices into the members (a padding slot repeats the last member) such that
    device ``d``'s contiguous block holds members ``d, d + n_devices, d + 2 n_devices, ...``: neighbouring
    slopes, which walk about as long, go to different devices, so a run of early falls (the shallow end
    of a protocol) does not leave one device idle.
    """
    if n < 1 or n_devices < 1:
        raise ValueError(f"device_order: need n >= 1 and n_devices >= 1, got {n}, {n_devices}")
    m = -(-n // n_devices)  # members per device
    dealt = np.arange(m * n_devices).reshape(m, n_devices).T.reshape(-1)
    return np.minimum(dealt, n - 1)


def protocol_starts(gaits: list[dict]) -> list[np.ndarray]:
    """Start states of the paper's protocol from :func:`follow_gait` records: each slope starts from the
    previous slope's periodic gait (the first from its own), or from the last converged one before it
    where that solve failed (an unconverged record's ``x`` belongs to no gait; it may be NaN).

    Raises:
        ValueError: the first slope's gait did not converge (nothing to start from).
    """
    if not gaits or not gaits[0]["converged"]:
        raise ValueError("protocol_starts: the first slope's periodic gait did not converge")
    starts, last = [], gaits[0]["x"]
    for g in gaits:
        starts.append(last)
        if g["converged"]:
            last = g["x"]
    return starts


def section_states_to_q(xs, p: WalkerParams, config: WalkerConfig, slopes_deg):
    """(q0, qd0) arrays (n, 6) of section states ``xs`` (n, 10), each on its own slope."""
    qs, qds = [], []
    for s, x in zip(np.asarray(slopes_deg, float), np.asarray(xs), strict=True):
        q, qd = sm.full_state(jnp.asarray(x), p.replace(slope=math.radians(s)), config.knee)
        qs.append(np.asarray(q))
        qds.append(np.asarray(qd))
    return np.stack(qs), np.stack(qds)


def walk_program(
    p: WalkerParams, config: WalkerConfig, slopes_deg, q0, qd0, n_steps: int, batched="vmap", devices=None
):
    """The compiled walks of :func:`walk_batch` and their arguments: ``(f, args, first)`` such that
    ``f(*args)`` is the padded, dealt batch and ``first[i]`` is member ``i``'s index in it."""
    slopes = jnp.deg2rad(jnp.asarray(slopes_deg, jnp.float64))
    n = int(slopes.shape[0])
    devices = tuple(jax.local_devices() if devices is None else devices)[:n]  # no device without a member
    order = device_order(n, len(devices))
    n_out = int(math.ceil(n_steps * SECONDS_PER_STEP / WALK_OUT_DT))
    f = _walker(config, n_out, batched, devices if len(devices) > 1 else ())
    args = (p, slopes[order], jnp.asarray(q0)[order], jnp.asarray(qd0)[order])
    return f, args, np.unique(order, return_index=True)[1]


def walk_batch(
    p: WalkerParams, config: WalkerConfig, slopes_deg, q0, qd0, n_steps: int, batched="vmap", devices=None
):
    """The batched walks of :func:`walk_slopes` (arguments as there): a host-side (numpy) batched
    :class:`~jaxwalk.simulate.Trajectory`, member ``i`` at index ``i`` whatever the device split."""
    f, args, first = walk_program(p, config, slopes_deg, q0, qd0, n_steps, batched, devices)
    return jax.tree.map(lambda a: np.asarray(a)[first], f(*args))


def walk_slopes(
    p: WalkerParams,
    config: WalkerConfig,
    slopes_deg,
    q0,
    qd0,
    n_steps: int = 100,
    batched: str = "vmap",
    devices=None,
) -> list[dict]:
    """The paper's protocol: steps walked (out of ``n_steps``) on each slope, in one compiled call.

    Args:
        p: parameters (slope replaced per member).
        slopes_deg: (n,) slopes [deg].
        q0, qd0: (n, 6) start states (e.g. from :func:`section_states_to_q` of each slope's
            predecessor's periodic gait).
        n_steps: steps to walk; horizon ``n_steps * SECONDS_PER_STEP``.
        batched: ``"vmap"`` (lockstep, the default) or ``"map"`` (members one after the other in one
            program): see :func:`_walker`.
        devices: devices to split the members over (default ``jax.local_devices()``: every core when
            the CPU is split into host devices, as the commands do; one device otherwise). Each
            member walks the same steps whatever the split; its states differ only by rounding
            (batched kernels round differently from a single walk's in the last bits).
    Returns:
        one dict per slope: ``slope_deg``, ``steps`` (walked, capped at ``n_steps``), ``stable``
        (``steps >= n_steps`` and no fall), ``status`` (text: "ok" or why it fell and when).
    """
    traj = walk_batch(p, config, slopes_deg, q0, qd0, n_steps, batched, devices)
    out = []
    for i, s in enumerate(np.asarray(slopes_deg, float)):
        st, t = traj.status[i], traj.t[i]
        fatal = (st & FATAL) != 0
        cut = int(np.argmax(fatal)) + 1 if fatal.any() else len(st)
        steps = min(n_steps, count_steps(SimpleNamespace(t=t[:cut], grf=traj.grf[i, :cut])))
        if fatal.any():
            status = f"fell at step {steps + 1} ({describe_status(int(st[-1]))}, t = {t[cut - 1]:.2f} s)"
        else:
            status = "ok" if steps >= n_steps else f"walked only {steps} steps in {t[-1]:.0f} s"
        out.append(
            dict(
                slope_deg=float(s),
                steps=int(steps),
                stable=bool(steps >= n_steps and not fatal.any()),
                status=status,
            )
        )
    return out


def last_stable(records: list[dict], key: str = "stable") -> dict | None:
    """The record of the shallowest slope before the first unstable one (slopes ordered steep to flat)."""
    last = None
    for r in records:
        if not r[key]:
            break
        last = r
    return last


def loss_of_stability(gaits: list[dict]) -> dict:
    """Where the followed periodic gait first loses stability (spectral radius crossing 1).

    Returns:
        dict ``slope_deg`` (linear interpolation of the crossing between the bracketing slopes, or
        None if it stays stable / is never stable), ``last_stable_deg``, ``how`` (the stability text of
        the first unstable gait), ``cot`` (sin|slope| at the crossing).
    """
    prev = None
    for g in gaits:
        if not g["converged"]:
            how = f"the periodic gait was lost at {g['slope_deg']:+.3f} deg (Newton did not converge)"
            return dict(
                slope_deg=None, last_stable_deg=prev["slope_deg"] if prev else None, how=how, cot=None
            )
        if g["spectral_radius"] >= 1.0:
            if prev is None:
                return dict(slope_deg=None, last_stable_deg=None, how=g["stability"], cot=None)
            a, b = prev["spectral_radius"], g["spectral_radius"]
            s = prev["slope_deg"] + (1.0 - a) / (b - a) * (g["slope_deg"] - prev["slope_deg"])
            return dict(
                slope_deg=s,
                last_stable_deg=prev["slope_deg"],
                how=g["stability"],
                cot=abs(math.sin(math.radians(s))),
            )
        prev = g
    how = "stable over the whole range" if prev else "no converged gait"
    return dict(slope_deg=None, last_stable_deg=prev["slope_deg"] if prev else None, how=how, cot=None)
