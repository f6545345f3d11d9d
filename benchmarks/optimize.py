"""Design-optimisation benchmark: cost of a gradient, and the gradient method against Nelder-Mead.

1. **Gradient vs objective.** :func:`optimize.objectives.evaluate` at a design one typical Adam step
   away from Table I (z = ``STEP_Z`` on every coordinate), warm-started from Table I's periodic gait,
   with ``grad=False`` (the objective: the gait solver's Newton on the four-bar step map, impact
   window, spectral radius, swing-foot clearance) and ``grad=True`` (the same plus the IFT gradient:
   4 tangents through one step map, the impact window's and the clearance's jvps and the spectral radius' 16
   first-order tangents). Compile time separately (first
   call), then the median of ``--repeats`` runs after ``block_until_ready``; the figure is the ratio
   (target <= 3).
2. **Gradient method vs derivative-free.** Both start from Table I with the same budget, counted in
   objective evaluations (one evaluation = one periodic gait + the impact window): Adam
   (:func:`optimize.loop.run`) gets ``floor(budget / ratio)`` gradient iterations, with the ratio
   measured in step 1; scipy's Nelder-Mead on the same objective gets ``budget`` evaluations, each
   warm-started from the nearest gait found so far. Reported: the best objective each reaches.

Run ``python benchmarks/optimize.py [--budget 12] [--repeats 3] [--skip-baseline]``; the figures are
in benchmarks/README.md (Design optimisation) and docs/optimize.md (Benchmark).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import sys
import time
from pathlib import Path

# run as a script, this file's folder is sys.path[0] and ``import optimize`` would import this file
# (it shares the package's name): drop the folder so that the package is found
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import jax  # noqa: E402
import numpy as np  # noqa: E402

jax.config.update("jax_enable_x64", True)

from jaxwalk.params import WalkerConfig  # noqa: E402
from jaxwalk.presets import default_params  # noqa: E402
from optimize.loop import LoopSettings, run  # noqa: E402
from optimize.objectives import ObjectiveSpec, evaluate, failure_message, gait_guess  # noqa: E402
from optimize.params import make_parametrization  # noqa: E402

STEP_Z = 0.05  # design offset of the timed evaluations (about one Adam step of lr 0.25 / 5)
TARGET_RATIO = 3.0


def timed(f, repeats: int):
    """(first call [s] incl. compilation, median of ``repeats`` further calls [s], last result)."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(f())
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(f())
        times.append(time.perf_counter() - t0)
    return first, statistics.median(times), out


def nelder_mead(objective, z0, budget: int):
    """scipy Nelder-Mead limited to ``budget`` evaluations: (best value, best z, evaluations used)."""
    from scipy.optimize import minimize

    best = [math.inf, np.asarray(z0, float)]
    count = [0]

    def f(z):
        count[0] += 1
        v = objective(z)
        if v < best[0]:
            best[:] = [v, np.asarray(z, float)]
        return v

    minimize(
        f, np.asarray(z0, float), method="Nelder-Mead", options=dict(maxfev=budget, initial_simplex=None)
    )
    return best[0], best[1], count[0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=int, default=12, help="objective evaluations per method")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs after the first")
    ap.add_argument("--skip-baseline", action="store_true", help="only the gradient/objective cost")
    ap.add_argument("--json", help="write the figures here")
    ap.add_argument(
        "--impact-only",
        action="store_true",
        help="the impact objective alone (w_efficiency = w_stability = 0, no spectral-radius gradient); "
        "default: the combined objective of examples/optimize.toml",
    )
    args = ap.parse_args(argv)

    print(
        f"device: {jax.devices()[0].device_kind} ({platform.processor() or platform.machine()}), "
        f"jax {jax.__version__}",
        flush=True,
    )
    base = default_params(-1.0)
    config = WalkerConfig(knee="fourbar")
    par = make_parametrization(base)
    rho_gradient = not args.impact_only
    spec = (
        ObjectiveSpec.make(w_efficiency=0.0, w_stability=0.0, w_clearance=0.0)
        if args.impact_only
        else ObjectiveSpec.make()
    )
    x_guess = gait_guess(base, config)
    ev0 = evaluate(np.zeros(4), x_guess, base, spec, par, config, grad=False)
    if failure_message(ev0):
        print(f"Table I: {failure_message(ev0)}", file=sys.stderr)
        return 1
    x0 = ev0.gait.x
    z1 = np.full(4, STEP_Z)
    c_val, t_val, ev_val = timed(lambda: evaluate(z1, x0, base, spec, par, config, grad=False), args.repeats)
    c_grad, t_grad, ev_grad = timed(
        lambda: evaluate(z1, x0, base, spec, par, config, grad=True, rho_grad=rho_gradient), args.repeats
    )
    ratio = t_grad / t_val
    figures = dict(
        objective_first_call_s=c_val,
        objective_s=t_val,
        gradient_first_call_s=c_grad,
        gradient_s=t_grad,
        ratio=ratio,
        objective=float(ev_val.objective),
        grad=np.asarray(ev_grad.grad).tolist(),
    )
    print(f"objective evaluation: {t_val:.1f} s (first call {c_val:.0f} s incl. compilation)")
    print(f"value + gradient:     {t_grad:.1f} s (first call {c_grad:.0f} s incl. compilation)")
    print(
        f"gradient / objective: {ratio:.2f}x (target <= {TARGET_RATIO:g}x: "
        f"{'met' if ratio <= TARGET_RATIO else 'missed'})",
        flush=True,
    )

    if not args.skip_baseline:
        iters = max(1, int(args.budget // ratio))
        t0 = time.perf_counter()
        res = run(
            base,
            config,
            par,
            spec,
            x0,
            settings=LoopSettings(max_iters=iters, patience=iters, rho_gradient=rho_gradient),
            stream=sys.stdout,
        )
        t_adam = time.perf_counter() - t0
        gaits = [(np.zeros(4), x0)]

        def objective(z):
            near = min(gaits, key=lambda g: float(np.sum((g[0] - z) ** 2)))
            ev = evaluate(z, near[1], base, spec, par, config, grad=False)
            if failure_message(ev):
                return 1e3  # Nelder-Mead only needs an ordering: a failed design is worse than any
            gaits.append((np.asarray(z), ev.gait.x))
            return float(ev.objective)

        t0 = time.perf_counter()
        nm_best, nm_z, nm_used = nelder_mead(objective, np.zeros(4), args.budget)
        t_nm = time.perf_counter() - t0
        figures |= dict(
            budget=args.budget,
            adam_iterations=iters,
            adam_best=float(res.evaluation.objective),
            adam_z=res.z.tolist(),
            adam_s=t_adam,
            nelder_mead_evaluations=nm_used,
            nelder_mead_best=nm_best,
            nelder_mead_z=nm_z.tolist(),
            nelder_mead_s=t_nm,
            start=float(ev0.objective),
        )
        print(f"budget {args.budget} objective evaluations, start {float(ev0.objective):.5f}:")
        print(f"  Adam ({iters} gradient iterations): best {figures['adam_best']:.5f} ({t_adam:.0f} s)")
        print(f"  Nelder-Mead ({nm_used} evaluations): best {nm_best:.5f} ({t_nm:.0f} s)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(figures, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
