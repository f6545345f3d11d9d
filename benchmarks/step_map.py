"""The cost of one step map (touchdown to touchdown): graded steps against fixed 0.1 ms steps.

Per knee, the default walker's periodic gait at -1 deg (solved first, untimed): for the step map with
:func:`jaxwalk.step_map.step_size`'s graded steps (the default) and with fixed steps of ``p.dt`` (the
reference, the same code with ``graded=False``), each stopping at the touchdown:

* integration steps to the touchdown, and the map's distance from the gait's fixed point;
* cold compile time (no persistent cache) and run time after compilation (median of ``--repeats``) of
  the map and of ``jacfwd`` of it with its value (10 tangents: what each Newton iteration does);
* the spectral radius of the Jacobian.

    python benchmarks/step_map.py            # ~4 min on one core
    python benchmarks/step_map.py --quick    # pin only, 1 repeat
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from jaxwalk import periodic  # noqa: E402
from jaxwalk import step_map as sm  # noqa: E402
from jaxwalk.limit_cycle import _jacfwd_and_value  # noqa: E402
from jaxwalk.params import WalkerConfig  # noqa: E402
from jaxwalk.presets import default_params  # noqa: E402

jax.config.update("jax_compilation_cache_dir", None)  # cold compiles


def _timed(f, *args, repeats: int):
    t0 = time.perf_counter()
    out = jax.block_until_ready(f(*args))
    first = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        runs.append(time.perf_counter() - t0)
    med = statistics.median(runs)
    return out, first - med, med


def measure(knee: str, repeats: int) -> list[dict]:
    p, cfg = default_params(-1.0), WalkerConfig(knee=knee)
    gait = periodic.solve(p, cfg)
    rows = []
    for graded in (True, False):
        n = sm.N_STEPS if graded else sm.FIXED_STEPS

        def one(x, p, n=n, graded=graded):
            return sm.step_record(x, p, cfg, n, graded)

        rec = jax.jit(one)
        jac = jax.jit(lambda x, p, one=one: _jacfwd_and_value(lambda z: one(z, p)["x_next"], x))
        r, c_map, t_map = _timed(rec, gait.x, p, repeats=repeats)
        (jm, _), c_jac, t_jac = _timed(jac, gait.x, p, repeats=repeats)
        rows.append(
            dict(
                knee=knee,
                steps="graded" if graded else "fixed 0.1 ms",
                n=int(r["steps"]),
                dist=float(np.max(np.abs(np.asarray(r["x_next"]) - np.asarray(gait.x)))),
                compile_map=c_map,
                map=t_map,
                compile_jac=c_jac,
                jac=t_jac,
                rho=float(np.max(np.abs(np.linalg.eigvals(np.asarray(jm))))),
            )
        )
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3, help="timed runs after compilation, median (3)")
    ap.add_argument("--quick", action="store_true", help="pin only, one repeat")
    args = ap.parse_args(argv)
    knees = ("pin",) if args.quick else ("pin", "fourbar")
    repeats = 1 if args.quick else args.repeats
    rows = [r for k in knees for r in measure(k, repeats)]
    print(
        "| knee | steps | integration steps | from x* | compile map [s] | map [ms] | compile jacfwd [s] "
        "| jacfwd+value [ms] | spectral radius |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(
            f"| {r['knee']} | {r['steps']} | {r['n']} | {r['dist']:.1e} | {r['compile_map']:.1f} | "
            f"{r['map'] * 1e3:.0f} | {r['compile_jac']:.1f} | {r['jac'] * 1e3:.0f} | {r['rho']:.5f} |"
        )
    for k in knees:
        g, f = [r for r in rows if r["knee"] == k]
        print(
            f"{k}: graded / fixed: {g['n'] / f['n']:.3f} of the steps, map {g['map'] / f['map']:.3f} "
            f"of the time, jacfwd {g['jac'] / f['jac']:.3f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
