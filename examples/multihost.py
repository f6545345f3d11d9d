r"""Run one jaxwalk sweep on several machines with ``jax.distributed.initialize()``.

How the work is split (what this example does):

1. Every machine (host) runs this same script as one JAX *process*; ``jax.distributed.initialize()``
   connects them through a coordinator (host 0's address and a free port), so that
   ``jax.process_index()`` / ``jax.process_count()`` say who is who. On SLURM, Open MPI or Cloud TPU
   the arguments are detected from the environment (``initialize()`` with no arguments); elsewhere
   pass them (``--coordinator``, ``--num-processes``, ``--process-id``).
2. :func:`jaxwalk.sweep.run_sweep` gives process p the chunks k with ``k % process_count == p``. Each
   process evaluates its chunks on its own devices (``jax.local_devices()``: a chunk is sharded over
   the local GPUs, or over the CPU cores split into host devices) and writes each finished chunk as
   its own file into the results folder, which must be one folder that every host sees (NFS, Lustre,
   a mounted bucket). During the sweep the processes never communicate.
3. When a process has done its chunks it waits (polling the folder, ``--wait-s``) until every chunk
   file exists; process 0 then writes ``results.npz`` and the summary.

Why independent chunk slices and not one global sharded array over every host's devices: a global
array would put all hosts in lockstep (a batched adaptive ``while_loop`` runs until its slowest member
anywhere is done, so one host's hard member stalls all of them), the host-side gait descriptors would
need the other hosts' shards gathered first, and one crashed host would kill every host's chunk. With
slices a crashed or pre-empted process is simply started again with the same command: it skips the
chunk files that exist and computes the rest (the chunk assignment depends only on its process id).
The price is static load balancing: every process gets the same number of equal-size chunks.

Run (the same sweep, three hosts, shared folder /shared/sweep)::

    host0$ python examples/multihost.py --coordinator host0:12345 --num-processes 3 \
               --process-id 0 --out /shared/sweep
    host1$ python examples/multihost.py --coordinator host0:12345 --num-processes 3 \
               --process-id 1 --out /shared/sweep
    host2$ python examples/multihost.py --coordinator host0:12345 --num-processes 3 \
               --process-id 2 --out /shared/sweep

Try it on one machine (two local processes, a short pin-knee slope sweep, ~1 min on 2 cores)::

    python examples/multihost.py --local-test 2 --out out/multihost

The sweep itself (``make_sweep``) is a 16-slope study of the pin walker; edit it, or build the spec from
a TOML file with ``jaxwalk.cli_sweep.load_config`` / ``build_sweep``, as long as every process builds
the same one (the results folder's ``meta.json`` refuses a different sweep).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

WAIT_POLL_S = 2.0  # [s] how often a finished process looks for the other processes' chunk files


def make_sweep():
    """The sweep every process runs: (SweepSpec, Walk, chunk size)."""
    import numpy as np

    from jaxwalk import presets, sweep
    from jaxwalk.params import WalkerConfig

    spec = sweep.SweepSpec.grid(
        presets.default_params(), WalkerConfig(knee="pin"), {"slope_deg": np.linspace(-0.5, -2.0, 16)}
    )
    return spec, sweep.Walk(t_final=1.7), 4


def run_process(args) -> int:
    """One process of the sweep: connect, compute this process's chunks, wait, assemble (process 0)."""
    import jax

    if args.coordinator is None:
        jax.distributed.initialize()  # SLURM / Open MPI / Cloud TPU: everything from the environment
    else:
        jax.distributed.initialize(args.coordinator, args.num_processes, args.process_id)
    from jaxwalk import sweep

    pid, count = jax.process_index(), jax.process_count()
    spec, walk, chunk = make_sweep()
    print(f"[process {pid}/{count}] {len(jax.local_devices())} local device(s); {spec.n_members} members")
    res = sweep.run_sweep(spec, walk, args.out, chunk_size=chunk)  # this process's chunks only
    deadline = time.monotonic() + args.wait_s
    while not res.complete:  # the other processes' chunks
        if time.monotonic() > deadline:
            done = len(res.data.get("index", []))
            print(
                f"[process {pid}] gave up waiting: {done}/{spec.n_members} members in {args.out}; "
                "rerun the missing process(es)"
            )
            return 1
        time.sleep(WAIT_POLL_S)
        res = sweep.load_results(args.out, spec)
    if pid == 0:
        # every chunk file exists: this call computes nothing and writes results.npz
        res = sweep.run_sweep(spec, walk, args.out, chunk_size=chunk, process_index=0, process_count=1)
        print(sweep.summary_table(res))
        print(f"[process 0] wrote {Path(args.out) / sweep.RESULTS_NAME}")
    return 0


def local_test(n: int, out: str, wait_s: float) -> int:
    """Start ``n`` processes of this script on this machine, coordinated over localhost."""
    import socket

    with socket.socket() as s:  # a free port for the coordinator
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    procs = [
        subprocess.Popen(
            [sys.executable, __file__, "--coordinator", f"localhost:{port}", "--num-processes", str(n),
             "--process-id", str(i), "--out", out, "--wait-s", str(wait_s)],
            env=dict(os.environ),
        )
        for i in range(n)
    ]  # fmt: skip
    return max(p.wait() for p in procs)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description="One jaxwalk sweep over several JAX processes (see the docstring)."
    )
    ap.add_argument("--coordinator", help="host:port of process 0 (omit on SLURM / MPI / Cloud TPU)")
    ap.add_argument("--num-processes", type=int, help="number of processes")
    ap.add_argument("--process-id", type=int, help="this process's id, 0 .. num_processes - 1")
    ap.add_argument("--out", required=True, help="results folder, shared by every host")
    ap.add_argument(
        "--wait-s", type=float, default=3600.0, help="how long to wait for the other processes [s]"
    )
    ap.add_argument("--local-test", type=int, metavar="N", help="run N processes on this machine")
    args = ap.parse_args(argv)
    if args.local_test:
        return local_test(args.local_test, args.out, args.wait_s)
    return run_process(args)


if __name__ == "__main__":
    sys.exit(main())
