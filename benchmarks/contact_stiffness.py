"""Gait descriptors against ground-contact stiffness: do they converge towards the rigid limit?

DESIGN sec. 3: a compliant contact should approach the rigid model as k_g grows. This script walks the
default walker for ``--t-final`` seconds at each stiffness (one compilation: k_g is a traced leaf) and
prints the steady-state descriptors of the last 4 steps, with the raw heel-strike peak (which grows
without bound, as it must) next to the loading peak (which should settle).

    python benchmarks/contact_stiffness.py [--knee pin|fourbar] [--t-final 6]
"""

from __future__ import annotations

import argparse
import sys
import time

import jax
import numpy as np

from jaxwalk.gait import steady_state, step_descriptors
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
    args = ap.parse_args(argv)
    print(f"jax {jax.__version__}; devices: {jax.devices()}; knee={args.knee}; t_final={args.t_final} s")
    base = default_params()
    cfg = WalkerConfig(knee=args.knee)
    weight = float(base.M + 2 * (base.m_f + base.m_t)) * float(base.g)
    print(f"{'k_g [N/m^1.5]':>14s} " + " ".join(f"{n:>12s}" for n in SHOW) + "  wall [s]  status")
    for k in STIFFNESSES:
        p = base.replace(k_ground=k)
        t0 = time.perf_counter()
        tr = simulate(p, initial_state(p, args.knee), cfg, t_final=args.t_final, out_dt=0.001)
        ss = steady_state(step_descriptors(tr, weight))
        wall = time.perf_counter() - t0
        vals = " ".join(f"{ss[n][0]:12.5g}" for n in SHOW)
        print(f"{k:14.0e} {vals}  {wall:8.1f}  {status_summary(tr)}", flush=True)
    print(f"sin|slope| = {np.sin(abs(float(base.slope))):.5f} (the COT of any periodic passive gait)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
