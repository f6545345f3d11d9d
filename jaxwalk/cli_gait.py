"""``jaxwalk gait``: the periodic gait of a walker, its Floquet multipliers and its descriptors."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from jaxwalk import presets

GAIT_KNEES = ("pin", "fourbar")


def add_gait(subparsers) -> None:
    """Register ``jaxwalk gait``."""
    parser = subparsers.add_parser(
        "gait",
        help="periodic gait (limit cycle) of a walker: fixed point, Floquet multipliers, descriptors",
        description="Find the periodic gait of the default walker (set A) on a slope by Newton on the "
        "touchdown step map (residual <= 1e-11), print the fixed point, the Floquet multipliers, the "
        "energy identity (COT = sin|slope|) and the gait descriptors over two simulated steps, and "
        "write gait_<knee>.json into --out. Exit status 1 if Newton did not converge, 2 on bad input.",
    )
    parser.add_argument("--knee", choices=(*GAIT_KNEES, "both"), default="pin", help="knee(s) (pin)")
    parser.add_argument("--slope", type=float, default=-1.0, help="slope [deg], negative = downhill (-1)")
    parser.add_argument("--set", dest="param_set", choices=sorted(presets.LAB_FACTORS), default="A")
    parser.add_argument("--out", type=Path, default=Path("out/gait"), help="output folder (out/gait)")
    parser.set_defaults(func=run_gait)


def gait_summary(gait, p, config, with_descriptors: bool = True) -> dict:
    """Host-side dict of a :class:`~jaxwalk.periodic.PeriodicGait` (JSON-ready)."""
    from jaxwalk.periodic import X_NAMES, gait_descriptors

    lam = np.asarray(gait.multipliers)
    out = dict(
        knee=config.knee,
        slope_deg=math.degrees(float(p.slope)),
        converged=bool(gait.converged),
        residual=float(gait.residual),
        x={n: float(v) for n, v in zip(X_NAMES, np.asarray(gait.x), strict=True)},
        multipliers=[[float(z.real), float(z.imag)] for z in lam],
        multiplier_abs=[float(abs(z)) for z in lam],
        spectral_radius=float(np.max(np.abs(lam))),
        stability=gait.stability(),
        period=float(gait.period),
        step_length=float(gait.advance),
        speed=float(gait.speed),
        dissipated=float(gait.dissipated),
        cot=float(gait.cot),
        sin_slope=abs(math.sin(float(p.slope))),
    )
    if with_descriptors and out["converged"]:
        out["descriptors"] = gait_descriptors(gait, p, config)
    return out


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
    from jaxwalk.cli import _atomic, _enable_compilation_cache, _error, _git_revision
    from jaxwalk.params import WalkerConfig
    from jaxwalk.periodic import SETTLE_S, solve

    _enable_compilation_cache()
    knees = GAIT_KNEES if args.knee == "both" else (args.knee,)
    try:
        p = presets.default_params(slope_deg=args.slope, param_set=args.param_set)
    except ValueError as e:
        return _error(str(e))
    rc = 0
    for knee in knees:
        cfg = WalkerConfig(knee=knee)
        print(
            f"[{knee}] walking {SETTLE_S:.0f} s for a guess, then Newton on the step map "
            "(compiles once: ~2 min pin, several min four-bar) ...",
            file=sys.stderr,
            flush=True,
        )
        start = time.perf_counter()
        try:
            gait = solve(p, cfg)
        except ValueError as e:
            return _error(str(e))
        s = gait_summary(gait, p, cfg)
        s.update(wall_s=time.perf_counter() - start, git_revision=_git_revision(), param_set=args.param_set)
        print_summary(s)
        args.out.mkdir(parents=True, exist_ok=True)
        with _atomic(args.out / f"gait_{knee}.json") as tmp:
            tmp.write_text(json.dumps(s, indent=1))
        print(f"wrote {args.out / f'gait_{knee}.json'} ({s['wall_s']:.0f} s)")
        rc = rc or (0 if s["converged"] else 1)
    return rc
