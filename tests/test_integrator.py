"""Radau IIA integrator: convergence order, L-stability, implicit-function gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxwalk.integrator import ORDER, exact_jacobian, newton_lu, radau_step

ORDER_TOL = 0.25  # fitted slope within +-0.25 of the theoretical order 3 (asymptotic regime h <= 0.2)
GRAD_RTOL = 1e-6  # IFT gradient vs central finite differences (step 1e-6, float64)


def _integrate(acc, q0, v0, h, n, iters=8):
    jac = exact_jacobian(acc)

    def body(c, _):
        q, v, a = c
        lu = newton_lu(jac, q, v, h)
        q1, v1, a1, *_ = radau_step(acc, q, v, h, a, lu, iters)
        return (q1, v1, jnp.stack([a1[-1], a1[-1]])), None

    a0 = acc(q0, v0)
    (q, v, _), _ = jax.lax.scan(body, (q0, v0, jnp.stack([a0, a0])), None, length=n)
    return q, v


@pytest.mark.parametrize("which", ["q", "v"])
def test_convergence_order_matches_theory(which):
    """Linear oscillator q'' = -q, q(0) = 1: error at t = 2 falls as h^3."""
    acc = lambda q, v: -q  # noqa: E731
    hs = np.array([0.2, 0.1, 0.05, 0.025])
    errs = []
    for h in hs:
        n = int(round(2.0 / h))
        q, v = jax.jit(_integrate, static_argnums=(0, 4))(acc, jnp.ones(1), jnp.zeros(1), h, n)
        exact = np.cos(2.0) if which == "q" else -np.sin(2.0)
        errs.append(abs(float((q if which == "q" else v)[0]) - exact))
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert abs(slope - ORDER) < ORDER_TOL, (slope, errs)


def test_l_stable_on_stiff_decay():
    """q'' = -1e8 q - 2e4 q' with h = 0.01 (h * lambda ~ 100): decays, no oscillation growth."""
    acc = lambda q, v: -1e8 * q - 2e4 * v  # noqa: E731
    q, v = _integrate(acc, jnp.ones(1), jnp.zeros(1), 0.01, 20, iters=2)
    assert np.all(np.isfinite(q)) and abs(float(q[0])) < 1e-6


def test_gradient_through_implicit_solve_matches_finite_differences():
    """d q(T)/d omega for q'' = -omega^2 q by custom_root IFT vs central differences of re-solved runs."""

    def final_q(omega):
        acc = lambda q, v: -(omega**2) * q  # noqa: E731
        return _integrate(acc, jnp.ones(1), jnp.zeros(1), 0.05, 40)[0][0]

    g = jax.grad(final_q)(1.3)
    eps = 1e-6
    fd = (final_q(1.3 + eps) - final_q(1.3 - eps)) / (2 * eps)
    assert np.isfinite(g)
    assert abs(float(g) - float(fd)) <= GRAD_RTOL * abs(float(fd))
    # and both approximate the exact derivative d cos(omega t)/d omega = -t sin(omega t)
    assert abs(float(g) - (-2.0 * np.sin(2.6))) < 1e-2
