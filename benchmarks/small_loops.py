"""``JAXWALK_SMALL_LOOPS`` and LLVM's optimisation level: small while loops compiled as one function.

Each variant runs in its own child process (XLA reads ``XLA_FLAGS`` once, when its backend starts; no
persistent compilation cache): the default; ``--xla_backend_optimization_level=1`` (LLVM -O1 instead
of -O3) alone; the small-loop threshold at LLVM -O3; ``JAXWALK_SMALL_LOOPS=1`` as it is (the threshold
and -O1). On the default walkers at -1 deg from ``initial_state``:

* **walk**: one ``simulate_adaptive`` walk of ``--seconds`` (75 s: the paper's 100 steps) sampled every
  10 ms: cold compile, then the median of ``--repeats`` runs, the steps taken, the end state;
* **batch**: ``--batch`` walkers (slopes -1.2..-0.8 deg) of ``--batch-seconds`` each, ``jit(vmap)``-ed on
  one device: compile, then one timed run.

Printed side by side with the ratios to the default, and the largest end-state difference from it.

    python benchmarks/small_loops.py            # both knees, four variants (~12 min)
    python benchmarks/small_loops.py --quick    # 5 s walks, batch of 4 over 1 s (~5 min)
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

CHILD = r"""
import json, sys, time
import jaxwalk, jax, jax.numpy as jnp, numpy as np
from jaxwalk import WalkerConfig, default_params
from jaxwalk.initial import initial_state
from jaxwalk.simulate import simulate_adaptive

seconds, repeats, batch, batch_s = float(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
out = {}
for knee in ("pin", "fourbar"):
    p, cfg = default_params(-1.0), WalkerConfig(knee=knee)
    s0 = initial_state(p, knee)
    n_out = round(seconds / 0.01)
    t = time.perf_counter()
    walk = simulate_adaptive.lower(p, s0, cfg, n_out, 0.01).compile()
    compile_s = time.perf_counter() - t
    runs = []
    for _ in range(repeats):
        t = time.perf_counter()
        tr = jax.block_until_ready(walk(p, s0, 0.01))
        runs.append(time.perf_counter() - t)
    slopes = jnp.deg2rad(jnp.linspace(-1.2, -0.8, batch))
    n_b = round(batch_s / 0.01)
    many = jax.jit(jax.vmap(lambda s: simulate_adaptive(p.replace(slope=s), s0, cfg, n_b, 0.01)))
    t = time.perf_counter()
    many = many.lower(slopes).compile()
    batch_compile_s = time.perf_counter() - t
    t = time.perf_counter()
    bt = jax.block_until_ready(many(slopes))
    batch_run_s = time.perf_counter() - t
    out[knee] = dict(
        compile_s=compile_s, run_s=float(np.median(runs)), steps=int(tr.n_steps.sum()),
        status=int(tr.status[-1]), q=np.asarray(tr.q[-1]).tolist(),
        batch_compile_s=batch_compile_s, batch_run_s=batch_run_s, batch_q=np.asarray(bt.q[:, -1]).tolist(),
    )
print("RESULT " + json.dumps(out))
"""


#: (label, JAXWALK_SMALL_LOOPS, extra XLA_FLAGS): the option sets -O1 itself; a user's level wins
VARIANTS = (
    ("default", "", ""),
    ("-O1", "", "--xla_backend_optimization_level=1"),
    ("small, -O3", "1", "--xla_backend_optimization_level=3"),
    ("small loops", "1", ""),
)


def run_child(variant, args) -> dict:
    label, small, flags = variant
    env = dict(os.environ)
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    env["JAX_ENABLE_X64"] = "1"
    env["JAXWALK_SMALL_LOOPS"] = small
    env["XLA_FLAGS"] = " ".join(f for f in (os.environ.get("XLA_FLAGS", ""), flags) if f)
    argv = [str(args.seconds), str(args.repeats), str(args.batch), str(args.batch_seconds)]
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, *argv], cwd=REPO, env=env, capture_output=True, text=True, check=False
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        raise SystemExit(f"child ({label}) failed:\n{proc.stderr[-3000:]}")
    return json.loads(lines[-1][len("RESULT ") :])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=75.0, help="simulated seconds of the walk (75)")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs of the walk, median (3)")
    ap.add_argument("--batch", type=int, default=20, help="walkers in the vmapped batch (20)")
    ap.add_argument("--batch-seconds", type=float, default=3.0, help="simulated seconds per batch member (3)")
    ap.add_argument("--quick", action="store_true", help="5 s walks, a batch of 4 over 1 s")
    args = ap.parse_args(argv)
    if args.quick:
        args.seconds, args.repeats, args.batch, args.batch_seconds = 5.0, 2, 4, 1.0
    print(f"load before: {os.getloadavg()[0]:.2f}", flush=True)
    res = [run_child(v, args) for v in VARIANTS]
    labels = [v[0] for v in VARIANTS]
    print(f"{'':36s}" + "".join(f"{x:>13s}" for x in labels) + "   ratios to the default")
    for knee in ("pin", "fourbar"):
        base = res[0][knee]
        for key, label in (
            ("compile_s", f"walk {args.seconds:g} s: cold compile [s]"),
            ("run_s", f"walk {args.seconds:g} s: run [s]"),
            ("batch_compile_s", f"batch {args.batch} x {args.batch_seconds:g} s: compile [s]"),
            ("batch_run_s", f"batch {args.batch} x {args.batch_seconds:g} s: run [s]"),
        ):
            vals = [r[knee][key] for r in res]
            ratios = " / ".join(f"{v / base[key]:.2f}" for v in vals[1:])
            print(f"{knee + ' ' + label:36s}" + "".join(f"{v:13.3f}" for v in vals) + f"   {ratios}")
        for lab, r in zip(labels[1:], res[1:], strict=True):
            b = r[knee]
            dq = max(abs(x - y) for x, y in zip(base["q"], b["q"], strict=True))
            dqb = max(
                abs(x - y)
                for u, w in zip(base["batch_q"], b["batch_q"], strict=True)
                for x, y in zip(u, w, strict=True)
            )
            print(
                f"  {knee} {lab}: steps {b['steps']} (default {base['steps']}), status {b['status']}, "
                f"end state {dq:.1e} from the default's (walk), {dqb:.1e} (batch)"
            )
    print(f"load after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
