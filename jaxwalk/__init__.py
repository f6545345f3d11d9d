"""jaxwalk: a differentiable JAX simulator of passive dynamic biped walkers with pin or four-bar knees."""

import os as _os

from jaxwalk import _xla

# before JAX starts its backend: XLA:CPU's fusion emitters made the four-bar programs crash its JIT
# linker (SIGSEGV, a stack overflow; see jaxwalk/_xla.py). JAXWALK_KEEP_XLA_FLAGS=1 skips it.
_xla.configure()

import jax  # noqa: E402

# float64 is required for all physics (house rule); set JAXWALK_NO_X64=1 to leave JAX's default alone.
if not _os.environ.get("JAXWALK_NO_X64"):
    jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"
