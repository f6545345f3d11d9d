"""Sweep benchmark: walker integration steps per second against batch size, vmap against a loop of
single calls, sharded against unsharded, memory, and the paper's Fig. 8 study time.

Every figure is for :func:`jaxwalk.sweep.batched_adaptive` (``jit(vmap(simulate_adaptive))``, the
function the sweeps run) on the default walker (set A) from its near-gait state, members spread over
slopes -0.8 ... -1.2 deg, outputs every 10 ms:

* **walker integration steps**: accepted adaptive Radau steps, ``sum(Trajectory.n_steps -
  Trajectory.n_rejected)`` over members and samples; per second of wall time of a compiled call
  (median of ``--repeats`` calls after ``block_until_ready``; compile time separately, AOT
  ``lower().compile()``).
* **lockstep efficiency**: the batch runs one ``while_loop`` per window of
  ``simulate.SAMPLES_PER_WINDOW`` samples, one attempted step of every member per iteration until the
  window's slowest member is done, so each window costs ``max over members`` of its attempted steps;
  efficiency = attempted steps / (batch x the sum of those maxima), the fraction of the batch's work
  that was not padding.
* **memory**: XLA's compiled memory analysis (arguments + outputs + temporaries of the call) and the
  process's peak resident set size so far (``resource.getrusage``, monotone).
* **vmap vs loop**: the same members as single unbatched ``simulate_adaptive`` calls in a Python loop.
* **sharded vs unsharded**: a subprocess with ``XLA_FLAGS=--xla_force_host_platform_device_count=2``
  runs one batch on both forced host devices (``shard_map``) and on one of them.
* **Fig. 8 study** (2 knees x 40 slopes x 100 steps): one batch of 40 per knee, measured over
  ``--fig8-seconds`` and **extrapolated** to 80 s (100 steps x 0.8 s) at the measured cost per simulated
  second; compile times separately.

Run ``python benchmarks/sweep.py [--quick]``; results and their interpretation are in
``benchmarks/README.md``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np

from jaxwalk import sweep
from jaxwalk.params import WalkerConfig, WalkerParams
from jaxwalk.presets import default_params
from jaxwalk.simulate import SAMPLES_PER_WINDOW, simulate_adaptive

OUT_DT = 0.01  # [s] output interval (as the sweeps)
SLOPES_DEG = (-0.8, -1.2)  # members spread over this slope range
FIG8_SLOPES = 40
FIG8_STEPS = 100
# [s] simulated per member: Walk(steps=100) stops at the first 10 s segment end after the 100th step,
# which the default gait (0.74 s per step) reaches at ~74 s
FIG8_SIM_S = 80.0
TARGET_STEPS_PER_S = 5e5
TARGET_FIG8_S = 60.0
TARGET_VMAP_SPEEDUP = 10.0
REPO_ROOT = Path(__file__).resolve().parent.parent


def members(knee: str, n: int, lo: float = SLOPES_DEG[0], hi: float = SLOPES_DEG[1]):
    """Batched (params, state0) of ``n`` walkers on slopes spread over [lo, hi] deg."""
    spec = sweep.SweepSpec.list(
        default_params(), WalkerConfig(knee=knee), {"slope_deg": np.linspace(lo, hi, n)}
    )
    leaves, q, qd = spec.inputs(np.arange(n))
    params = WalkerParams(**leaves)
    return params, sweep.place_states(params, q, qd, knee), spec.config


def _median_wall(call, repeats: int, long_s: float = 30.0):
    """(median wall [s], its process CPU time [s], last result) of ``repeats`` calls (one if > long_s).

    The CPU time (all threads of this process) is what the call cost whatever else the machine runs;
    on one device it is ~ the wall time of a quiet machine.
    """
    runs, out = [], None
    for _ in range(repeats):
        start, cpu = time.perf_counter(), time.process_time()
        out = jax.block_until_ready(call())
        runs.append((time.perf_counter() - start, time.process_time() - cpu))
        if runs[0][0] > long_s:
            break
    wall = statistics.median(w for w, _ in runs)
    return wall, next(c for w, c in runs if w == wall), out


def _counts(traj) -> tuple[int, float]:
    """(accepted steps of the batch, lockstep efficiency)."""
    n = np.asarray(traj.n_steps, dtype=np.int64)  # (B, samples) attempted per interval
    accepted = int((n - np.asarray(traj.n_rejected, dtype=np.int64)).sum())
    w = SAMPLES_PER_WINDOW
    after = n[:, 1:]  # the first sample is the initial state
    pad = -after.shape[1] % w
    per_window = np.pad(after, ((0, 0), (0, pad))).reshape(n.shape[0], -1, w).sum(axis=2)
    worst = per_window.max(axis=0).sum()
    return accepted, float(n.sum() / (n.shape[0] * worst)) if worst else 1.0


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far [MB] (Linux: ru_maxrss in kB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def measure_batch(knee: str, batch: int, sim_s: float, repeats: int, devices=()) -> dict:
    """Compile and time one batched call of ``batch`` members over ``sim_s`` simulated seconds."""
    params, state0, config = members(knee, batch)
    n_out = round(sim_s / OUT_DT)
    f = sweep.batched_adaptive(config, n_out, tuple(devices) if len(devices) > 1 else ())
    if len(devices) > 1:
        params, state0 = jax.device_put((params, state0), sweep.batch_sharding(devices))
    start = time.perf_counter()
    compiled = f.lower(params, state0, OUT_DT).compile()
    compile_s = time.perf_counter() - start
    wall, cpu, traj = _median_wall(lambda: compiled(params, state0, OUT_DT), repeats)
    steps, eff = _counts(traj)
    ma = compiled.memory_analysis()
    xla_mb = (
        (ma.argument_size_in_bytes + ma.output_size_in_bytes + ma.temp_size_in_bytes) / 2**20 if ma else None
    )
    return dict(
        knee=knee,
        batch=batch,
        sim_s=sim_s,
        wall_s=wall,
        cpu_s=cpu,
        compile_s=compile_s,
        steps=steps,
        steps_per_s=steps / wall,
        steps_per_cpu_s=steps / cpu,
        member_s_per_s=batch * sim_s / wall,
        lockstep=eff,
        xla_mb=xla_mb,
        rss_mb=peak_rss_mb(),
    )


def measure_loop(knee: str, batch: int, sim_s: float) -> dict:
    """The same members as a Python loop of single (unbatched) compiled calls."""
    params, state0, config = members(knee, batch)
    n_out = round(sim_s / OUT_DT)
    one = [
        (jax.tree.map(lambda a, i=i: a[i], params), jax.tree.map(lambda a, i=i: a[i], state0))
        for i in range(batch)
    ]
    start = time.perf_counter()
    compiled = simulate_adaptive.lower(*one[0], config, n_out, OUT_DT).compile()
    compile_s = time.perf_counter() - start
    start, cpu = time.perf_counter(), time.process_time()
    steps = 0
    for p, s in one:
        traj = jax.block_until_ready(compiled(p, s, OUT_DT))
        steps += int((np.asarray(traj.n_steps) - np.asarray(traj.n_rejected)).sum())
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    return dict(
        knee=knee,
        batch=batch,
        sim_s=sim_s,
        wall_s=wall,
        cpu_s=cpu,
        compile_s=compile_s,
        steps=steps,
        steps_per_s=steps / wall,
    )


def sharding_child(batch: int, sim_s: float, repeats: int) -> None:
    """Run in a subprocess with two forced host devices: print sharded and unsharded rows as JSON."""
    devs = jax.local_devices()
    assert len(devs) == 2, devs
    rows = [
        measure_batch("pin", batch, sim_s, repeats, devs),
        measure_batch("pin", batch, sim_s, repeats, devs[:1]),
    ]
    rows[0]["devices"], rows[1]["devices"] = 2, 1
    print("JSON" + json.dumps(rows))


def run_sharding(batch: int, sim_s: float, repeats: int) -> list[dict]:
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", PYTHONPATH=str(REPO_ROOT))
    argv = [sys.executable, __file__, "--sharding-child", str(batch), str(sim_s), str(repeats)]
    run = subprocess.run(argv, env=env, capture_output=True, text=True, cwd=REPO_ROOT)
    line = next((ln for ln in run.stdout.splitlines() if ln.startswith("JSON")), None)
    if run.returncode or line is None:
        raise RuntimeError(f"sharding subprocess failed:\n{run.stderr[-3000:]}")
    return json.loads(line[4:])


def _fmt_rows(rows: list[dict], base: float) -> list[str]:
    head = (
        f"{'knee':7s} {'batch':>5s} {'sim [s]':>7s} {'wall [s]':>8s} {'cpu [s]':>7s} {'compile':>7s} "
        f"{'steps':>9s} {'steps/s':>9s} {'ratio':>6s} {'steps/cpu-s':>11s} {'walker-s/s':>10s} "
        f"{'lockstep':>8s} {'XLA MB':>7s} {'RSS MB':>7s}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        xla = "-" if r.get("xla_mb") is None else f"{r['xla_mb']:.1f}"
        lines.append(
            f"{r['knee']:7s} {r['batch']:5d} {r['sim_s']:7.2f} {r['wall_s']:8.3f} {r['cpu_s']:7.2f} "
            f"{r['compile_s']:7.1f} {r['steps']:9d} {r['steps_per_s']:9.3g} {r['steps_per_s'] / base:6.2f} "
            f"{r['steps_per_cpu_s']:11.3g} {r['member_s_per_s']:10.3g} {r['lockstep']:8.2f} {xla:>7s} "
            f"{r['rss_mb']:7.0f}"
        )
    return lines


def _revision() -> str:
    """The code measured: git revision, and whether jaxwalk/ differs from it."""
    git = ["git", "-C", str(REPO_ROOT)]
    out = dict(capture_output=True, text=True)
    rev = subprocess.run([*git, "rev-parse", "--short", "HEAD"], **out).stdout.strip()
    dirty = subprocess.run([*git, "status", "--porcelain", "jaxwalk"], **out).stdout
    return f"commit {rev or '?'}{' + uncommitted changes in jaxwalk/' if dirty.strip() else ''}"


def load() -> str:
    """The 1-minute load average against the core count (other work on the machine skews every figure)."""
    return f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"


def _verdict(ok: bool) -> str:
    return "met" if ok else "missed"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="small batches, short horizons (a few minutes)")
    ap.add_argument("--batches", type=str, default=None, help="comma-separated batch sizes")
    ap.add_argument("--sim-seconds", type=float, default=None, help="simulated seconds per call")
    ap.add_argument("--repeats", type=int, default=3, help="timed calls per row (median)")
    ap.add_argument("--loop-batch", type=int, default=None, help="members of the vmap-vs-loop row")
    ap.add_argument("--fig8-seconds", type=float, default=None, help="measured horizon of the Fig. 8 batch")
    ap.add_argument("--no-fourbar", action="store_true", help="Fig. 8: pin only (four-bar compile: 1-2 min)")
    ap.add_argument("--sharding-child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.sharding_child:
        b, s, r = args.sharding_child
        sharding_child(int(b), float(s), int(r))
        return 0
    batches = (
        [int(b) for b in args.batches.split(",")]
        if args.batches
        else ([1, 4, 16, 64] if args.quick else [1, 4, 16, 64, 256, 1024])
    )
    sim_s = args.sim_seconds or 1.0
    loop_batch = args.loop_batch or (16 if args.quick else 256)
    fig8_s = args.fig8_seconds or (1.0 if args.quick else 4.0)
    shard_batch = 16 if args.quick else 64

    print(f"jaxwalk sweep benchmark, {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, {_revision()}")
    print(
        f"device: {jax.devices()[0].platform} x {len(jax.devices())} ({platform.machine()}, "
        f"{os.cpu_count()} CPUs), jax {jax.__version__}; pin walker unless stated, outputs every {OUT_DT} s"
    )
    print(f"at the start: {load()}")
    print()
    rows = [measure_batch("pin", b, sim_s, args.repeats) for b in batches]
    base = rows[0]["steps_per_s"]
    print(
        f"1. walker integration steps per second against batch size "
        f"(ratio: to batch {rows[0]['batch']}; {load()})"
    )
    print("\n".join(_fmt_rows(rows, base)))
    best = max(rows, key=lambda r: r["steps_per_s"])
    print(
        f"best: {best['steps_per_s']:.3g} steps/s at batch {best['batch']} "
        f"(target >= {TARGET_STEPS_PER_S:.0e}: {_verdict(best['steps_per_s'] >= TARGET_STEPS_PER_S)})"
    )
    print()

    vm = next((r for r in rows if r["batch"] == loop_batch), None) or measure_batch(
        "pin", loop_batch, sim_s, 1
    )
    lp = measure_loop("pin", loop_batch, sim_s)
    speedup = lp["wall_s"] / vm["wall_s"]
    print(f"2. vmap against a Python loop of single calls, {loop_batch} members x {sim_s} s ({load()})")
    for name, r in (("vmap", vm), ("loop", lp)):
        print(
            f"   {name}: {r['wall_s']:.3f} s wall, {r['cpu_s']:.2f} s cpu ({r['steps_per_s']:.3g} steps/s), "
            f"compile {r['compile_s']:.1f} s"
        )
    verdict = "met" if speedup >= TARGET_VMAP_SPEEDUP else "missed"
    print(
        f"   vmap speed-up: {speedup:.2f}x wall, {lp['cpu_s'] / vm['cpu_s']:.2f}x cpu "
        f"(target >= {TARGET_VMAP_SPEEDUP:g}x at batch 256: {verdict})"
    )
    print()

    sh = run_sharding(shard_batch, sim_s, args.repeats)
    print(f"3. sharded (2 forced host devices, shard_map) against unsharded (1 of them), batch {shard_batch}")
    print(f"   ({load()}; needs an idle second core)")
    print("\n".join(_fmt_rows(sh, sh[1]["steps_per_s"])))
    print(f"   sharded / unsharded speed: {sh[0]['steps_per_s'] / sh[1]['steps_per_s']:.2f}x")
    print()

    knees = ("pin",) if args.no_fourbar else ("pin", "fourbar")
    f8 = [measure_batch(k, FIG8_SLOPES, fig8_s, 1 if k == "fourbar" else args.repeats) for k in knees]
    print(
        f"4. Fig. 8 study: {FIG8_SLOPES} slopes x {FIG8_STEPS} steps ({FIG8_SIM_S:g} s), one batch per knee"
    )
    print(
        f"   EXTRAPOLATED from {fig8_s:g} s measured per member (cost per simulated second assumed constant)"
    )
    total = 0.0
    for r in f8:
        est = r["wall_s"] * FIG8_SIM_S / r["sim_s"]
        total += est
        print(
            f"   {r['knee']:7s}: {r['wall_s']:.2f} s ({r['cpu_s']:.2f} s cpu) for {r['sim_s']:g} s -> "
            f"{est:.0f} s for {FIG8_SIM_S:g} s (+ compile {r['compile_s']:.0f} s), "
            f"{r['steps_per_s']:.3g} steps/s, lockstep {r['lockstep']:.2f}"
        )
    print(
        f"   total (extrapolated, run time only{', pin only' if args.no_fourbar else ''}): {total:.0f} s "
        f"(target <= {TARGET_FIG8_S:g} s: {'met' if total <= TARGET_FIG8_S else 'missed'})"
    )
    print(f"peak RSS of this process: {peak_rss_mb():.0f} MB; at the end: {load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
