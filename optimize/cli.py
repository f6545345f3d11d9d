"""``python -m optimize`` (and ``jaxwalk optimize`` via :func:`add_optimize`): design the four-bar knee.

Settings come from a TOML file (``--config``, sections ``walker``, ``bounds``, ``objective``,
``loop``, ``report``; see ``examples/optimize.toml``) and/or flags, flags winning. Writes into
``--out``: ``log.jsonl`` (one line per iteration), ``result.json`` (the best design, the verification
of Table I and of the optimum), ``report.md`` (the comparison table) and ``convergence.png``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

DEFAULTS = {
    "walker": {"param_set": "A", "slope_deg": -1.0, "guess_from_deg": None, "kneecap": "paper"},
    "bounds": {},
    "objective": {},
    "loop": {},
    "report": {"out": "optimize_out", "verify": True, "walk_steps": 100, "slopes_deg": None},
}


def _flag_overrides(args) -> dict:
    over = {
        ("walker", "slope_deg"): args.slope_deg,
        ("walker", "param_set"): args.param_set,
        ("loop", "max_iters"): args.iters,
        ("loop", "learning_rate"): args.lr,
        ("objective", "w_impact"): args.w_impact,
        ("objective", "w_rigid"): args.w_rigid,
        ("objective", "w_efficiency"): args.w_efficiency,
        ("objective", "w_stability"): args.w_stability,
        ("objective", "rho_max"): args.rho_max,
        ("report", "out"): args.out,
        ("report", "slopes_deg"): args.slopes_deg,
        ("report", "walk_steps"): args.walk_steps,
    }
    if args.no_verify:
        over[("report", "verify")] = False
    return {k: v for k, v in over.items() if v is not None}


def settings(args) -> dict:
    """Merged settings: defaults < TOML < flags (ValueError naming an unknown section or key)."""
    cfg = {k: dict(v) for k, v in DEFAULTS.items()}
    if args.config:
        with open(args.config, "rb") as f:
            toml = tomllib.load(f)
        for sec, vals in toml.items():
            if sec not in cfg:
                raise ValueError(f"{args.config}: unknown section [{sec}] (known: {', '.join(cfg)})")
            cfg[sec].update(vals)
    for (sec, key), v in _flag_overrides(args).items():
        cfg[sec][key] = v
    return cfg


def run_from_settings(cfg: dict, stream=None) -> dict:
    """Optimise, verify and write the outputs; returns the result dict (also in result.json)."""
    import dataclasses

    stream = sys.stderr if stream is None else stream  # looked up at call time (pytest swaps it)

    from jaxwalk.params import WalkerConfig
    from jaxwalk.presets import LAB_FACTORS, default_params
    from jaxwalk.validate import validate
    from optimize import report
    from optimize.loop import LoopSettings, run
    from optimize.objectives import ObjectiveSpec, followed_guess, gait_guess
    from optimize.params import DesignBounds, make_parametrization

    def known(cls, sec):
        names = {f.name for f in dataclasses.fields(cls)}
        bad = set(cfg[sec]) - names
        if bad:
            raise ValueError(f"[{sec}]: unknown keys {sorted(bad)} (known: {sorted(names)})")
        return {k: tuple(v) if isinstance(v, list) else v for k, v in cfg[sec].items()}

    for sec in ("walker", "report"):
        bad = set(cfg[sec]) - set(DEFAULTS[sec])
        if bad:
            raise ValueError(f"[{sec}]: unknown keys {sorted(bad)} (known: {sorted(DEFAULTS[sec])})")
    w = cfg["walker"]
    if w["param_set"] not in LAB_FACTORS:
        raise ValueError(f"[walker] param_set must be one of {sorted(LAB_FACTORS)}, got {w['param_set']!r}")
    if w["kneecap"] not in ("paper", "push-only"):
        raise ValueError(f"[walker] kneecap must be 'paper' or 'push-only', got {w['kneecap']!r}")
    base = default_params(float(w["slope_deg"]), w["param_set"])
    from jaxwalk.cli_common import KNEECAP_LAWS

    config = WalkerConfig(knee="fourbar", **KNEECAP_LAWS[w["kneecap"]])
    validate(base, config)  # e.g. a slope out of range: before anything is compiled
    par = make_parametrization(base, DesignBounds(**known(DesignBounds, "bounds")))
    spec = ObjectiveSpec.make(**known(ObjectiveSpec, "objective"))
    loop_settings = LoopSettings(**known(LoopSettings, "loop"))
    rep = cfg["report"]
    out = Path(rep["out"])
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    start_deg = w.get("guess_from_deg")
    if start_deg is None or float(start_deg) == float(w["slope_deg"]):
        print(f"[optimize] guess of the Table I gait at {w['slope_deg']} deg ...", file=stream, flush=True)
        x0 = gait_guess(base, config)
    else:
        print(
            f"[optimize] Table I gait guessed at {start_deg} deg, followed to {w['slope_deg']} deg ...",
            file=stream,
            flush=True,
        )
        x0 = followed_guess(base, config, float(start_deg), stream=stream)
    res = run(base, config, par, spec, x0, settings=loop_settings, log_path=out / "log.jsonl", stream=stream)
    first = res.history[0]
    result = dict(
        settings=cfg,
        stop_reason=res.stop_reason,
        optimisation_s=res.runtime_s,
        iterations=len(res.history),
        z=res.z.tolist(),
        start=first,
        best=next(h for h in res.history if np.allclose(h["z"], res.z)),
    )
    print(f"[optimize] stopped: {res.stop_reason} ({res.runtime_s:.0f} s)", file=stream, flush=True)
    _write_result(out, result)
    report.plot_convergence(res.history, out / "convergence.png")
    if rep["verify"]:
        slopes = rep["slopes_deg"]
        x_start = np.asarray(res.history[0]["x"])
        rows = {}
        for name, z, xg in (("table_i", np.zeros(4), x_start), ("optimum", res.z, res.evaluation.gait.x)):
            print(f"[optimize] verifying {name} ...", file=stream, flush=True)
            rows[name] = report.verify(
                z,
                base,
                par,
                config,
                xg,
                spec=spec,
                n_steps=int(rep["walk_steps"]),
                slopes_deg=slopes,
                stream=stream,
            )
        result["verification"] = rows
        # written before the table is formatted: minutes of verification are never lost to it
        _write_result(out, result)
        table = report.comparison_table(rows["table_i"], rows["optimum"])
        (out / "report.md").write_text(table + "\n")
        print(table, file=stream)
    result["total_s"] = time.perf_counter() - t0
    _write_result(out, result)
    return result


def _write_result(out: Path, result: dict) -> None:
    from optimize.report import write_json

    write_json(out / "result.json", result)


def check_flags(args) -> None:
    """The flags' values, before anything is read or computed (``BadInput`` naming the flag)."""
    from jaxwalk import cli_common as cc

    for flag, v in (
        ("--iters", args.iters),
        ("--walk-steps", args.walk_steps),
        ("--cpu-devices", getattr(args, "cpu_devices", None)),
    ):
        cc.check_at_least(v, 1, flag)
    cc.check_positive(args.lr, "--lr")
    cc.check_positive(args.rho_max, "--rho-max")
    cc.check_finite(args.slope_deg, "--slope-deg")
    cc.check_finite(args.slopes_deg, "--slopes-deg")
    for flag in ("--w-impact", "--w-efficiency", "--w-stability"):
        v = getattr(args, flag[2:].replace("-", "_"))
        if v is not None and not (math.isfinite(v) and v >= 0):
            raise cc.BadInput(f"{flag} must be a finite number >= 0, got {v}")
    if args.config is not None and not Path(args.config).is_file():
        raise cc.BadInput(f"--config {args.config}: no such file")
    if args.out is not None:
        cc.check_out_path(args.out)


def _check_walker(cfg: dict, args) -> None:
    """The design walker of the merged settings is valid (a slope in range, a known parameter set)."""
    from jaxwalk import cli_common as cc
    from jaxwalk.params import WalkerConfig
    from jaxwalk.presets import LAB_FACTORS, default_params

    w = cfg["walker"]
    if w["param_set"] not in LAB_FACTORS:
        raise cc.BadInput(f"[walker] param_set must be one of {sorted(LAB_FACTORS)}, got {w['param_set']!r}")
    if w.get("kneecap", "paper") not in cc.KNEECAP_LAWS:
        raise cc.BadInput(f"[walker] kneecap must be one of {sorted(cc.KNEECAP_LAWS)}, got {w['kneecap']!r}")
    slope = f"--slope-deg {args.slope_deg:g}" if args.slope_deg is not None else "[walker] slope_deg"
    cc.check_walker(default_params(float(w["slope_deg"]), w["param_set"]), WalkerConfig(), {"slope": slope})


def _add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--config", help="TOML settings file (see examples/optimize.toml)")
    ap.add_argument("--slope-deg", type=float, help="design slope [deg], paper sign (default -1)")
    ap.add_argument("--param-set", choices=("A", "B"), help="lab parameter set (default A)")
    ap.add_argument("--iters", type=int, help="optimisation iterations (gradient evaluations)")
    ap.add_argument("--lr", type=float, help="Adam learning rate in design units")
    ap.add_argument("--w-impact", type=float, help="weight of the impact term (compliant smooth peak)")
    ap.add_argument("--w-rigid", type=float, help="weight of the rigid-comparable force (default 0)")
    ap.add_argument("--w-efficiency", type=float, help="weight of the spectral radius")
    ap.add_argument("--w-stability", type=float, help="weight of the stability penalty")
    ap.add_argument("--rho-max", type=float, help="spectral radius above which the penalty acts")
    ap.add_argument("--out", help="output folder (default optimize_out)")
    ap.add_argument("--slopes-deg", type=float, nargs="+", help="slopes of the verification continuation")
    ap.add_argument("--walk-steps", type=int, help="steps of the plain verification walk (default 100)")
    ap.add_argument("--no-verify", action="store_true", help="skip the verification and the comparison")
    ap.add_argument(
        "--cpu-devices",
        type=int,
        help="split the CPU into this many host devices, the verification's protocol walks split over "
        "them (default: the number of cores; 1 = off)",
    )


def _main(args) -> int:
    from jaxwalk import cli_common as cc

    prog = getattr(args, "prog", "python -m optimize")
    try:
        check_flags(args)
        cc.split_cpu(getattr(args, "cpu_devices", None))  # before JAX starts its backend (walker parameters)
        cfg = settings(args)
        _check_walker(cfg, args)
        out = cfg["report"]["out"]
        cc.make_out_dir(out, "--out" if args.out is not None else "[report] out")
    except (ValueError, OSError) as err:  # cc.BadInput is a ValueError; OSError: an unreadable --config
        print(f"{prog}: error: {cc.one_line(err)}", file=sys.stderr)
        return 2

    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxwalk.io import enable_compilation_cache
    from optimize.objectives import DesignFailure

    # the four-bar value-and-gradient program takes ~10 min to compile on a 2-core CPU: keep it
    enable_compilation_cache()

    try:
        run_from_settings(cfg)
    except (ValueError, DesignFailure, OSError) as err:
        print(f"{prog}: error: {cc.one_line(err)}", file=sys.stderr)
        return 2
    return 0


def add_optimize(subparsers) -> argparse.ArgumentParser:
    """Register the ``optimize`` subcommand on an argparse ``subparsers`` (``set_defaults(func=...)``)."""
    from jaxwalk import cli_common as cc

    ap = cc.add_command(
        subparsers,
        "optimize",
        help="gradient-based design of the four-bar knee (b1..b4)",
        description=__doc__.split("\n\n")[0].replace("\n", " "),
        examples=(
            "jaxwalk optimize --config examples/optimize.toml --iters 5 --out out/optimize",
            "jaxwalk optimize --slope-deg -0.8 --iters 3 --no-verify",
        ),
    )
    _add_arguments(ap)
    ap.set_defaults(func=_main, prog=ap.prog)
    return ap


def main(argv=None) -> int:
    from jaxwalk.cli_common import Parser

    ap = Parser(prog="python -m optimize", description=__doc__.splitlines()[0])
    _add_arguments(ap)
    return _main(ap.parse_args(argv))
