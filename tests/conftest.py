"""Test setup: float64 everywhere and JAX's persistent compilation cache in ``.jax_cache``.

The package switches float64 on at import too (unless JAXWALK_NO_X64 is set); doing it here as well
makes the tests independent of import order. The cache (gitignored) keeps repeated runs fast;
``JAX_COMPILATION_CACHE_DIR`` overrides its location (.ci/run sets it).
"""

import os
from pathlib import Path

import jax

import jaxwalk  # noqa: F401  (sets XLA_FLAGS before JAX's backend starts: jaxwalk/_xla.py)

REPO_ROOT = Path(__file__).resolve().parent.parent

jax.config.update("jax_enable_x64", True)
jax.config.update(
    "jax_compilation_cache_dir", os.environ.get("JAX_COMPILATION_CACHE_DIR", str(REPO_ROOT / ".jax_cache"))
)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)


#: most pytest-xdist workers ``-n auto`` starts: each worker compiles its own programs (1-3 GB of
#: memory for the largest), and the suite's ~30 files give little to more than a few workers
MAX_WORKERS = 4


def pytest_xdist_auto_num_workers(config):
    """Workers for ``-n auto``: the cores this process may run on, at most :data:`MAX_WORKERS`.

    One core gives 0 (no workers: the tests run in this process, without xdist's start-up).
    """
    from jaxwalk._xla import usable_cores

    cores = usable_cores()
    return 0 if cores < 2 else min(cores, MAX_WORKERS)
