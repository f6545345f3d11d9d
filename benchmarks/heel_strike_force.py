"""The new stance foot's normal force right after a heel strike, on dense samples, against contact stiffness.

What a rigid model calls the post-impact force needs a compliant counterpart that converges as the
contact stiffens. This script shows the force history around one heel strike (the last one of a
``--t-final`` walk at -1 deg from the initial state, sampled every 0.1 ms): the impact peak, the first
minimum after it (the foot unloading: a rebound), the next maximum (the foot loading again), and the
force at fixed times after the strike, for each stiffness (one compilation: k_ground is a traced leaf).
It also prints the heel's normal speed at touchdown v0 (its material point's, at the last sample
above ground), the restitution that the Hunt-Crossley law gives a single mass hitting the ground at v0
(``jaxwalk.impact.hc_restitution``: it depends on c_ground * v0 only, not on k_ground or the mass, so
it is the coefficient the contact tends to as it stiffens), and the force when the compression ends
(the deepest penetration, interpolated between samples).
``--c`` repeats the study for other Hunt-Crossley dampings (c_ground, also a traced leaf).

    python benchmarks/heel_strike_force.py [--knee pin,fourbar] [--t-final 3.2] [--k 1e6,1e7,1e8,1e9,1e10]
        [--c 10,1000] [--out-dt 1e-4] [--plot heel_strike_force.png]
"""

from __future__ import annotations

import argparse
import sys
import time

import jax
import numpy as np

from jaxwalk.impact import STIFF_NEWTON_ITERS, hc_restitution, post_impact_force
from jaxwalk.initial import initial_state
from jaxwalk.params import WalkerConfig
from jaxwalk.presets import default_params
from jaxwalk.simulate import simulate, status_summary

AFTER_MS = (1, 2, 3, 5, 10, 20, 40)  # [ms] after the strike


def strike_history(traj, window_s: float = 0.06) -> dict:
    """Impact peak, first minimum after it, the next maximum (within 40 ms), F at AFTER_MS, v0 and the
    force at the deepest penetration (the compression's end, by a parabola through the lowest samples)."""
    t, fn = np.asarray(traj.t), np.asarray(traj.grf)[:, :, 1]
    h = post_impact_force(traj, 1e-3 * np.asarray(AFTER_MS))
    a, f, v0 = float(h["strikes"][-1]), int(h["foot"][-1]), float(h["v0"][-1])
    y = np.asarray(traj.contact_pos)[:, f, 1]
    touch = int(np.searchsorted(t, a)) - 1
    touch += int(np.argmax(y[touch:] <= 0.0))  # first sample on or below the ground
    j = touch + int(np.argmin(y[touch : touch + int(0.02 / (t[1] - t[0]))]))
    # parabola through the three samples around the deepest one: the compression's end inside the sample
    ym, y0, yp = y[j - 1], y[j], y[j + 1]
    den = ym - 2 * y0 + yp
    s = 0.5 * (ym - yp) / den if den > 0 else 0.0
    fm, f0, fp = fn[j - 1, f], fn[j, f], fn[j + 1, f]
    f_end = f0 + 0.5 * s * (fp - fm) + 0.5 * s * s * (fp - 2 * f0 + fm)
    t_end = t[j] + s * (t[1] - t[0]) - a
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
        after=[float(x) for x in h["force"][-1]],
        v0=v0,
        compression_end=(float(f_end), float(t_end)),
        history=(tt, ff),
    )


def plot(histories: dict, knees, cs, ks, path: str) -> None:
    """Force histories after the strike: a panel per (knee, c_ground), a line per stiffness."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        len(knees), len(cs), figsize=(4.2 * len(cs), 3.0 * len(knees)), squeeze=False, sharex=True
    )
    for i, knee in enumerate(knees):
        for j, c in enumerate(cs):
            ax = axes[i, j]
            for k in ks:
                tt, ff = histories[knee, c, k]
                ax.plot(1e3 * tt, np.maximum(ff, 0.1), lw=1, label=f"k_g {k:.0e}")
            ax.set_yscale("log")
            ax.set_ylim(0.5, 3e4)
            ax.set_xlim(-1, 40)
            ax.set_title(f"{'JK' if knee == 'pin' else '4B'}, c_g {c:g} s/m", fontsize=9)
            ax.grid(alpha=0.3)
            if i == len(knees) - 1:
                ax.set_xlabel("time after the heel strike [ms]")
            if j == 0:
                ax.set_ylabel("stance foot F_n [N]")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--knee", default="pin", help="pin, fourbar or both, comma-separated")
    ap.add_argument("--t-final", type=float, default=3.2)
    ap.add_argument("--k", default="1e6,1e7,1e8,1e9,1e10", help="stiffnesses [N/m^1.5], comma-separated")
    ap.add_argument("--c", default="10", help="Hunt-Crossley dampings c_ground [s/m], comma-separated")
    ap.add_argument("--out-dt", type=float, default=1e-4, help="sample spacing [s]")
    ap.add_argument("--plot", default=None, help="PNG of the force histories: a panel per knee and c_ground")
    ap.add_argument(
        "--newton-iters",
        type=int,
        default=STIFF_NEWTON_ITERS,
        help="Newton iterations per step (the default walker's 6 flag the first strike at c 1e3, k 1e9+)",
    )
    args = ap.parse_args(argv)
    ks = [float(k) for k in args.k.split(",")]
    cs = [float(c) for c in args.c.split(",")]
    knees = args.knee.split(",")
    if any(k not in ("pin", "fourbar") for k in knees):
        ap.error(f"--knee: pin or fourbar (comma-separated), got {args.knee!r}")
    print(
        f"jax {jax.__version__}; devices: {jax.devices()}; knee={args.knee}; t_final={args.t_final} s; "
        f"samples every {1e3 * args.out_dt:g} ms"
    )
    print(
        f"kn {'c_g':>6s} {'k_g':>7s} {'v0':>6s} {'e_HC':>5s} {'peak [N] @ms':>15s} {'compr. end @ms':>15s} "
        f"{'first min @ms':>15s} {'next max @ms':>15s}  "
        + " ".join(f"{'F+' + str(d) + 'ms':>8s}" for d in AFTER_MS)
        + "  wall [s]  status"
    )
    cell = lambda v: f"{v[0]:8.1f} {1e3 * v[1]:6.2f}"  # noqa: E731
    histories = {}
    for knee in knees:
        cfg = WalkerConfig(knee=knee, newton_iters=args.newton_iters)
        for c in cs:
            for k in ks:
                p = default_params(-1.0).replace(k_ground=k, c_ground=c)
                t0 = time.perf_counter()
                tr = simulate(p, initial_state(p, knee), cfg, t_final=args.t_final, out_dt=args.out_dt)
                h = strike_history(tr)
                histories[knee, c, k] = h["history"]
                print(
                    f"{'JK' if knee == 'pin' else '4B'} {c:6g} {k:7.0e} {h['v0']:6.3f} "
                    f"{hc_restitution(c * h['v0']):5.2f} {cell(h['peak'])} "
                    f"{cell(h['compression_end'])} {cell(h['first_min'])} {cell(h['next_max'])}  "
                    + " ".join(f"{x:8.1f}" for x in h["after"])
                    + f"  {time.perf_counter() - t0:8.1f}  {status_summary(tr)}",
                    flush=True,
                )
    if args.plot:
        plot(histories, knees, cs, ks, args.plot)
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
