"""``jaxwalk gait``: the periodic gait of a walker, its Floquet multipliers and its descriptors."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from jaxwalk import cli_common as cc
from jaxwalk.summaries import gait_summary

__all__ = ["add_gait", "gait_summary", "print_summary", "run_gait"]
GAIT_KNEES = ("pin", "fourbar")


def add_gait(subparsers) -> None:
    """Register ``jaxwalk gait``."""
    parser = cc.add_command(
        subparsers,
        "gait",
        help="periodic gait (limit cycle) of a walker: fixed point, Floquet multipliers, descriptors",
        description="Find the periodic gait of a walker (default: set A) on a slope by Newton on the "
        "touchdown step map (residual <= 1e-11), print the fixed point, the Floquet multipliers, the "
        "energy identity (COT = sin|slope|) and the gait descriptors over two simulated steps, and "
        "write gait_<knee>.json into --out. Exit status 1 if Newton did not converge, 2 on bad input.",
        examples=(
            "jaxwalk gait --knee pin --slope -0.8",
            "jaxwalk gait --knee both --set B --param c_knee=8 --kneecap push-only --out out/gait_B",
        ),
    )
    parser.add_argument("--knee", choices=(*GAIT_KNEES, "both"), default="pin", help="knee(s) (pin)")
    parser.add_argument("--slope", type=float, default=-1.0, help="slope [deg], negative = downhill (-1)")
    parser.add_argument("--out", type=Path, default=Path("out/gait"), help="output folder (out/gait)")
    cc.add_walker_options(parser)
    parser.set_defaults(func=run_gait)


def print_summary(s: dict, stream=None) -> None:
    """The human-readable report of :func:`gait_summary` (to ``stream``, default the current stdout)."""
    stream = sys.stdout if stream is None else stream
    pr = lambda *a: print(*a, file=stream)  # noqa: E731
    pr(
        f"== {s['knee']} knee at {s['slope_deg']:+.3f} deg: converged {s['converged']}, "
        f"residual {s['residual']:.1e}"
    )
    pr("fixed point on the touchdown section (leg 1 touching down) [rad, m/s, rad/s]:")
    pr("  " + "  ".join(f"{k}={v:+.6f}" for k, v in s["x"].items()))
    pr("Floquet multipliers (|lambda|):")
    pr(
        "  "
        + "  ".join(
            f"{re:+.4f}{im:+.4f}i ({a:.4f})"
            for (re, im), a in zip(s["multipliers"], s["multiplier_abs"], strict=True)
        )
    )
    pr(f"spectral radius {s['spectral_radius']:.4f}: {s['stability']}")
    pr(f"period {s['period']:.4f} s, step {s['step_length']:.4f} m, speed {s['speed']:.4f} m/s")
    rel = abs(s["cot"] / s["sin_slope"] - 1.0) if s["sin_slope"] > 0 else float("nan")
    pr(f"energy identity: COT {s['cot']:.6f} vs sin|slope| {s['sin_slope']:.6f} (relative {rel:.1e})")
    if "descriptors" in s:
        d = s["descriptors"]
        pr("descriptors (mean over 2 simulated steps, adaptive rtol 1e-5):")
        pr(
            f"  damped {d['damped']:.4f} J/step, clearance {1e3 * d['clearance']:.2f} mm, "
            f"GRF raw {d['grf_raw']:.1f} N, loading {d['grf_loading']:.1f} N, "
            f"kneecap elastic {1e3 * d['elastic']:.2f} mJ"
        )
        pr(
            f"  double stance {100 * d['double_stance']:.2f} %, slip {1e3 * d['slip']:.3f} mm, "
            f"penetration {1e3 * d['penetration']:.3f} mm"
        )


def run_gait(args: argparse.Namespace) -> int:
    """Handler of ``jaxwalk gait``."""
    from jaxwalk.io import atomic, enable_compilation_cache, git_revision

    knees = GAIT_KNEES if args.knee == "both" else (args.knee,)
    try:
        p, blame = cc.walker_params(args, args.slope, forbid={"slope": "set the slope with --slope [deg]"})
        blame["slope"] = f"--slope {args.slope:g}"
        setups = {}
        for knee in knees:
            cfg = cc.walker_config(args, knee)
            setups[knee] = (cc.check_walker(p, cfg, blame), cfg)
        out = cc.make_out_dir(args.out)
    except cc.BadInput as e:
        return cc.fail("gait", str(e))

    from jaxwalk.periodic import SETTLE_S, solve

    enable_compilation_cache()
    rc = 0
    for knee, (p, cfg) in setups.items():
        print(
            f"[{knee}] walking {SETTLE_S:.0f} s for a guess, then Newton on the step map "
            "(compiles once: ~2 min pin, several min four-bar) ...",
            file=sys.stderr,
            flush=True,
        )
        start = time.perf_counter()
        try:
            gait = solve(p, cfg)
        except ValueError as e:  # no guess: the walker fell while walking for it
            return cc.fail("gait", f"{knee} knee: {cc.status_words(str(e))}")
        s = gait_summary(gait, p, cfg)
        s.update(
            wall_s=time.perf_counter() - start,
            git_revision=git_revision(),
            param_set=args.param_set,
            param=list(args.param),
            kneecap_pull=cfg.kneecap_pull,
            scuff_gate=cfg.scuff_gate,
        )
        print_summary(s)
        with atomic(out / f"gait_{knee}.json") as tmp:
            tmp.write_text(json.dumps(s, indent=1))
        print(f"wrote {out / f'gait_{knee}.json'} ({s['wall_s']:.0f} s)")
        rc = rc or (0 if s["converged"] else 1)
    return rc
