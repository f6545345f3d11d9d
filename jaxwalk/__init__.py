"""jaxwalk: a differentiable JAX simulator of passive dynamic biped walkers with pin or four-bar knees."""

import os as _os

import jax

# float64 is required for all physics (house rule); set JAXWALK_NO_X64=1 to leave JAX's default alone.
if not _os.environ.get("JAXWALK_NO_X64"):
    jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"
