"""XLA:CPU's intra-op threads (``PJRT_NPROC``): one thread per device against one per core.

jaxwalk sets ``PJRT_NPROC=1`` when it is imported (``jaxwalk/_xla.py``). This script measures what
that buys, each setting in its own child process (XLA reads the variable once, when its backend
starts), on the default walker at -1 deg from ``initial_state``:

* **walk**: on one host device (what a script that calls jaxwalk gets), one ``simulate_adaptive``
  walk of ``--seconds`` (75 s = the paper's 100 steps), sampled
  every 10 ms: the first call (compile and run, cold cache), then wall and process CPU time of
  ``--repeats`` calls (median; min beside it), steps, and the largest difference of the states
  against the other setting's run;
* **sharded batch**: ``--batch`` pin walkers (slopes -1.2..-0.8 deg) of ``--batch-seconds`` each,
  ``vmap``-ed and split over one host device per core (``jaxwalk.sweep_run.batched_adaptive``, as
  the sweep commands run). With several host devices XLA keeps at least one thread per device, so a
  program that runs on one of them still has the others' threads to hand work to.

    python benchmarks/threads.py            # both knees and the batch (~5 min)
    python benchmarks/threads.py --quick    # 5 s walks, batch of 4 (~1.5 min)
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
KNEES = ("pin", "fourbar")


def child(args) -> dict:
    sys.path.insert(0, str(REPO))
    import importlib

    import jax
    import jax.numpy as jnp

    import jaxwalk  # noqa: F401  (before JAX starts: XLA_FLAGS; PJRT_NPROC is the parent's choice)
    from jaxwalk.initial import initial_state
    from jaxwalk.params import WalkerConfig
    from jaxwalk.presets import default_params

    jax.config.update("jax_compilation_cache_dir", None)
    simulate = importlib.import_module("jaxwalk.simulate")
    sweep_run = importlib.import_module("jaxwalk.sweep_run")
    out = {"threads": os.environ.get("PJRT_NPROC"), "devices": jax.device_count()}

    def timed(f, *a):
        t0, c0 = time.perf_counter(), time.process_time()
        r = jax.block_until_ready(f(*a))
        return r, time.perf_counter() - t0, time.process_time() - c0

    def repeat(f, *a):
        walls, cpus = [], []
        for _ in range(args.repeats):
            r, w, c = timed(f, *a)
            walls.append(w)
            cpus.append(c)
        return r, walls, cpus

    for knee in filter(None, args.knees.split(",")):
        config = WalkerConfig(knee=knee)
        p = default_params(-1.0)
        s0 = initial_state(p, knee)
        n_out = round(args.seconds / 0.01)
        run = functools.partial(simulate.simulate_adaptive, config=config, n_out=n_out, out_dt=0.01)
        _, first, _ = timed(run, p, s0)
        tr, walls, cpus = repeat(run, p, s0)
        out[knee] = dict(
            first=first,
            wall=float(np.median(walls)),
            wall_min=float(np.min(walls)),
            cpu=float(np.median(cpus)),
            steps=int(tr.n_steps.sum()),
            q=np.asarray(tr.q).tolist(),
        )
    if args.batch:
        config = WalkerConfig(knee="pin")
        ps = [default_params(s) for s in np.linspace(-1.2, -0.8, args.batch)]
        stack = lambda xs: jax.tree.map(lambda *a: jnp.stack(a), *xs)  # noqa: E731
        batch = (stack(ps), stack([initial_state(p, "pin") for p in ps]))
        devices = tuple(jax.devices())
        f = sweep_run.batched_adaptive(config, round(args.batch_seconds / 0.01), devices)
        if len(devices) > 1:
            batch = jax.device_put(batch, sweep_run.batch_sharding(devices))
        timed(f, *batch, 0.01)
        tr, walls, cpus = repeat(f, *batch, 0.01)
        out["batch"] = dict(
            wall=float(np.median(walls)), cpu=float(np.median(cpus)), steps=int(tr.n_steps.sum())
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--knees", default=",".join(KNEES))
    ap.add_argument("--seconds", type=float, default=75.0, help="simulated seconds of a walk")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--batch", type=int, default=16, help="walkers of the sharded batch (0 = skip it)")
    ap.add_argument("--batch-seconds", type=float, default=10.0)
    ap.add_argument("--quick", action="store_true", help="5 s walks, a batch of 4 walkers of 2 s")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.quick:
        args.seconds, args.repeats, args.batch, args.batch_seconds = 5.0, 3, 4, 2.0
    if args.child:
        print(json.dumps(child(args)))
        return

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1

    def run_child(threads: str, devices: int, extra: list[str]) -> dict:
        env = dict(os.environ, PJRT_NPROC=threads)
        env.pop("JAX_COMPILATION_CACHE_DIR", None)
        flags = env.get("XLA_FLAGS", "")
        if devices > 1 and "xla_force_host_platform_device_count" not in flags:
            env["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={devices}".strip()
        cmd = [sys.executable, __file__, "--child", "--knees", args.knees, "--seconds", str(args.seconds)]
        cmd += ["--repeats", str(args.repeats), "--batch-seconds", str(args.batch_seconds), *extra]
        done = subprocess.run(cmd, check=True, stdout=subprocess.PIPE, text=True, env=env)
        return json.loads(done.stdout.strip().splitlines()[-1])

    # walks on one host device (what a script calling jaxwalk gets); the batch split over one per core
    one, many = (run_child(t, 1, ["--batch", "0"]) for t in ("1", str(cores)))
    if args.batch:
        for r, t in ((one, "1"), (many, str(cores))):
            b = run_child(t, cores, ["--knees", "", "--batch", str(args.batch)])
            r["batch"], r["batch_devices"] = b["batch"], b["devices"]

    print(f"PJRT_NPROC = 1 against {cores} (this machine's cores): wall and CPU time of one call (median of")
    print(f"{args.repeats}; min in brackets); the first call (cold compile and run) apart")
    print()
    print("| run | threads | first call [s] | wall [s] | CPU [s] | steps | wall ratio | max abs state diff |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for knee in args.knees.split(","):
        diff = float(np.max(np.abs(np.asarray(one[knee]["q"]) - np.asarray(many[knee]["q"]))))
        for r, ratio in ((many, ""), (one, f"{many[knee]['wall'] / one[knee]['wall']:.2f}x")):
            k = r[knee]
            print(
                f"| {knee} walk {args.seconds:g} s | {r['threads']} | {k['first']:.1f} | {k['wall']:.2f} "
                f"({k['wall_min']:.2f}) | {k['cpu']:.2f} | {k['steps']} | {ratio} | {diff:.1e} |"
            )
    if args.batch:
        for r, ratio in ((many, ""), (one, f"{many['batch']['wall'] / one['batch']['wall']:.2f}x")):
            b = r["batch"]
            print(
                f"| pin batch {args.batch} x {args.batch_seconds:g} s, {r['batch_devices']} devices "
                f"| {r['threads']} | - "
                f"| {b['wall']:.2f} | {b['cpu']:.2f} | {b['steps']} | {ratio} | - |"
            )


if __name__ == "__main__":
    main()
