"""The new stance foot's normal force right after a heel strike, on dense samples, against contact stiffness.

What a rigid model calls the post-impact force needs a compliant counterpart that converges as the
contact stiffens. This script shows the force history around one heel strike (the last one of a
``--t-final`` walk at -1 deg from the initial state, sampled every 0.1 ms): the impact peak, the first
minimum after it (the foot unloading: a rebound), the next maximum (the foot loading again), and the
force at fixed times after the strike, for each stiffness (one compilation: k_ground is a traced leaf).

    python benchmarks/heel_strike_force.py [--knee pin|fourbar] [--t-final 3.2] [--k 1e6,1e7,1e8,1e9,1e10]
"""

from __future__ import annotations

import argparse
import sys
import time

import jax
import numpy as np

from jaxwalk.events import heel_strikes
from jaxwalk.initial import initial_state
from jaxwalk.params import WalkerConfig
from jaxwalk.presets import default_params
from jaxwalk.simulate import simulate, status_summary

AFTER_MS = (1, 2, 3, 5, 10, 20, 40)  # [ms] after the strike


def strike_history(traj, window_s: float = 0.06) -> dict:
    """Impact peak, first minimum after it, the next maximum (within 40 ms) and F at AFTER_MS."""
    t, fn = np.asarray(traj.t), np.asarray(traj.grf)[:, :, 1]
    ts, feet = heel_strikes(traj)
    a, f = float(ts[-1]), int(feet[-1])
    w = (t >= a - 2e-3) & (t <= a + window_s)
    tt, ff = t[w] - a, fn[w, f]
    ipk = int(np.argmax(ff))
    post, tp = ff[ipk:], tt[ipk:]
    mins = np.nonzero((post[1:-1] <= post[:-2]) & (post[1:-1] <= post[2:]))[0]
    jmin = int(mins[0]) + 1 if len(mins) else len(post) - 1
    reach = jmin + int(np.searchsorted(tp[jmin:], tp[jmin] + 0.04))
    jmax = jmin + int(np.argmax(post[jmin:reach]))
    return dict(
        strike=a,
        peak=(float(ff[ipk]), float(tt[ipk])),
        first_min=(float(post[jmin]), float(tp[jmin])),
        next_max=(float(post[jmax]), float(tp[jmax])),
        after=[float(np.interp(1e-3 * d, tt, ff)) for d in AFTER_MS],
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--knee", choices=("pin", "fourbar"), default="pin")
    ap.add_argument("--t-final", type=float, default=3.2)
    ap.add_argument("--k", default="1e6,1e7,1e8,1e9,1e10", help="stiffnesses [N/m^1.5], comma-separated")
    args = ap.parse_args(argv)
    ks = [float(k) for k in args.k.split(",")]
    print(
        f"jax {jax.__version__}; devices: {jax.devices()}; knee={args.knee}; t_final={args.t_final} s; "
        "samples every 0.1 ms"
    )
    print(
        f"{'k_g':>7s} {'peak [N] @ms':>15s} {'first min @ms':>15s} {'next max @ms':>15s}  "
        + " ".join(f"{'F+' + str(d) + 'ms':>8s}" for d in AFTER_MS)
        + "  wall [s]  status"
    )
    cfg = WalkerConfig(knee=args.knee)
    for k in ks:
        p = default_params(-1.0).replace(k_ground=k)
        t0 = time.perf_counter()
        tr = simulate(p, initial_state(p, args.knee), cfg, t_final=args.t_final, out_dt=1e-4)
        h = strike_history(tr)
        cell = lambda v: f"{v[0]:8.1f} {1e3 * v[1]:6.2f}"  # noqa: E731
        print(
            f"{k:7.0e} {cell(h['peak'])} {cell(h['first_min'])} {cell(h['next_max'])}  "
            + " ".join(f"{x:8.1f}" for x in h["after"])
            + f"  {time.perf_counter() - t0:8.1f}  {status_summary(tr)}",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
