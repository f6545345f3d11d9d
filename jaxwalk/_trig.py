"""``sincos``: the sine and cosine of an angle, evaluated once however many kernels use them.

XLA:CPU fuses an elementwise producer into every fusion that consumes it whenever that adds no memory
traffic (its input is no larger than its output), so ``jnp.sin(theta)`` used by the leg's coordinates,
their tangents and the Jacobian columns was evaluated in each of those fusions: 19 sine and 19 cosine
operations per leg pass where three angles need one each (``benchmarks/kernels.py``; libm's sin and
cos took 17 % of a pin walk's time under ``perf``). A reduction's input is larger than its output, so
XLA computes a reduction once and lets its consumers read the result: :func:`sincos` passes each value
through a sum over a trailing axis of (value, 0). Under differentiation the tangents reuse the same
sine and cosine (a ``custom_jvp``), so no level of autodiff adds evaluations. For one walker the values
are exactly ``jnp.sin`` / ``jnp.cos`` (x + 0 is x; only a negative zero becomes a positive one).

Under ``vmap`` (a batch of walkers, and the Radau step's two stages, which it evaluates as a ``vmap``)
they come from :func:`polynomial_sincos` instead (``jax.custom_batching.custom_vmap``): XLA:CPU calls
libm's ``sin`` and ``cos`` once per element, which does not vectorise across a batch (10 % of a vmapped
batch of 20 pin walkers' time under ``perf`` at a6a138c), while the polynomial is multiply-adds; the
two agree to 1 ulp. Alternating rounds in one process: 64 vmapped pin walkers over 2 s 0.94x the time
(median ratio; 0.86x and 1.06x in two shorter runs), 40 four-bar 0.96x, single walks unchanged
(0.98-1.07x). Unbatched (the stiff Jacobian, a single walk's samples) libm's are kept.
"""

from __future__ import annotations

import math
from decimal import Decimal, localcontext

import jax
import jax.numpy as jnp
from jax.custom_batching import custom_vmap


def _materialised(y):
    return jnp.sum(jnp.stack([y, jnp.zeros_like(y)], axis=-1), axis=-1)


def _split_half_pi():
    """pi / 2 as P1 + P2 + P3 (Cody-Waite): P1 and P2 with 33 significant bits, so that k P1 and k P2
    are exact for |k| < 2^20, from 60 digits of pi."""
    with localcontext() as ctx:
        ctx.prec = 70
        rest = Decimal("3.14159265358979323846264338327950288419716939937510582097494459") / 2
        parts = []
        for _ in range(2):
            m, e = math.frexp(float(rest))
            part = math.ldexp(math.floor(m * 2.0**33) / 2.0**33, e)
            parts.append(part)
            rest -= Decimal(part)
        return (*parts, float(rest))


_P1, _P2, _P3 = _split_half_pi()
# Taylor coefficients in z = r^2 on |r| <= pi / 4: sin r = r + r z S(z) through r^15, cos r = 1 - z / 2 +
# z^2 C(z) through r^16; the first terms left out are below 6e-17 relative there
_S = tuple((-1.0) ** (k + 1) / math.factorial(2 * k + 3) for k in range(7))
_C = tuple((-1.0) ** k / math.factorial(2 * k + 4) for k in range(7))


def _horner(coeffs, z):
    out = coeffs[-1]
    for c in coeffs[-2::-1]:
        out = c + z * out
    return out


def polynomial_sincos(x):
    """``(sin x, cos x)`` in multiply-adds: x = k pi / 2 + r (Cody-Waite reduction, |r| <= pi / 4), the
    Taylor polynomials of sin r and cos r, and k's quadrant. Within a few ulp of libm for |x| < 1e5
    (every walker angle; measured 2.2e-16 absolute on [-100, 100]); the reduction loses accuracy beyond
    |x| ~ 1.6e6. Non-finite x gives NaN."""
    k = jnp.round(x * (2.0 / math.pi))
    r = ((x - k * _P1) - k * _P2) - k * _P3
    z = r * r
    s = r + r * z * _horner(_S, z)
    c = (1.0 - 0.5 * z) + z * z * _horner(_C, z)
    n = jnp.where(jnp.isfinite(k), k, 0.0).astype(jnp.int32)
    swap = (n & 1) == 1
    sin_v, cos_v = jnp.where(swap, c, s), jnp.where(swap, s, c)
    return jnp.where((n & 2) != 0, -sin_v, sin_v), jnp.where(((n + 1) & 2) != 0, -cos_v, cos_v)


@custom_vmap
def _sin_cos(x):
    return jnp.sin(x), jnp.cos(x)


@_sin_cos.def_vmap
def _sin_cos_vmap(axis_size, in_batched, x):
    if not in_batched[0]:
        return _sin_cos(x), (False, False)
    return polynomial_sincos(x), (True, True)


@jax.custom_jvp
def sincos(x):
    """``(sin x, cos x)``, each computed once in the compiled program (see the module docstring)."""
    s, c = _sin_cos(x)
    return _materialised(s), _materialised(c)


@sincos.defjvp
def _sincos_jvp(primals, tangents):
    (x,), (t,) = primals, tangents
    s, c = sincos(x)
    return (s, c), (c * t, -s * t)
