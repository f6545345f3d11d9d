"""``python -m optimize.cli_front`` (and ``jaxwalk optimize-front``): the heel-strike force / stability
boundary trade-off front of the four-bar knee (:mod:`optimize.front`).

Writes into ``--out``: ``front.json`` (every point as it is finished), ``front.md`` (the table and
which designs beat Table I), ``front.png`` (the front with Table I) and one ``log_K.jsonl`` per
weighting.
"""

from __future__ import annotations

import argparse
import sys


def _add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument(
        "--slope-deg", type=float, default=-0.4, help="design slope [deg], paper sign (default -0.4)"
    )
    ap.add_argument(
        "--guess-from-deg",
        type=float,
        default=-1.0,
        help="slope at which Table I's gait is guessed, then followed to the design slope (default -1)",
    )
    ap.add_argument(
        "--alphas",
        type=float,
        nargs="+",
        help="weightings in [0, 1]: 0 = force only, 1 = spectral radius only (default 0, 0.46-0.57, 1: 8)",
    )
    ap.add_argument(
        "--force",
        choices=("rigid", "impact"),
        default="rigid",
        help="the force optimised: rigid-comparable (2 ms after the strike on a plastic stiff contact, "
        "default) or the compliant contact's smooth impact peak",
    )
    ap.add_argument("--iters", type=int, default=8, help="Adam iterations per weighting (default 8)")
    ap.add_argument(
        "--lr", type=float, default=0.25, help="Adam learning rate in design units (default 0.25)"
    )
    ap.add_argument(
        "--slopes-deg",
        type=float,
        nargs="+",
        help="slopes of the verification (default: the design slope to -0.1 in 0.05 deg steps)",
    )
    ap.add_argument("--walk-steps", type=int, default=100, help="steps of each protocol walk (default 100)")
    ap.add_argument("--w-clearance", type=float, default=0.0, help="clearance penalty weight (default 0)")
    ap.add_argument("--no-verify", action="store_true", help="skip the verification (no boundary axis)")
    ap.add_argument("--out", default="front_out", help="output folder (default front_out)")
    ap.add_argument(
        "--cpu-devices",
        type=int,
        help="split the CPU into this many host devices, the protocol walks split over them "
        "(default: the number of cores; 1 = off)",
    )


def settings(args):
    """:class:`optimize.front.FrontSettings` from the parsed flags (ValueError naming a bad one)."""
    from optimize.front import DEFAULT_ALPHAS, FrontSettings

    return FrontSettings(
        slope_deg=args.slope_deg,
        guess_from_deg=args.guess_from_deg,
        alphas=tuple(args.alphas) if args.alphas else DEFAULT_ALPHAS,
        iters=args.iters,
        lr=args.lr,
        slopes_deg=tuple(args.slopes_deg) if args.slopes_deg else None,
        walk_steps=args.walk_steps,
        verify=not args.no_verify,
        w_clearance=args.w_clearance,
        force=args.force,
    )


def _main(args) -> int:
    from jaxwalk import cli_common as cc

    prog = getattr(args, "prog", "python -m optimize.cli_front")
    try:
        if not (args.lr > 0):
            raise ValueError(f"--lr must be positive, got {args.lr}")
        if args.w_clearance < 0:
            raise ValueError(f"--w-clearance must be >= 0, got {args.w_clearance}")
        front_settings = settings(args)
        cc.split_cpu(getattr(args, "cpu_devices", None))
        out = cc.make_out_dir(args.out)
    except (ValueError, OSError) as err:
        print(f"{prog}: error: {cc.one_line(err)}", file=sys.stderr)
        return 2

    from jaxwalk.io import enable_compilation_cache
    from optimize.front import run_front
    from optimize.objectives import DesignFailure

    enable_compilation_cache()
    try:
        front = run_front(front_settings, out)
    except (ValueError, DesignFailure, OSError) as err:
        print(f"{prog}: error: {cc.one_line(err)}", file=sys.stderr)
        return 2
    print((out / "front.md").read_text())
    return 0 if front["points"] else 1


def add_optimize_front(subparsers) -> argparse.ArgumentParser:
    """Register the ``optimize-front`` subcommand on an argparse ``subparsers``."""
    from jaxwalk import cli_common as cc

    ap = cc.add_command(
        subparsers,
        "optimize-front",
        help="the heel-strike force / stability boundary front of the four-bar knee",
        description=__doc__.split("\n\n")[0].replace("\n", " "),
        examples=(
            "jaxwalk optimize-front --out out/front",
            "jaxwalk optimize-front --alphas 0 0.5 1 --iters 4 --slopes-deg -0.4 -0.3 -0.2",
        ),
    )
    _add_arguments(ap)
    ap.set_defaults(func=_main, prog=ap.prog)
    return ap


def main(argv=None) -> int:
    from jaxwalk.cli_common import Parser

    ap = Parser(prog="python -m optimize.cli_front", description=__doc__.splitlines()[0])
    _add_arguments(ap)
    return _main(ap.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
