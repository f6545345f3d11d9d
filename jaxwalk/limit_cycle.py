"""Periodic gaits as fixed points of a step (Poincare) map, with Floquet multipliers.

Generic over the map: any pure function ``step_map(x, params) -> x_next`` on a flat state vector.
Newton's method uses the autodiff Jacobian ``dP/dx`` (``jax.jacfwd``); the fixed point is
differentiable with respect to ``params`` by the implicit function theorem (a ``jax.custom_jvp``):
``dx*/dtheta = (I - dP/dx)^-1 dP/dtheta``, so no Newton iteration is differentiated.

The Floquet (characteristic) multipliers of the periodic gait are the eigenvalues of ``dP/dx`` at the
fixed point. A map written on a Poincare section in reduced coordinates (translation removed, section
constraint eliminated) has no trivial multipliers; a map on a redundant state has zero multipliers for
each constraint, which :func:`floquet_multipliers` drops on request.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class FixedPoint:
    """Result of :func:`find_fixed_point`.

    Attributes:
        x: the fixed point (n,) (differentiable in ``params``, IFT).
        residual: ``max |P(x) - x|`` at the returned x (differentiable).
        converged: ``residual <= tol``.
        jacobian: ``dP/dx`` at x (n, n) (not differentiated: see :func:`find_fixed_point`).
        multipliers: eigenvalues of ``jacobian`` sorted by decreasing magnitude (complex, (n,)).
        aux: the map's auxiliary output at x (``has_aux=True``; differentiable), else None.
    """

    x: jax.Array
    residual: jax.Array
    converged: jax.Array
    jacobian: jax.Array
    multipliers: jax.Array
    aux: object = None

    @property
    def spectral_radius(self):
        """Largest multiplier magnitude (< 1: the periodic gait is asymptotically stable)."""
        return jnp.max(jnp.abs(self.multipliers), axis=-1)


def floquet_multipliers(jacobian, n_trivial: int = 0):
    """Eigenvalues of a step-map Jacobian, sorted by decreasing magnitude, the ``n_trivial`` smallest
    (the zero multipliers of section or constraint directions) dropped."""
    ev = jnp.linalg.eigvals(jacobian)
    ev = ev[jnp.argsort(-jnp.abs(ev))]
    return ev[: ev.shape[0] - n_trivial] if n_trivial else ev


def _jacfwd_and_value(f, x, has_aux: bool = False):
    """(df/dx, f(x)) from one forward-mode pass (the value rides along as jacfwd's aux output).

    With ``has_aux``, ``f`` returns ``(y, aux)``: the Jacobian is dy/dx and the value is ``(y, aux)``.
    """

    def both(z):
        out = f(z)
        return (out[0] if has_aux else out), out

    return jax.jacfwd(both, has_aux=True)(x)


def newton(linearize, x0, extras0, *, iters: int, tol: float):
    """Newton's method for ``r(x) = 0`` with an early exit (a ``while_loop``: not differentiable).

    Args:
        linearize: ``x -> (dr/dx (n, n), r (n,), extras)``, one evaluation per iteration; ``extras``
            is anything else that evaluation computes (e.g. the Jacobian or tangents at the root).
        x0: initial guess (n,); extras0: a pytree like ``extras`` (returned if no iteration runs).
        iters: budget; tol: the loop stops once ``max |r| <= tol`` (or on a non-finite update).
    Returns:
        ``(x, extras, max |r|)``: ``extras`` and the residual norm of the last evaluated iterate; the
        update is taken on the converged iteration too (it is already paid for), so ``x`` is accurate
        to the map's rounding, not just to ``tol``.
    """

    def cond(carry):
        i, _, _, _, stop = carry
        return (i < iters) & ~stop

    def body(carry):
        i, x, _, _, _ = carry
        jac, r, extras = linearize(x)
        rnorm = jnp.max(jnp.abs(r))
        dx = jnp.linalg.solve(jac, r)
        finite = jnp.all(jnp.isfinite(dx))
        stop = ~(rnorm > tol) | ~finite  # converged, or a NaN residual/update
        return i + 1, jnp.where(finite, x - dx, x), extras, rnorm, stop

    init = (0, x0, extras0, jnp.asarray(jnp.nan, x0.dtype), jnp.asarray(False))
    _, x, extras, rnorm, _ = jax.lax.while_loop(cond, body, init)
    return x, extras, rnorm


def _implicit_root(residual, solve, params, x0):
    """``(x, aux) = solve(params, x0)``, a root of ``residual(x, params)``, differentiable in params (IFT).

    ``dx = -(dr/dx)^-1 (dr/dparams . dparams)`` at the root, with ``dr/dx`` from ``jax.jacfwd``; ``aux`` and
    the guess carry no derivative. A ``jax.custom_jvp``: its rule is traced only when something
    differentiates. (``jax.lax.custom_root`` traces the linearised residual and the tangent solve on
    every call, differentiated or not: for the walker's step map that is a forward-mode trace of the
    whole map, 24 of the 51 s that tracing the pin walker's periodic-gait program took, one core.)
    Reverse mode works where the map's jvp can be transposed, as for ``custom_root``.
    """

    @jax.custom_jvp
    def root(pp, z0):
        return solve(pp, z0)

    @root.defjvp
    def root_jvp(primals, tangents):
        pp, z0 = primals
        dpp, _ = tangents
        x, aux = root(pp, z0)
        rhs = jax.jvp(lambda q: residual(x, q), (pp,), (dpp,))[1]
        a = jax.jacfwd(lambda z: residual(z, pp))(x)
        dx = -jnp.linalg.solve(a, rhs)
        return (x, aux), (dx, jax.tree.map(jnp.zeros_like, aux))

    return root(params, x0)


def find_fixed_point(
    step_map,
    x0,
    params,
    *,
    iters: int = 30,
    tol: float = 1e-12,
    n_trivial: int = 0,
    has_aux: bool = False,
    differentiable_multipliers: bool = False,
):
    """Newton's method for ``P(x, params) = x``, differentiable in ``params`` (IFT).

    Each Newton iteration evaluates ``P`` and ``dP/dx`` in one forward-mode pass; the iteration that
    finds the residual below ``tol`` has the Jacobian at the fixed point, which gives the Floquet
    multipliers at no extra cost, and still takes its Newton update (a free polish: the returned
    point's residual is then near the map's rounding level, 1e-13 for the walker, not just below
    ``tol``). Those are outside the differentiated path (the root's auxiliary
    output): their derivatives are zero unless ``differentiable_multipliers`` recomputes
    ``dP/dx`` at the root (its derivatives then need second derivatives of the map).

    Args:
        step_map: pure function ``(x, params) -> x_next`` (jittable), or ``-> (x_next, aux)`` with
            ``has_aux=True``. Everything the fixed point is differentiated in must reach it through
            ``params``: a differentiated value the map closes over raises JAX's
            ``UnexpectedTracerError`` (the derivative is a ``jax.custom_jvp`` in ``params``).
        x0: initial guess (n,).
        params: any pytree the map depends on (differentiated through the implicit function theorem).
        iters: Newton budget (the loop stops once the residual is below ``tol``).
        tol: residual ``max |P(x) - x|`` below which Newton stops and the result counts as converged.
        n_trivial: number of trivial (zero) multipliers to drop.
        has_aux: static; the map returns ``(x_next, aux)``; ``aux`` at the root is returned,
            differentiable (e.g. the step period).
        differentiable_multipliers: static; see above.
    Returns:
        :class:`FixedPoint`. Never raises inside traced code: check ``converged``.
    """

    def full_map(x, pp):
        out = step_map(x, pp)
        return out if has_aux else (out, None)

    def full(x):
        return full_map(x, params)

    def solve(f, x_init):
        # (``solve`` is never differentiated: _implicit_root differentiates the root instead)
        n = x_init.shape[0]

        def linearize(x):
            jac, r = _jacfwd_and_value(f, x)
            return jac, r, jac

        x, jac, _ = newton(linearize, x_init, jnp.full((n, n), jnp.nan, x_init.dtype), iters=iters, tol=tol)
        return x, jac + jnp.eye(n, dtype=x.dtype)  # d(P - x)/dx + I = dP/dx

    def residual(z, pp):
        return full_map(z, pp)[0] - z

    x, jac = _implicit_root(
        residual, lambda pp, z0: solve(lambda z: residual(z, pp), z0), params, jnp.asarray(x0)
    )
    if differentiable_multipliers:
        jac, (x_next, aux) = _jacfwd_and_value(full, x, has_aux=True)
    else:
        x_next, aux = full(x)
    res = jnp.max(jnp.abs(x_next - x))
    return FixedPoint(
        x=x,
        residual=res,
        converged=res <= tol,
        jacobian=jac,
        multipliers=floquet_multipliers(jac, n_trivial),
        aux=aux if has_aux else None,
    )
