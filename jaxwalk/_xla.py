"""XLA:CPU settings that jaxwalk needs, set in ``XLA_FLAGS`` and ``PJRT_NPROC`` before JAX starts its backend.

**Fusion emitters off** (``--xla_cpu_use_fusion_emitters=false``). With them on (jax 0.10.2's
default), XLA:CPU compiles every fusion into its own LLVM module and object file, and its ORC JIT
links those objects *recursively*: each object's symbol lookup materialises the next outstanding
one on the same thread. The four-bar walker's large programs (the periodic gait's implicit
derivative, the design gradient) hold ~1150 such objects; gdb on the crashed test
(``tests/test_periodic.py::test_fourbar_periodic_gait_drift_energy_and_gradients``) showed 8012
frames of ``jitLinkForORC -> lookup -> dispatchOutstandingMUs -> materialize -> emit`` on an XLA
worker thread with a 2 MiB stack (set by XLA itself, so ``ulimit -s`` does not reach it), ending in
SIGSEGV, both when compiling and when loading from the persistent cache. With the fusion emitters
off, fusions are emitted into the program's main module, which XLA splits into at most
``xla_cpu_parallel_codegen_split_count`` (32) parts, so the recursion is that shallow. Measured on
the pin walker's step-map Jacobian: 580 instead of 1534 linked objects (all programs of the run),
compile 69 s instead of 88 s, run time 2.51 s vs 2.45 s, the same Jacobian to the last digit shown.

**One thread per device** (``PJRT_NPROC=1``). XLA:CPU runs a program's independent operations
concurrently on an intra-op thread pool as wide as the machine. The walker's operations are tiny (a
6 x 6 mass matrix, 12 x 12 Newton matrices), so handing them between threads costs more than it
saves: a single 75 s adaptive walk (the default walker at -1 deg) kept both cores of the 2-core
machine busy and ran *slower*, 4.91 s (pin) and 6.74 s (four-bar) against 3.03 s and 6.02 s with one
thread, at a third and a half of the CPU time (``benchmarks/threads.py``, one run; benchmarks/README.md,
"Threads"). Batched (``vmap``) programs ran on one thread either way, and a batch sharded over host
devices still runs one device per core (each device has its own thread): 16 walkers over 2 devices
took 6.00 s with the pool and 5.97 s without. Compiles are unchanged (the pin periodic-gait solver:
33.7 and 34.6 s). The program XLA compiles depends on the thread count, so results agree to rounding
(the four-bar walk's identically; the pin's 100 steps, which amplify rounding, end 0.18 mm apart).

**YNNPACK fusions off** (``--xla_cpu_experimental_ynn_fusion_type=``, an empty list). In batched
programs (``vmap``: sweeps, the protocol's walks, ``jax.jacfwd``'s tangents) XLA:CPU 0.10 hands small
reductions and products (the field's multiply-and-sum matrix products, :mod:`jaxwalk._trig`'s
materialising sums) to YNNPACK, one library call each, outside the surrounding fusions: under ``perf``
a vmapped batch of 64 pin walkers spent 8.8 % in YNNPACK's multiply and 3.2 % in its sum kernels. Without
them, the same batch (2 s, the default walker at slopes -1.2 to -0.8 deg) ran in 1.18 / 1.33 s against
1.53 / 1.80 s (pin, two rounds alternating, fresh processes) and 2.04 / 2.64 s against 2.18 / 3.09 s
(four-bar); 256 pin walkers over 1 s in 2.50-3.27 s against 4.34-5.68 s (three rounds); the four-bar's
batch of 40 (the Fig. 8 batch) over 1 s in 0.652 s against 0.656-0.684 s. Single walks are unchanged
(0.35-0.37 s pin), the same steps, end states equal (pin) or 3e-14 apart (four-bar). (Another project
reported YNNPACK fusions miscompiling large float64 batches in jaxlib 0.11 and turned them off the same
way.)

**Small loops as one function, LLVM at -O1** (opt-in: ``JAXWALK_SMALL_LOOPS=1``, or a byte threshold
such as ``JAXWALK_SMALL_LOOPS=262144``; adds ``--xla_backend_extra_options=
xla_cpu_small_while_loop_byte_threshold=N`` and ``--xla_backend_optimization_level=1``). XLA:CPU runs a
program as a sequence of thunks, one per kernel, and a single walker's kernels are tiny: under ``perf``
a single pin walk spent 44 % of its time in XLA's thunk executor, 11 % in malloc / free and 31 % in the
compiled kernels (151 kernels per step body, 46 per Newton iteration; ``benchmarks/kernels.py --perf``).
XLA compiles a while loop whose body accesses fewer bytes than the threshold (default 1024), and holds
no custom call, into one function instead; the option raises the threshold (:data:`SMALL_LOOP_BYTES`
for ``1``) and solves a single walker's linear systems by Gauss-Jordan elimination instead of LAPACK
(:mod:`jaxwalk._linalg`), so that its adaptive step loop qualifies. That one function compiles 1.4-1.7x
longer at LLVM's default -O3, less at -O1. ``benchmarks/small_loops.py`` (fresh processes, one run,
quiet): the 100-step walk pin 1.56 -> 0.45 s, four-bar 2.62 -> 1.02 s, cold compile 7.2 -> 7.8 s /
10.3 -> 11.5 s; a vmapped batch of 20 over 3 s compiles in 0.74x / 0.85x the time and runs in 0.84x /
1.00x. ``benchmarks/step_cost.py --quick --against 63ced32`` (one run, side by side): 26 against 109 us
per pin step, 62 against 102 us per four-bar step, but compiles 1.30-1.35x longer and the field under
``vmap`` 1.24-1.37x slower (-O1 vectorises less). Off by default: it pays for long single walks from one
compiled program, not for one short walk or for batches.

Each is left alone when the user set it (``XLA_FLAGS`` names the flag, ``PJRT_NPROC`` is set), and
all when ``JAXWALK_KEEP_XLA_FLAGS`` is set.
XLA reads ``XLA_FLAGS`` once, when its backend starts: importing jaxwalk after JAX has run a
computation is too late (a warning says so).
"""

from __future__ import annotations

import os
import sys
import warnings

#: the XLA flags jaxwalk sets (each unless ``XLA_FLAGS`` already names it); :data:`FLAG` is the one
#: large four-bar programs need to compile at all
FLAGS = ("--xla_cpu_use_fusion_emitters=false", "--xla_cpu_experimental_ynn_fusion_type=")
#: what ``JAXWALK_SMALL_LOOPS`` adds besides the threshold
SMALL_LOOP_FLAGS = ("--xla_backend_optimization_level=1",)
FLAG = FLAGS[0]
#: XLA:CPU's threads per device (its intra-op pool), read from ``PJRT_NPROC`` when the backend starts
THREADS = "1"


#: the while-loop byte threshold ``JAXWALK_SMALL_LOOPS=1`` sets (1 MiB: a single walker's step loop
#: qualifies; with 64 KiB or 256 KiB only parts of it did, and walks ran 1.3-3x slower)
SMALL_LOOP_BYTES = 1 << 20
_SMALL_LOOPS = "xla_cpu_small_while_loop_byte_threshold"


def small_loops(environ=None) -> int:
    """The small-loop byte threshold ``JAXWALK_SMALL_LOOPS`` asks for: 0 (off, the default) when unset
    or ``0``; :data:`SMALL_LOOP_BYTES` for ``1``; another integer: that threshold.

    Raises:
        ValueError: the variable is set to something other than a non-negative integer.
    """
    environ = os.environ if environ is None else environ
    raw = environ.get("JAXWALK_SMALL_LOOPS", "").strip()
    if raw in ("", "0"):
        return 0
    if not raw.isdigit():
        raise ValueError(f"JAXWALK_SMALL_LOOPS must be 1 or a byte threshold (an integer), got {raw!r}")
    return SMALL_LOOP_BYTES if raw == "1" else int(raw)


def small_loops_active(environ=None) -> bool:
    """Whether ``XLA_FLAGS`` sets a positive small-loop threshold (what XLA will do; read when jaxwalk
    traces a program, to choose its linear solves: :mod:`jaxwalk._linalg`)."""
    environ = os.environ if environ is None else environ
    key = f"{_SMALL_LOOPS}="
    for part in environ.get("XLA_FLAGS", "").replace(",", " ").split():
        if key in part:
            value = part.split(key, 1)[1]
            return value.isdigit() and int(value) > 0
    return False


def _name(flag: str) -> str:
    return flag.lstrip("-").split("=", 1)[0]


def configure(environ=None) -> bool:
    """Add each of :data:`FLAGS` to ``XLA_FLAGS`` and set ``PJRT_NPROC`` (:data:`THREADS`), each unless
    the user set it; returns whether a flag was added."""
    live = environ is None
    environ = os.environ if live else environ
    if environ.get("JAXWALK_KEEP_XLA_FLAGS"):
        return False
    environ.setdefault("PJRT_NPROC", THREADS)
    flags = environ.get("XLA_FLAGS", "")
    added = [f for f in FLAGS if _name(f) not in flags]
    threshold = small_loops(environ)
    if threshold:
        added += [f for f in SMALL_LOOP_FLAGS if _name(f) not in flags]
        if "xla_backend_extra_options" not in flags:
            added.append(f"--xla_backend_extra_options={_SMALL_LOOPS}={threshold}")
    if not added:
        return False
    environ["XLA_FLAGS"] = " ".join([flags, *added]).strip()
    if live and _backend_running():
        warnings.warn(
            "jaxwalk was imported after JAX started its backend, so XLA ignores "
            f"XLA_FLAGS={' '.join(added)}; the four-bar walker's large programs may then crash XLA:CPU "
            "(see jaxwalk/_xla.py). Import jaxwalk before running any JAX computation.",
            RuntimeWarning,
            stacklevel=3,
        )
    return True


def _backend_running() -> bool:
    bridge = sys.modules.get("jax._src.xla_bridge")
    return bool(getattr(bridge, "_backends", None))


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity; ``os.cpu_count()`` where that is unknown)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1
