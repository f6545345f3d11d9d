"""Cold compile of the periodic-gait solver: tracing, lowering and XLA compilation, before and after.

Per knee, the default walker at -1 deg: the guess (:func:`jaxwalk.periodic.gait_guess`, untimed), then
``jax.jit(periodic_gait)`` traced (``.trace``), lowered (``.lower``), compiled (``.compile``, no persistent
cache) and run from the guess: the first call, then the median of three more ("warm"). Tracing is paid
in every process (the persistent cache keeps only XLA's output), so it is reported apart. ``--against
REV`` measures git revision REV the same way (a temporary ``git worktree`` in a child process) and
prints both side by side.

    python benchmarks/periodic_compile.py                  # this tree, both knees (~4 min)
    python benchmarks/periodic_compile.py --against HEAD~1 # and the revision before (~8 min)
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from _revision import run_at_revision  # benchmarks/_revision.py (this script's folder is on sys.path)

REPO = Path(__file__).resolve().parent.parent
KNEES = ("pin", "fourbar")


def measure(src: str | None, knees) -> dict:
    root = Path(src).resolve() if src else REPO
    sys.path.insert(0, str(root))
    import jaxwalk

    if root not in Path(jaxwalk.__file__).resolve().parents:
        raise SystemExit(f"periodic_compile: imported jaxwalk from {jaxwalk.__file__}, not from {root}")
    import jax

    jax.config.update("jax_compilation_cache_dir", None)  # cold compiles
    from jaxwalk import periodic
    from jaxwalk.params import WalkerConfig
    from jaxwalk.presets import default_params

    out = {}
    for knee in knees:
        p, cfg = default_params(-1.0), WalkerConfig(knee=knee)
        x0 = periodic.gait_guess(p, cfg)
        f = jax.jit(lambda x, pp, cfg=cfg: periodic.periodic_gait(x, pp, cfg))
        t0 = time.perf_counter()
        traced = f.trace(x0, p)
        t1 = time.perf_counter()
        lowered = traced.lower()
        t2 = time.perf_counter()
        compiled = lowered.compile()
        t3 = time.perf_counter()
        g = jax.block_until_ready(compiled(x0, p))
        t4 = time.perf_counter()
        again = []
        for _ in range(3):  # the same solve, compiled and warm
            t5 = time.perf_counter()
            jax.block_until_ready(compiled(x0, p))
            again.append(time.perf_counter() - t5)
        out[knee] = dict(
            trace=t1 - t0,
            lower=t2 - t1,
            compile=t3 - t2,
            solve=t4 - t3,
            warm=sorted(again)[1],
            residual=float(g.residual),
            rho=float(g.spectral_radius),
        )
        print(f"  measured {knee} ({src or 'this tree'})", file=sys.stderr, flush=True)
    return out


def _child(rev: str, knees) -> dict:
    """The measurements of git revision ``rev`` in a child process (a temporary worktree)."""
    return run_at_revision(rev, __file__, ["--knees", ",".join(knees)])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", metavar="REV", help="also measure git revision REV (side by side)")
    ap.add_argument("--knees", default=",".join(KNEES), help="comma-separated knees (default pin,fourbar)")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)  # child: print JSON only
    ap.add_argument("--src", help=argparse.SUPPRESS)  # child: the checkout to import
    args = ap.parse_args(argv)
    knees = args.knees.split(",")
    if args.json:
        print(json.dumps(measure(args.src, knees)))
        return 0
    new = measure(None, knees)
    import platform

    import jax

    print(f"device: {jax.devices()[0].device_kind} ({platform.machine()}), jax {jax.__version__}")
    old = _child(args.against, knees) if args.against else None
    cols = ("trace", "lower", "compile", "solve", "warm")
    head = ["knee", "tree"] + [f"{c} [s]" for c in cols] + ["trace+lower+compile [s]", "residual", "rho"]
    print("| " + " | ".join(head) + " |\n|" + " --- |" * len(head))
    for knee in knees:
        for label, r in (("this tree", new[knee]), (args.against, old[knee] if old else None)):
            if r is None:
                continue
            total = r["trace"] + r["lower"] + r["compile"]
            cells = [knee, label] + [f"{r[c]:.1f}" for c in cols]
            cells += [f"{total:.1f}", f"{r['residual']:.1e}", f"{r['rho']:.5f}"]
            print("| " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
