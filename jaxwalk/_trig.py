"""``sincos``: the sine and cosine of an angle, evaluated once however many kernels use them.

XLA:CPU fuses an elementwise producer into every fusion that consumes it whenever that adds no memory
traffic (its input is no larger than its output), so ``jnp.sin(theta)`` used by the leg's coordinates,
their tangents and the Jacobian columns was evaluated in each of those fusions: 19 sine and 19 cosine
operations per leg pass where three angles need one each (``benchmarks/kernels.py``; libm's sin and
cos took 17 % of a pin walk's time under ``perf``). A reduction's input is larger than its output, so
XLA computes a reduction once and lets its consumers read the result: :func:`sincos` passes each value
through a sum over a trailing axis of (value, 0). Under differentiation the tangents reuse the same
sine and cosine (a ``custom_jvp``), so no level of autodiff adds evaluations. The values are exactly
``jnp.sin`` / ``jnp.cos`` (x + 0 is x; only a negative zero becomes a positive one).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _materialised(y):
    return jnp.sum(jnp.stack([y, jnp.zeros_like(y)], axis=-1), axis=-1)


@jax.custom_jvp
def sincos(x):
    """``(sin x, cos x)``, each computed once in the compiled program (see the module docstring)."""
    return _materialised(jnp.sin(x)), _materialised(jnp.cos(x))


@sincos.defjvp
def _sincos_jvp(primals, tangents):
    (x,), (t,) = primals, tangents
    s, c = sincos(x)
    return (s, c), (c * t, -s * t)
