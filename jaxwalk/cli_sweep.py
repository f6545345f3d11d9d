"""``jaxwalk sweep``: a parameter sweep from a TOML file and/or flags, with resumable results and plots.

Register with ``add_sweep(subparsers)`` (``jaxwalk.cli.SUBCOMMANDS``). The TOML file (all tables
optional; unknown keys are errors)::

    knee = "pin"                 # "pin" or "fourbar"
    kneecap = "push-only"        # the kneecap law, "paper" or "push-only" (default: WalkerConfig's)
    param_set = "A"              # the lab's parameter set (presets.from_lab_factors)
    mode = "grid"                # "grid": cartesian product of [axes]; "list": i-th value of every axis

    [fixed]                      # changed from the preset for every member (any sweep axis name)
    k_knee = 30.0

    [axes]                       # swept: a list of values or {start, stop, num} (linspace, inclusive)
    slope_deg = { start = -0.5, stop = -1.5, num = 5 }
    c_knee = [5.0, 10.0]

    [walk]                       # the evaluation (sweep.Walk): steps and/or t_final [s], out_dt, last
    steps = 20

    [run]
    out = "out/sweep"            # results folder
    chunk = 16                   # members per vmapped chunk

Flags override the file: ``--knee``, ``--set``, ``--kneecap`` (the walker options of every command,
:mod:`jaxwalk.cli_common`; the file's ``kneecap = "paper"`` or ``"push-only"``), ``--param
NAME=SPEC`` (SPEC ``start:stop:num`` or ``v1,v2,...``: a swept axis; one number: a fixed parameter,
as on the other commands), ``--fixed NAME=VALUE`` (always fixed; ``v1,v2`` for a vector field),
``--steps``, ``--t-final``, ``--out``, ``--chunk``. Without a file, the flags alone describe the
sweep, e.g. ``jaxwalk sweep --knee pin --param slope_deg=-0.5:-1.5:5 --steps 10``.

Writes into the results folder: the sweep's files (``jaxwalk.sweep``: meta.json, chunks/,
results.npz), ``summary.txt`` (one row per member and the status counts) and, for a sweep with one or
two varying axes, ``sweep.png``. A rerun of the same command resumes; ``--overwrite`` starts again.
"""

from __future__ import annotations

import argparse
import math
import tomllib
from pathlib import Path

from jaxwalk import cli_common as cc
from jaxwalk.cli_common import parse_assignment, parse_values

DEFAULT_OUT = Path("out/sweep")
DEFAULT_CHUNK = 16
SUMMARY_NAME = "summary.txt"
PLOT_NAME = "sweep.png"
_TOP_KEYS = {"knee", "kneecap", "param_set", "mode", "fixed", "axes", "walk", "run"}
_WALK_KEYS = {"steps", "t_final", "out_dt", "segment_s", "last"}
_RUN_KEYS = {"out", "chunk"}
PLOT_METRICS = (
    ("steps_walked", "steps walked"),
    ("speed", "speed [m/s]"),
    ("period", "step period [s]"),
    ("grf_loading", "peak GRF after impact [N]"),
)


def add_sweep(subparsers) -> None:
    """Register ``jaxwalk sweep``."""
    parser = cc.add_command(
        subparsers,
        "sweep",
        help="parameter sweep (grid or list): steps walked, status and gait descriptors per member",
        description="Run a sweep of walkers over parameters and/or initial states, chunk by chunk "
        "(jax.vmap, sharded over the local devices), writing resumable results, a summary table and "
        "plots. See the module docstring of jaxwalk.cli_sweep (or examples/sweep_slopes.toml) for the "
        "TOML format.",
        examples=(
            "jaxwalk sweep --knee pin --param slope_deg=-0.5:-1.5:5 --param k_knee=150,190 --steps 10",
            "jaxwalk sweep examples/sweep_slopes.toml --param c_knee=8 --kneecap push-only --out out/s",
        ),
    )
    parser.add_argument("config", nargs="?", type=Path, help="TOML file describing the sweep (optional)")
    parser.add_argument("--knee", choices=("pin", "fourbar"), help="knee (TOML knee; default pin)")
    cc.add_walker_options(parser, sweep=True)
    parser.add_argument(
        "--list", dest="mode", action="store_const", const="list", help="list mode (not grid)"
    )
    parser.add_argument("--steps", type=int, help="steps to walk (at most steps x 1.0 s, or --t-final)")
    parser.add_argument("--t-final", type=float, help="horizon [s] (with --steps: the cap)")
    parser.add_argument("--out", type=Path, help=f"results folder (TOML run.out; default {DEFAULT_OUT})")
    parser.add_argument(
        "--chunk", type=int, help=f"members per chunk (TOML run.chunk; default {DEFAULT_CHUNK})"
    )
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--resume", action="store_true", help="continue an existing sweep (the default)")
    mode.add_argument(
        "--overwrite", action="store_true", help="delete an existing sweep's results, start again"
    )
    cc.add_cpu_devices(parser, "each chunk sharded over them")
    parser.add_argument("--no-plots", action="store_true", help="skip the plots")
    parser.add_argument("--stop-after", type=int, default=None, help=argparse.SUPPRESS)  # tests: k chunks
    parser.set_defaults(func=run_sweep)


def _toml_values(name: str, v) -> list:
    if isinstance(v, dict):
        if set(v) != {"start", "stop", "num"}:
            raise ValueError(f"axes.{name}: a range needs exactly start, stop and num, got {sorted(v)}")
        return parse_values(f"{v['start']}:{v['stop']}:{v['num']}")
    if isinstance(v, list):
        return v
    if isinstance(v, int | float):
        return [v]
    raise ValueError(f"axes.{name}: expected a list, a number or {{start, stop, num}}, got {v!r}")


def _unknown(keys, allowed, where: str) -> None:
    extra = sorted(set(keys) - set(allowed))
    if extra:
        raise ValueError(
            f"unknown key(s) {', '.join(extra)} in {where} (allowed: {', '.join(sorted(allowed))})"
        )


def load_config(args: argparse.Namespace) -> dict:
    """The sweep description from the TOML file (if any) with the flags applied on top.

    Returns:
        dict: knee, kneecap (None: WalkerConfig's default), param_set, mode, fixed (name -> value),
        axes (name -> list), walk (Walk kwargs), out (Path), chunk (int).
    Raises:
        ValueError: unreadable file, unknown keys, bad values.
    """
    from jaxwalk.sweep_spec import axis_target

    doc = {}
    if args.config is not None:
        try:
            doc = tomllib.loads(Path(args.config).read_text())
        except OSError as e:
            raise ValueError(f"cannot read {args.config}: {e.strerror}") from None
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"{args.config} is not valid TOML: {e}") from None
    _unknown(doc, _TOP_KEYS, "the sweep file")
    walk, run = dict(doc.get("walk", {})), dict(doc.get("run", {}))
    _unknown(walk, _WALK_KEYS, "[walk]")
    _unknown(run, _RUN_KEYS, "[run]")
    axes = {name: _toml_values(name, v) for name, v in doc.get("axes", {}).items()}
    fixed = dict(doc.get("fixed", {}))
    for text in args.param:
        name, value = parse_assignment(text, "--param")
        # one number fixes a parameter (as --param does on every command); a list or range sweeps it,
        # and so does one value of a state entry or of one entry of a vector field (no fixed form)
        t = axis_target(name)
        if ":" in value or "," in value or t.kind != "param" or t.index is not None:
            axes[name] = parse_values(value)
        else:
            fixed[name] = cc.parse_fixed(text, "--param")[1]
    for text in args.fixed:
        name, value = cc.parse_fixed(text, "--fixed")
        fixed[name] = value
    cc.check_at_least(args.steps, 1, "--steps")
    cc.check_positive(args.t_final, "--t-final", "s")
    kneecap = getattr(args, "kneecap", None) or doc.get("kneecap")
    if kneecap is not None and kneecap not in cc.KNEECAP_LAWS:
        raise ValueError(f"kneecap must be one of {', '.join(map(repr, cc.KNEECAP_LAWS))}, got {kneecap!r}")
    if args.steps is not None:
        walk["steps"] = args.steps
    if args.t_final is not None:
        walk["t_final"] = args.t_final
    if "steps" not in walk and "t_final" not in walk:
        raise ValueError("say how long to walk: [walk] steps / t_final in the file, or --steps / --t-final")
    if not axes:
        raise ValueError(
            "nothing to sweep: give [axes] in the file or --param NAME=v1,v2,... / NAME=start:stop:num"
        )
    mode = args.mode or doc.get("mode", "grid")
    if mode not in ("grid", "list"):
        raise ValueError(f"mode must be 'grid' or 'list', got {mode!r}")
    chunk = args.chunk if args.chunk is not None else run.get("chunk", DEFAULT_CHUNK)
    if not isinstance(chunk, int) or chunk < 1:
        where = "--chunk" if args.chunk is not None else "[run] chunk"
        raise ValueError(f"{where}: the chunk size must be a positive integer, got {chunk!r}")
    return dict(
        knee=args.knee or doc.get("knee", "pin"),
        kneecap=kneecap,
        param_set=args.param_set or doc.get("param_set", "A"),
        mode=mode,
        fixed=fixed,
        axes=axes,
        walk=walk,
        out=Path(args.out) if args.out is not None else Path(run.get("out", DEFAULT_OUT)),
        chunk=chunk,
    )


def build_sweep(cfg: dict):
    """(SweepSpec, Walk) from :func:`load_config`'s dict (names and values checked)."""
    from jaxwalk import presets, sweep
    from jaxwalk.params import WalkerConfig

    kw = {} if cfg.get("kneecap") is None else dict(cc.KNEECAP_LAWS[cfg["kneecap"]])
    config = WalkerConfig(knee=cfg["knee"], **kw)
    if cfg["param_set"] not in presets.LAB_FACTORS:
        raise ValueError(f"param_set must be one of {sorted(presets.LAB_FACTORS)}, got {cfg['param_set']!r}")
    base = sweep.fixed_params(presets.from_lab_factors(cfg["param_set"]), cfg["fixed"], what="sweep axis")
    make = sweep.SweepSpec.grid if cfg["mode"] == "grid" else sweep.SweepSpec.list
    try:
        walk = sweep.Walk(**cfg["walk"])
    except TypeError as e:
        raise ValueError(f"[walk]: {e}") from None
    return make(base, config, cfg["axes"]), walk


def run_sweep(args: argparse.Namespace) -> int:
    """Handler of ``jaxwalk sweep``."""
    try:
        cc.check_at_least(args.cpu_devices, 1, "--cpu-devices")
        cc.check_at_least(args.stop_after, 0, "--stop-after")
    except cc.BadInput as e:
        return cc.fail("sweep", str(e))
    cc.split_cpu(args.cpu_devices)  # before anything starts JAX's backend (the presets create arrays)
    try:
        cfg = load_config(args)
        spec, walk = build_sweep(cfg)
        try:
            cc.check_walker(spec.base, spec.config, {})
        except ValueError as e:
            raise ValueError(
                f"the fixed parameters (--set, --param NAME=VALUE, --fixed, [fixed]): {e}"
            ) from None
        out = cc.make_out_dir(cfg["out"], "--out" if args.out is not None else "[run] out")
    except ValueError as e:
        return cc.fail("sweep", str(e))

    import jax

    from jaxwalk import sweep
    from jaxwalk.io import atomic, enable_compilation_cache

    enable_compilation_cache()
    n_chunks = math.ceil(spec.n_members / cfg["chunk"])
    devices = jax.local_devices()
    how_long = f"{walk.horizon:g} s" if walk.steps is None else f"{walk.steps} steps (<= {walk.horizon:g} s)"
    print(
        f"sweep: {spec.n_members} members ({cfg['mode']} over {', '.join(spec.axes)}), {cfg['knee']} knee, "
        f"{how_long} each, {n_chunks} chunks of {cfg['chunk']} on {len(devices)} "
        f"{devices[0].platform} device(s) -> {out}"
    )
    try:
        res = sweep.run_sweep(
            spec, walk, out, chunk_size=cfg["chunk"], overwrite=args.overwrite, stop_after=args.stop_after
        )
    except (sweep.SweepResultsError, ValueError) as e:
        return cc.fail("sweep", str(e))
    table = sweep.summary_table(res)
    with atomic(out / SUMMARY_NAME) as tmp:
        tmp.write_text(table + "\n")
    print(table if len(res.data["index"]) <= 50 else table.splitlines()[-1])
    written = [out / SUMMARY_NAME]
    if res.complete and not args.no_plots:
        path = out / PLOT_NAME
        with atomic(path) as tmp:
            fig = plot_sweep(res, tmp)
        if fig is None:
            print("no plot: only sweeps with one or two varying axes (grid mode) are plotted")
        else:
            written.append(path)
    if not res.complete:
        print(f"stopped with {len(res.data.get('index', []))}/{spec.n_members} members done: rerun to resume")
    for p in written:
        print(f"wrote {p}")
    print(f"results: {out / sweep.RESULTS_NAME if res.complete else out / sweep.CHUNKS_DIR}")
    return 0


def plot_sweep(res, path=None, metrics=PLOT_METRICS):
    """Figure of a complete grid sweep: curves against one varying axis, or heat maps over two.

    Failed members are marked (1-D: a red x on the axis; 2-D: hatched, with the invalid ones grey).
    Returns the figure (saved to ``path`` when given as a small PNG), or None for other sweeps.
    """
    import numpy as np

    from jaxwalk import plots, sweep
    from jaxwalk.design_map import heatmap

    spec = res.spec
    varying = [(i, n) for i, n in enumerate(spec.axes) if spec.shape[i] > 1 and spec.axes[n].ndim == 1]
    if spec.mode != "grid" or not 1 <= len(varying) <= 2 or len(varying) != sum(s > 1 for s in spec.shape):
        return None
    fig = plots.new_figure((9, 6.5))
    axs = fig.subplots(2, 2)
    status = res.grid("status").reshape(-1)
    for ax, (col, label) in zip(axs.flat, metrics, strict=True):
        z = res.grid(col).reshape(-1).astype(float)
        if len(varying) == 1:
            name = varying[0][1]
            x = spec.axes[name].ravel()
            ok = status == sweep.OK
            ax.plot(x, np.where(ok, z, np.nan), "o-", ms=3, color="tab:blue", label="ok")
            # fell / incomplete: their values (descriptors over the steps walked before the fall)
            bad = ~ok & (status != sweep.INVALID)
            ax.plot(x[bad], z[bad], "x", color="red", ms=6, label="fell / incomplete")
            ax.set_xlabel(name)
            ax.set_title(label, fontsize=9)
            if bad.any():
                ax.legend(fontsize=7)
        else:
            (i0, n0), (i1, n1) = varying
            shape = (spec.shape[i0], spec.shape[i1])
            heatmap(ax, spec.axes[n1], spec.axes[n0], z.reshape(shape), status.reshape(shape), label)
            ax.set_xlabel(n1)
            ax.set_ylabel(n0)
    if path is not None:
        plots.save(fig, path)
    return fig
