"""Running a sweep: the :class:`Walk` evaluation, the batched (vmapped, sharded) chunk, :func:`run_sweep`.

Part of :mod:`jaxwalk.sweep` (which re-exports every public name).
"""

from __future__ import annotations

import dataclasses
import datetime
import functools
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Protocol

import jax
import numpy as np

from jaxwalk import events, gait
from jaxwalk.io import git_revision
from jaxwalk.params import WalkerConfig, WalkerParams
from jaxwalk.simulate import FATAL, HIP_LOW, KNEE_OUT_OF_RANGE, describe_status, simulate_adaptive
from jaxwalk.sweep_spec import (
    _PARAM_FIELDS,
    FELL,
    INCOMPLETE,
    INTEGRATOR_FAILURE,
    INVALID,
    OK,
    SweepSpec,
    check_member,
    place_states,
)
from jaxwalk.sweep_store import (
    LOG_NAME,
    RESULTS_NAME,
    SweepResult,
    _assemble,
    _chunk_path,
    _device_text,
    _identity,
    _load_chunk,
    _prepare_folder,
    write_npz,
)
from jaxwalk.validate import validate

FALL_BITS = HIP_LOW | KNEE_OUT_OF_RANGE  # the other fatal bits are integrator failures

# [s] horizon cap per requested step: the default gait steps every ~0.74 s, slower on shallow slopes
# (0.80 s at -0.4 deg); a member stops at the first segment end after it has walked them (Walk)
SECONDS_PER_STEP = 1.0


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
    the batch stops once every member is done (and runs only the members still walking once they are
    at most half of it: :meth:`simulate`). Then, per member on the host (:func:`summarize_walk`):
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
        """The batched walk on the host: (field -> (B, samples, ...) arrays, samples each member keeps).

        Between segments the batch is compacted: once at most half of the members are still walking,
        the next segments run only those (padded with repeats of the last one to a halved batch size,
        a multiple of the device count), so fallen and finished members stop costing work. Batches
        smaller than :data:`COMPACT_MIN` are never compacted: each new batch size compiles the walk
        program once more, which costs more than a small batch's idle members.
        """
        n_seg, n_out = self.segments()
        f = batched_adaptive(config, n_out, tuple(devices) if len(devices) > 1 else ())
        n = int(np.shape(jax.tree.leaves(state0)[0])[0])
        parts, state = [], state0
        done_at = np.full(n, n_seg)  # segments each member needs (n_seg: not done early)
        run = np.arange(n)  # the members the next segment runs (padded), their rows in the full batch
        for k in range(n_seg):
            live = np.nonzero(done_at == n_seg)[0]
            run = _compacted(run, live, max(1, len(devices)))
            sub = state if len(run) == n else _rows(state, run)
            p_sub = params if len(run) == n else _rows(params, run)
            traj = f(p_sub, sub, self.out_dt)
            got = {name: np.asarray(getattr(traj, name)) for name in _WALK_FIELDS}
            if len(run) == n:
                part, state = got, traj.final
            else:  # rows of members not run: zeros (past the samples they keep)
                part = {}
                for name, v in got.items():
                    full = np.zeros((n,) + v.shape[1:], v.dtype)
                    full[run] = v
                    part[name] = full
                state = _set_rows(state, run, traj.final)
            parts.append(part if k == 0 else {name: v[:, 1:] for name, v in part.items()})
            so_far = {name: np.concatenate([p[name] for p in parts], axis=1) for name in _WALK_FIELDS}
            for i in live:
                if self._done(SimpleNamespace(**{name: v[i] for name, v in so_far.items()})):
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


def _rows(tree, idx):
    """The rows ``idx`` of every leaf of a batched pytree."""
    return jax.tree.map(lambda a: a[idx], tree)


def _set_rows(tree, idx, rows):
    """``tree`` with the rows ``idx`` of every leaf replaced by ``rows``' leaves."""
    return jax.tree.map(lambda a, b: a.at[idx].set(b), tree, rows)


#: the smallest batch :meth:`Walk.simulate` compacts (see there)
COMPACT_MIN = 16


def _compacted(run: np.ndarray, live: np.ndarray, n_devices: int) -> np.ndarray:
    """The members the next segment runs: ``run`` unchanged, or, once ``live`` (the members still
    walking) fits in half of it, ``live`` padded with repeats of its last member to the smallest halved
    size (a multiple of ``n_devices``) that holds it. Never below :data:`COMPACT_MIN` members."""
    size = len(run)
    while len(live) and size // 2 >= max(COMPACT_MIN, len(live)) and (size // 2) % n_devices == 0:
        size //= 2
    if size == len(run):
        return run
    return np.concatenate([live, np.full(size - len(live), live[-1])])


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
# running
# ---------------------------------------------------------------------------------------------------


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
        git_revision=git_revision(),
        time=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    )
    with open(Path(out) / LOG_NAME, "a") as f:
        f.write(json.dumps(entry) + "\n")
