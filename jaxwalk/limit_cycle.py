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


def find_fixed_point(step_map, x0, params, *, iters: int = 30, tol: float = 1e-12, n_trivial: int = 0):
    """Newton's method for ``P(x, params) = x``, differentiable in ``params`` (IFT).

    Args:
        step_map: pure function ``(x, params) -> x_next`` (jittable).
        x0: initial guess (n,).
        params: any pytree the map depends on (differentiated through the implicit function theorem).
        iters: Newton budget (a fixed-count loop that becomes a no-op after convergence).
        tol: residual below which Newton stops updating and the result counts as converged.
        n_trivial: number of trivial (zero) multipliers to drop.
    Returns:
        :class:`FixedPoint`. Never raises inside traced code: check ``converged``.
    """

    def residual(x):
        return step_map(x, params) - x

    def solve(f, x_init):
        def body(x, _):
            r = f(x)
            jac = jax.jacfwd(f)(x)
            dx = jnp.linalg.solve(jac, r)
            done = jnp.max(jnp.abs(r)) <= tol
            bad = ~jnp.all(jnp.isfinite(dx))
            return jnp.where(done | bad, x, x - dx), None

        x, _ = jax.lax.scan(body, x_init, None, length=iters)
        return x

    def tangent_solve(g, y):
        return jnp.linalg.solve(jax.jacfwd(g)(y), y)

    x = jax.lax.custom_root(residual, jnp.asarray(x0), solve, tangent_solve)
    jac = jax.jacfwd(lambda z: step_map(z, params))(x)
    res = jnp.max(jnp.abs(step_map(x, params) - x))
    return FixedPoint(
        x=x,
        residual=res,
        converged=res <= tol,
        jacobian=jac,
        multipliers=floquet_multipliers(jac, n_trivial),
    )
