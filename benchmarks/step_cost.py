"""The cost of one walker step: the vector field, its stiff Jacobian and a 100-step walk, before and after.

What is measured, per knee (pin, four-bar), the default walker at -1 deg from ``initial_state``:

* **Per evaluation** of ``walker.acceleration`` and ``walker.stiff_jacobian``, as the simulations
  evaluate them (the parameters an argument, the four-bar's knee series attached once, as
  ``simulate``'s entry does): XLA's flop count of the compiled function
  (``jax.jit(f).lower(...).compile().cost_analysis()``) and its time inside a ``lax.fori_loop`` of
  ``--evals`` evaluations (no dispatch; each iteration feeds 1e-12 of its output back
  into the state so XLA cannot hoist it), single and ``vmap``-ed over ``--batch`` walkers (per walker).
  The GFLOP/s column is flops / time.
* **A 100-step walk**: ``simulate_adaptive`` over ``--walk-seconds`` (75 s: 100 steps of the ~0.74 s
  gait; the heel strikes counted are printed) sampled every 10 ms: cold compile time (no persistent cache),
  run time after compilation (median of ``--repeats``), integrator steps and rejections, cost per step,
  and steps per simulated second by phase - within 30 ms after a heel strike ("impact"), within 30 ms
  after the swing knee reaches its kneecap ("knee strike"), and the rest ("swing").

``--against REV`` runs the same measurements on git revision REV (a temporary ``git worktree``, imported
first on ``sys.path`` in a child process) and prints both side by side with ratios; every figure of both
comes from this run on this machine. Only API present in both revisions is used.

    python benchmarks/step_cost.py                      # this tree (~2 min)
    python benchmarks/step_cost.py --against cce68d7    # and the revision before the cheap step (~5 min)
    python benchmarks/step_cost.py --quick              # smoke: short walk, small batch
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from _revision import run_at_revision  # benchmarks/_revision.py (this script's folder is on sys.path)

REPO = Path(__file__).resolve().parent.parent
KNEES = ("pin", "fourbar")
OUT_DT = 0.01
PHASE_WINDOW = 0.03  # [s] after a heel strike / knee strike
HEEL_STRIKE_N = 5.0  # [N] a foot's normal force rising through this marks a heel strike


def _import_jaxwalk(src: str | None):
    """Import jaxwalk from ``src`` (a checkout) or from this repository; check which one was found."""
    root = Path(src).resolve() if src else REPO
    sys.path.insert(0, str(root))
    import jaxwalk  # noqa: F401  (sets XLA_FLAGS before JAX starts its backend)

    found = Path(jaxwalk.__file__).resolve()
    if root not in found.parents:
        raise SystemExit(f"step_cost: imported jaxwalk from {found}, not from {root}")
    import jax

    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_compilation_cache_dir", None)  # cold compiles
    return jax


def _flops(jax, f, *args) -> float:
    cost = jax.jit(f).lower(*args).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    return float(cost.get("flops", float("nan")))


def _loop_time(jax, f, q, qd, p, n: int, repeats: int = 5) -> float:
    """Seconds per evaluation of ``f(q, qd, p) -> (out6, ...)`` inside a fori_loop of n evaluations."""

    def run(q, qd, p):
        def body(_, c):
            a = f(c[0], c[1], p)
            fb = 1e-12 * a.reshape(c[1].shape[:-1] + (-1,))[..., :6]  # q and qd both change: no hoisting
            return c[0] + fb, c[1] + fb

        return jax.lax.fori_loop(0, n, body, (q, qd))

    g = jax.jit(run)
    jax.block_until_ready(g(q, qd, p))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(g(q, qd, p))
        times.append(time.perf_counter() - t0)
    return sorted(times)[len(times) // 2] / n


def _phases(traj) -> dict:
    """Steps per simulated second within 30 ms after heel strikes, knee strikes, and elsewhere."""
    import numpy as np

    t = np.asarray(traj.t)[1:]
    steps = np.asarray(traj.n_steps)[1:].astype(float)
    fn = np.asarray(traj.grf)[:, :, 1]
    phi = np.asarray(traj.q)[:, [3, 5]]
    heel = np.zeros(len(t), bool)
    knee = np.zeros(len(t), bool)
    for foot in range(2):
        for i in np.nonzero((fn[:-1, foot] < HEEL_STRIKE_N) & (fn[1:, foot] >= HEEL_STRIKE_N))[0]:
            heel |= (t > t[i] - 1e-9) & (t <= t[i] + PHASE_WINDOW + 1e-9)
        for i in np.nonzero((phi[:-1, foot] > 0) & (phi[1:, foot] <= 0) & (fn[1:, foot] < HEEL_STRIKE_N))[0]:
            knee |= (t > t[i] - 1e-9) & (t <= t[i] + PHASE_WINDOW + 1e-9)
    knee &= ~heel
    swing = ~(heel | knee)
    n_heel = int(np.sum((fn[:-1] < HEEL_STRIKE_N) & (fn[1:] >= HEEL_STRIKE_N)))
    rate = lambda m: float(steps[m].sum() / (m.sum() * OUT_DT)) if m.any() else float("nan")  # noqa: E731
    return dict(heel_strikes=n_heel, impact=rate(heel), knee_strike=rate(knee), swing=rate(swing))


def measure(args) -> dict:
    jax = _import_jaxwalk(args.src)
    import numpy as np

    from jaxwalk import walker
    from jaxwalk.fourbar import with_knee_series
    from jaxwalk.initial import initial_state
    from jaxwalk.params import WalkerConfig
    from jaxwalk.presets import default_params
    from jaxwalk.simulate import simulate_adaptive

    jnp = jax.numpy
    out = {}
    for knee in KNEES:
        p = default_params(-1.0)
        cfg = WalkerConfig(knee=knee)
        s0 = initial_state(p, knee)
        q, qd = s0.q, s0.qd
        # the field as the simulations evaluate it: the parameters an argument, the four-bar's knee
        # series attached once (simulate's entry does the same), not recomputed per evaluation
        pf = with_knee_series(p) if knee == "fourbar" else p
        acc = lambda q, qd, p: walker.acceleration(q, qd, p, cfg)[0]  # noqa: E731, B023
        sj = lambda q, qd, p: jnp.concatenate(walker.stiff_jacobian(q, qd, p, cfg), axis=1)  # noqa: E731, B023
        rng = np.random.default_rng(0)
        qb = q + 1e-3 * jnp.asarray(rng.normal(size=(args.batch, 6)))
        qdb = jnp.broadcast_to(qd, (args.batch, 6))
        r = {}
        for name, f in (("acceleration", acc), ("stiff_jacobian", sj)):
            r[name] = dict(
                flops=_flops(jax, f, q, qd, pf),
                single_s=_loop_time(jax, f, q, qd, pf, args.evals),
                batched_s=_loop_time(
                    jax, jax.vmap(f, in_axes=(0, 0, None)), qb, qdb, pf, max(args.evals // args.batch, 20)
                )
                / args.batch,
            )
        n_out = int(round(args.walk_seconds / OUT_DT))
        walk = jax.jit(lambda p, s: simulate_adaptive(p, s, cfg, n_out, OUT_DT))  # noqa: B023
        t0 = time.perf_counter()
        compiled = walk.lower(p, s0).compile()
        compile_s = time.perf_counter() - t0
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            traj = jax.block_until_ready(compiled(p, s0))
            times.append(time.perf_counter() - t0)
        run_s = sorted(times)[len(times) // 2]
        steps = int(np.asarray(traj.n_steps).sum())
        r["walk"] = dict(
            compile_s=compile_s,
            run_s=run_s,
            steps=steps,
            rejected=int(np.asarray(traj.n_rejected).sum()),
            status=int(np.asarray(traj.status)[-1]),
            per_step_s=run_s / max(steps, 1),
            steps_per_sim_s=steps / args.walk_seconds,
            **_phases(traj),
        )
        out[knee] = r
        print(f"  measured {knee} ({args.src or 'this tree'})", file=sys.stderr, flush=True)
    return out


def _child(rev: str, args) -> dict:
    """The measurements of git revision ``rev`` in a child process (a temporary worktree)."""
    return run_at_revision(rev, __file__, _shared_flags(args))


def _shared_flags(args) -> list[str]:
    return [
        f"--batch={args.batch}",
        f"--evals={args.evals}",
        f"--walk-seconds={args.walk_seconds}",
        f"--repeats={args.repeats}",
    ]


def _row(label, new, old, unit_scale, fmt):
    cells = [label, fmt.format(new * unit_scale)]
    if old is not None:
        cells += [fmt.format(old * unit_scale), f"{old / new:.2f}x" if new else "-"]
    return cells


def report(new: dict, old: dict | None, args, rev: str | None) -> str:
    head = ["quantity", "this tree"] + ([rev, "old / new"] if old is not None else [])
    rows, notes = [], []
    for knee in KNEES:
        n, o = new[knee], (old or {}).get(knee)
        for name in ("acceleration", "stiff_jacobian"):
            for key, label, scale, fmt in (
                ("flops", "flops", 1.0, "{:.0f}"),
                ("single_s", "us, 1 walker", 1e6, "{:.2f}"),
                ("batched_s", f"us per walker, vmap {args.batch}", 1e6, "{:.2f}"),
            ):
                rows.append(_row(f"{knee} {name}: {label}", n[name][key], o and o[name][key], scale, fmt))
            gf = n[name]["flops"] / n[name]["single_s"] / 1e9
            gfo = o and o[name]["flops"] / o[name]["single_s"] / 1e9
            rows.append(
                [f"{knee} {name}: GFLOP/s, 1 walker", f"{gf:.2f}"] + ([f"{gfo:.2f}", "-"] if o else [])
            )
        w, wo = n["walk"], o and o["walk"]
        for key, label, scale, fmt in (
            ("compile_s", f"walk {args.walk_seconds:g} s: cold compile [s]", 1.0, "{:.1f}"),
            ("run_s", f"walk {args.walk_seconds:g} s: run [s]", 1.0, "{:.2f}"),
            ("steps_per_sim_s", "steps per simulated s", 1.0, "{:.0f}"),
            ("per_step_s", "us per step", 1e6, "{:.0f}"),
            ("impact", "steps per s, 30 ms after heel strike", 1.0, "{:.0f}"),
            ("knee_strike", "steps per s, 30 ms after knee strike", 1.0, "{:.0f}"),
            ("swing", "steps per s, elsewhere", 1.0, "{:.0f}"),
        ):
            rows.append(_row(f"{knee} {label}", w[key], wo and wo[key], scale, fmt))
        extra = f"{w['rejected']} rejected, {w['heel_strikes']} heel strikes, status {w['status']}"
        if wo:
            extra += (
                f" | old: {wo['rejected']} rejected, {wo['heel_strikes']} heel strikes, status {wo['status']}"
            )
        notes.append(f"{knee} walk: {extra}")
    for knee_pair in (("acceleration", "single_s"), ("acceleration", "batched_s"), ("walk", "per_step_s")):
        ratio = new["fourbar"][knee_pair[0]][knee_pair[1]] / new["pin"][knee_pair[0]][knee_pair[1]]
        rows.append([f"four-bar / pin: {knee_pair[0]} {knee_pair[1]}", f"{ratio:.2f}"])
    width = [max(len(r[i]) for r in rows + [head] if i < len(r)) for i in range(len(head))]
    lines = ["  ".join(c.ljust(width[i]) for i, c in enumerate(r)) for r in [head] + rows]
    return "\n".join(lines + notes)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--against", metavar="REV", help="also measure git revision REV (side by side)")
    ap.add_argument("--batch", type=int, default=512, help="vmap batch size (512)")
    ap.add_argument("--evals", type=int, default=20000, help="evaluations per timing loop, single (20000)")
    ap.add_argument("--walk-seconds", type=float, default=75.0, help="simulated seconds of the walk (75)")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs of the walk, median (3)")
    ap.add_argument("--quick", action="store_true", help="smoke run: 3 s walk, batch 64, 2000 evaluations")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--src", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.quick:
        args.batch, args.evals, args.walk_seconds, args.repeats = 64, 2000, 3.0, 1
    for name in ("batch", "evals", "repeats"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} must be >= 1")
    if args.walk_seconds <= 0:
        ap.error("--walk-seconds must be > 0")
    if args.json:
        print(json.dumps(measure(args)))
        return 0
    old = _child(args.against, args) if args.against else None
    new = measure(args)
    import jax

    print(f"device: {jax.devices()[0].device_kind}, {os.cpu_count()} CPUs, jax {jax.__version__}, float64")
    print(report(new, old, args, args.against))
    return 0


if __name__ == "__main__":
    sys.exit(main())
