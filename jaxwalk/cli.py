"""Command line interface: ``jaxwalk <command> ...`` (also ``python -m jaxwalk``).

Each subcommand is registered by one small ``_add_<name>(subparsers)`` function that builds its parser
and binds its handler with ``set_defaults(func=...)``; :data:`SUBCOMMANDS` lists them. To add a
command, write ``_add_walk`` (say) and append it there.

Commands:
    knee    paper Figs. 3 and 4 for the Table I knee, and the d theta_k / d theta_t table
    params  the dimensional parameter set, with units
    walk    simulate the walkers on a slope: progress, per-step table, paper Figs. 5 and 6, GIFs, npz
    gait    the periodic gait: fixed point, Floquet multipliers, energy identity, descriptors
    reproduce  paper Figs. 3-8 and REPORT.md, claim by claim (``--quick`` for CI)
    sweep   many walkers at once (vmap, sharding, resumable results; TOML or flags)
    optimize  gradient-based design of the four-bar (the ``optimize`` package; also python -m optimize)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import re
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from jaxwalk import fourbar, presets
from jaxwalk.params import WalkerParams

# theta_k values of the rate table [deg]; all on the paper-procedure grid (1 deg)
RATE_TABLE_THETA_K_DEG = (-10.0, -1.0, 0.0, 1.0, 10.0, 30.0, 60.0, 90.0)
FIG3_NAME = "fig3_fourbar.png"
FIG4_NAME = "fig4_dthetak_dthetat.png"


def _param_set_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--set",
        dest="param_set",
        choices=sorted(presets.LAB_FACTORS),
        default="A",
        help="the lab's parameter set (A: scaled to 6 kg, 0.6 m, the default; B: the built robot)",
    )


# ---------------------------------------------------------------------------------------------
# knee
# ---------------------------------------------------------------------------------------------


def _add_knee(subparsers) -> None:
    parser = subparsers.add_parser(
        "knee",
        help="four-bar knee figures (paper Figs. 3, 4) and the d theta_k / d theta_t table",
        description="Draw the Table I four-bar knee (paper Fig. 3) and |d theta_k / d theta_t| "
        "(paper Fig. 4), and print the rate at full extension by autodiff, in closed form and by the "
        "paper's finite-difference procedure.",
    )
    parser.add_argument("--out", type=Path, default=Path("out/knee"), help="output folder (out/knee)")
    _param_set_option(parser)
    parser.set_defaults(func=_run_knee)


def _run_knee(args: argparse.Namespace) -> int:
    # plots pulls in matplotlib: imported here so that other commands (and --help) stay light
    from jaxwalk import plots

    p = presets.from_lab_factors(args.param_set)
    out = Path(args.out)
    fig3 = plots.save(plots.fig3_fourbar(p), out / FIG3_NAME)
    fig4 = plots.save(plots.fig4_dthetak_dthetat(p), out / FIG4_NAME)

    b_mm = ", ".join(f"{1e3 * float(getattr(p, k)):.2f}" for k in ("b1", "b2", "b3", "b4"))
    theta_bf, theta_bt = math.degrees(float(p.theta_bf)), math.degrees(float(p.theta_bt))
    print(f"Four-bar knee, paper Table I (L = {presets.TABLE_I_SCALE}): b1..b4 = {b_mm} mm, ", end="")
    print(f"theta_bf = {theta_bf:.2f} deg")
    print(f"theta_bt (tibia parallel to femur at phi = 0) = {theta_bt:.4f} deg ", end="")
    print(f"(Table I: {presets.TABLE_I_THETA_BT_DEG:.2f} deg)")
    legs = {k: float(v) for k, v in fourbar.leg_lengths_4b(p).items()}
    jk = ", ".join(f"{k} = {float(getattr(p, k)):.6f} m" for k in ("L_f", "L_t", "l_ty"))
    print(f"4B leg lengths, set {args.param_set} (ICR at phi = 0 placed at the JK knee; JK: {jk}):")
    for name, v in legs.items():
        print(f"  {name:18s} {v: .6f} m")

    rows = plots.rate_table(p, RATE_TABLE_THETA_K_DEG)
    step = plots.PAPER_GRID_STEP_DEG
    print()
    print("|d theta_k / d theta_t| with the femur fixed (theta_f = 0); JK = 1 for every theta_k")
    header = ("theta_k [deg]", "4B autodiff", "closed form", f"paper FD ({step:g} deg)")
    print("  ".join(f"{h:>15s}" for h in header))
    for r in rows:
        closed = "-" if r["closed_form"] is None else f"{r['closed_form']:.6f}"
        print(f"{r['theta_k_deg']:>15.1f}  {r['autodiff']:>15.6f}  {closed:>15s}  {r['paper_fd']:>15.6f}")

    by_deg = {r["theta_k_deg"]: r for r in rows}
    fd_zero = {s: plots.rate_table(p, (0.0,), s)[0]["paper_fd"] for s in (1.0, 0.1, 0.01)}
    print()
    print(
        "The zero of paper Fig. 4 at theta_k = 0 is an artifact of the formula, not of the mechanism: "
        "eq. (7)'s atan2 has its branch cut exactly at phi = 0, so theta_t computed with it jumps by "
        "2 pi there, and a central difference whose stencil spans the cut returns about h / pi for "
        f"a grid step h [rad] ({', '.join(f'{v:.2g} for {s:g} deg' for s, v in fd_zero.items())}), "
        "which tends to 0 as the grid is refined (the -1 deg row spans it too: atan2 puts phi = 0 on "
        "the + side of the cut). The mechanism itself is smooth: autodiff of the continuous "
        f"branch gives {by_deg[0.0]['autodiff']:.6f} at theta_k = 0, equal to the closed form "
        f"(b4 - b3)/b4 = {by_deg[0.0]['closed_form']:.6f}, and the paper's own finite differences "
        f"agree with it wherever they do not straddle phi = 0 ({by_deg[1.0]['paper_fd']:.4f} at "
        f"+1 deg, {by_deg[-10.0]['paper_fd']:.4f} at -10 deg vs autodiff "
        f"{by_deg[1.0]['autodiff']:.4f}, {by_deg[-10.0]['autodiff']:.4f})."
    )
    print()
    print(f"wrote {fig3}")
    print(f"wrote {fig4}")
    return 0


# ---------------------------------------------------------------------------------------------
# params
# ---------------------------------------------------------------------------------------------


def _add_params(subparsers) -> None:
    parser = subparsers.add_parser(
        "params",
        help="print the dimensional parameter set with units",
        description="Print every WalkerParams field of a built-in set (presets.from_lab_factors), "
        "with its unit and meaning.",
    )
    _param_set_option(parser)
    parser.set_defaults(func=_run_params)


_UNIT = re.compile(r"\s*\[([^\]]*)\]")


def _split_doc(doc: str) -> tuple[str, str]:
    """(unit, description) of a WalkerParams field doc: the first ``[...]`` is the unit."""
    m = _UNIT.search(doc)
    if m is None:
        return "", doc
    return m.group(1), (doc[: m.start()] + doc[m.end() :]).strip()


def _format_value(v, unit: str) -> str:
    a = np.asarray(v, dtype=float)
    if a.ndim:
        return "[" + ", ".join(f"{x:.6g}" for x in a.ravel()) + "]"
    s = f"{float(a):.6g}"
    if unit == "rad":
        s += f" ({math.degrees(float(a)):.4g} deg)"
    return s


def params_table(p: WalkerParams) -> list[tuple[str, str, str, str]]:
    """(name, value, unit, description) for every WalkerParams field, in declaration order."""
    rows = []
    for f in dataclasses.fields(p):
        unit, desc = _split_doc(f.metadata["doc"])
        rows.append((f.name, _format_value(getattr(p, f.name), unit), unit, desc))
    return rows


def _run_params(args: argparse.Namespace) -> int:
    factors = presets.LAB_FACTORS[args.param_set]
    p = presets.from_lab_factors(args.param_set)
    print(
        f"Parameter set {args.param_set} (presets.from_lab_factors): Mall = {factors['Mall']:g} kg, "
        f"Lall = {factors['Lall']:g} m; knee of paper Table I; l_f measured from the knee"
    )
    rows = params_table(p)
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    head = ("field", "value", "unit")
    widths = [max(w, len(h)) for w, h in zip(widths, head, strict=True)]
    print(f"{head[0]:<{widths[0]}}  {head[1]:>{widths[1]}}  {head[2]:<{widths[2]}}  meaning")
    for name, value, unit, desc in rows:
        print(f"{name:<{widths[0]}}  {value:>{widths[1]}}  {unit:<{widths[2]}}  {desc}")
    return 0


# ---------------------------------------------------------------------------------------------
# walk
# ---------------------------------------------------------------------------------------------

WALK_KNEES = ("pin", "fourbar")
WALK_SECONDS_PER_STEP = 0.8  # horizon per requested step [s]; the default gait's period is ~0.74 s
WALK_CHUNK_S = 1.0  # longest host-side chunk [s]: one progress update each
WALK_OUT_DT = 0.005  # output interval [s]: 200 samples/s for the plots, the GIF and step timing
FIG5_NAME = "fig5_phase.png"
FIG6_NAME = "fig6_knee.png"


def _add_walk(subparsers) -> None:
    parser = subparsers.add_parser(
        "walk",
        help="simulate the walkers: per-step table, paper Figs. 5 and 6, GIFs and trajectories",
        description="Simulate the default walker (set A) from a near-gait state after heel strike, with "
        "a pin (JK) and/or a four-bar (4B) knee, on a slope. Prints a per-step table and writes paper "
        "Figs. 5 and 6, an animated GIF and the trajectory (npz + json) of each knee into --out. "
        "A walker that falls is a result (exit status 0); bad input exits with status 2.",
    )
    parser.add_argument("--knee", choices=(*WALK_KNEES, "both"), default="both", help="knee(s) (both)")
    parser.add_argument(
        "--slope", type=float, default=-1.0, help="slope [deg], paper sign: negative = downhill (-1)"
    )
    parser.add_argument(
        "--steps", type=int, default=6, help=f"steps to walk: horizon = steps * {WALK_SECONDS_PER_STEP} s (6)"
    )
    parser.add_argument("--out", type=Path, default=Path("out/walk"), help="output folder (out/walk)")
    parser.add_argument("--dt", type=float, default=None, help="time step [s] (the parameter set's, 1e-4)")
    parser.add_argument("--no-gif", action="store_true", help="skip the animated GIFs")
    # hidden: a horizon in seconds instead of steps (tests)
    parser.add_argument("--t-final", type=float, default=None, help=argparse.SUPPRESS)
    parser.set_defaults(func=_run_walk)


def _error(msg: str) -> int:
    print(f"jaxwalk walk: error: {msg}", file=sys.stderr)
    return 2


@contextmanager
def _atomic(path: Path) -> Iterator[Path]:
    """A temporary name next to ``path`` (same suffix) that is renamed onto ``path`` on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _enable_compilation_cache() -> None:
    """Use JAX's persistent compilation cache (four-bar programs take 1-10 min to compile) unless one is set.

    Off switch: JAXWALK_NO_CACHE=1. Location: JAX_COMPILATION_CACHE_DIR, else ~/.cache/jaxwalk/jax.
    Set when a command runs (walk, gait, sweep, reproduce, optimize), not on import.
    """
    import jax

    if os.environ.get("JAXWALK_NO_CACHE") or jax.config.jax_compilation_cache_dir:
        return
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    jax.config.update("jax_compilation_cache_dir", str(base / "jaxwalk" / "jax"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def _git_revision() -> str | None:
    try:
        run = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return run.stdout.strip() or None if run.returncode == 0 else None


def _progress(label: str, t_done: float, t_final: float, eta_s: float | None, stream, note: str = "") -> None:
    frac = min(1.0, t_done / t_final)
    eta = "ETA ?" if eta_s is None else f"ETA {eta_s:.0f} s"
    line = f"[{label}] {t_done:.1f}/{t_final:.1f} s  {100 * frac:3.0f}%  {note or eta}"
    if stream.isatty():
        print(f"\r{line}   ", end="", file=stream, flush=True)
    else:
        print(line, file=stream, flush=True)


def simulate_chunked(params, state0, config, t_final: float, label: str, stream=None) -> dict:
    """Simulate ``t_final`` seconds in equal host-side chunks of at most WALK_CHUNK_S, with progress.

    Every chunk has the same length, so :func:`jaxwalk.simulate.simulate` compiles on the first one
    only; each later chunk continues from the previous ``traj.final`` and its first sample (the
    previous chunk's last) is dropped. Stops after a chunk in which a fatal status bit was set (the
    state is frozen from then on).

    Returns:
        dict of numpy arrays, one per :class:`~jaxwalk.simulate.Trajectory` field except ``final``.
    """
    from jaxwalk.simulate import FATAL, Trajectory, simulate

    stream = sys.stderr if stream is None else stream
    n_chunks = max(1, math.ceil(round(t_final / WALK_CHUNK_S, 9)))
    chunk_s = t_final / n_chunks
    names = [f.name for f in dataclasses.fields(Trajectory) if f.name != "final"]
    parts: list[dict] = []
    state, times = state0, []
    _progress(label, 0.0, t_final, None, stream)
    for k in range(n_chunks):
        start = time.perf_counter()
        traj = simulate(params, state, config, t_final=chunk_s, out_dt=WALK_OUT_DT, check=(k == 0))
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


def step_table(traj: dict, newton_tol: float = 1e-6) -> dict:
    """Per-step summary of a walk: steps between consecutive heel strikes, and the fall if any.

    The initial state is right after a heel strike, so the first step starts at t = 0 with the foot
    loaded there. Steps are numbered from 1.

    Args:
        traj: dict of trajectory arrays (see :func:`simulate_chunked`).
        newton_tol: the config's ``newton_tol``, to count the samples with an unconverged step.
    Returns:
        dict with ``rows`` (list of dicts: step, stance (1 or 2), t_start, period [s], length [m],
        peak_grf [N], status), ``steps_walked`` (complete steps before any fall), ``fell`` (bool),
        ``fell_at_step``, ``fall_time`` [s], ``fall_status`` (text) and ``status`` (one-line text).
    """
    from jaxwalk import events
    from jaxwalk.simulate import FATAL, describe_status

    t, status = traj["t"], traj["status"].astype(int)
    fn0, fmax, cpos = traj["grf"][0, :, 1], traj["grf_max"], traj["contact_pos"]
    fatal = (status & FATAL) != 0
    i_fall = int(np.argmax(fatal)) if fatal.any() else None
    t_end = t[-1] if i_fall is None else t[i_fall]
    times, feet_ = events.heel_strikes(SimpleNamespace(**traj))
    keep = times <= t_end
    starts, foot = [float(x) for x in times[keep]], [int(x) for x in feet_[keep]]
    if np.max(fn0) > events.CONTACT_THRESHOLD:
        starts, foot = [float(t[0]), *starts], [int(np.argmax(fn0)), *foot]

    def x_contact(f, ts):
        return float(np.interp(ts, t, cpos[:, f, 0]))

    def peak(f, a, b):
        sel = (t > a) & (t <= b)
        return float(np.max(fmax[sel, f])) if sel.any() else float("nan")

    rows = []
    for i in range(len(starts) - 1):
        a, b = starts[i], starts[i + 1]
        rows.append(
            dict(
                step=i + 1,
                stance=foot[i] + 1,
                t_start=a,
                period=b - a,
                length=x_contact(foot[i + 1], b) - x_contact(foot[i], a),
                peak_grf=peak(foot[i], a, b),
                status="walking" if foot[i + 1] != foot[i] else "walking (same foot struck again)",
            )
        )
    steps_walked = len(rows)
    out = dict(rows=rows, steps_walked=steps_walked, fell=i_fall is not None)
    if i_fall is not None:
        k = steps_walked + 1
        text = describe_status(status[i_fall] & FATAL)
        a = starts[-1] if starts else float(t[0])
        f = foot[-1] if foot else 0
        rows.append(
            dict(
                step=k,
                stance=f + 1,
                t_start=a,
                period=None,
                length=None,
                peak_grf=peak(f, a, t[i_fall]),
                status=f"fell at step {k}: {text}",
            )
        )
        out.update(fell_at_step=k, fall_time=float(t[i_fall]), fall_status=text)
        out["status"] = f"fell at step {k} ({text}, t = {float(t[i_fall]):.3f} s)"
    elif status[-1] == 0:
        out["status"] = "ok"
    else:
        flagged = status != 0
        n_bad = int(np.sum(traj["newton_err"] > newton_tol))
        out["status"] = (
            f"ok with warnings: {describe_status(status[-1])} at {n_bad} samples (first at t = "
            f"{float(t[np.argmax(flagged)]):.3f} s, largest relative Newton update "
            f"{float(np.max(traj['newton_err'])):.1e})"
        )
    return out


def _print_step_table(knee: str, summary: dict) -> None:
    print(f"{knee}: per-step summary")
    head = ("step", "stance", "period [s]", "length [m]", "peak GRF [N]")
    print("  " + "  ".join(f"{h:>{w}s}" for h, w in zip(head, (4, 6, 10, 10, 12), strict=True)) + "  status")
    for r in summary["rows"]:
        period = "-" if r["period"] is None else f"{r['period']:.3f}"
        length = "-" if r["length"] is None else f"{r['length']:.4f}"
        print(
            f"  {r['step']:>4d}  {'leg ' + str(r['stance']):>6s}  {period:>10s}  {length:>10s}  "
            f"{r['peak_grf']:>12.1f}  {r['status']}"
        )
    if not summary["rows"]:
        print("  (no complete step)")
    if summary["fell"]:
        print(f"{knee}: {summary['status']}")
    else:
        print(f"{knee}: walked {summary['steps_walked']} steps, status {summary['status']}")


def _run_walk(args: argparse.Namespace) -> int:
    import jaxwalk
    from jaxwalk import initial
    from jaxwalk.params import WalkerConfig
    from jaxwalk.validate import validate

    knees = WALK_KNEES if args.knee == "both" else (args.knee,)
    if args.steps < 1:
        return _error(f"--steps must be at least 1, got {args.steps}")
    t_final = args.steps * WALK_SECONDS_PER_STEP if args.t_final is None else args.t_final
    if not (math.isfinite(t_final) and t_final > 0):
        return _error(f"the horizon must be positive, got {t_final} s")
    if args.dt is not None and not (math.isfinite(args.dt) and 0 < args.dt <= WALK_OUT_DT):
        return _error(f"--dt must be in (0, {WALK_OUT_DT}] s, got {args.dt}")
    setups = {}
    try:
        for knee in knees:
            p = presets.default_params(args.slope)
            if args.dt is not None:
                p = p.replace(dt=args.dt)
            config = WalkerConfig(knee=knee)
            setups[knee] = (validate(p, config), config)
    except ValueError as e:
        return _error(str(e))

    _enable_compilation_cache()
    # plots pulls in matplotlib: imported here so that other commands (and --help) stay light
    from jaxwalk import events, plots

    out = Path(args.out)
    written, runs, strikes = [], {}, {}
    for knee, (p, config) in setups.items():
        traj = simulate_chunked(p, initial.initial_state(p, knee), config, t_final, knee)
        summary = step_table(traj, config.newton_tol)
        _print_step_table(knee, summary)
        runs[knee] = (traj, p)
        strikes[knee] = events.heel_strikes(SimpleNamespace(**traj))

        with _atomic(out / f"traj_{knee}.npz") as tmp, open(tmp, "wb") as f:
            np.savez(f, **traj)
        written.append(out / f"traj_{knee}.npz")
        meta = dict(
            knee=knee,
            slope_deg=args.slope,
            dt=float(p.dt),
            t_final=t_final,
            out_dt=WALK_OUT_DT,
            jaxwalk_version=jaxwalk.__version__,
            git_revision=_git_revision(),
            params=p.to_dict(),
            steps=summary["rows"],
            steps_walked=summary["steps_walked"],
            fell=summary["fell"],
            status=summary["status"],
        )
        with _atomic(out / f"traj_{knee}.json") as tmp:
            tmp.write_text(json.dumps(meta, indent=1) + "\n")
        written.append(out / f"traj_{knee}.json")
        if not args.no_gif:
            with _atomic(out / f"walk_{knee}.gif") as tmp:
                plots.walk_animation(_cut_at_fall(traj), p, knee, tmp)
            written.append(out / f"walk_{knee}.gif")
        print()

    cut = {k: (_cut_at_fall(traj), p) for k, (traj, p) in runs.items()}
    for name, fig in ((FIG5_NAME, plots.fig5_phase(cut)), (FIG6_NAME, plots.fig6_knee(cut, strikes))):
        with _atomic(out / name) as tmp:
            plots.save(fig, tmp)
        written.append(out / name)
    for path in written:
        print(f"wrote {path}")
    return 0


def _cut_at_fall(traj: dict) -> dict:
    """The samples up to and including the first one with a fatal status bit (the rest is frozen)."""
    from jaxwalk.simulate import FATAL

    fatal = (traj["status"].astype(int) & FATAL) != 0
    if not fatal.any():
        return traj
    n = int(np.argmax(fatal)) + 1
    return {k: v[:n] for k, v in traj.items()}


# ---------------------------------------------------------------------------------------------


#: Registration functions of the subcommands, in the order ``--help`` lists them.
def _add_gait(subparsers) -> None:
    from jaxwalk.cli_gait import add_gait

    add_gait(subparsers)


def _add_reproduce(subparsers) -> None:
    from jaxwalk.reproduce import add_reproduce

    add_reproduce(subparsers)


def _add_sweep(subparsers) -> None:
    from jaxwalk.cli_sweep import add_sweep

    add_sweep(subparsers)


def _add_optimize(subparsers) -> None:
    # optimize/ is a separate top-level package built on jaxwalk (installed with it); the alias is
    # registered lazily so jaxwalk never imports it unless the command is used
    try:
        from optimize.cli import add_optimize
    except ModuleNotFoundError as e:  # a jaxwalk installed without the optimize package
        if e.name != "optimize":
            raise
        return
    add_optimize(subparsers)


SUBCOMMANDS: list[Callable] = [
    _add_knee,
    _add_params,
    _add_walk,
    _add_gait,
    _add_reproduce,
    _add_sweep,
    _add_optimize,
]


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every registered subcommand."""
    parser = argparse.ArgumentParser(
        prog="jaxwalk", description="Differentiable passive biped walkers with pin or four-bar knees."
    )
    subparsers = parser.add_subparsers(dest="command", required=True)
    for add in SUBCOMMANDS:
        add(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    args = build_parser().parse_args(sys.argv[1:] if argv is None else list(argv))
    return int(args.func(args) or 0)
