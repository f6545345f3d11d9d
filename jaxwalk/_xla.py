"""XLA:CPU settings that jaxwalk needs, applied through ``XLA_FLAGS`` before JAX starts its backend.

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

Left alone when ``XLA_FLAGS`` already names the flag, or when ``JAXWALK_KEEP_XLA_FLAGS`` is set.
XLA reads ``XLA_FLAGS`` once, when its backend starts: importing jaxwalk after JAX has run a
computation is too late (a warning says so).
"""

from __future__ import annotations

import os
import sys
import warnings

FLAG = "--xla_cpu_use_fusion_emitters=false"


def configure(environ=None) -> bool:
    """Add :data:`FLAG` to ``XLA_FLAGS`` unless the user set it; returns whether it was added."""
    live = environ is None
    environ = os.environ if live else environ
    flags = environ.get("XLA_FLAGS", "")
    if environ.get("JAXWALK_KEEP_XLA_FLAGS") or "xla_cpu_use_fusion_emitters" in flags:
        return False
    environ["XLA_FLAGS"] = f"{flags} {FLAG}".strip()
    if live and _backend_running():
        warnings.warn(
            "jaxwalk was imported after JAX started its backend, so XLA ignores "
            f"XLA_FLAGS={FLAG}; the four-bar walker's large programs may then crash XLA:CPU "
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
