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
        x: the fixed point (n,).
        residual: ``max |P(x) - x|`` at the returned x.
        converged: ``residual <= tol``.
        jacobian: ``dP/dx`` at x (n, n).
        multipliers: eigenvalues of ``jacobian`` sorted by decreasing magnitude (complex, (n,)).
    """

    x: jax.Array
    residual: jax.Array
    converged: jax.Array
    jacobian: jax.Array
    multipliers: jax.Array

    @property
    def spectral_radius(self):
        """Largest multiplier magnitude (< 1: the periodic gait is asymptotically stable)."""
        return jnp.max(jnp.abs(self.multipliers))


def floquet_multipliers(jacobian, n_trivial: int = 0):
    """Eigenvalues of a step-map Jacobian, sorted by decreasing magnitude, the ``n_trivial`` smallest
    (the zero multipliers of section or constraint directions) dropped."""
    ev = jnp.linalg.eigvals(jacobian)
    ev = ev[jnp.argsort(-jnp.abs(ev))]
    return ev[: ev.shape[0] - n_trivial] if n_trivial else ev


def _value_and_jacfwd(f, x):
    """(df/dx, f(x)) from one forward-mode pass (the value rides along as jacfwd's aux output)."""

    def both(z):
        y = f(z)
        return y, y

    return jax.jacfwd(both, has_aux=True)(x)


def find_fixed_point(
    step_map, x0, params, *, iters: int = 30, tol: float = 1e-12, n_trivial: int = 0, jacobian: bool = True
):
    """Newton's method for ``P(x, params) = x``, differentiable in ``params`` (IFT).

    Args:
        step_map: pure function ``(x, params) -> x_next`` (jittable).
        x0: initial guess (n,).
        params: any pytree the map depends on (differentiated through the implicit function theorem).
        iters: Newton budget (the loop stops early once the residual is below ``tol``).
        tol: residual ``max |P(x) - x|`` below which Newton stops and the result counts as converged.
        n_trivial: number of trivial (zero) multipliers to drop.
        jacobian: static; compute ``dP/dx`` and the multipliers at the fixed point. Off, they are NaN
            and differentiating the result costs first derivatives of the map only (the multipliers'
            derivatives need second ones).
    Returns:
        :class:`FixedPoint`. Never raises inside traced code: check ``converged``.
    """

    def residual(x):
        return step_map(x, params) - x

    def solve(f, x_init):
        # Newton with an early exit (a while_loop: ``solve`` is never differentiated, custom_root
        # differentiates the root instead); the Jacobian is only built while the residual is too big
        def cond(carry):
            i, _, rnorm = carry
            return (i < iters) & (rnorm > tol)

        def finite_norm(r):  # a non-finite residual stops the loop (the result is flagged unconverged)
            n = jnp.max(jnp.abs(r))
            return jnp.where(jnp.isfinite(n), n, 0.0)

        def body(carry):
            i, x, _ = carry
            jac, r = _value_and_jacfwd(f, x)
            dx = jnp.linalg.solve(jac, r)
            x_new = jnp.where(jnp.all(jnp.isfinite(dx)), x - dx, x)
            return i + 1, x_new, finite_norm(f(x_new))

        _, x, _ = jax.lax.while_loop(cond, body, (0, x_init, finite_norm(f(x_init))))
        return x

    def tangent_solve(g, y):
        return jnp.linalg.solve(jax.jacfwd(g)(y), y)

    x = jax.lax.custom_root(residual, jnp.asarray(x0), solve, tangent_solve)
    if jacobian:
        jac, x_next = _value_and_jacfwd(lambda z: step_map(z, params), x)
        lam = floquet_multipliers(jac, n_trivial)
    else:
        x_next = step_map(x, params)
        jac = jnp.full((x.shape[0],) * 2, jnp.nan)
        lam = jnp.full(x.shape[0] - n_trivial, jnp.nan, dtype=jnp.complex128)
    res = jnp.max(jnp.abs(x_next - x))
    return FixedPoint(x=x, residual=res, converged=res <= tol, jacobian=jac, multipliers=lam)
