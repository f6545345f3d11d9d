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
