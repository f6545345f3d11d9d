"""Integrator benchmark: jaxwalk's fixed-step Radau IIA against diffrax Kvaerno5 and scipy Radau / BDF.

All methods integrate the same vector field, ``y = (q, qd) -> (qd, acceleration(q, qd)[0])``, of the
default walker (``presets.default_params()``, pin knee unless ``--knee``) from ``initial_state`` for
``--t-final`` seconds (default 1.6 s, two steps), and are scored against a reference run for

* the GRF peak: the largest normal ground force over the run. jaxwalk: ``Trajectory.grf_max`` (all
  Radau stages of every step); diffrax / scipy: ``acceleration``'s ``aux["grf"]`` evaluated on their
  dense output on a 1e-4 s grid (not timed);
* the hip position ``q[0:2]`` at ``t_final``.

Cost is the wall time of a compiled run (median of ``REPEATS`` runs after ``block_until_ready``;
a single run when one takes longer than ``LONG_RUN_S``), with the compile time separately (AOT
``lower().compile()`` for the jitted solvers; the first calls of the jitted right-hand side and
Jacobian for scipy). Every cost is also given as a ratio to a jaxwalk run in the same process.

Run ``python benchmarks/integrator.py [--knee pin] [--t-final 1.6] [--quick]``; results and their
interpretation are in ``benchmarks/README.md``.
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import platform
import statistics
import sys
import time
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from jaxwalk.initial import initial_state
from jaxwalk.params import WalkerConfig
from jaxwalk.presets import default_params
from jaxwalk.simulate import simulate_adaptive, simulate_steps, status_summary, step_counts
from jaxwalk.walker import acceleration, stiff_jacobian

REPEATS = 3  # timed runs per contestant (median reported)
LONG_RUN_S = 30.0  # a run longer than this is timed once (the median of 3 would cost minutes)
SCIPY_TIMEOUT_S = 120.0  # a scipy run is abandoned (reported 'timeout') after this long
GRF_GRID_DT = 1e-4  # [s] grid on which diffrax / scipy dense output is scanned for the GRF peak
JAXWALK_OUT_DT = 1e-3  # [s] jaxwalk output interval (grf_max covers every stage in between)
REF_DT = 1.25e-5  # [s] reference: jaxwalk Radau at 1/8 of the default step (benchmarks/README.md, Integrator)
NEWTON_TOL = 1e-6  # a jaxwalk output interval counts as a Newton failure above this update size
GRF_TARGET = 1e-3  # the issue's accuracy target: relative GRF-peak error
WALK_100_STEPS_S = 75.0  # [s] simulated time of a 100-step walk (about 0.75 s per step)
TARGET_SPEEDUP_VS_SCIPY = 50.0
TARGET_WALK_100_S = 1.0
TARGET_COMPILE_S = 20.0


@dataclass
class Row:
    method: str
    setting: str
    wall: float = math.nan  # [s] median run time
    runs: int = 0
    compile_s: float = math.nan
    steps: float = math.nan  # accepted steps (jaxwalk: fixed steps)
    grf_peak: float = math.nan  # [N]
    hip_end: np.ndarray | None = None  # (2,) [m]
    notes: list[str] = field(default_factory=list)
    grf_err: float = math.nan
    hip_err: float = math.nan
    cost_ratio: float = math.nan


def _median_time(fn, repeats: int = REPEATS):
    """(median wall [s], runs, last result) of ``fn()`` with ``jax.block_until_ready``."""
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
        if times[-1] > LONG_RUN_S:
            break
    return statistics.median(times), len(times), out


def _energy_and_status_notes(row, traj) -> None:
    """Append the energy drift (mechanical + elastic + dissipated) and any status flag to row.notes."""
    energy = np.asarray(traj.total_energy)
    row.notes.append(
        f"dE_end={energy[-1] - energy[0]:+.1e} J, max|dE|={np.max(np.abs(energy - energy[0])):.1e} J"
    )
    status = status_summary(traj)
    if status != "ok":
        row.notes.append(f"status: {status}")


class Bench:
    """The walker, its first-order vector field and the contestants' runners."""

    def __init__(self, knee: str, t_final: float):
        self.knee = knee
        self.t_final = t_final
        self.params = default_params()
        self.config = WalkerConfig(knee=knee)
        self.state0 = initial_state(self.params, knee)
        self.y0 = jnp.concatenate([self.state0.q, self.state0.qd])
        n_grid = int(round(t_final / GRF_GRID_DT))
        self.grid = np.linspace(0.0, t_final, n_grid + 1)
        p, cfg = self.params, self.config

        def field_fn(y):
            q, qd = y[:6], y[6:]
            return jnp.concatenate([qd, acceleration(q, qd, p, cfg)[0]])

        self.field_fn = field_fn

        @jax.jit
        def grf_peak(ys):
            grf = jax.vmap(lambda y: acceleration(y[:6], y[6:], p, cfg)[1]["grf"])(ys)
            return jnp.max(grf[..., 1])

        self.grf_peak_of_states = grf_peak

    # ------------------------------------------------------------------ jaxwalk
    def jaxwalk(
        self, dt: float, out_dt: float = JAXWALK_OUT_DT, label: str = "jaxwalk Radau IIA", repeats=REPEATS
    ):
        """Fixed-step jaxwalk run at ``dt``; returns (Row, trajectory)."""
        params = self.params.replace(dt=dt)
        n_out, save_every = step_counts(dt, self.t_final, out_dt, self.config.jac_every)
        n_steps = n_out * save_every
        t0 = time.perf_counter()
        compiled = simulate_steps.lower(
            params, self.state0, config=self.config, n_out=n_out, save_every=save_every
        ).compile()
        compile_s = time.perf_counter() - t0
        wall, runs, traj = _median_time(lambda: compiled(params, self.state0), repeats)
        row = Row(label, f"dt={dt:.3g}", wall=wall, runs=runs, compile_s=compile_s, steps=n_steps)
        row.grf_peak = float(jnp.max(traj.grf_max))
        row.hip_end = np.asarray(traj.q[-1, :2])
        t_end = n_steps * dt
        if abs(t_end - self.t_final) > 1e-9:
            row.notes.append(f"ends at t={t_end:.6f} s")
        fails = int((traj.newton_err > NEWTON_TOL).sum())
        row.notes.append(f"Newton-failed intervals {fails}/{n_out}")
        _energy_and_status_notes(row, traj)
        return row, traj

    def jaxwalk_adaptive(self, tol: float, out_dt: float = JAXWALK_OUT_DT, repeats=REPEATS):
        """Adaptive-step jaxwalk run (``simulate_adaptive``) at rtol = atol = ``tol``; returns a Row."""
        params = self.params.replace(rtol=tol, atol=tol)
        n_out = int(round(self.t_final / out_dt))
        t0 = time.perf_counter()
        compiled = simulate_adaptive.lower(
            params, self.state0, config=self.config, n_out=n_out, out_dt=out_dt
        ).compile()
        compile_s = time.perf_counter() - t0
        wall, runs, traj = _median_time(lambda: compiled(params, self.state0, out_dt=out_dt), repeats)
        steps = int(traj.n_steps.sum())
        row = Row(
            "jaxwalk adaptive", f"rtol=atol={tol:g}", wall=wall, runs=runs, compile_s=compile_s, steps=steps
        )
        row.grf_peak = float(jnp.max(traj.grf_max))
        row.hip_end = np.asarray(traj.q[-1, :2])
        row.notes.append(f"rejected {int(traj.n_rejected.sum())}")
        _energy_and_status_notes(row, traj)
        return row

    # ------------------------------------------------------------------ diffrax
    def diffrax_solver(self):
        """AOT-compiled ``(y0, rtol, atol) -> (ys on the GRF grid, stats, result)`` and its compile time.

        rtol / atol are traced, so every tolerance shares one compilation.
        """
        import diffrax

        term = diffrax.ODETerm(lambda t, y, args: self.field_fn(y))
        ts = jnp.asarray(self.grid)
        t_final = self.t_final

        @jax.jit
        def solve(y0, rtol, atol):
            sol = diffrax.diffeqsolve(
                term,
                diffrax.Kvaerno5(),
                0.0,
                t_final,
                GRF_GRID_DT,
                y0,
                saveat=diffrax.SaveAt(ts=ts),
                stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol),
                max_steps=2**20,
                throw=False,
            )
            return sol.ys, sol.stats, sol.result == diffrax.RESULTS.successful

        tol = jnp.asarray(1e-6)
        t0 = time.perf_counter()
        compiled = solve.lower(self.y0, tol, tol).compile()
        return compiled, time.perf_counter() - t0

    def diffrax(self, compiled, compile_s: float, tol: float, repeats=REPEATS) -> Row:
        tol_arr = jnp.asarray(tol)
        wall, runs, (ys, stats, ok) = _median_time(lambda: compiled(self.y0, tol_arr, tol_arr), repeats)
        row = Row("diffrax Kvaerno5+PID", f"rtol=atol={tol:.0e}", wall=wall, runs=runs, compile_s=compile_s)
        row.steps = int(stats["num_accepted_steps"])
        row.notes.append(f"rejected {int(stats['num_rejected_steps'])}")
        if not bool(ok):
            row.notes.append("diffrax did not finish successfully (max_steps or a solver failure)")
        row.grf_peak = float(self.grf_peak_of_states(ys))
        row.hip_end = np.asarray(ys[-1, :2])
        return row

    # ------------------------------------------------------------------ scipy
    def scipy_functions(self):
        """Jitted numpy-boundary (rhs, jac) and the time of their first calls (compilation)."""
        rhs = jax.jit(self.field_fn)
        jac = jax.jit(jax.jacfwd(self.field_fn))
        y0 = np.asarray(self.y0)
        t0 = time.perf_counter()
        jax.block_until_ready(rhs(y0))
        jax.block_until_ready(jac(y0))
        return rhs, jac, time.perf_counter() - t0

    def scipy(self, rhs, jac, compile_s: float, method: str, tol: float, repeats=REPEATS) -> Row:
        from scipy.integrate import solve_ivp

        row = Row(f"scipy {method}", f"rtol=atol={tol:.0e}", compile_s=compile_s)

        class Timeout(Exception):
            pass

        def run():
            deadline = time.perf_counter() + SCIPY_TIMEOUT_S

            def fun(t, y):
                if time.perf_counter() > deadline:
                    raise Timeout
                return np.asarray(rhs(y))

            return solve_ivp(
                fun,
                (0.0, self.t_final),
                np.asarray(self.y0),
                method=method,
                rtol=tol,
                atol=tol,
                jac=lambda t, y: np.asarray(jac(y)),
                dense_output=True,
            )

        try:
            wall, runs, sol = _median_time(run, repeats)
        except Timeout:
            row.notes.append(f"timeout (> {SCIPY_TIMEOUT_S:.0f} s)")
            return row
        row.wall, row.runs = wall, runs
        row.steps = len(sol.t) - 1
        row.notes.append(f"nfev {sol.nfev}, njev {sol.njev}, nlu {sol.nlu}")
        if sol.status != 0:
            row.notes.append(f"scipy status {sol.status}: {sol.message}")
            return row
        ys = jnp.asarray(sol.sol(self.grid).T)
        row.grf_peak = float(self.grf_peak_of_states(ys))
        row.hip_end = np.asarray(sol.y[:2, -1])
        return row

    # ------------------------------------------------------------------ where the time goes
    def breakdown(self, n: int = 2000) -> list[str]:
        """Per-call costs inside one compiled scan (no dispatch) and through the numpy boundary."""
        p, cfg = self.params, self.config
        y0 = self.y0

        def looped(fn):
            @jax.jit
            def run(y):
                def body(c, _):
                    out = fn(y + 1e-12 * c)  # depends on the carry, so XLA cannot hoist it
                    return c + jnp.sum(jax.tree_util.tree_leaves(out)[0]) * 1e-30, None

                return jax.lax.scan(body, jnp.zeros(()), None, length=n)[0]

            jax.block_until_ready(run(y0))
            wall, _, _ = _median_time(lambda: run(y0))
            return wall / n * 1e6

        acc_us = looped(lambda y: acceleration(y[:6], y[6:], p, cfg)[0])
        stiff_us = looped(lambda y: stiff_jacobian(y[:6], y[6:], p, cfg))
        full_jac_us = looped(jax.jacfwd(self.field_fn))
        rhs = jax.jit(self.field_fn)
        y_np = np.asarray(y0)
        np.asarray(rhs(y_np))
        t0 = time.perf_counter()
        for _ in range(n):
            np.asarray(rhs(y_np))
        rhs_np_us = (time.perf_counter() - t0) / n * 1e6
        return [
            f"acceleration (one vector-field evaluation), inside a compiled scan: {acc_us:.1f} us",
            f"stiff_jacobian (jaxwalk's Newton Jacobian), inside a compiled scan: {stiff_us:.1f} us",
            f"jax.jacfwd of the whole first-order field, inside a compiled scan: {full_jac_us:.1f} us",
            f"jitted right-hand side called from numpy (scipy's path): {rhs_np_us:.1f} us per call",
        ]


def score(rows: list[Row], ref: Row) -> None:
    for r in rows:
        if r.hip_end is not None:
            r.grf_err = abs(r.grf_peak - ref.grf_peak) / ref.grf_peak
            r.hip_err = float(np.linalg.norm(r.hip_end - ref.hip_end))


def pick_baseline(rows: list[Row]) -> tuple[Row, str]:
    """The cheapest jaxwalk row meeting the GRF target (else the most accurate one), with a reason."""
    jw = [r for r in rows if r.method.startswith("jaxwalk") and not math.isnan(r.grf_err)]
    ok = [r for r in jw if r.grf_err <= GRF_TARGET]
    if ok:
        return min(ok, key=lambda r: r.wall), f"cheapest jaxwalk run with GRF-peak error <= {GRF_TARGET:g}"
    best = min(jw, key=lambda r: r.grf_err)
    return best, f"no jaxwalk run reached GRF-peak error <= {GRF_TARGET:g}; the most accurate one"


def _fmt(x, spec):
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def format_table(rows: list[Row], t_final: float) -> str:
    head = (
        f"{'method':22s} {'setting':17s} {'wall/sim-s':>10s} {'steps/s':>9s} {'steps':>7s} "
        f"{'compile':>8s} {'GRF err':>8s} {'hip err':>8s} {'cost':>7s} {'100-step':>9s}  notes"
    )
    units = (
        f"{'':22s} {'':17s} {'[s/s]':>10s} {'':>9s} {'':>7s} {'[s]':>8s} {'[rel]':>8s} {'[m]':>8s} "
        f"{'ratio':>7s} {'walk [s]':>9s}"
    )
    lines = [head, units, "-" * len(head)]
    for r in rows:
        per_sim_s = r.wall / t_final
        lines.append(
            f"{r.method:22s} {r.setting:17s} {_fmt(per_sim_s, '10.3f')} "
            f"{_fmt(r.steps / r.wall, '9.0f')} {_fmt(float(r.steps), '7.0f')} "
            f"{_fmt(r.compile_s, '8.1f')} {_fmt(r.grf_err, '8.1e')} {_fmt(r.hip_err, '8.1e')} "
            f"{_fmt(r.cost_ratio, '7.2f')} {_fmt(per_sim_s * WALK_100_STEPS_S, '9.1f')}  "
            + "; ".join(r.notes + ([f"{r.runs} run"] if r.runs == 1 else []))
        )
    return "\n".join(lines)


def _met(ok: bool) -> str:
    return "met" if ok else "missed"


def targets(rows: list[Row], base: Row, t_final: float) -> list[str]:
    out = []
    radau = [r for r in rows if r.method == "scipy Radau" and r.grf_err <= GRF_TARGET]
    if radau:
        s = min(radau, key=lambda r: r.wall)
        speed = s.wall / base.wall
        out.append(
            f"speed-up vs scipy Radau at GRF error <= {GRF_TARGET:g} ({s.setting}): {speed:.2f}x "
            f"(target >= {TARGET_SPEEDUP_VS_SCIPY:g}x: {_met(speed >= TARGET_SPEEDUP_VS_SCIPY)})"
        )
    else:
        out.append(f"no scipy Radau run reached GRF error <= {GRF_TARGET:g}: speed-up target not assessed")
    walk = base.wall / t_final * WALK_100_STEPS_S
    out.append(
        f"100-step walk ({WALK_100_STEPS_S:g} s simulated), extrapolated from {base.method} {base.setting}: "
        f"{walk:.1f} s (target <= {TARGET_WALK_100_S:g} s: {_met(walk <= TARGET_WALK_100_S)})"
    )
    out.append(
        f"compile of {base.method} {base.setting}: {base.compile_s:.1f} s "
        f"(target <= {TARGET_COMPILE_S:g} s: {_met(base.compile_s <= TARGET_COMPILE_S)})"
    )
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--knee", choices=("pin", "fourbar"), default="pin")
    ap.add_argument(
        "--t-final", type=float, default=None, help="simulated time [s] (default 1.6; quick: 0.3)"
    )
    ap.add_argument("--quick", action="store_true", help="smoke mode: 0.3 s, one setting per method")
    args = ap.parse_args(argv)
    t_final = args.t_final if args.t_final is not None else (0.3 if args.quick else 1.6)

    print(f"date: {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC")
    print(
        f"jax {jax.__version__}; devices: {jax.devices()}; host: {platform.machine()}, "
        f"{os.cpu_count()} CPUs; python {platform.python_version()}"
    )
    try:
        import diffrax
        import scipy

        print(f"diffrax {diffrax.__version__}; scipy {scipy.__version__}")
    except ImportError as e:  # the 'bench' extra
        print(f"missing benchmark dependency ({e}); pip install -e '.[bench]'")
        return 2
    print(
        f"walker: default_params(), knee={args.knee}, t_final={t_final} s, "
        f"mode={'quick' if args.quick else 'full'}"
    )
    sys.stdout.flush()

    b = Bench(args.knee, t_final)
    if args.quick:
        jw_dts, jw_tols, dx_tols, sp_runs = [1e-4], [1e-5], [1e-6], [("Radau", 1e-6)]
    else:
        jw_dts = [4e-4, 2e-4, 1e-4, 5e-5]
        jw_tols = [1e-4, 1e-5, 1e-6]
        dx_tols = [1e-6, 1e-8, 1e-10]
        sp_runs = [("Radau", 1e-6), ("BDF", 1e-6), ("Radau", 1e-8), ("BDF", 1e-8)]

    def progress(msg):
        print(f"  [{time.strftime('%H:%M:%S')}] {msg}", flush=True)

    progress(f"reference: jaxwalk dt={REF_DT:g}")
    ref, ref_traj = b.jaxwalk(REF_DT, out_dt=GRF_GRID_DT, label="reference jaxwalk", repeats=1)
    ref.setting = f"dt={REF_DT:g}"
    # how much a 1e-4 s sampling of the state loses against grf_max over all stages
    floor = abs(float(jnp.max(ref_traj.grf[..., 1])) - ref.grf_peak) / ref.grf_peak
    del ref_traj

    rows: list[Row] = []
    for dt in jw_dts:
        progress(f"jaxwalk dt={dt:g}")
        rows.append(b.jaxwalk(dt)[0])
    for tol in jw_tols:
        progress(f"jaxwalk adaptive tol={tol:g}")
        rows.append(b.jaxwalk_adaptive(tol))
    progress("diffrax: compile")
    dx, dx_compile = b.diffrax_solver()
    for tol in dx_tols:
        progress(f"diffrax tol={tol:g}")
        rows.append(b.diffrax(dx, dx_compile, tol))
    rhs, jac, sp_compile = b.scipy_functions()
    for method, tol in sp_runs:
        progress(f"scipy {method} tol={tol:g}")
        rows.append(b.scipy(rhs, jac, sp_compile, method, tol))
    other = None
    if not args.quick:
        other_knee = "fourbar" if args.knee == "pin" else "pin"
        progress(f"jaxwalk {other_knee} knee dt=1e-4 (cost only)")
        other = Bench(other_knee, t_final).jaxwalk(1e-4, label=f"jaxwalk {other_knee} knee")[0]
        other.hip_end = None  # a different walker: no accuracy against this reference
        progress("cost breakdown")
        breakdown = b.breakdown()

    score(rows, ref)
    base, why = pick_baseline(rows)
    for r in rows + ([other] if other else []):
        r.cost_ratio = r.wall / base.wall
    ref.grf_err = ref.hip_err = 0.0

    print()
    print(
        f"reference: {ref.method} {ref.setting}: GRF peak {ref.grf_peak:.4f} N, hip end {ref.hip_end} m, "
        f"{ref.wall:.1f} s run, {ref.compile_s:.1f} s compile; {'; '.join(ref.notes)}"
    )
    print(
        f"GRF-peak sampling floor: a {GRF_GRID_DT:g} s sampling of the reference state misses {floor:.1e} "
        "(relative) of its all-stage peak"
    )
    print(f"cost ratio baseline: {base.method} {base.setting} ({why})")
    print()
    print(format_table(rows + ([other] if other else []), t_final))
    print()
    for line in targets(rows, base, t_final):
        print(line)
    if not args.quick:
        print()
        print("where the time goes (pin walker unless stated):")
        for line in breakdown:
            print("  " + line)
        jw = next(r for r in rows if r.setting == "dt=0.0001" and r.method.startswith("jaxwalk"))
        print(
            f"  jaxwalk step at dt=1e-4: {jw.wall / jw.steps * 1e6:.1f} us "
            f"({other.method}: {other.wall / other.steps * 1e6:.1f} us, {other.wall / jw.wall:.1f}x)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
