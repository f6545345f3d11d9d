"""Host-side walks: :func:`jaxwalk.simulate.simulate` in equal chunks with a progress line.

Used by ``jaxwalk walk`` and ``jaxwalk reproduce`` (and by anything that walks one walker for many
seconds and wants progress and numpy arrays back).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time

import numpy as np

CHUNK_S = 1.0  # longest host-side chunk [s]: one progress update each
OUT_DT = 0.005  # output interval [s]: 200 samples/s for the plots, the GIF and step timing


def _progress(label: str, t_done: float, t_final: float, eta_s: float | None, stream, note: str = "") -> None:
    frac = min(1.0, t_done / t_final)
    eta = "ETA ?" if eta_s is None else f"ETA {eta_s:.0f} s"
    line = f"[{label}] {t_done:.1f}/{t_final:.1f} s  {100 * frac:3.0f}%  {note or eta}"
    if stream.isatty():
        print(f"\r{line}   ", end="", file=stream, flush=True)
    else:
        print(line, file=stream, flush=True)


def simulate_chunked(params, state0, config, t_final: float, label: str, stream=None) -> dict:
    """Simulate ``t_final`` seconds in equal host-side chunks of at most :data:`CHUNK_S`, with progress.

    Every chunk has the same length, so :func:`jaxwalk.simulate.simulate` compiles on the first one
    only; each later chunk continues from the previous ``traj.final`` and its first sample (the
    previous chunk's last) is dropped. Samples every :data:`OUT_DT`. Stops after a chunk in which a
    fatal status bit was set (the state is frozen from then on).

    Returns:
        dict of numpy arrays, one per :class:`~jaxwalk.simulate.Trajectory` field except ``final``.
    """
    from jaxwalk.simulate import FATAL, Trajectory, simulate

    stream = sys.stderr if stream is None else stream
    n_chunks = max(1, math.ceil(round(t_final / CHUNK_S, 9)))
    chunk_s = t_final / n_chunks
    names = [f.name for f in dataclasses.fields(Trajectory) if f.name != "final"]
    parts: list[dict] = []
    state, times = state0, []
    _progress(label, 0.0, t_final, None, stream)
    for k in range(n_chunks):
        start = time.perf_counter()
        traj = simulate(params, state, config, t_final=chunk_s, out_dt=OUT_DT, check=(k == 0))
        part = {n: np.asarray(getattr(traj, n)) for n in names}  # blocks until computed
        times.append(time.perf_counter() - start)
        parts.append(part if k == 0 else {n: v[1:] for n, v in part.items()})
        state = traj.final
        fell = bool(int(part["status"][-1]) & FATAL)
        done = float(part["t"][-1] - parts[0]["t"][0])
        # the first chunk includes the compilation: no estimate until a later chunk has been timed
        left = n_chunks - k - 1
        eta = 0.0 if left == 0 else float(np.mean(times[1:])) * left if len(times) > 1 else None
        note = f"ETA ? (first chunk incl. compilation: {times[0]:.0f} s)" if eta is None else ""
        _progress(label, done, t_final, eta, stream, "stopped: the walker fell" if fell else note)
        if fell:
            break
    if stream.isatty():
        print(file=stream)
    return {n: np.concatenate([p[n] for p in parts]) for n in names}


def cut_at_fall(traj: dict) -> dict:
    """The samples up to and including the first one with a fatal status bit (the rest is frozen)."""
    from jaxwalk.simulate import FATAL

    fatal = (traj["status"].astype(int) & FATAL) != 0
    if not fatal.any():
        return traj
    n = int(np.argmax(fatal)) + 1
    return {k: v[:n] for k, v in traj.items()}
