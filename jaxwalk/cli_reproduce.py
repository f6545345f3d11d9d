"""``jaxwalk reproduce``: the command of :mod:`jaxwalk.reproduce` (paper Figs. 3-8 and REPORT.md).

The walker options (``--set``, ``--param``, ``--kneecap``) change the walker of every figure and
row; the slopes are the paper's (-1 deg, and Fig. 8's), so ``--param slope`` is refused.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from jaxwalk import cli_common as cc

_SLOPE = "reproduce walks the paper's slopes (-1 deg and those of Fig. 8)"


def add_reproduce(subparsers) -> None:
    """Register ``jaxwalk reproduce``."""
    parser = cc.add_command(
        subparsers,
        "reproduce",
        help="regenerate the paper's Figs. 3-8 and REPORT.md (paper vs jaxwalk, claim by claim)",
        description="Regenerate paper Figs. 3-8 and write REPORT.md with the paper's value, jaxwalk's value "
        "and their agreement for every claim. --quick is a reduced-resolution smoke run (CI).",
        examples=(
            "jaxwalk reproduce --quick --out out/reproduce_quick",
            "jaxwalk reproduce --kneecap push-only --param k_knee=150 --out out/reproduce_push_only",
        ),
    )
    parser.add_argument(
        "--out", type=Path, default=Path("out/reproduce"), help="output folder (out/reproduce)"
    )
    parser.add_argument("--quick", action="store_true", help="reduced resolution (minutes, for CI)")
    cc.add_walker_options(parser)
    cc.add_cpu_devices(parser, "the 100-step protocol's walks split over them")
    parser.set_defaults(func=run_reproduce)


def run_reproduce(args: argparse.Namespace) -> int:
    """Handler of ``jaxwalk reproduce``."""
    try:
        cc.check_at_least(args.cpu_devices, 1, "--cpu-devices")
        cc.split_cpu(args.cpu_devices)  # before anything starts JAX's backend (the parameters are arrays)
        p, blame = cc.walker_params(args, -1.0, forbid={"slope": _SLOPE})
        # the knee kind here only picks the checks: the four-bar's assembly check covers both walkers
        config = cc.walker_config(args, "fourbar")
        cc.check_walker(p, config, blame)
        out = cc.make_out_dir(args.out)
    except cc.BadInput as e:
        return cc.fail("reproduce", str(e))

    import datetime

    import jax

    import jaxwalk
    from jaxwalk import plots
    from jaxwalk.io import atomic, enable_compilation_cache, git_revision
    from jaxwalk.reproduce import (
        FIG_NAMES,
        KNEES,
        fig7,
        fig8,
        knee_numbers,
        kneecap_text,
        periodic_numbers,
        report_rows,
        settings,
        slope_study,
        variants,
        walk_descriptors,
        write_report,
    )
    from jaxwalk.runner import cut_at_fall

    enable_compilation_cache()
    cfg = settings(args.quick)
    stream = sys.stderr
    start = time.perf_counter()

    def save(name, fig):
        with atomic(out / name) as tmp:
            plots.save(fig, tmp)

    save(FIG_NAMES[0], plots.fig3_fourbar(p))
    save(FIG_NAMES[1], plots.fig4_dthetak_dthetat(p))
    r = dict(quick=args.quick, knee=knee_numbers(p))
    r["walks"] = {k: walk_descriptors(k, cfg.walk_s, cfg.steady_last, stream, p, config) for k in KNEES}
    runs = {k: (cut_at_fall(v["traj"]), v["p"]) for k, v in r["walks"].items()}
    save(FIG_NAMES[2], plots.fig5_phase(runs))
    save(FIG_NAMES[3], plots.fig6_knee(runs, {k: v["strikes"] for k, v in r["walks"].items()}))
    save(FIG_NAMES[4], fig7(r["walks"]))
    if cfg.periodic:
        r["periodic"] = {k: periodic_numbers(k, stream, p, config) for k in KNEES}
    if cfg.variants:
        r["variants"] = {}
        for name, (pv, cv) in variants(p, config).items():
            print(f"[variant] {name}: walks at -1 deg ...", file=stream, flush=True)
            r["variants"][name] = {
                k: walk_descriptors(k, cfg.walk_s, cfg.steady_last, stream, pv, cv) for k in KNEES
            }
    if cfg.rigid_limit:
        from jaxwalk.impact import rigid_limit

        print("[stiff limit] post-impact force of a plastic stiff contact ...", file=stream, flush=True)
        r["rigid_limit"] = rigid_limit(p, config, stream=stream)
    r["slopes"] = {}
    for k in KNEES:
        # a periodic gait that did not converge is reported as such; the walks then start from the
        # initial state, like the quick run's
        g0 = r["periodic"][k]["gait"] if cfg.periodic and r["periodic"][k]["converged"] else None
        s = slope_study(k, cfg.slopes, cfg.walk_n, g0, stream, p, config)
        s["n_steps"] = cfg.walk_n
        r["slopes"][k] = s
    save(FIG_NAMES[5], fig8(r["slopes"]))
    r.update(
        wall_s=time.perf_counter() - start,
        date=datetime.date.today().isoformat(),
        device=f"{jax.devices()[0].platform} x{jax.device_count()}",
        version=jaxwalk.__version__,
        git_revision=git_revision(),
        kneecap_law=kneecap_text(config),
    )
    rows = report_rows(r)
    with atomic(out / "REPORT.md") as tmp:
        write_report(tmp, r, rows)
    walker = dict(
        param_set=args.param_set,
        param=list(args.param),
        kneecap_pull=config.kneecap_pull,
        scuff_gate=config.scuff_gate,
    )
    with atomic(out / "report.json") as tmp:
        tmp.write_text(
            json.dumps(dict(rows=rows, wall_s=r["wall_s"], quick=args.quick, walker=walker), indent=1)
        )
    print((out / "REPORT.md").read_text())
    print(f"wrote {', '.join(FIG_NAMES)}, REPORT.md and report.json in {out} ({r['wall_s']:.0f} s)")
    return 0
