"""Small dense linear solves for the adaptive step: Gauss-Jordan elimination in array operations.

On XLA:CPU, LAPACK (``jnp.linalg.solve``, ``jnp.linalg.inv``) is a custom call into OpenBLAS per
matrix, so under ``vmap`` a batch of B walkers makes B calls, one matrix after the other (OpenBLAS was
16 % of a vmapped batch of 20 pin walkers' time under ``perf`` at 3162255). Written as array operations
(:func:`gauss_jordan_solve`: unrolled, a few fused operations per column), the elimination is
elementwise across the batch, and XLA fuses and vectorises it. For a single walker it lets XLA compile
the adaptive step loop as one function (a loop holding a LAPACK call never is; :mod:`jaxwalk._xla`).
:func:`solve` takes Gauss-Jordan under ``vmap`` (``jax.custom_batching.custom_vmap``), for one system
too where ``XLA_FLAGS`` sets a small-loop threshold (``JAXWALK_SMALL_LOOPS``) or it has at most
:data:`GJ_SINGLE_N` unknowns (where its few fused operations cost less than LAPACK's calls); LAPACK for
one larger system otherwise (the default). It is for matrices whose derivatives are not wanted (the error
filter): its inputs are ``stop_gradient``-ed (``custom_vmap`` has no derivative rules of its own).
:func:`complex_gauss_jordan_inverse` inverts the Newton matrix's complex form
(:func:`jaxwalk.integrator.newton_inverse`, which chooses between it and LAPACK the same way).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.custom_batching import custom_vmap

from jaxwalk._xla import small_loops_active as _small_loops  # read when a program is traced


def gauss_jordan_solve(a, b):
    """``x`` with ``a x = b``: Gauss-Jordan elimination with partial pivoting, in array operations.

    Args:
        a: (n, n) matrix (n static; meant for n <= ~16).
        b: (n,) or (n, k) right-hand side(s).
    Returns:
        ``x``, shaped as ``b``. A singular ``a`` gives non-finite entries (as LAPACK's solve does), which
        callers treat as a failed solve.
    """
    _check(a, b)
    n = a.shape[-1]
    vec = b.ndim == 1
    m = jnp.concatenate([a, b[:, None] if vec else b], axis=1).astype(jnp.result_type(a, b))
    # an iota, not a numpy constant: a constant in a custom_vmap body that runs inside a vmapped
    # ``lax.cond`` (the adaptive step's new Newton matrix) becomes a batched operand, which it refuses
    rows = jax.lax.iota(jnp.int32, n)
    for k in range(n):
        # m holds a's columns k.. (the earlier ones are unit columns by now, not kept) and b's
        e_k = (rows == k).astype(m.dtype)
        # pivot: the largest |entry| of column k at or below the diagonal (rows above hold pivots)
        col = jnp.where(rows >= k, jnp.abs(m[:, 0]), -1.0)
        e_p = (rows == jnp.argmax(col)).astype(m.dtype)
        r_p = jnp.sum(e_p[:, None] * m, axis=0)
        # swap rows k and p (nothing when p = k), then eliminate column k from every other row
        m = m + (e_k - e_p)[:, None] * (r_p - m[k])[None, :]
        r = r_p[1:] / r_p[0]
        m = m[:, 1:] - (m[:, 0] - e_k)[:, None] * r[None, :]
    return m[:, 0] if vec else m


def complex_gauss_jordan_inverse(ar, ai):
    """The inverse of the complex (n, n) matrix ``ar + i ai`` as ``(real, imaginary)`` parts, by
    :func:`gauss_jordan_solve`'s elimination (partial pivoting on |entry|^2) in real arithmetic.

    For the Newton matrix under ``vmap`` (:func:`jaxwalk.integrator.newton_inverse`): the real 2n x 2n
    matrix it stands for takes 2n pivots over 4n columns, this n pivots over 2n complex columns (XLA's
    cost analysis, vmap 256, n = 6: 8.3e3 flops per matrix against 1.8e4 for the real 12 x 12). Real and
    imaginary parts are separate arrays: elementwise across a batch. Accuracy as
    :func:`gauss_jordan_solve`'s (residual ~1e-15 relative to entries of 1, 8e-10 to entries of 1e6:
    the update of a row by differences rounds at the pivot's size; plenty for a Newton matrix). A
    singular matrix gives non-finite entries.
    """
    n = ar.shape[-1]
    if ar.shape != (n, n) or ai.shape != (n, n):
        raise ValueError(f"complex inverse: need two (n, n) parts, got {ar.shape} and {ai.shape}")
    rows = jax.lax.iota(jnp.int32, n)
    eye = (rows[:, None] == rows[None, :]).astype(ar.dtype)
    mr = jnp.concatenate([ar, eye], axis=1)
    mi = jnp.concatenate([ai, jnp.zeros_like(eye)], axis=1)
    for k in range(n):
        e_k = (rows == k).astype(mr.dtype)
        col = jnp.where(rows >= k, mr[:, 0] ** 2 + mi[:, 0] ** 2, -1.0)
        e_p = (rows == jnp.argmax(col)).astype(mr.dtype)
        pr, pi = jnp.sum(e_p[:, None] * mr, axis=0), jnp.sum(e_p[:, None] * mi, axis=0)
        mr = mr + (e_k - e_p)[:, None] * (pr - mr[k])[None, :]
        mi = mi + (e_k - e_p)[:, None] * (pi - mi[k])[None, :]
        # the pivot row divided by its pivot c + i d: (a + i b) / (c + i d) = (a + i b)(c - i d) / |.|^2
        c, d = pr[0], pi[0]
        mag = c * c + d * d
        rr = (pr[1:] * c + pi[1:] * d) / mag
        ri = (pi[1:] * c - pr[1:] * d) / mag
        # every other row minus its column-k entry times that row; row k becomes the divided row
        fr, fi = (mr[:, 0] - e_k)[:, None], mi[:, 0][:, None]
        mr = mr[:, 1:] - (fr * rr[None, :] - fi * ri[None, :])
        mi = mi[:, 1:] - (fr * ri[None, :] + fi * rr[None, :])
    return mr, mi


#: one system of at most this size is solved by Gauss-Jordan too (the error filter's 6 x 6: 1.1 us against
#: 2.7 us for LAPACK's solve in a ``fori_loop``; a 12 x 12 inverse 7.6-9.0 us against 6.5-7.8)
GJ_SINGLE_N = 8


@custom_vmap
def _solve(a, b):
    if _small_loops() or a.shape[-1] <= GJ_SINGLE_N:
        return gauss_jordan_solve(a, b)
    return jnp.linalg.solve(a, b)


def broadcast_unbatched(axis_size: int, in_batched, *xs) -> tuple:
    """A ``custom_vmap`` rule's arguments with the unbatched ones broadcast to the batch axis."""
    return tuple(
        x if b else jnp.broadcast_to(x, (axis_size, *jnp.shape(x)))
        for x, b in zip(xs, in_batched, strict=True)
    )


@_solve.def_vmap
def _solve_vmap(axis_size, in_batched, a, b):
    if not any(in_batched):
        return _solve(a, b), False
    return jax.vmap(gauss_jordan_solve)(*broadcast_unbatched(axis_size, in_batched, a, b)), True


def solve(a, b):
    """``x`` with ``a x = b`` (a (n, n), b (n,) or (n, k)), not differentiated: :func:`gauss_jordan_solve`
    under ``vmap``, for one system of at most :data:`GJ_SINGLE_N` unknowns, and for any one system with
    small loops on (``JAXWALK_SMALL_LOOPS``, :mod:`jaxwalk._xla`); LAPACK for one larger system
    otherwise."""
    _check(a, b)
    return _solve(jax.lax.stop_gradient(a), jax.lax.stop_gradient(b))


def _check(a, b):
    n = a.shape[-1]
    if a.shape != (n, n) or b.shape[:1] != (n,) or b.ndim > 2:
        raise ValueError(f"solve: need a (n, n) and b (n,) or (n, k), got {a.shape} and {b.shape}")
