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
import numpy as np


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class FixedPoint:
    """Result of :func:`find_fixed_point`.

    Attributes:
        x: the fixed point (n,) (differentiable in ``params``, IFT).
        residual: ``max |P(z) - z|`` at Newton's last evaluated iterate ``z``, of which ``x`` is the
            Newton update (differentiable).
        converged: ``residual <= tol``.
        jacobian: ``dP/dx`` at z (n, n) (not differentiated: see :func:`find_fixed_point`).
        multipliers: eigenvalues of ``jacobian`` sorted by decreasing magnitude (complex, (n,)).
        aux: the map's auxiliary output at z (``has_aux=True``; differentiable), else None.

    With ``differentiable_multipliers``, ``z`` is ``x`` itself (the map is evaluated again there).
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


def _inexact(leaf) -> bool:
    return jnp.issubdtype(jnp.result_type(leaf), jnp.inexact)


def _linearized_map(full_map, x, pp):
    """``(P(x), aux)`` and the derivatives of its floating-point leaves along x, from one forward pass.

    Returns ``(jacs, out)``: ``out = full_map(x, pp)``; ``jacs`` lists ``d leaf / dx`` (``leaf.shape + (n,)``)
    for each inexact leaf of ``out`` in ``jax.tree.leaves`` order (the first is ``dP/dx``).
    """

    def both(z):
        out = full_map(z, pp)
        return [leaf for leaf in jax.tree.leaves(out) if _inexact(leaf)], out

    return jax.jacfwd(both, has_aux=True)(x)


def _implicit_root(full_map, solve, params, x0):
    """The fixed point of ``full_map`` (``(x, pp) -> (P(x), aux)``) and the map's output there,
    differentiable in params (IFT).

    ``solve(params, x0) -> (x, (z, jacs, out))``: the root ``x`` (Newton's last update included), the
    last evaluated iterate ``z`` (within the tolerance of ``x``), ``out = full_map(z, params)`` and
    ``jacs`` its derivatives along z (:func:`_linearized_map`). The tangents reuse those derivatives:
    ``dx = -(dP/dx - I)^-1 (dP/dp . dp)`` and ``d out = (d out/dx) dx + d out/dp . dp``, with the
    parameter derivatives from one ``jax.jvp`` of the map at ``z``: the only pass the tangents add, and
    only when something differentiates (a ``jax.custom_jvp``; ``jax.lax.custom_root`` traces the
    linearised residual and the tangent solve on every call, differentiated or not). The
    derivatives ``jacs`` themselves carry none. Reverse mode works where the map's jvp can be
    transposed, as for ``custom_root``.
    """

    @jax.custom_jvp
    def root(pp, z0):
        return solve(pp, z0)

    @root.defjvp
    def root_jvp(primals, tangents):
        pp, z0 = primals
        dpp, _ = tangents
        x, (z, jacs, out) = root(pp, z0)
        d_out = jax.jvp(lambda q: full_map(z, q), (pp,), (dpp,))[1]
        leaves, treedef = jax.tree.flatten(d_out)
        d_p = [leaf for leaf in leaves if _inexact(leaf)]
        n = x.shape[0]
        dx = -jnp.linalg.solve(jacs[0] - jnp.eye(n, dtype=x.dtype), d_p[0])
        d_float = iter([d + j @ dx for d, j in zip(d_p, jacs, strict=True)])
        d_leaves = [next(d_float) if _inexact(leaf) else leaf for leaf in leaves]
        zero = lambda a: jnp.zeros_like(a) if _inexact(a) else np.zeros(np.shape(a), jax.dtypes.float0)  # noqa: E731
        d_extra = (dx, jax.tree.map(zero, jacs), jax.tree.unflatten(treedef, d_leaves))
        return (x, (z, jacs, out)), (dx, d_extra)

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

    Each Newton iteration evaluates ``P``, ``dP/dx`` (and the derivatives of ``aux``) in one
    forward-mode pass. The iteration that finds the residual below ``tol`` is the last evaluated
    one: its map value, ``aux``, residual and Jacobian (the Floquet multipliers) are returned, and it
    still takes its Newton update (a free polish: the returned ``x`` is then accurate to the map's
    rounding, 1e-13 for the walker, not just to ``tol``). So nothing is evaluated at the root itself:
    ``residual``, ``aux`` and ``jacobian`` belong to a point within ``tol`` of ``x``. The multipliers
    are outside the differentiated path: their derivatives are zero unless
    ``differentiable_multipliers`` recomputes ``dP/dx`` (and ``aux``) at the root (its derivatives
    then need second derivatives of the map).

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
        has_aux: static; the map returns ``(x_next, aux)``; ``aux`` of the last evaluated iterate is
            returned, differentiable (e.g. the step period).
        differentiable_multipliers: static; see above.
    Returns:
        :class:`FixedPoint`. Never raises inside traced code: check ``converged``.
    """

    # one trace of the map serves the extras' shapes below and every later call (jit caches it)
    @jax.jit
    def full_map(x, pp):
        out = step_map(x, pp)
        return out if has_aux else (out, None)

    x0 = jnp.asarray(x0)
    n = x0.shape[0]

    def solve(pp, x_init):
        # (``solve`` is never differentiated: _implicit_root differentiates the root instead)
        def linearize(z):
            jacs, out = _linearized_map(full_map, z, pp)
            return jacs[0] - jnp.eye(n, dtype=z.dtype), out[0] - z, (z, jacs, out)

        out = jax.eval_shape(full_map, x_init, pp)  # abstract: jit keeps the trace for the loop's pass
        jacs = [jax.ShapeDtypeStruct(a.shape + (n,), a.dtype) for a in jax.tree.leaves(out) if _inexact(a)]
        fill = lambda a: jnp.full(a.shape, jnp.nan if _inexact(a) else 0, a.dtype)  # noqa: E731
        extras0 = jax.tree.map(fill, (x_init, jacs, out))
        x, extras, _ = newton(linearize, x_init, extras0, iters=iters, tol=tol)
        return x, extras

    x, (z, jacs, (x_next, aux)) = _implicit_root(full_map, solve, params, x0)
    jac = jacs[0]
    if differentiable_multipliers:
        (jac, *_), (x_next, aux) = _linearized_map(full_map, x, params)
        z = x
    res = jnp.max(jnp.abs(x_next - z))
    return FixedPoint(
        x=x,
        residual=res,
        converged=res <= tol,
        jacobian=jac,
        multipliers=floquet_multipliers(jac, n_trivial),
        aux=aux if has_aux else None,
    )
