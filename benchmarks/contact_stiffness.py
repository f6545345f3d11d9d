"""Gait descriptors against ground-contact stiffness: do they converge towards the rigid limit?

DESIGN sec. 3: a compliant contact should approach the rigid model as k_g grows. This script walks the
default walker for ``--t-final`` seconds at each stiffness (one compilation: k_g is a traced leaf) and
prints the steady-state descriptors of the last 4 steps, with the raw heel-strike peak (which grows
without bound, as it must) next to the loading peak. ``--c`` repeats it for other Hunt-Crossley dampings
(1000 s/m: the plastic contact of ``jaxwalk.impact``; the walks then use its Newton budget).

    python benchmarks/contact_stiffness.py [--knee pin|fourbar] [--t-final 6] [--k 1e6,...] [--c 10,1000]
"""

from __future__ import annotations

import argparse
import sys
import time

import jax
import numpy as np

from jaxwalk.gait import steady_state, step_descriptors
from jaxwalk.impact import STIFF_NEWTON_ITERS
from jaxwalk.initial import initial_state
from jaxwalk.params import WalkerConfig
from jaxwalk.presets import default_params
from jaxwalk.simulate import simulate, status_summary

STIFFNESSES = (1e6, 3e6, 1e7, 3e7, 1e8)  # [N/m^1.5]
SHOW = ("period", "length", "speed", "damped", "cot", "clearance", "grf_raw", "grf_loading", "penetration")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--knee", choices=("pin", "fourbar"), default="pin")
    ap.add_argument("--t-final", type=float, default=6.0)
    ap.add_argument(
        "--k", default=",".join(f"{k:g}" for k in STIFFNESSES), help="stiffnesses, comma-separated"
    )
    ap.add_argument("--c", default="10", help="Hunt-Crossley dampings c_ground [s/m], comma-separated")
    args = ap.parse_args(argv)
    ks = [float(k) for k in args.k.split(",")]
    cs = [float(c) for c in args.c.split(",")]
    print(f"jax {jax.__version__}; devices: {jax.devices()}; knee={args.knee}; t_final={args.t_final} s")
    base = default_params()
    cfg = WalkerConfig(knee=args.knee, newton_iters=STIFF_NEWTON_ITERS)
    weight = float(base.M + 2 * (base.m_f + base.m_t)) * float(base.g)
    print(f"{'c_g':>6s} {'k_g [N/m^1.5]':>14s} " + " ".join(f"{n:>12s}" for n in SHOW) + "  wall [s]  status")
    for c in cs:
        for k in ks:
            p = base.replace(k_ground=k, c_ground=c)
            t0 = time.perf_counter()
            tr = simulate(p, initial_state(p, args.knee), cfg, t_final=args.t_final, out_dt=0.001)
            ss = steady_state(step_descriptors(tr, weight))
            wall = time.perf_counter() - t0
            vals = " ".join(f"{ss[n][0]:12.5g}" for n in SHOW)
            print(f"{c:6g} {k:14.0e} {vals}  {wall:8.1f}  {status_summary(tr)}", flush=True)
    print(f"sin|slope| = {np.sin(abs(float(base.slope))):.5f} (the COT of any periodic passive gait)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
