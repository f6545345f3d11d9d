"""Periodic gaits as fixed points of a step (Poincare) map, with Floquet multipliers.

Generic over the map: any pure function ``step_map(x, params) -> x_next`` on a flat state vector.
Newton's method uses the autodiff Jacobian ``dP/dx`` (``jax.jacfwd``); the fixed point is
differentiable with respect to ``params`` by the implicit function theorem (``jax.lax.custom_root``):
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
    ``tol``). Those are outside the differentiated path (``custom_root``'s
    auxiliary output): their derivatives are zero unless ``differentiable_multipliers`` recomputes
    ``dP/dx`` at the root (its derivatives then need second derivatives of the map).

    Args:
        step_map: pure function ``(x, params) -> x_next`` (jittable), or ``-> (x_next, aux)`` with
            ``has_aux=True``.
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

    def full(x):
        out = step_map(x, params)
        return out if has_aux else (out, None)

    def residual(x):
        return full(x)[0] - x

    def solve(f, x_init):
        # Newton with an early exit (a while_loop: ``solve`` is never differentiated, custom_root
        # differentiates the root instead)
        n = x_init.shape[0]

        def cond(carry):
            i, _, _, stop = carry
            return (i < iters) & ~stop

        def body(carry):
            i, x, _, _ = carry
            jac, r = _jacfwd_and_value(f, x)
            rnorm = jnp.max(jnp.abs(r))
            dx = jnp.linalg.solve(jac, r)
            finite = jnp.all(jnp.isfinite(dx))
            stop = ~(rnorm > tol) | ~finite  # converged, or a NaN residual/update
            # the update is taken on the converged iteration too (it is already paid for): the
            # returned fixed point is then accurate to the map's rounding, not just to ``tol``
            return i + 1, jnp.where(finite, x - dx, x), jac, stop

        init = (0, x_init, jnp.full((n, n), jnp.nan, x_init.dtype), jnp.asarray(False))
        _, x, jac, _ = jax.lax.while_loop(cond, body, init)
        return x, jac + jnp.eye(n, dtype=x.dtype)  # d(P - x)/dx + I = dP/dx

    def tangent_solve(g, y):
        # g is linear: its matrix is built at zero so that a batch of tangents (jacfwd) shares it
        return jnp.linalg.solve(jax.jacfwd(g)(jnp.zeros(y.shape, y.dtype)), y)

    x, jac = jax.lax.custom_root(residual, jnp.asarray(x0), solve, tangent_solve, has_aux=True)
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
