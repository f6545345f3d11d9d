"""Parameter sweeps: many walkers at once, in host-side chunks, with results that survive (DESIGN sec. 6).

Three pieces:

* :class:`SweepSpec` names the *members*: a grid (cartesian product) or a list over any
  :class:`~jaxwalk.params.WalkerParams` leaf and over the initial state, around fixed ``base``
  parameters and a static :class:`~jaxwalk.params.WalkerConfig`. Axis names are checked (an unknown
  name is an error that suggests the nearest field).
* An *evaluation* turns a batch of members into per-member arrays. It is any callable
  ``evaluation(params, state0, config, devices) -> dict[str, np.ndarray]`` (see :class:`Evaluation`)
  with a ``spec()`` describing itself for the results' metadata. :class:`Walk` (simulate a horizon,
  count the steps walked, steady-state gait descriptors) is the built-in one; a periodic-gait
  evaluation plugs in the same way.
* :func:`run_sweep` runs the members in chunks of ``chunk_size`` (one compilation: the last chunk is
  padded by repeating its last member, padding dropped afterwards), each chunk ``jax.vmap``-ped and
  sharded across ``jax.local_devices()``, prints a progress line (members/s, integration steps/s, ETA)
  to stderr and writes each chunk as it completes.

Per-member status (column ``status``, text in ``status_text``): :data:`OK`, :data:`FELL` ("fell at
step k (reason, t = ...)"), :data:`INTEGRATOR_FAILURE`, :data:`INVALID` ("not assemblable: ..." for a
four-bar that :func:`jaxwalk.validate.validate` rejects, "invalid parameters: ..." otherwise; such a
member is never simulated: a valid member of its chunk stands in and its outputs are masked),
:data:`INCOMPLETE` (did not fall but its descriptors are undefined, e.g. no complete step in the
horizon), :data:`NOT_CONVERGED` (for periodic-gait evaluations). A failed member never poisons the
others: the simulator freezes it (never NaN) and every per-member quantity is computed per member.

Results on disk are a folder::

    meta.json            what was swept (the spec, the evaluation, the chunk size) and provenance
                         (jaxwalk version, git revision, device, creation time)
    chunks/chunk_000003.npz   one file per completed chunk: the evaluation's outputs + member index
    results.npz          all members in order, with the axis values (written when every chunk is done)
    log.jsonl            one line per computed chunk (wall time, device, git revision, process)

Why a folder of per-chunk npz files rather than one growing file: every chunk is written once, by an
atomic rename, so a crash loses at most the chunk in flight and never damages finished ones (an npz or
HDF5 file appended in place can be left half-written); resuming is "compute the chunks whose files are
missing"; processes of a multi-host run (``examples/multihost.py``) write disjoint chunk files into
one shared folder with no coordination; and npz needs nothing beyond numpy. The files are written with
a fixed zip timestamp, so a resumed sweep's ``results.npz`` is byte-identical to an uninterrupted run's.

Resuming: rerunning the same sweep into the same folder computes only the missing chunks. A folder
whose ``meta.json`` describes a different sweep, or a corrupt ``meta.json`` or chunk file, raises
:class:`SweepResultsError` with the reason; ``overwrite=True`` is the explicit way to start again (it
deletes only the files listed above).
"""

from __future__ import annotations

import dataclasses
import datetime
import difflib
import functools
import io
import json
import math
import os
import re
import sys
import time
import zipfile
from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Protocol

import jax
import jax.numpy as jnp
import numpy as np

from jaxwalk import events, fourbar, gait

# the cli's atomic-write and git helpers; jaxwalk.cli imports no sweep module at import time (cli_sweep
# imports this one only when the command runs), so there is no import cycle
from jaxwalk.cli import _atomic, _git_revision
from jaxwalk.initial import RIGID_GAIT_GUESS
from jaxwalk.kinematics import lowest_points
from jaxwalk.params import WalkerConfig, WalkerParams
from jaxwalk.simulate import FATAL, HIP_LOW, KNEE_OUT_OF_RANGE, describe_status, make_state, simulate_adaptive
from jaxwalk.validate import validate

# --- per-member status -----------------------------------------------------------------------------
OK = 0
FELL = 1
INTEGRATOR_FAILURE = 2
INVALID = 3
INCOMPLETE = 4
NOT_CONVERGED = 5
STATUS_NAMES = {
    OK: "ok",
    FELL: "fell",
    INTEGRATOR_FAILURE: "integrator failure",
    INVALID: "invalid",
    INCOMPLETE: "incomplete",
    NOT_CONVERGED: "not converged",
}
FALL_BITS = HIP_LOW | KNEE_OUT_OF_RANGE  # the other fatal bits are integrator failures

# [s] horizon cap per requested step: the default gait steps every ~0.74 s, slower on shallow slopes
# (0.80 s at -0.4 deg); a member stops at the first segment end after it has walked them (Walk)
SECONDS_PER_STEP = 1.0
FORMAT = "jaxwalk-sweep"
FORMAT_VERSION = 1
META_NAME = "meta.json"
RESULTS_NAME = "results.npz"
LOG_NAME = "log.jsonl"
CHUNKS_DIR = "chunks"
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # fixed zip member timestamp: identical runs give identical bytes
_FOURBAR_GEOMETRY = ("b1", "b2", "b3", "b4", "theta_bf")


class SweepResultsError(Exception):
    """A results folder that does not match the requested sweep, or that cannot be read."""


# ---------------------------------------------------------------------------------------------------
# axes
# ---------------------------------------------------------------------------------------------------

_PARAM_FIELDS = {f.name: f for f in dataclasses.fields(WalkerParams)}
_INDEXED = re.compile(r"^(\w+)\[(\d+)\]$")
N_Q = 6


@dataclasses.dataclass(frozen=True)
class AxisTarget:
    """What an axis name sets: a parameter leaf (or one entry of a vector leaf), or a state entry.

    Attributes:
        kind: ``"param"``, ``"q"`` or ``"qd"``.
        field: the WalkerParams field (``kind == "param"``).
        index: entry of a vector leaf / of q or qd, or None for the whole leaf.
        to_si: factor from the axis's unit to the leaf's (``pi / 180`` for ``*_deg`` names, else 1).
    """

    kind: str
    field: str
    index: int | None
    to_si: float


def axis_target(name: str) -> AxisTarget:
    """Parse a sweep axis name.

    Accepted: a WalkerParams field (``"slope"``, ``"b3"``, ``"foot_heel"`` with vector values); one
    entry of a vector field (``"foot_coeffs[2]"``); a field whose unit is [rad] given in degrees
    (``"slope_deg"``, ``"theta_bf_deg"``); an initial-state entry ``"q[i]"`` / ``"qd[i]"`` or the whole
    vector ``"q"`` / ``"qd"`` (the unplaced state guess, see :class:`SweepSpec`).

    Raises:
        ValueError: for an unknown name, naming the closest valid ones.
    """
    m = _INDEXED.match(name)
    base, index = (m.group(1), int(m.group(2))) if m else (name, None)
    if base in ("q", "qd"):
        if index is not None and not 0 <= index < N_Q:
            raise ValueError(f"sweep axis {name!r}: state index must be in 0..{N_Q - 1}")
        return AxisTarget(base, "", index, 1.0)
    to_si = 1.0
    if base not in _PARAM_FIELDS and base.endswith("_deg") and base[:-4] in _PARAM_FIELDS:
        base, to_si = base[:-4], math.pi / 180.0
        if "[rad]" not in _PARAM_FIELDS[base].metadata["doc"]:
            raise ValueError(f"sweep axis {name!r}: {base} is not an angle in rad, so it has no _deg form")
    if base not in _PARAM_FIELDS:
        valid = [*_PARAM_FIELDS, "slope_deg", "q[i]", "qd[i]"]
        close = difflib.get_close_matches(base, valid, n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise ValueError(
            f"unknown sweep axis {name!r}: not a WalkerParams field (jaxwalk params lists them), a "
            f"<angle field>_deg, q[i] or qd[i]{hint}"
        )
    return AxisTarget("param", base, index, to_si)


def _leaf_shape(base: WalkerParams, t: AxisTarget) -> tuple[int, ...]:
    if t.kind != "param":
        return () if t.index is not None else (N_Q,)
    shape = np.shape(getattr(base, t.field))
    if t.index is None:
        return shape
    if len(shape) != 1 or t.index >= shape[0]:
        raise ValueError(f"sweep axis {t.field}[{t.index}]: {t.field} has shape {shape}")
    return ()


@dataclasses.dataclass(frozen=True, eq=False)
class SweepSpec:
    """The members of a sweep: fixed ``base`` parameters, swept axes, the static config.

    Build with :meth:`grid` or :meth:`list`. Each member's initial state is the state guess ``q0``,
    ``qd0`` (default: the near-gait guess right after heel strike, ``initial.RIGID_GAIT_GUESS``) with
    its ``q[i]`` / ``qd[i]`` axes applied, then (``place_state``) shifted like
    :func:`jaxwalk.initial.initial_state`: ``x_h`` so the stance foot's contact point is at x = 0,
    ``y_h`` so the stance foot rests at its static penetration (so ``q[0]``, ``q[1]`` cannot be swept
    then).

    Four-bar consistency (``derive_fourbar``, default True): when b1..b4 or theta_bf are swept,
    each member's ``theta_bt`` is re-derived with :func:`jaxwalk.fourbar.derive_theta_bt` (tibia
    parallel to the femur at phi = 0, as the presets do) and the attachment points ``l_1t``, ``l_3f``
    keep their fraction of ``b1``, ``b3`` (Table I: one half), unless those fields are swept too. The
    JK-equivalent leg lengths need no change: the knee map places the phi = 0 ICR at the JK knee for
    any b1..b4 (``fourbar.leg_lengths_4b`` reports the implied 4B lengths).

    Attributes:
        base: fixed parameters (unbatched).
        config: static configuration (``config.knee`` picks the state guess).
        axes: axis name -> values, shape ``(n,) + entry shape``, in the axis's unit (degrees for
            ``*_deg``).
        mode: ``"grid"`` (cartesian product, last axis fastest) or ``"list"`` (the i-th member takes
            the i-th value of every axis).
        shape: the members' shape (grid: the axes' lengths; list: ``(n,)`` or a given reshape).
        q0, qd0: the state guess (6,) each.
        place_state, derive_fourbar: see above.
    """

    base: WalkerParams
    config: WalkerConfig
    axes: dict[str, np.ndarray]
    mode: str
    shape: tuple[int, ...]
    q0: np.ndarray
    qd0: np.ndarray
    place_state: bool = True
    derive_fourbar: bool = True

    @classmethod
    def grid(cls, base: WalkerParams, config: WalkerConfig, axes: dict, **kw) -> SweepSpec:
        """Cartesian product of ``axes`` (name -> 1-D values; last axis varies fastest)."""
        axes = _check_axes(base, axes)
        return cls._make(base, config, axes, "grid", tuple(len(v) for v in axes.values()), **kw)

    @classmethod
    def list(cls, base: WalkerParams, config: WalkerConfig, axes: dict, shape=None, **kw) -> SweepSpec:
        """Members given column-wise: every axis has one value per member (equal lengths).

        Args:
            shape: optional shape of the members (product = number of members), e.g. a 2-D design map.
        """
        axes = _check_axes(base, axes)
        lengths = {len(v) for v in axes.values()}
        if len(lengths) > 1:
            raise ValueError(f"list sweep: every axis needs the same number of values, got {lengths}")
        n = lengths.pop() if lengths else 1
        shape = (n,) if shape is None else tuple(int(s) for s in shape)
        if math.prod(shape) != n:
            raise ValueError(f"list sweep: shape {shape} does not hold {n} members")
        return cls._make(base, config, axes, "list", shape, **kw)

    @classmethod
    def _make(cls, base, config, axes, mode, shape, q0=None, qd0=None, place_state=True, derive_fourbar=True):
        gq, gqd = RIGID_GAIT_GUESS[config.knee]
        q0 = np.array(gq if q0 is None else q0, dtype=np.float64)
        qd0 = np.array(gqd if qd0 is None else qd0, dtype=np.float64)
        if q0.shape != (N_Q,) or qd0.shape != (N_Q,):
            raise ValueError(f"q0 and qd0 must have shape ({N_Q},)")
        if place_state:
            for name in axes:
                t = axis_target(name)
                if t.kind == "q" and t.index in (0, 1):
                    raise ValueError(
                        f"sweep axis {name!r}: x_h and y_h are placed from the feet (place_state=True); "
                        "pass place_state=False to set them"
                    )
        if len(shape) == 0 or math.prod(shape) == 0:
            raise ValueError("a sweep needs at least one member")
        return cls(base, config, axes, mode, shape, q0, qd0, place_state, derive_fourbar)

    @property
    def n_members(self) -> int:
        """Number of members."""
        return math.prod(self.shape)

    def axis_values(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        """Each axis's value (axis unit) for the members ``idx``: name -> (len(idx), ...)."""
        idx = np.asarray(idx, dtype=np.int64)
        if self.mode == "grid":
            sub = np.unravel_index(idx, self.shape)
            return {name: v[s] for (name, v), s in zip(self.axes.items(), sub, strict=True)}
        return {name: v[idx] for name, v in self.axes.items()}

    def inputs(self, idx: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
        """Host-side batched inputs of the members ``idx``.

        Returns:
            (leaves, q, qd): ``leaves`` maps every WalkerParams field to a float64 array
            ``(len(idx), ...)``; ``q``, ``qd`` are the (unplaced) state guesses ``(len(idx), 6)``.
        """
        n = len(idx)
        leaves = {k: _tile(getattr(self.base, k), n) for k in _PARAM_FIELDS}
        q = np.repeat(self.q0[None], n, 0)
        qd = np.repeat(self.qd0[None], n, 0)
        swept = set()
        for name, v in self.axis_values(idx).items():
            t = axis_target(name)
            v = v * t.to_si
            arr = leaves[t.field] if t.kind == "param" else (q if t.kind == "q" else qd)
            if t.index is None:
                arr[...] = v
            else:
                arr[:, t.index] = v
            swept.add(t.field)
        if self.derive_fourbar and swept & set(_FOURBAR_GEOMETRY):
            for link, attach in (("b1", "l_1t"), ("b3", "l_3f")):
                if link in swept and attach not in swept:
                    ratio = float(getattr(self.base, attach)) / float(getattr(self.base, link))
                    leaves[attach] = leaves[link] * ratio
            if "theta_bt" not in swept:
                leaves["theta_bt"] = np.asarray(fourbar.derive_theta_bt(SimpleNamespace(**leaves)))
        return leaves, q, qd

    def member(self, i: int) -> tuple[WalkerParams, np.ndarray, np.ndarray]:
        """Member ``i``'s parameters (unbatched, numpy leaves) and (unplaced) state guess q, qd."""
        leaves, q, qd = self.inputs(np.array([i]))
        return WalkerParams(**{k: v[0] for k, v in leaves.items()}), q[0], qd[0]

    def to_json(self) -> dict:
        """JSON-ready description (the part of the metadata a resumed sweep must match)."""
        return dict(
            mode=self.mode,
            shape=list(self.shape),
            axes={name: v.tolist() for name, v in self.axes.items()},
            base=self.base.to_dict(),
            config=dataclasses.asdict(self.config),
            q0=self.q0.tolist(),
            qd0=self.qd0.tolist(),
            place_state=self.place_state,
            derive_fourbar=self.derive_fourbar,
        )


def _tile(leaf, n: int) -> np.ndarray:
    return np.repeat(np.asarray(leaf, np.float64)[None], n, axis=0)


def _check_axes(base: WalkerParams, axes: dict) -> dict[str, np.ndarray]:
    out, taken = {}, []
    for name, values in axes.items():
        t = axis_target(name)
        for other, u in taken:
            if (u.kind, u.field) == (t.kind, t.field) and (None in (u.index, t.index) or u.index == t.index):
                raise ValueError(f"sweep axes {other!r} and {name!r} set the same entry")
        taken.append((name, t))
        v = np.array(values, dtype=np.float64)
        want = _leaf_shape(base, t)
        if v.ndim == len(want):  # a single value: one member along this axis
            v = v[None]
        if v.shape[1:] != want or len(v) == 0:
            raise ValueError(f"sweep axis {name!r}: values must have shape (n,) + {want}, got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"sweep axis {name!r}: values must be finite")
        out[name] = v
    return out


def check_member(leaves: dict[str, np.ndarray], i: int, config: WalkerConfig) -> str | None:
    """None if member ``i`` of batched host ``leaves`` is valid, else its status text.

    "not assemblable: ..." when the four-bar check rejects it, "invalid parameters: ..." for any
    other :func:`jaxwalk.validate.validate` error.
    """
    try:
        validate(WalkerParams(**{k: v[i] for k, v in leaves.items()}), config)
    except ValueError as e:
        msg = str(e)
        return f"not assemblable: {msg}" if msg.startswith("four-bar") else f"invalid parameters: {msg}"
    return None


@functools.partial(jax.jit, static_argnames=("knee", "place"))
def place_states(params: WalkerParams, q, qd, knee: str, place: bool = True):
    """Batched :func:`jaxwalk.initial.initial_state` (traceable): states right after heel strike.

    Args:
        params: batched parameters (leading axis B).
        q, qd: (B, 6) state guesses.
        knee: ``"pin"`` or ``"fourbar"``.
        place: shift x_h, y_h so leg 1's foot has its contact point at x = 0 and rests at its static
            penetration ``(W cos|slope| / k_g)^(2/3)`` [m] (as ``initial_state``); else use q as is.
    Returns:
        batched :class:`~jaxwalk.simulate.State` at t = 0.
    """

    def one(p, q, qd):
        if place:
            q = q.at[0].add(-lowest_points(q, p, knee)[0, 0])
            weight = (p.M + 2 * (p.m_f + p.m_t)) * p.g * jnp.cos(p.slope)
            pen = (weight / p.k_ground) ** (2.0 / 3.0)
            q = q.at[1].add(-(lowest_points(q, p, knee)[0, 1] + pen))
        return make_state(q, qd)

    return jax.vmap(one)(params, q, qd)


# ---------------------------------------------------------------------------------------------------
# evaluations
# ---------------------------------------------------------------------------------------------------


class Evaluation(Protocol):
    """What :func:`run_sweep` calls on each chunk.

    ``__call__(params, state0, config, devices)`` gets batched parameters and initial states (leading
    axis B, already sharded over ``devices`` when there are several; B is a multiple of their number)
    and returns a dict of per-member numpy arrays ``(B, ...)``. It must include ``status`` (int, the
    codes above) and ``status_text`` (str); ``int_steps`` (accepted integration steps), when present,
    feeds the progress rate. Floats of failed members may be NaN only where the status says so.
    ``spec()`` returns a JSON-ready dict of every setting that changes the outputs.
    """

    def spec(self) -> dict: ...

    def __call__(
        self, params: WalkerParams, state0, config: WalkerConfig, devices: Sequence
    ) -> dict[str, np.ndarray]: ...


def batch_sharding(devices: Sequence):
    """``NamedSharding`` splitting the leading (batch) axis across ``devices`` (a 1-D mesh "batch")."""
    mesh = jax.sharding.Mesh(np.asarray(devices), ("batch",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))


@functools.lru_cache(maxsize=16)
def batched_adaptive(config: WalkerConfig, n_out: int, devices: tuple = ()):
    """``jit(vmap(simulate_adaptive))`` over (params, state0) with a shared ``out_dt``, sharded if asked.

    Several devices: ``shard_map`` over a 1-D mesh, so each device runs its own slice's adaptive
    ``while_loop``s (a plain sharded ``jit`` would make the batched loop's "any member still running"
    test a cross-device reduction every step, keeping all devices in lockstep with the slowest).

    Returns:
        f(params, state0, out_dt) -> batched :class:`~jaxwalk.simulate.Trajectory`.
    """

    def one(p, s, out_dt):
        return simulate_adaptive(p, s, config, n_out, out_dt)

    f = jax.vmap(one, in_axes=(0, 0, None))
    if len(devices) > 1:
        # check_vma=False: out_dt is replicated while the loop carries vary per device (each device's
        # slice is independent, so there is nothing for the check to protect)
        P = jax.sharding.PartitionSpec
        mesh = jax.sharding.Mesh(np.asarray(devices), ("batch",))
        spec = P("batch")
        f = jax.shard_map(f, mesh=mesh, in_specs=(spec, spec, P()), out_specs=spec, check_vma=False)
    return jax.jit(f)


#: Trajectory fields a walk keeps on the host (what events / gait read, the state, the step counts)
_WALK_FIELDS = (
    "t",
    "q",
    "qd",
    "grf",
    "grf_max",
    "contact_pos",
    "contact_vel",
    "dissipated",
    "elastic_knee",
    "status",
    "n_steps",
    "n_rejected",
)


@dataclasses.dataclass(frozen=True)
class Walk:
    """Evaluation: walk a horizon (or until a number of steps), count the steps, and the gait descriptors.

    Each member is simulated with :func:`jaxwalk.simulate.simulate_adaptive` from its initial state,
    sampled every ``out_dt``, in equal segments of at most ``segment_s`` seconds (each continues from
    the previous segment's final state and restarts the step-size controller at ``params.dt``). A
    member is *done* at the end of the first segment in which it fell or (with ``steps``) completed
    ``steps`` steps; its trajectory ends there, so its result does not depend on its batch mates, and
    the batch stops once every member is done. Then, per member on the host (:func:`summarize_walk`):
    the steps walked before any fall, and the mean and standard deviation of each
    :data:`jaxwalk.gait.DESCRIPTORS` over its last ``last`` complete steps (fewer if it walked fewer: a
    fallen member's descriptors cover the steps it walked before the fall).

    Attributes:
        t_final: horizon [s] (with ``steps``: the cap); default ``steps * SECONDS_PER_STEP``.
        steps: target number of steps: ``stable`` means walked at least this many without falling, and
            a member that neither falls nor reaches it is :data:`INCOMPLETE`.
        out_dt: output interval [s] (the descriptors' time resolution).
        segment_s: longest simulated time per compiled call [s] (bounds device memory).
        last: steps in the steady-state window.
        min_step_s: a heel strike counts as a step only this long after the previous one [s] (see
            :func:`count_steps`).
    """

    t_final: float | None = None
    steps: int | None = None
    out_dt: float = 0.01
    segment_s: float = 10.0
    last: int = 4
    min_step_s: float = 0.2

    def __post_init__(self):
        if self.t_final is None and self.steps is None:
            raise ValueError("Walk needs t_final [s] or steps")
        if self.steps is not None and self.steps < 1:
            raise ValueError(f"Walk.steps must be >= 1, got {self.steps}")
        for name in ("t_final", "out_dt", "segment_s"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"Walk.{name} must be positive, got {v}")
        if self.last < 1:
            raise ValueError("Walk.last must be >= 1")

    def segments(self) -> tuple[int, int]:
        """(number of segments, output samples per segment); the horizon is their product x out_dt."""
        t = self.t_final if self.t_final is not None else self.steps * SECONDS_PER_STEP
        n_total = max(1, math.ceil(round(t / self.out_dt, 6)))
        n_seg = max(1, math.ceil(round(n_total * self.out_dt / self.segment_s, 6)))
        return n_seg, math.ceil(n_total / n_seg)

    @property
    def horizon(self) -> float:
        """Simulated time [s] (``t_final`` rounded up to whole output samples and equal segments)."""
        n_seg, n_out = self.segments()
        return n_seg * n_out * self.out_dt

    def spec(self) -> dict:
        return dict(kind="walk", **dataclasses.asdict(self), horizon=self.horizon)

    def simulate(
        self, params: WalkerParams, state0, config: WalkerConfig, devices: Sequence = ()
    ) -> tuple[dict, np.ndarray]:
        """The batched walk on the host: (field -> (B, samples, ...) arrays, samples each member keeps)."""
        n_seg, n_out = self.segments()
        f = batched_adaptive(config, n_out, tuple(devices) if len(devices) > 1 else ())
        parts, state = [], state0
        done_at = None  # segments each member needs (n_seg: not done early)
        for k in range(n_seg):
            traj = f(params, state, self.out_dt)
            part = {n: np.asarray(getattr(traj, n)) for n in _WALK_FIELDS}
            parts.append(part if k == 0 else {n: v[:, 1:] for n, v in part.items()})
            state = traj.final
            if done_at is None:
                done_at = np.full(len(part["t"]), n_seg)
            so_far = {n: np.concatenate([p[n] for p in parts], axis=1) for n in _WALK_FIELDS}
            for i in np.nonzero(done_at == n_seg)[0]:
                if self._done(SimpleNamespace(**{n: v[i] for n, v in so_far.items()})):
                    done_at[i] = k + 1
            if np.all(done_at <= k + 1):
                break
        return so_far, done_at * n_out + 1

    def _done(self, traj) -> bool:
        """Fell, or (with ``steps``) walked them: the member needs no further segment."""
        if int(np.asarray(traj.status)[-1]) & FATAL:
            return True
        return self.steps is not None and walked_steps(traj, self.min_step_s) >= self.steps

    def __call__(self, params: WalkerParams, state0, config: WalkerConfig, devices: Sequence = ()) -> dict:
        traj, keep = self.simulate(params, state0, config, devices)
        leaves = {f: np.asarray(getattr(params, f)) for f in _PARAM_FIELDS}
        rows = []
        for i in range(len(keep)):
            p = WalkerParams(**{k: v[i] for k, v in leaves.items()})
            member = SimpleNamespace(**{n: v[i, : keep[i]] for n, v in traj.items()})
            rows.append(summarize_walk(member, p, self))
        return {k: np.stack([r[k] for r in rows]) for k in rows[0]}


def _cut_at_fall(traj) -> tuple[SimpleNamespace, int | None]:
    """The samples up to the first fatal one (the rest is frozen) and that sample's index."""
    fatal = (np.asarray(traj.status).astype(np.int64) & FATAL) != 0
    if not fatal.any():
        return traj, None
    n = int(np.argmax(fatal)) + 1
    return SimpleNamespace(**{k: getattr(traj, k)[:n] for k in _WALK_FIELDS}), n - 1


def count_steps(strikes, feet, stance0: int, min_step_s: float) -> int:
    """Steps walked from t = 0 (right after a heel strike of foot ``stance0``), from heel strike events.

    A strike ends a step when it is by the other foot than the current stance foot and at least
    ``min_step_s`` [s] after the current step began. Strikes closer than that (the feet touching down
    alternately within milliseconds as a stumbling walker falls) and the stance foot bouncing are not
    steps; ``events.heel_strikes`` reports both.

    Args:
        strikes: heel strike times [s]; feet: their feet (0 / 1), as from ``events.heel_strikes``.
        stance0: the stance foot at t = 0.
        min_step_s: shortest step [s].
    """
    n, t0, stance = 0, 0.0, stance0
    for ts, f in zip(strikes, feet, strict=True):
        if f != stance and ts - t0 >= min_step_s:
            n, t0, stance = n + 1, float(ts), int(f)
    return n


def walked_steps(traj, min_step_s: float) -> int:
    """:func:`count_steps` of a trajectory, the stance foot at t = 0 being the loaded one (else foot 0)."""
    fn0 = np.asarray(traj.grf)[0, :, 1]
    stance0 = int(np.argmax(fn0)) if np.max(fn0) > events.CONTACT_THRESHOLD else 0
    return count_steps(*events.heel_strikes(traj), stance0, min_step_s)


def summarize_walk(traj, params: WalkerParams, walk: Walk) -> dict:
    """Per-member outputs of :class:`Walk` from an unbatched trajectory (host side).

    Args:
        traj: object with the ``_WALK_FIELDS`` of an unbatched :class:`~jaxwalk.simulate.Trajectory`.
        params: the member's parameters (for its weight).
        walk: the evaluation (``steps``, ``last``).
    Returns:
        dict: ``status``, ``status_text``, ``sim_status`` (simulator status bits at the end),
        ``steps_walked`` (steps completed before any fall, see :func:`count_steps`), ``stable``
        (bool), ``t_end`` (time of the fall, else the horizon) [s], ``distance`` (hip advance along
        the slope up to t_end) [m], ``int_steps`` / ``int_rejected`` (accepted /
        rejected integration steps), ``q_end``, ``qd_end`` (6,) (the final, or frozen, state),
        ``n_steady`` (steps averaged), and ``<descriptor>`` / ``<descriptor>_std`` for each of
        :data:`jaxwalk.gait.DESCRIPTORS` (units there; NaN only when ``n_steady == 0`` or the
        descriptor is undefined on those steps, and then the status is not OK).
    """
    bits = int(np.asarray(traj.status)[-1])
    cut, i_fall = _cut_at_fall(traj)
    t = np.asarray(cut.t)
    steps_walked = walked_steps(cut, walk.min_step_s)
    weight = float(params.weight())
    desc = gait.step_descriptors(cut, weight)
    n_complete = len(desc["period"])
    k = min(walk.last, n_complete)
    out: dict[str, Any] = {}
    for name in gait.DESCRIPTORS:
        v = desc[name][n_complete - k :]
        out[name] = float(np.mean(v)) if k else np.nan
        out[f"{name}_std"] = float(np.std(v)) if k else np.nan
    undefined = [name for name in gait.DESCRIPTORS if not np.isfinite(out[name])]
    if i_fall is not None:
        reason = describe_status(bits & FATAL)
        code = FELL if bits & FALL_BITS else INTEGRATOR_FAILURE
        what = "fell" if code == FELL else "integrator failure"
        text = f"{what} at step {steps_walked + 1} ({reason}, t = {float(t[-1]):.3f} s)"
    elif walk.steps is not None and steps_walked < walk.steps:
        code = INCOMPLETE
        text = f"walked {steps_walked} of {walk.steps} steps in {float(t[-1]):.1f} s without falling"
    elif n_complete == 0:
        code, text = INCOMPLETE, f"no complete step in {float(t[-1]):.2f} s: descriptors undefined"
    elif undefined:
        code, text = INCOMPLETE, f"walked {steps_walked} steps; undefined descriptors: {', '.join(undefined)}"
    else:
        code = OK
        text = "ok" if bits == 0 else f"ok (warning: {describe_status(bits)})"
    q = np.asarray(cut.q)
    accepted = np.asarray(traj.n_steps, dtype=np.int64) - np.asarray(traj.n_rejected, dtype=np.int64)
    return dict(
        out,
        status=np.int8(code),
        status_text=text,
        sim_status=np.int32(bits),
        steps_walked=np.int32(steps_walked),
        stable=bool(i_fall is None and steps_walked >= (walk.steps or 0)),
        t_end=float(t[-1]),
        distance=float(q[-1, 0] - q[0, 0]),
        int_steps=np.int64(accepted.sum()),
        int_rejected=np.int64(np.sum(traj.n_rejected)),
        q_end=np.asarray(traj.q)[-1].astype(np.float64),
        qd_end=np.asarray(traj.qd)[-1].astype(np.float64),
        n_steady=np.int32(k),
    )


# ---------------------------------------------------------------------------------------------------
# results on disk
# ---------------------------------------------------------------------------------------------------


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Atomically write ``arrays`` as an npz (readable by ``np.load``) with a fixed zip timestamp.

    The same arrays give the same bytes (``np.savez`` stamps each member with the current time).
    """
    with _atomic(path) as tmp:
        with open(tmp, "wb") as fh:
            with zipfile.ZipFile(fh, "w", zipfile.ZIP_STORED) as zf:
                for name in sorted(arrays):
                    buf = io.BytesIO()
                    np.lib.format.write_array(buf, np.asarray(arrays[name]), allow_pickle=False)
                    zf.writestr(zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_DATE), buf.getvalue())
            fh.flush()
            os.fsync(fh.fileno())


def read_npz(path: Path) -> dict[str, np.ndarray]:
    """Every array of an npz, CRC-checked; :class:`SweepResultsError` if it cannot be read."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as e:
        raise SweepResultsError(
            f"{path} is corrupt or unreadable ({type(e).__name__}: {e}); delete it to recompute that "
            "chunk, or rerun with overwrite=True (--overwrite) to start the sweep again"
        ) from e


def _write_json(path: Path, obj: dict) -> None:
    with _atomic(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=1) + "\n")


def _roundtrip(obj):
    return json.loads(json.dumps(obj))


def _device_text(devices) -> str:
    d = devices[0]
    kind = getattr(d, "device_kind", d.platform)
    return f"{d.platform}: {len(devices)} x {kind} (process {jax.process_index()})"


def _describe_diff(stored, wanted, prefix: str = "") -> list[str]:
    if isinstance(stored, dict) and isinstance(wanted, dict):
        out = []
        for k in sorted(set(stored) | set(wanted)):
            if k not in stored or k not in wanted:
                where = "missing in the results" if k not in stored else "not in the requested sweep"
                out.append(f"{prefix}{k} is {where}")
            elif stored[k] != wanted[k]:
                out.extend(_describe_diff(stored[k], wanted[k], f"{prefix}{k}."))
        return out

    def short(v):
        s = json.dumps(v)
        return s if len(s) <= 60 else s[:57] + "..."

    return [f"{prefix.rstrip('.')}: stored {short(stored)}, requested {short(wanted)}"]


def _identity(spec: SweepSpec, evaluation, chunk_size: int) -> dict:
    return _roundtrip(
        dict(
            format=FORMAT,
            format_version=FORMAT_VERSION,
            spec=spec.to_json(),
            evaluation=evaluation.spec(),
            chunk_size=chunk_size,
            n_members=spec.n_members,
            n_chunks=math.ceil(spec.n_members / chunk_size),
        )
    )


_IDENTITY_KEYS = ("format", "format_version", "spec", "evaluation", "chunk_size", "n_members", "n_chunks")


def read_meta(out: Path) -> dict:
    """The ``meta.json`` of a results folder; :class:`SweepResultsError` if missing or corrupt."""
    path = Path(out) / META_NAME
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError as e:
        raise SweepResultsError(f"{out} has no {META_NAME}: not a jaxwalk sweep results folder") from e
    except (OSError, ValueError) as e:
        raise SweepResultsError(
            f"{path} is corrupt ({e}); rerun with overwrite=True (--overwrite) to start again"
        ) from e
    if not isinstance(meta, dict) or meta.get("format") != FORMAT or not set(_IDENTITY_KEYS) <= set(meta):
        raise SweepResultsError(f"{path} is not a jaxwalk sweep metadata file (format {FORMAT!r})")
    return meta


def _chunk_path(out: Path, k: int) -> Path:
    return Path(out) / CHUNKS_DIR / f"chunk_{k:06d}.npz"


def _prepare_folder(out: Path, identity: dict, overwrite: bool, devices) -> dict:
    """Create, check or (overwrite) reset a results folder; returns its metadata."""
    out = Path(out)
    meta_path = out / META_NAME
    if out.exists() and not out.is_dir():
        raise SweepResultsError(f"{out} exists and is not a folder")
    if out.is_dir() and not meta_path.exists() and any(out.iterdir()):
        raise SweepResultsError(
            f"{out} is not empty and has no {META_NAME}: not a jaxwalk sweep folder (nothing is deleted); "
            "choose another output folder"
        )
    if overwrite and meta_path.exists():
        ours = [meta_path, out / RESULTS_NAME, out / LOG_NAME, *(out / CHUNKS_DIR).glob("chunk_*.npz")]
        for p in ours:
            p.unlink(missing_ok=True)
    if meta_path.exists():
        meta = read_meta(out)
        diffs = _describe_diff({k: meta[k] for k in _IDENTITY_KEYS}, identity)
        if diffs:
            raise SweepResultsError(
                f"{out} holds the results of a different sweep ({'; '.join(diffs[:5])}"
                f"{'; ...' if len(diffs) > 5 else ''}); use another output folder, or overwrite=True "
                "(--overwrite) to delete them and start again"
            )
        return meta
    import jaxwalk

    meta = dict(
        identity,
        jaxwalk_version=jaxwalk.__version__,
        jax_version=jax.__version__,
        git_revision=_git_revision(),
        device=_device_text(devices),
        created=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    )
    # metadata first, then the chunk folder: a process of a multi-host run that arrives in between
    # must find a sweep folder, not "a non-empty folder without meta.json"; processes that all find
    # no metadata write equivalent files (atomic renames, the same identity)
    _write_json(meta_path, meta)
    (out / CHUNKS_DIR).mkdir(parents=True, exist_ok=True)
    return meta


def _load_chunk(out: Path, k: int, expected_index: np.ndarray) -> dict[str, np.ndarray]:
    path = _chunk_path(out, k)
    data = read_npz(path)
    n = len(expected_index)
    if "index" not in data or "status" not in data or any(len(v) != n for v in data.values()):
        raise SweepResultsError(f"{path} is corrupt: expected {n} members with an index and a status column")
    if not np.array_equal(data["index"], expected_index):
        raise SweepResultsError(f"{path} holds other members than chunk {k}: delete it or overwrite")
    return data


# ---------------------------------------------------------------------------------------------------
# running
# ---------------------------------------------------------------------------------------------------


@dataclasses.dataclass
class SweepResult:
    """Outputs of a sweep.

    Attributes:
        spec: the sweep.
        data: column -> array ``(n, ...)`` over the completed members, in member order: the
            evaluation's outputs, ``index`` (member number) and ``axis.<name>`` (axis values).
        meta: the metadata (as in ``meta.json``; in-memory runs too).
        complete: every member done.
        out: the results folder, or None.
    """

    spec: SweepSpec
    data: dict[str, np.ndarray]
    meta: dict
    complete: bool
    out: Path | None = None

    @property
    def ok(self) -> np.ndarray:
        """Mask of members with status OK."""
        return self.data["status"] == OK

    def grid(self, column: str) -> np.ndarray:
        """A column reshaped to the members' shape (complete results only)."""
        if not self.complete:
            raise ValueError("the sweep is not complete: rerun it to finish the missing chunks")
        v = self.data[column]
        return v.reshape(self.spec.shape + v.shape[1:])

    def status_counts(self) -> dict[str, int]:
        """Number of members per status name."""
        codes, counts = np.unique(self.data["status"], return_counts=True)
        return {STATUS_NAMES.get(int(c), str(c)): int(n) for c, n in zip(codes, counts, strict=True)}


def _assemble(spec: SweepSpec, chunks: list[dict]) -> dict[str, np.ndarray]:
    if not chunks:
        return {}
    data = {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}
    for name, v in spec.axis_values(data["index"]).items():
        data[f"axis.{name}"] = v
    return data


def _fill(template: dict[str, np.ndarray], n: int) -> dict[str, np.ndarray]:
    """Masked outputs for ``n`` invalid members, shaped like ``template``'s columns."""
    out = {}
    for k, v in template.items():
        shape = (n,) + v.shape[1:]
        if v.dtype.kind == "f":
            out[k] = np.full(shape, np.nan, v.dtype)
        elif v.dtype.kind == "U":
            out[k] = np.full(shape, "", v.dtype)
        else:
            out[k] = np.zeros(shape, v.dtype)
    return out


def run_chunk(
    spec: SweepSpec, evaluation, idx: np.ndarray, batch: int, devices: Sequence, template: dict | None = None
) -> dict[str, np.ndarray]:
    """Evaluate the members ``idx`` as one batch of ``batch`` (>= len(idx)) and mask the invalid ones.

    Invalid members (see :func:`check_member`) are replaced by the chunk's first valid member (or by
    the base parameters if it has none) and the batch is padded by repeating its last member; their
    outputs are masked (floats NaN, integers 0, status :data:`INVALID` with the reason) and the padding
    dropped. A chunk without any valid member is not evaluated at all when ``template`` (a previous
    chunk's outputs) gives the columns.

    Returns:
        the evaluation's columns for the ``len(idx)`` members, plus ``index``.
    """
    n = len(idx)
    leaves, q, qd = spec.inputs(idx)
    reasons = [check_member(leaves, i, spec.config) for i in range(n)]
    valid = np.array([r is None for r in reasons])
    if not valid.any() and template is not None:
        out = _fill(template, n)
    else:
        if valid.any():
            j, src = int(np.argmax(valid)), (leaves, q, qd)
        else:  # the base parameters (checked by run_sweep) stand in
            base = {k: np.asarray(getattr(spec.base, k), np.float64)[None] for k in leaves}
            j, src = 0, (base, spec.q0[None], spec.qd0[None])
        rows = np.concatenate([np.arange(n), np.full(batch - n, n - 1)])
        use = valid[rows]

        def pick(a, s):
            res = a[rows].copy()
            res[~use] = s[j]
            return res

        params = WalkerParams(**{k: pick(v, src[0][k]) for k, v in leaves.items()})
        state0 = place_states(params, pick(q, src[1]), pick(qd, src[2]), spec.config.knee, spec.place_state)
        if len(devices) > 1:
            params, state0 = jax.device_put((params, state0), batch_sharding(devices))
        res = evaluation(params, state0, spec.config, devices)
        out = {k: np.asarray(v)[:n].copy() for k, v in res.items()}
        if not valid.all():
            masked = _fill(out, int((~valid).sum()))
            for k in out:
                out[k][~valid] = masked[k]
    if not valid.all():
        out["status"][~valid] = INVALID
        out["status_text"] = np.array([reasons[i] or str(out["status_text"][i]) for i in range(n)])
    out["index"] = np.asarray(idx, dtype=np.int64)
    return out


class _Progress:
    """One progress line per chunk on ``stream``: members, rates and ETA (after the compiling chunk)."""

    def __init__(self, n_members: int, n_todo: int, done: int, stream, label: str = "sweep"):
        self.n, self.todo, self.done0, self.done = n_members, n_todo, done, done
        self.stream, self.label = stream, label
        self.times, self.members, self.steps = [], [], []

    def update(self, n_chunk: int, wall: float, int_steps: int) -> None:
        self.done += n_chunk
        self.times.append(wall)
        self.members.append(n_chunk)
        self.steps.append(int_steps)
        # the first chunk includes the compilation: rates and ETA from the later ones when there are any
        sl = slice(1, None) if len(self.times) > 1 else slice(None)
        t = sum(self.times[sl])
        rate, srate = sum(self.members[sl]) / t, sum(self.steps[sl]) / t
        left = len(self.times) < self.todo
        if len(self.times) == 1 and left:
            eta = f"ETA ? (first chunk incl. compilation: {wall:.0f} s)"
        else:
            eta = f"ETA {(self.todo - len(self.times)) * t / len(self.times[sl]):.0f} s" if left else "done"
        line = (
            f"[{self.label}] {self.done}/{self.n} members  {100 * self.done / self.n:3.0f}%  "
            f"{rate:.3g} members/s  {srate:.3g} integration steps/s  {eta}"
        )
        self.emit(line)

    def emit(self, line: str) -> None:
        if self.stream is None:
            return
        tty = getattr(self.stream, "isatty", lambda: False)()
        print(f"\r{line}   " if tty else line, end="" if tty else "\n", file=self.stream, flush=True)

    def close(self) -> None:
        if self.stream is not None and getattr(self.stream, "isatty", lambda: False)():
            print(file=self.stream)


def _check_x64() -> None:
    if not jax.config.jax_enable_x64:
        raise RuntimeError(
            "jaxwalk sweeps need float64 (jax_enable_x64), which importing jaxwalk switches on unless "
            "JAXWALK_NO_X64 is set"
        )


def run_sweep(
    spec: SweepSpec,
    evaluation: Evaluation,
    out: str | Path | None = None,
    *,
    chunk_size: int = 32,
    overwrite: bool = False,
    stop_after: int | None = None,
    devices: Sequence | None = None,
    process_index: int | None = None,
    process_count: int | None = None,
    progress: bool = True,
    stream=None,
) -> SweepResult:
    """Run (or resume) a sweep, chunk by chunk.

    Args:
        spec: the members.
        evaluation: e.g. ``Walk(steps=20)``.
        out: results folder (None: in memory only). An existing folder of the same sweep is resumed:
            only its missing chunks are computed.
        chunk_size: members per chunk (one ``vmap``-ped batch; part of the sweep's identity).
        overwrite: delete an existing sweep's files in ``out`` and start again.
        stop_after: compute at most this many chunks in this call (then return the partial result).
        devices: devices to shard each chunk over (default ``jax.local_devices()``); the batch is padded
            to a multiple of their number.
        process_index, process_count: this process's share of the chunks (chunk k is computed by the
            process with ``k % process_count == process_index``); default ``jax.process_index()`` /
            ``jax.process_count()`` (1 process unless ``jax.distributed.initialize()`` was called).
        progress: print a progress line per chunk to ``stream`` (default stderr).
    Returns:
        :class:`SweepResult`; ``complete`` tells whether every member is done (when it is and ``out``
        is given, ``results.npz`` has been written).
    Raises:
        SweepResultsError: ``out`` holds another sweep or a corrupt file.
        ValueError: invalid base parameters or arguments.
    """
    _check_x64()
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
    try:
        validate(spec.base, spec.config)
    except ValueError as e:
        raise ValueError(f"the sweep's fixed (base) parameters are invalid: {e}") from e
    devices = list(jax.local_devices() if devices is None else devices)
    pi = jax.process_index() if process_index is None else process_index
    pc = jax.process_count() if process_count is None else process_count
    n, n_chunks = spec.n_members, math.ceil(spec.n_members / chunk_size)
    batch = math.ceil(chunk_size / len(devices)) * len(devices)
    chunk_idx = [np.arange(k * chunk_size, min(n, (k + 1) * chunk_size)) for k in range(n_chunks)]
    identity = _identity(spec, evaluation, chunk_size)
    stream = sys.stderr if stream is None else stream
    here = _device_text(devices)  # this process's devices (meta.json has the creator's)
    chunks: dict[int, dict] = {}
    if out is not None:
        out = Path(out)
        meta = _prepare_folder(out, identity, overwrite, devices)
        for k in range(n_chunks):
            if _chunk_path(out, k).exists():
                chunks[k] = _load_chunk(out, k, chunk_idx[k])
    else:
        meta = dict(identity, device=here)
    todo = [k for k in range(n_chunks) if k % pc == pi and k not in chunks]
    if stop_after is not None:
        todo = todo[: max(0, stop_after)]
    prog = _Progress(n, len(todo), sum(len(chunk_idx[k]) for k in chunks), stream if progress else None)
    if chunks and todo:
        prog.emit(f"[sweep] resuming: {len(chunks)}/{n_chunks} chunks already in {out}")
    template = next(iter(chunks.values()), None)
    for k in todo:
        start = time.perf_counter()
        res = run_chunk(spec, evaluation, chunk_idx[k], batch, devices, template)
        wall = time.perf_counter() - start
        if out is not None:
            write_npz(_chunk_path(out, k), res)
            _log(out, dict(chunk=k, members=len(chunk_idx[k]), wall_s=round(wall, 3), device=here))
        chunks[k], template = res, res
        prog.update(len(chunk_idx[k]), wall, int(np.sum(res.get("int_steps", 0))))
    prog.close()
    if out is not None and len(chunks) < n_chunks:  # other processes' chunks may have landed meanwhile
        for k in range(n_chunks):
            if k not in chunks and _chunk_path(out, k).exists():
                chunks[k] = _load_chunk(out, k, chunk_idx[k])
    complete = len(chunks) == n_chunks
    data = _assemble(spec, [chunks[k] for k in sorted(chunks)])
    if complete and out is not None:
        write_npz(out / RESULTS_NAME, data)
    return SweepResult(spec, data, meta, complete, out)


def _log(out: Path, entry: dict) -> None:
    entry = dict(
        entry,
        process=jax.process_index(),
        git_revision=_git_revision(),
        time=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    )
    with open(Path(out) / LOG_NAME, "a") as f:
        f.write(json.dumps(entry) + "\n")


def load_results(out: str | Path, spec: SweepSpec | None = None) -> SweepResult:
    """Read a results folder (``results.npz`` if complete, else the finished chunks).

    Args:
        out: the folder.
        spec: the sweep, to check against the metadata (default: rebuilt from the metadata).
    """
    out = Path(out)
    meta = read_meta(out)
    if spec is None:
        spec = spec_from_json(meta["spec"])
    elif diffs := _describe_diff(meta["spec"], _roundtrip(spec.to_json())):
        raise SweepResultsError(f"{out} holds a different sweep: {'; '.join(diffs[:5])}")
    if (out / RESULTS_NAME).exists():
        data = read_npz(out / RESULTS_NAME)
        if len(data.get("index", ())) != spec.n_members:
            raise SweepResultsError(f"{out / RESULTS_NAME} is corrupt: expected {spec.n_members} members")
        return SweepResult(spec, data, meta, True, out)
    cs = meta["chunk_size"]
    chunks = []
    for k in range(meta["n_chunks"]):
        if _chunk_path(out, k).exists():
            chunks.append(_load_chunk(out, k, np.arange(k * cs, min(spec.n_members, (k + 1) * cs))))
    return SweepResult(spec, _assemble(spec, chunks), meta, len(chunks) == meta["n_chunks"], out)


def spec_from_json(d: dict) -> SweepSpec:
    """Rebuild a :class:`SweepSpec` from its :meth:`SweepSpec.to_json` form."""
    base = WalkerParams(**{k: jnp.asarray(v, jnp.float64) for k, v in d["base"].items()})
    config = WalkerConfig(**d["config"])
    kw = dict(q0=d["q0"], qd0=d["qd0"], place_state=d["place_state"], derive_fourbar=d["derive_fourbar"])
    if d["mode"] == "grid":
        return SweepSpec.grid(base, config, d["axes"], **kw)
    return SweepSpec.list(base, config, d["axes"], shape=d["shape"], **kw)


# ---------------------------------------------------------------------------------------------------
# reporting
# ---------------------------------------------------------------------------------------------------

SUMMARY_COLUMNS = ("steps_walked", "speed", "period", "length", "grf_loading", "clearance")


def summary_table(result: SweepResult, columns: Sequence[str] = SUMMARY_COLUMNS, max_rows: int = 200) -> str:
    """A text table: one row per member (axis values, chosen columns, status), then counts per status."""
    d = result.data
    axes = [k for k in d if k.startswith("axis.") and d[k].ndim == 1]
    cols = [c for c in columns if c in d]
    head = ["#", *(a[5:] for a in axes), *cols, "status"]
    rows = []
    for r in range(min(len(d["index"]), max_rows)):
        vals = [str(int(d["index"][r]))]
        vals += [f"{float(d[a][r]):.6g}" for a in axes]
        vals += [f"{d[c][r]:.4g}" if d[c].dtype.kind == "f" else str(d[c][r]) for c in cols]
        rows.append([*vals, str(d["status_text"][r])])
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head[:-1])] if rows else []
    lines = ["  ".join(f"{h:>{w}}" for h, w in zip(head[:-1], widths, strict=True)) + "  " + head[-1]]
    for r in rows:
        lines.append("  ".join(f"{v:>{w}}" for v, w in zip(r[:-1], widths, strict=True)) + "  " + r[-1])
    if len(d["index"]) > max_rows:
        lines.append(f"... ({len(d['index']) - max_rows} more members in {RESULTS_NAME})")
    counts = ", ".join(f"{v} {k}" for k, v in result.status_counts().items())
    lines.append(f"{len(d['index'])} of {result.spec.n_members} members: {counts}")
    return "\n".join(lines)
