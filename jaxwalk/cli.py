"""Command line interface: ``jaxwalk <command> ...`` (also ``python -m jaxwalk``).

Each subcommand is registered by one small ``_add_<name>(subparsers)`` function that builds its parser
(``cli_common.add_command``: an example in its ``--help``) and binds its handler with
``set_defaults(func=...)``; :data:`SUBCOMMANDS` lists them. To add a command, write ``_add_walk``
(say) and append it there. The walker options (``--set``, ``--param``, ``--kneecap``), the up-front
checks and the one-line errors are :mod:`jaxwalk.cli_common`'s; what the commands compute lives in
library modules (``runner``, ``summaries``, ``io``, ``sweep``, ``reproduce``), none of which imports
a ``cli*`` module.

Commands:
    knee    paper Figs. 3 and 4 for the Table I knee, and the d theta_k / d theta_t table
    params  the dimensional parameter set, with units
    walk    simulate the walkers on a slope: progress, per-step table, paper Figs. 5 and 6, GIFs, npz
    gait    the periodic gait: fixed point, Floquet multipliers, energy identity, descriptors
    reproduce  paper Figs. 3-8 and REPORT.md, claim by claim (``--quick`` for CI; jaxwalk.cli_reproduce)
    sweep   many walkers at once (vmap, sharding, resumable results; TOML or flags)
    optimize  gradient-based design of the four-bar (the ``optimize`` package; also python -m optimize)
    optimize-front  the heel-strike force / stability boundary front (also python -m optimize.cli_front)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from jaxwalk import cli_common as cc
from jaxwalk import fourbar, presets
from jaxwalk.io import atomic, enable_compilation_cache, git_revision
from jaxwalk.params import WalkerParams
from jaxwalk.runner import OUT_DT as WALK_OUT_DT
from jaxwalk.runner import cut_at_fall, simulate_chunked
from jaxwalk.summaries import step_table

__all__ = ["build_parser", "main", "params_table", "simulate_chunked", "step_table"]

# theta_k values of the rate table [deg]; all on the paper-procedure grid (1 deg)
RATE_TABLE_THETA_K_DEG = (-10.0, -1.0, 0.0, 1.0, 10.0, 30.0, 60.0, 90.0)
FIG3_NAME = "fig3_fourbar.png"
FIG4_NAME = "fig4_dthetak_dthetat.png"


# ---------------------------------------------------------------------------------------------
# knee
# ---------------------------------------------------------------------------------------------


def _add_knee(subparsers) -> None:
    parser = cc.add_command(
        subparsers,
        "knee",
        help="four-bar knee figures (paper Figs. 3, 4) and the d theta_k / d theta_t table",
        description="Draw the Table I four-bar knee (paper Fig. 3) and |d theta_k / d theta_t| "
        "(paper Fig. 4), and print the rate at full extension by autodiff, in closed form and by the "
        "paper's finite-difference procedure.",
        examples=("jaxwalk knee --set B --out out/knee_B",),
    )
    parser.add_argument("--out", type=Path, default=Path("out/knee"), help="output folder (out/knee)")
    cc.add_set_option(parser)
    parser.set_defaults(func=_run_knee)


def _run_knee(args: argparse.Namespace) -> int:
    try:
        out = cc.make_out_dir(args.out)
    except cc.BadInput as e:
        return cc.fail("knee", str(e))
    # plots pulls in matplotlib: imported here so that other commands (and --help) stay light
    from jaxwalk import plots

    p = presets.from_lab_factors(args.param_set)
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
    parser = cc.add_command(
        subparsers,
        "params",
        help="print the dimensional parameter set with units",
        description="Print every WalkerParams field of a built-in set (presets.from_lab_factors), "
        "with its unit and meaning: the names that --param NAME=VALUE of walk, gait, reproduce and "
        "sweep take.",
        examples=("jaxwalk params --set B",),
    )
    cc.add_set_option(parser)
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
FIG5_NAME = "fig5_phase.png"
FIG6_NAME = "fig6_knee.png"
WALKS_GIF_NAME = "walk.gif"  # both knees side by side (written when more than one knee walks)
_SLOPE_FLAG = "set the slope with --slope [deg]"


def _add_walk(subparsers) -> None:
    parser = cc.add_command(
        subparsers,
        "walk",
        help="simulate the walkers: per-step table, paper Figs. 5 and 6, GIFs and trajectories",
        description="Simulate a walker (default: set A) from a near-gait state after heel strike, with "
        "a pin (JK) and/or a four-bar (4B) knee, on a slope. Prints a per-step table and writes paper "
        "Figs. 5 and 6, an animated GIF and the trajectory (npz + json) of each knee into --out, and "
        f"with both knees {WALKS_GIF_NAME}, the two walkers side by side. "
        "A walker that falls is a result (exit status 0); bad input exits with status 2.",
        examples=(
            "jaxwalk walk --knee pin --steps 10 --out out/walk_pin",
            "jaxwalk walk --set B --param k_knee=150 --param theta_bf_deg=20 --kneecap push-only",
        ),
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
    cc.add_walker_options(parser)
    # hidden: a horizon in seconds instead of steps (tests)
    parser.add_argument("--t-final", type=float, default=None, help=argparse.SUPPRESS)
    parser.set_defaults(func=_run_walk)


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


def _walk_setups(args: argparse.Namespace) -> tuple[float, dict]:
    """(horizon [s], knee -> (validated params, config)); ``cli_common.BadInput`` on bad flags."""
    cc.check_at_least(args.steps, 1, "--steps")
    t_final = args.steps * WALK_SECONDS_PER_STEP if args.t_final is None else args.t_final
    cc.check_positive(t_final, "--t-final", "s")
    if args.dt is not None and not (math.isfinite(args.dt) and 0 < args.dt <= WALK_OUT_DT):
        raise cc.BadInput(f"--dt must be in (0, {WALK_OUT_DT}] s, got {args.dt}")
    p, blame = cc.walker_params(args, args.slope, forbid={"slope": _SLOPE_FLAG})
    blame["slope"] = f"--slope {args.slope:g}"
    if args.dt is not None:
        p = p.replace(dt=args.dt)
        blame["dt"] = f"--dt {args.dt:g}"
    if not 0 < float(p.dt) <= WALK_OUT_DT:
        raise cc.BadInput(f"{blame.get('dt', '--set')}: the time step must be in (0, {WALK_OUT_DT}] s")
    knees = WALK_KNEES if args.knee == "both" else (args.knee,)
    setups = {}
    for knee in knees:
        config = cc.walker_config(args, knee)
        setups[knee] = (cc.check_walker(p, config, blame), config)
    return t_final, setups


def _run_walk(args: argparse.Namespace) -> int:
    import jaxwalk
    from jaxwalk import initial

    try:
        t_final, setups = _walk_setups(args)
        out = cc.make_out_dir(args.out)
    except cc.BadInput as e:
        return cc.fail("walk", str(e))

    enable_compilation_cache()
    # plots pulls in matplotlib: imported here so that other commands (and --help) stay light
    from jaxwalk import events, plots

    written, runs, strikes = [], {}, {}
    for knee, (p, config) in setups.items():
        traj = simulate_chunked(p, initial.initial_state(p, knee), config, t_final, knee)
        summary = step_table(traj, config.newton_tol)
        _print_step_table(knee, summary)
        runs[knee] = (traj, p)
        strikes[knee] = events.heel_strikes(SimpleNamespace(**traj))

        with atomic(out / f"traj_{knee}.npz") as tmp, open(tmp, "wb") as f:
            np.savez(f, **traj)
        written.append(out / f"traj_{knee}.npz")
        meta = dict(
            knee=knee,
            slope_deg=args.slope,
            dt=float(p.dt),
            t_final=t_final,
            out_dt=WALK_OUT_DT,
            param_set=args.param_set,
            param=list(args.param),
            kneecap_pull=config.kneecap_pull,
            scuff_gate=config.scuff_gate,
            jaxwalk_version=jaxwalk.__version__,
            git_revision=git_revision(),
            params=p.to_dict(),
            steps=summary["rows"],
            steps_walked=summary["steps_walked"],
            fell=summary["fell"],
            status=summary["status"],
        )
        with atomic(out / f"traj_{knee}.json") as tmp:
            tmp.write_text(json.dumps(meta, indent=1) + "\n")
        written.append(out / f"traj_{knee}.json")
        if not args.no_gif:
            with atomic(out / f"walk_{knee}.gif") as tmp:
                plots.walk_animation(cut_at_fall(traj), p, knee, tmp)
            written.append(out / f"walk_{knee}.gif")
        print()

    cut = {k: (cut_at_fall(traj), p) for k, (traj, p) in runs.items()}
    for name, fig in ((FIG5_NAME, plots.fig5_phase(cut)), (FIG6_NAME, plots.fig6_knee(cut, strikes))):
        with atomic(out / name) as tmp:
            plots.save(fig, tmp)
        written.append(out / name)
    if len(cut) > 1 and not args.no_gif:  # both knees: one GIF with the walkers side by side
        with atomic(out / WALKS_GIF_NAME) as tmp:
            plots.walks_animation(cut, tmp)
        written.append(out / WALKS_GIF_NAME)
    for path in written:
        print(f"wrote {path}")
    return 0


# ---------------------------------------------------------------------------------------------


#: Registration functions of the subcommands, in the order ``--help`` lists them.
def _add_gait(subparsers) -> None:
    from jaxwalk.cli_gait import add_gait

    add_gait(subparsers)


def _add_reproduce(subparsers) -> None:
    from jaxwalk.cli_reproduce import add_reproduce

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


def _add_optimize_front(subparsers) -> None:
    try:  # as _add_optimize
        from optimize.cli_front import add_optimize_front
    except ModuleNotFoundError as e:
        if e.name != "optimize":
            raise
        return
    add_optimize_front(subparsers)


SUBCOMMANDS: list[Callable] = [
    _add_knee,
    _add_params,
    _add_walk,
    _add_gait,
    _add_reproduce,
    _add_sweep,
    _add_optimize,
    _add_optimize_front,
]


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every registered subcommand."""
    parser = cc.Parser(
        prog="jaxwalk",
        description="Differentiable passive biped walkers with pin or four-bar knees. "
        "Each command's --help shows an example; bad input exits with status 2 and a one-line message.",
    )
    subparsers = parser.add_subparsers(dest="command", required=True)
    for add in SUBCOMMANDS:
        add(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    args = build_parser().parse_args(sys.argv[1:] if argv is None else list(argv))
    return int(args.func(args) or 0)
