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


SOLVE_RTOL = 1e-12  # Gauss-Jordan with partial pivoting vs LAPACK on well-conditioned 6 x 6 / 12 x 12


def test_gauss_jordan_solve_matches_lapack_pivots_and_batches():
    """jaxwalk._linalg.gauss_jordan_solve against numpy's LAPACK solve: random well-conditioned matrices,
    a zero on the diagonal (needs a row swap), several right-hand sides; a singular matrix gives
    non-finite entries (callers flag them), not a silent finite answer. The dispatchers take Gauss-Jordan
    under vmap (no LAPACK call in the program), also when only one argument is batched."""
    from jaxwalk import _linalg

    gj = jax.jit(_linalg.gauss_jordan_solve)  # op by op, the unrolled elimination took ~40 s
    rng = np.random.default_rng(3)
    for n in (1, 6, 12):
        a = rng.normal(size=(n, n)) + n * np.eye(n) * rng.choice([-1, 1], size=n)
        b = rng.normal(size=n)
        np.testing.assert_allclose(gj(a, b), np.linalg.solve(a, b), rtol=SOLVE_RTOL, atol=1e-14)
        np.testing.assert_allclose(gj(a, np.eye(n)), np.linalg.inv(a), rtol=SOLVE_RTOL, atol=1e-14)
    swap = np.array([[0.0, 2.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 3.0]])
    np.testing.assert_allclose(gj(swap, np.array([2.0, 1.0, 3.0])), [1.0, 1.0, 1.0], rtol=1e-15)
    a6, bb = rng.normal(size=(6, 6)) + 6 * np.eye(6), rng.normal(size=(6, 3))
    np.testing.assert_allclose(gj(a6, bb), np.linalg.solve(a6, bb), rtol=SOLVE_RTOL, atol=1e-14)
    assert not np.all(np.isfinite(gj(np.ones((3, 3)), np.ones(3))))
    with pytest.raises(ValueError, match="solve: need a"):
        _linalg.solve(np.ones((3, 2)), np.ones(3))

    A, B = rng.normal(size=(5, 12, 12)) + 12 * np.eye(12), rng.normal(size=(5, 12))

    def lapack_calls(f, *args):
        return jax.jit(f).lower(*args).as_text().count("lapack")

    # one system: LAPACK (the default), Gauss-Jordan with JAXWALK_SMALL_LOOPS (tests/test_xla.py)
    one = 0 if _linalg._small_loops() else 1
    assert min(lapack_calls(_linalg.solve, A[0], B[0]), 1) == one
    assert lapack_calls(jax.vmap(_linalg.solve), A, B) == 0
    assert lapack_calls(jax.vmap(_linalg.solve, in_axes=(None, 0)), A[0], B) == 0
    np.testing.assert_allclose(
        jax.jit(jax.vmap(_linalg.solve))(A, B),
        np.linalg.solve(A, B[..., None])[..., 0],
        rtol=SOLVE_RTOL,
        atol=1e-14,
    )
    # one small system (the error filter's 6 x 6): Gauss-Jordan, cheaper than LAPACK's calls there
    assert lapack_calls(_linalg.solve, A[0, :6, :6], B[0, :6]) == 0
    np.testing.assert_allclose(
        jax.jit(_linalg.solve)(A[0, :6, :6], B[0, :6]),
        np.linalg.solve(A[0, :6, :6], B[0, :6]),
        rtol=SOLVE_RTOL,
        atol=1e-14,
    )


def test_complex_gauss_jordan_inverse_matches_numpy_pivots_and_batches():
    """jaxwalk._linalg.complex_gauss_jordan_inverse against numpy's complex inverse: random matrices, a
    zero leading entry (needs a row swap), a purely imaginary one, and vmapped; a singular matrix gives
    non-finite entries; bad shapes a clear error."""
    from jaxwalk import _linalg

    inv = jax.jit(_linalg.complex_gauss_jordan_inverse)
    rng = np.random.default_rng(5)

    def check(a, xr, xi):
        np.testing.assert_allclose(
            np.asarray(xr) + 1j * np.asarray(xi), np.linalg.inv(a), rtol=SOLVE_RTOL, atol=1e-14
        )

    for n in (1, 3, 6):
        a = rng.normal(size=(n, n)) + 1j * rng.normal(size=(n, n)) + n * np.eye(n)
        check(a, *inv(a.real, a.imag))
    swap = np.array([[0.0, 2.0j, 0.0], [1.0 + 1.0j, 0.0, 0.0], [0.0, 0.0, -3.0j]])
    check(swap, *inv(swap.real, swap.imag))
    many = rng.normal(size=(4, 6, 6)) + 1j * rng.normal(size=(4, 6, 6)) + 6 * np.eye(6)
    xr, xi = jax.jit(jax.vmap(_linalg.complex_gauss_jordan_inverse))(many.real, many.imag)
    for i in range(4):
        check(many[i], xr[i], xi[i])
    assert not np.all(np.isfinite(np.asarray(inv(np.ones((3, 3)), np.ones((3, 3)))[0])))
    with pytest.raises(ValueError, match="complex inverse: need two"):
        _linalg.complex_gauss_jordan_inverse(np.ones((3, 3)), np.ones((3, 2)))


def test_newton_inverse_by_the_complex_transformation_equals_the_real_inverse():
    """integrator.newton_inverse: 2 Re(P (x) B^-1) from one complex 6 x 6 inverse (LAPACK for one walker,
    Gauss-Jordan in real arithmetic under vmap); both equal numpy's inverse of newton_matrix (stiff K_q
    as at a contact: entries up to 1e6), and the projector P with lam reproduces R."""
    from jaxwalk.integrator import RADAU_LAM, RADAU_P, RADAU_R, newton_inverse, newton_matrix

    np.testing.assert_allclose(
        (RADAU_LAM * RADAU_P + np.conj(RADAU_LAM) * np.conj(RADAU_P)).real, RADAU_R, atol=1e-15
    )
    rng = np.random.default_rng(7)
    kq = rng.normal(size=(4, 6, 6)) * np.array([1.0, 1e2, 1e4, 1e6])[:, None, None]
    kv = rng.normal(size=(4, 6, 6)) * np.array([1.0, 1e1, 1e2, 1e3])[:, None, None]
    h = np.array([1e-2, 5e-3, 1e-3, 1e-4])
    want = np.linalg.inv(np.asarray(jax.vmap(newton_matrix)(kq, kv, h)))
    single = np.stack([jax.jit(newton_inverse)(kq[i], kv[i], h[i]) for i in range(4)])
    batched = jax.jit(jax.vmap(newton_inverse))(kq, kv, h)
    # one walker: LAPACK (by default; tests/test_xla.py for small loops), a batch: Gauss-Jordan
    assert jax.jit(jax.vmap(newton_inverse)).lower(kq, kv, h).as_text().count("lapack") == 0
    for got in (single, batched):
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12 * np.abs(want).max())


def test_radau_step_with_the_inverted_newton_matrix_equals_the_lu_one():
    """The Newton matrix inverted (the adaptive path's choice) or LU-factored converges to the same
    Radau step: a stiff damped oscillator with a cubic spring, to rounding."""
    acc = lambda q, v: -1e4 * q - 50.0 * q**3 - 30.0 * v  # noqa: E731
    jac = exact_jacobian(acc)
    q, v, h = jnp.array([0.3, -0.1]), jnp.array([1.0, 2.0]), 0.01
    a = jnp.stack([acc(q, v)] * 2)
    by_lu = radau_step(acc, q, v, h, a, newton_lu(jac, q, v, h), 20)
    by_inv = radau_step(acc, q, v, h, a, newton_lu(jac, q, v, h, inverse=True), 20)
    assert float(by_lu[-1]) < 1e-10 and float(by_inv[-1]) < 1e-10
    for x, y in zip(by_lu[:2], by_inv[:2], strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-15)


def test_newton_stopping_at_convergence_meets_its_estimate_and_gives_up_early():
    """``estimate=True`` (the adaptive steps' Newton): it stops at the convergence tolerance, and the
    stages it returns are as close to the fully converged ones as its reported error says (Hairer and
    Wanner's theta / (1 - theta) estimate, within a factor 10); a Newton whose updates grow stops after
    its second iteration with the error flagged above the tolerance, where the plain measure runs the
    whole budget."""
    acc = lambda q, v: -1e4 * q - 500.0 * q**3 - 30.0 * v  # noqa: E731
    jac = exact_jacobian(acc)
    q, v, h = jnp.array([0.3, -0.1]), jnp.array([1.0, 2.0]), 0.01
    a = jnp.stack([acc(q, v)] * 2)
    lu = newton_lu(jac, q, v, h)
    tight = radau_step(acc, q, v, h, a, lu, 40)
    loose = radau_step(acc, q, v, h, a, lu, 6, stop_tol=1e-6, estimate=True)
    assert float(tight[-1]) < 1e-10 and 0.0 < float(loose[-1]) <= 1e-6
    actual = float(jnp.max(jnp.abs(loose[2] - tight[2])) / (1 + jnp.max(jnp.abs(tight[2]))))
    assert 0.0 < actual <= 10 * float(loose[-1]), (actual, float(loose[-1]))

    calls = []

    def counted(q, v):
        jax.debug.callback(lambda: calls.append(1))
        return acc(q, v)

    # the fixed-point iteration (a Newton matrix without the field's Jacobian) at 5x the step: the
    # spring's h^2 k is 25, so the updates grow
    explicit = newton_lu(lambda q, v: (jnp.zeros((2, 2)), jnp.zeros((2, 2))), q, v, 5 * h)
    for estimate, evals in ((True, 2), (False, 6)):
        calls.clear()
        out = radau_step(counted, q, v, 5 * h, a, explicit, 6, stop_tol=1e-6, estimate=estimate)
        jax.effects_barrier()
        assert float(out[-1]) > 1e-6
        # one callback per residual (the stages' vmap batches it)
        assert len(calls) == evals, (estimate, len(calls))
