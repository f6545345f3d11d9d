"""Two-stage Radau IIA (order 3, L-stable) for second-order systems qdd = a(q, qd).

Written in the two stage accelerations A = (A_1, A_2) (2n Newton unknowns, not 4n): with the Radau
matrix R and nodes c,

    V_i = v0 + h sum_j R_ij A_j,   Q_i = q0 + c_i h v0 + h^2 sum_j (R R)_ij A_j,   A_i = a(Q_i, V_i).

The method is stiffly accurate, so the step ends at the last stage: (q1, v1) = (Q_2, V_2).

Newton: at most a fixed budget of simplified-Newton iterations with the Jacobian of ``a`` at the step's
start (``jax.jacfwd``), the Newton matrix ``I - h^2 (R R) (x) K_q - h R (x) K_v`` LU-factored or
inverted once (:func:`newton_lu`) and optionally reused over several steps. The size of the last Newton
update, or Hairer and Wanner's estimate of the error left after it (``estimate``), is returned as the
convergence measure (no extra residual evaluation), and callers flag it.

Gradients: the stage solve is wrapped in ``jax.lax.custom_root``, so derivatives with respect to
anything the vector field closes over (parameters, the state) come from the implicit function theorem
at the converged stages, not from unrolling Newton. Rejected alternatives: unrolled Newton (gradients
depend on the iteration count and cost memory per iteration); diffrax's Kvaerno5 + PID (8x the cost of
fixed-step jaxwalk at rtol 1e-6 on a two-step walk, measured in benchmarks/README.md).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_batching import custom_vmap
from jax.scipy.linalg import lu_factor, lu_solve

from jaxwalk import _linalg
from jaxwalk._xla import small_loops_active  # read when a program is traced

RADAU_R = np.array([[5.0 / 12.0, -1.0 / 12.0], [3.0 / 4.0, 1.0 / 4.0]])
RADAU_C = np.array([1.0 / 3.0, 1.0])
RADAU_B = np.array([3.0 / 4.0, 1.0 / 4.0])
RADAU_RR = RADAU_R @ RADAU_R
ORDER = 3
#: R's eigenvalues are lam and conj(lam) (1/3 +- i sqrt(2)/6); R = lam P + conj(lam) conj(P), with P the
#: projector onto lam's eigenvector (Hairer and Wanner's transformation of the Newton matrix)
RADAU_LAM = complex(max(np.linalg.eigvals(RADAU_R), key=lambda z: z.imag))
RADAU_P = (RADAU_R - np.conj(RADAU_LAM) * np.eye(2)) / (RADAU_LAM - np.conj(RADAU_LAM))
#: Newton stops early once its relative update is below this (the error after it is smaller still)
STOP_TOL = 1e-10
#: with ``estimate``, Newton gives up once its contraction predicts an error above this many times the
#: stop tolerance at the end of its budget (a failed step is retried shorter anyway)
GIVE_UP_FACTOR = 100.0


def exact_jacobian(acc_fn):
    """``jac_fn`` for :func:`newton_lu`: (da/dq, da/dv) of ``acc_fn`` by ``jax.jacfwd``."""

    def jac_fn(q, v):
        n = q.shape[0]
        k = jax.jacfwd(lambda y: acc_fn(y[:n], y[n:]))(jnp.concatenate([q, v]))
        return k[:, :n], k[:, n:]

    return jac_fn


def newton_lu(jac_fn, q, v, h, inverse: bool = False):
    """The simplified Newton matrix at (q, v) for step h (shape (2n, 2n)), factored for :func:`radau_step`.

    Args:
        jac_fn: ``(q, v) -> (K_q, K_v)``, the (possibly approximate) Jacobians of the acceleration.
            An approximation only slows Newton's convergence, never changes the converged step.
        inverse: static; False: LAPACK's LU factors (``jax.scipy.linalg.lu_factor``); True: the
            inverse (:func:`newton_inverse`), so that a Newton iteration is one fused matrix-vector
            product. The adaptive walks use it (with the error filter's solve the same way: vmapped
            64 pin walkers over 2 s took 0.79x the time of LU factors and LAPACK solves, 40 four-bar
            walkers 0.86x); the fixed-step and step-map paths (periodic gaits, gradients) keep the
            LU factors.
    """
    kq, kv = jac_fn(q, v)
    if inverse:
        return newton_inverse(kq, kv, h)
    return lu_factor(newton_matrix(kq, kv, h))


def newton_matrix(kq, kv, h):
    """The simplified Newton matrix ``I - h^2 (R R) (x) K_q - h R (x) K_v``, shape (2n, 2n)."""
    n = kq.shape[0]
    return jnp.eye(2 * n, dtype=kq.dtype) - h**2 * jnp.kron(RADAU_RR, kq) - h * jnp.kron(RADAU_R, kv)


def newton_inverse(kq, kv, h):
    """The inverse of :func:`newton_matrix`, not differentiated (its inputs are ``stop_gradient``-ed).

    One walker: with ``R = lam P + conj(lam) conj(P)`` (``RADAU_LAM``, ``RADAU_P``) the matrix is
    ``P (x) B + conj(P) (x) conj(B)`` with ``B = I - (h lam)^2 K_q - h lam K_v``, so its inverse is
    ``2 Re(P (x) B^-1)``: one complex n x n LAPACK inverse instead of a real 2n x 2n one (5.2 against
    7.5 us for the walker's 12 x 12, in a ``fori_loop``; equal to 4e-16). Under ``vmap``, and for one
    walker with small loops on (``JAXWALK_SMALL_LOOPS``, no LAPACK call), the same complex inverse by
    Gauss-Jordan elimination in real arithmetic (:func:`jaxwalk._linalg.complex_gauss_jordan_inverse`:
    vmap 256 in a ``fori_loop``: 0.98 against 2.42 us and 9.4e3 against 2.0e4 flops per walker for
    Gauss-Jordan of the real 12 x 12; 256 walkers over 1 s 0.94x (pin) / 0.93x (four-bar) the time).
    """
    return _newton_inverse(*(jax.lax.stop_gradient(x) for x in (kq, kv, jnp.asarray(h, kq.dtype))))


def _from_complex_inverse(xr, xi):
    """``2 Re(P (x) X)`` for ``X = xr + i xi``: the real 2n x 2n inverse from the complex n x n one. P's
    entries as Python scalars: no array constants in a custom_vmap body (under ``vmap`` a ``lax.cond``
    around the call, the adaptive step's, batches them, which custom_vmap refuses)."""
    p = [[complex(x) for x in row] for row in RADAU_P]
    return jnp.block([[2.0 * (p[i][j].real * xr - p[i][j].imag * xi) for j in range(2)] for i in range(2)])


def _complex_block(kq, kv, h):
    """``B = I - (h lam)^2 K_q - h lam K_v`` (complex n x n), whose inverse :func:`newton_inverse` takes."""
    hl = h * RADAU_LAM
    return jnp.eye(kq.shape[0], dtype=kq.dtype) - hl**2 * kq - hl * kv


def _gauss_jordan_newton_inverse(kq, kv, h):
    """:func:`newton_inverse` by :func:`jaxwalk._linalg.complex_gauss_jordan_inverse` (no LAPACK call)."""
    b = _complex_block(kq, kv, h)
    return _from_complex_inverse(*_linalg.complex_gauss_jordan_inverse(jnp.real(b), jnp.imag(b)))


@custom_vmap
def _newton_inverse(kq, kv, h):
    if small_loops_active():
        return _gauss_jordan_newton_inverse(kq, kv, h)
    x = jnp.linalg.inv(_complex_block(kq, kv, h))
    return _from_complex_inverse(jnp.real(x), jnp.imag(x))


@_newton_inverse.def_vmap
def _newton_inverse_vmap(axis_size, in_batched, kq, kv, h):
    if not any(in_batched):
        return _newton_inverse(kq, kv, h), False
    return jax.vmap(_gauss_jordan_newton_inverse)(
        *_linalg.broadcast_unbatched(axis_size, in_batched, kq, kv, h)
    ), True


def stage_states(q0, v0, h, a):
    """Stage positions and velocities (2, n) from stage accelerations a (2, n)."""
    qs = q0 + (RADAU_C * h)[:, None] * v0 + h**2 * (RADAU_RR @ a)
    vs = v0 + h * (RADAU_R @ a)
    return qs, vs


def _tangent_solve(g, y):
    # g is the residual linearised at the converged stages (only used under differentiation). Its
    # matrix is built at zero, not at y: under jax.jacfwd (vmap over tangents) y is batched, and a
    # matrix built at y would be rebuilt once per tangent although it does not depend on it.
    mat = jax.jacfwd(lambda x: g(x.reshape(y.shape)).ravel())(jnp.zeros(y.size, y.dtype))
    return jnp.linalg.solve(mat, y.ravel()).reshape(y.shape)


def radau_step(
    acc_fn,
    q0,
    v0,
    h,
    a_guess,
    lu,
    iters: int,
    stop_tol=STOP_TOL,
    estimate: bool = False,
    count: bool = False,
    has_aux: bool = False,
):
    """One Radau IIA step.

    Args:
        acc_fn: ``a(q, v) -> qdd`` (pure, jittable); with ``has_aux``, ``(q, v) -> (qdd, aux)``.
        q0, v0: state at the step's start, shape (n,).
        h: step size [s].
        a_guess: initial guess for the stage accelerations, shape (2, n).
        lu: :func:`newton_lu`'s factors or inverse (for this h), or a ``jac_fn`` (see :func:`newton_lu`) to
            rebuild and factor the Newton matrix at every iterate (at the last stage's state): more
            robust through contact switching, at the cost of one Jacobian per iteration.
        iters: Newton iterations at most (static).
        stop_tol: Newton stops once its error measure is at or below this.
        estimate: static. False: the error measure is the relative size of the last update
            ``max |da| / (1 + max |a|)``. True: Hairer and Wanner's estimate of the error left after
            it, ``theta / (1 - theta)`` times that size, with the contraction ``theta`` the ratio of the
            last two updates (the first update counts as it is; where updates do not contract, the
            last update); and Newton gives up as soon as ``theta`` predicts more than
            ``GIVE_UP_FACTOR * stop_tol`` at the end of the budget. The adaptive steps use it with
            the convergence tolerance (``WalkerConfig.newton_tol``): they stop once converged rather
            than at 1e-10, and a step that will fail fails early (10 s walks: Newton iterations 19669
            -> 8791 pin, 19787 -> 8326 four-bar, with the extrapolated guess of the adaptive step).
        count: static; also return the iterations Newton took (``iters`` where it gave up; a float).
        has_aux: static; also return ``aux`` at both stages (leading axis 2) from Newton's last
            evaluation of the field, at the iterate before its last update (within Newton's error of
            the converged stages; not differentiated: zero tangents).
    Returns:
        (q1, v1, stage accelerations (2, n), stage positions (2, n), stage velocities (2, n),
        newton_err: the error measure above[, iterations with ``count``][, aux with ``has_aux``]).
    """
    n = q0.shape[0]

    def field(a):
        qs, vs = stage_states(q0, v0, h, a)
        out = jax.vmap(acc_fn)(qs, vs)
        return out if has_aux else (out, None)

    def residual(a):
        return a - field(a)[0]

    def solve(f, a_init):
        # at most ``iters`` iterations; stops early once the update is below STOP_TOL (a while_loop:
        # under vmap it runs until every member has stopped, so a batch costs its slowest member)
        def update(a):
            # the field's aux from the same evaluation (``has_aux``; f is ``residual`` at primal values)
            qdd, aux = field(a)
            r = (a - qdd).reshape(2 * n)
            if callable(lu):
                qs, vs = stage_states(q0, v0, h, a)
                fac = newton_lu(lu, qs[-1], vs[-1], h)
            else:
                fac = lu
            if isinstance(fac, tuple):  # LU factors and pivots
                return lu_solve(fac, r).reshape(2, n), aux
            return jnp.sum(fac * r[None, :], axis=1).reshape(2, n), aux  # the inverse (a fused product)

        def rel(da, a):
            return jnp.max(jnp.abs(da)) / (1.0 + jnp.max(jnp.abs(a)))

        def cond(carry):
            i, _, err, _, _ = carry
            return (i < iters) & (err > stop_tol)

        def body(carry):
            i, a, _, last, _ = carry
            da, aux = update(a)
            a = a - da
            r = rel(da, a)
            if not estimate:
                return i + 1, a, r, r, aux
            theta = r / last  # last = inf at the first iteration: theta = 0, err = r
            contracting = theta < 1.0
            err = jnp.where(contracting & (i > 0), theta / (1.0 - theta) * r, r)
            left = iters - i - 1
            final = r * theta**left / jnp.maximum(1.0 - theta, 1e-3)
            hopeless = (i > 0) & (err > stop_tol) & (~contracting | (final > GIVE_UP_FACTOR * stop_tol))
            return jnp.where(hopeless, iters, i + 1), a, err, r, aux

        inf = jnp.asarray(jnp.inf, a_init.dtype)
        aux0 = None
        if has_aux:  # zeros shaped as the aux of both stages (never returned: Newton iterates at least once)
            one = jax.eval_shape(acc_fn, q0, v0)[1]
            aux0 = jax.tree.map(lambda x: jnp.zeros((2, *x.shape), x.dtype), one)
        i, a, err, _, aux = jax.lax.while_loop(cond, body, (0, a_init, inf, inf, aux0))
        # custom_root's aux: floats (its JVP gives them tangents), the field's aux among them
        return a, (err, i.astype(err.dtype), aux)

    a, (err, i, aux) = jax.lax.custom_root(residual, a_guess, solve, _tangent_solve, has_aux=True)
    qs, vs = stage_states(q0, v0, h, a)
    return (qs[-1], vs[-1], a, qs, vs, err) + ((i,) if count else ()) + ((aux,) if has_aux else ())
