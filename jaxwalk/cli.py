"""Command line interface: ``jaxwalk <command> ...`` (also ``python -m jaxwalk``).

Each subcommand is registered by one small ``_add_<name>(subparsers)`` function that builds its parser
and binds its handler with ``set_defaults(func=...)``; :data:`SUBCOMMANDS` lists them. To add a
command, write ``_add_walk`` (say) and append it there.

Commands:
    knee    paper Figs. 3 and 4 for the Table I knee, and the d theta_k / d theta_t table
    params  the dimensional parameter set, with units
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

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

#: Registration functions of the subcommands, in the order ``--help`` lists them.
SUBCOMMANDS: list[Callable] = [_add_knee, _add_params]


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
