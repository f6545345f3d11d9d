"""Fig. 8 study benchmark: the paper's protocol as ``jaxwalk reproduce`` runs it, timed, not extrapolated.

For each knee: the periodic gait followed over ``--slopes`` slopes from ``--from`` to ``--to`` deg
(:func:`jaxwalk.continuation.follow_gait`, timed), then ``--steps`` steps walked on every slope from the
previous slope's periodic gait (:func:`jaxwalk.continuation.walk_slopes`, the study the issue times):
split over every host device (``--cpu-devices``, default the number of cores) and, as the baseline in the
same run, on one device. Compile times are separate (AOT ``lower().compile()`` into the persistent
cache, ``JAX_COMPILATION_CACHE_DIR`` or a temporary one, which the timed call then loads: a warm cache
shows a load time, not a compile time), and the steps walked must be the same on both.

Run ``python benchmarks/fig8.py [--quick]``; results in ``benchmarks/README.md`` ("Fig. 8 study").
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO_ROOT))

from jaxwalk import cli_common as cc  # noqa: E402  (the device split must precede JAX's backend)

TARGET_S = 60.0  # issue: both knees, 40 slopes, 100 steps each, after compilation


def _compile_walks(config, n_steps, p, slopes, q0, qd0, devices) -> float:
    """Seconds to compile the walks' program for ``devices`` (AOT, into the persistent cache)."""
    from jaxwalk import continuation as c

    f, args, _ = c.walk_program(p, config, slopes, q0, qd0, n_steps, devices=devices)
    t0 = time.perf_counter()
    f.lower(*args).compile()
    return time.perf_counter() - t0


def study(knee: str, slopes, n_steps: int, baseline: bool, stream) -> dict:
    import jax

    from jaxwalk import continuation as c
    from jaxwalk.params import WalkerConfig
    from jaxwalk.presets import default_params

    p, cfg = default_params(float(slopes[0])), WalkerConfig(knee=knee)
    t0 = time.perf_counter()
    gaits = c.follow_gait(p, cfg, slopes, stream=stream)
    cont_s = time.perf_counter() - t0
    q0, qd0 = c.section_states_to_q(c.protocol_starts(gaits), p, cfg, slopes)
    every = jax.local_devices()
    row = dict(knee=knee, slopes=len(slopes), steps=n_steps, continuation_s=cont_s, devices=len(every))
    runs = [("split", every)] + ([("one", every[:1])] if baseline and len(every) > 1 else [])
    for name, devs in runs:
        row[f"compile_{name}_s"] = _compile_walks(cfg, n_steps, p, slopes, q0, qd0, devs)
        t0 = time.perf_counter()
        walks = c.walk_slopes(p, cfg, slopes, q0, qd0, n_steps, devices=devs)
        row[f"walks_{name}_s"] = time.perf_counter() - t0
        row[f"walked_{name}"] = [w["steps"] for w in walks]
        print(
            f"[{knee}] {name}: {len(devs)} device(s), {row[f'walks_{name}_s']:.1f} s", file=stream, flush=True
        )
    last = c.last_stable(walks)
    row["last_stable_deg"] = None if last is None else last["slope_deg"]
    row["stable_gaits"] = sum(g["converged"] and g["spectral_radius"] < 1 for g in gaits)
    if "walked_one" in row:
        row["same_steps"] = row["walked_one"] == row["walked_split"]
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="8 slopes, 10 steps, the pin walker (minutes)")
    ap.add_argument("--slopes", type=int, default=None, help="slopes (default 40)")
    ap.add_argument("--steps", type=int, default=None, help="steps walked per slope (default 100)")
    ap.add_argument("--from", dest="lo", type=float, default=-1.0, help="steepest slope [deg] (-1)")
    ap.add_argument("--to", dest="hi", type=float, default=-0.22, help="shallowest slope [deg] (-0.22)")
    ap.add_argument("--knees", default=None, help="comma-separated knees (default pin,fourbar)")
    ap.add_argument("--no-baseline", action="store_true", help="skip the one-device walks")
    ap.add_argument("--cpu-devices", type=int, default=None, help="host devices (default: the cores)")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = ap.parse_args(argv)
    cc.split_cpu(args.cpu_devices)

    import jax
    import numpy as np

    cache = os.environ.get("JAX_COMPILATION_CACHE_DIR") or tempfile.mkdtemp(prefix="jaxwalk-fig8-")
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    n = args.slopes or (8 if args.quick else 40)
    steps = args.steps or (10 if args.quick else 100)
    knees = (args.knees or ("pin" if args.quick else "pin,fourbar")).split(",")
    slopes = [float(s) for s in np.linspace(args.lo, args.hi, n)]
    print(
        f"{jax.local_device_count()} host device(s); {n} slopes {args.lo:+g} .. {args.hi:+g} deg, "
        f"{steps} steps"
    )
    rows = [study(k, slopes, steps, not args.no_baseline, sys.stderr) for k in knees]
    head = ("knee", "continuation [s]", "compile walks [s]", "walks, split [s]", "walks, one device [s]")
    head += ("split speed-up", "steps walked equal", "last stable walk [deg]")
    print("\n| " + " | ".join(head) + " |\n|" + " --- |" * len(head))
    for r in rows:
        one, split = r.get("walks_one_s"), r["walks_split_s"]
        cells = (r["knee"], f"{r['continuation_s']:.1f}", f"{r['compile_split_s']:.1f}")
        cells += (f"{split:.1f} ({r['devices']} devices)", "-" if one is None else f"{one:.1f}")
        cells += ("-" if one is None else f"{one / split:.2f}x", str(r.get("same_steps", "-")))
        cells += (str(r["last_stable_deg"]),)
        print("| " + " | ".join(cells) + " |")
    total = sum(r["walks_split_s"] for r in rows)
    full = len(knees) == 2 and n >= 40 and steps >= 100
    verdict = ("met" if total <= TARGET_S else "missed") if full else "not judged (a reduced study)"
    print(f"\nstudy (the walks, after compilation): {total:.1f} s; target <= {TARGET_S:g} s: {verdict}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
