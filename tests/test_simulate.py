"""simulate: vmap equals single calls, failures flagged without NaN, gradients match finite differences."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxwalk.initial import initial_state
from jaxwalk.params import WalkerConfig
from jaxwalk.presets import default_params
from jaxwalk.simulate import FATAL, HIP_LOW, make_state, simulate_steps

VMAP_TOL = 1e-12  # vmapped and single rollouts run the same float64 operations
GRAD_RTOL = 1e-5  # forward-mode (IFT) gradient vs central differences, issue requirement


def test_vmap_over_slopes_equals_single_calls():
    p = default_params()
    cfg = WalkerConfig(knee="pin")
    s0 = initial_state(p, "pin")
    slopes = jnp.deg2rad(jnp.array([-0.8, -1.0, -1.2]))
    batched = jax.vmap(lambda s: simulate_steps(p.replace(slope=s), s0, cfg, 4, 50))(slopes)
    for i, s in enumerate(slopes):
        single = simulate_steps(p.replace(slope=s), s0, cfg, 4, 50)
        np.testing.assert_allclose(batched.q[i], single.q, atol=VMAP_TOL, rtol=0)
        np.testing.assert_allclose(batched.grf[i], single.grf, atol=1e-9, rtol=VMAP_TOL)


def test_fall_is_flagged_and_state_stays_finite():
    p = default_params()
    q = jnp.array([0.0, 0.3, 0.2, 0.0, -0.2, 0.0])  # hip far below the leg length
    # the (4, 50) grid of test_vmap_over_slopes_equals_single_calls: one compiled program for both
    tr = simulate_steps(p, make_state(q, jnp.zeros(6)), WalkerConfig(knee="pin"), 4, 50)
    assert int(tr.status[-1]) & HIP_LOW
    assert int(tr.status[-1]) & FATAL
    for leaf in jax.tree_util.tree_leaves(tr):
        assert np.all(np.isfinite(np.asarray(leaf)))


@pytest.mark.slow  # reverse mode through the four-bar fixed-step scan: 62 s (79 s at c303c4d) on 2 cores
def test_gradient_of_rollout_matches_finite_differences_across_phi_zero():
    """d x_hip(T) / d (b1..b4, slope, k_knee) for the 4B walker over 20 ms; the trailing knee's phi
    starts at -0.0118 and crosses 0 as it flexes. On the push-only kneecap: with the paper's law the
    pulling damper holds the knee in its stop past these 20 ms (phi = -0.0057 at the end)."""
    p = default_params()
    cfg = WalkerConfig(knee="fourbar", kneecap_pull=False, scuff_gate=True)
    s0 = initial_state(p, "fourbar")
    names = ["b1", "b2", "b3", "b4", "slope", "k_knee"]
    x0 = jnp.array([float(getattr(p, n)) for n in names])

    def final_x(x):
        pp = p.replace(**dict(zip(names, x, strict=True)))
        tr = simulate_steps(pp, s0, cfg, 2, 100)
        return tr.q[-1, 0], tr.q[:, 5]

    f = jax.jit(final_x)
    _, phi = f(x0)
    assert float(phi[0]) < 0.0 < float(phi[-1])
    grad = jax.jit(jax.jacfwd(lambda x: final_x(x)[0]))(x0)
    for i in range(len(names)):
        eps = 1e-6 * max(abs(float(x0[i])), 1e-3)
        e = jnp.zeros_like(x0).at[i].set(eps)
        fd = (f(x0 + e)[0] - f(x0 - e)[0]) / (2 * eps)
        assert np.isfinite(float(grad[i]))
        assert abs(float(grad[i]) - float(fd)) <= GRAD_RTOL * abs(float(fd)) + 1e-10, (names[i], grad[i], fd)


@pytest.mark.slow  # reverse mode through the Radau step and its fallbacks: ~45 s of compilation
def test_reverse_mode_equals_forward_mode_through_the_rollout():
    """jax.grad (reverse) and jax.jacfwd (forward) of a short pin rollout agree: the zero tangents that
    ``simulate._tangent_like`` gives the loop carries must stay linear (transposable) and exact."""
    p = default_params()
    cfg = WalkerConfig(knee="pin")
    s0 = initial_state(p, "pin")
    names = ["slope", "k_knee", "k_ground"]
    x0 = jnp.array([float(getattr(p, n)) for n in names])

    def hip(x):
        tr = simulate_steps(p.replace(**dict(zip(names, x, strict=True))), s0, cfg, 3, 2)
        return tr.q[-1, 0] + tr.dissipated[-1]

    rev, fwd = jax.jit(jax.grad(hip))(x0), jax.jit(jax.jacfwd(hip))(x0)
    assert np.all(np.isfinite(np.asarray(rev)))
    np.testing.assert_allclose(rev, fwd, rtol=1e-10, atol=1e-14)


ADAPTIVE_X_TOL = 1e-4  # [m] hip after 1.6 s, adaptive (rtol 1e-6) vs fixed dt = 1e-4 (both ~1e-6 accurate)


def test_adaptive_matches_fixed_step_through_two_heel_strikes():
    from jaxwalk.events import heel_strikes
    from jaxwalk.simulate import simulate_adaptive

    p = default_params().replace(rtol=1e-6, atol=1e-6)
    cfg = WalkerConfig(knee="pin")
    s0 = initial_state(p, "pin")
    fixed = simulate_steps(p, s0, cfg, 160, 100)
    adapt = simulate_adaptive(p, s0, cfg, 160, 0.01)
    np.testing.assert_allclose(adapt.t, fixed.t, atol=1e-12)
    assert abs(float(adapt.q[-1, 0] - fixed.q[-1, 0])) < ADAPTIVE_X_TOL
    np.testing.assert_allclose(heel_strikes(adapt)[0], heel_strikes(fixed)[0], atol=2e-3)
    assert int(adapt.n_steps.sum()) < 0.25 * int(fixed.n_steps.sum())  # the point of adapting
    assert (int(adapt.status[-1]) & FATAL) == 0


def test_vmapped_adaptive_equals_single_calls():
    from jaxwalk.simulate import simulate_adaptive

    p = default_params()
    cfg = WalkerConfig(knee="pin")
    s0 = initial_state(p, "pin")
    slopes = jnp.deg2rad(jnp.array([-0.8, -1.2]))
    # 30 samples: the single calls share their compiled program with the next test's coarse run
    batched = jax.vmap(lambda s: simulate_adaptive(p.replace(slope=s), s0, cfg, 30, 0.01))(slopes)
    for i, s in enumerate(slopes):
        single = simulate_adaptive(p.replace(slope=s), s0, cfg, 30, 0.01)
        np.testing.assert_allclose(batched.q[i], single.q, atol=VMAP_TOL, rtol=0)


def test_a_newton_failure_keeps_the_next_steps_below_half_the_failed_one():
    """The adaptive controller after a step whose simplified Newton did not converge: rejected, the next
    step quartered, and a ceiling at half the failed step (on the step grid) that the following accepted
    steps may not exceed, rising by CAP_RELAX per accepted step."""
    import importlib

    sim = importlib.import_module("jaxwalk.simulate")  # the package's ``simulate`` name is the function
    p = default_params()
    cfg = WalkerConfig(knee="pin")
    # 20 ms after the initial heel strike, where the default Newton converges at a quarter of dt_max
    # (the (4, 50) grid of test_vmap_over_slopes_equals_single_calls: one compiled program)
    mid = simulate_steps(p, initial_state(p, "pin"), cfg, 4, 50).final
    h = p.dt_max
    hist0 = sim.adaptive_hist0()
    # one Newton iteration cannot bring the update below newton_tol: a Newton failure
    one_iter = WalkerConfig(knee="pin", newton_iters=1)
    st = sim._with_stage_guess(p, one_iter, mid)
    step = jax.jit(sim._adaptive_step, static_argnums=1)
    new, _, h_next, hist, e, _, accept = step(p, one_iter, st, st, h, hist0, 10.0)
    assert not bool(accept) and float(e) == 0.0 and float(new.t) == float(st.t)
    cap = float(hist[2])
    assert cap == pytest.approx(float(sim._grid_step(0.5 * h, p.dt_max)), rel=1e-12)
    assert float(h_next) <= 0.25 * h * (1 + 1e-12)
    # an accepted step from there (the default budget converges at the quartered step) proposes at
    # most the relaxed ceiling, where its error alone lets the step grow further
    small = float(h_next)
    new, _, h2, hist2, _, _, accept = step(p, cfg, st, st, small, hist, 10.0)
    assert bool(accept)
    assert float(hist2[2]) == pytest.approx(cap * sim.CAP_RELAX, rel=1e-12)
    assert float(h2) <= float(hist2[2]) * (1 + 1e-12)
    _, _, h_free, _, _, _, _ = step(p, cfg, st, st, small, hist0, 10.0)  # the same step, no ceiling
    assert float(h_free) > float(h2)


def test_an_adaptive_step_reuses_the_last_newton_matrix_and_retries_a_stale_one_fresh():
    """A step accepted within REUSE_ITERS Newton iterations hands its Newton matrix to the next step of
    the same size, which then takes it (no new Jacobian) and lands within Newton's tolerance of the
    step with a new matrix; a reused matrix that fails (here tripled, so that Newton diverges) rejects
    the step, retries the same size with a new matrix and leaves the step ceiling alone, unlike a
    Newton failure."""
    import importlib

    sim = importlib.import_module("jaxwalk.simulate")
    p, cfg = default_params(), WalkerConfig(knee="pin")
    # mid-swing at 0.3 s (the program of test_vmapped_adaptive_equals_single_calls' single calls)
    st = sim._with_stage_guess(p, cfg, sim.simulate_adaptive(p, initial_state(p, "pin"), cfg, 30, 0.01).final)
    step = jax.jit(sim._adaptive_step, static_argnums=1)
    h = p.dt_max
    s1, pv1, h1, hist1, _, _, accept = step(p, cfg, st, st, h, sim.adaptive_hist0(), 10.0)
    inv1, _, _, h_c, valid = hist1[3]
    assert bool(accept) and bool(valid) and float(h_c) == float(h) and float(h1) == float(h)
    s2, _, _, hist2, _, _, accept = step(p, cfg, s1, pv1, h1, hist1, 10.0)
    assert bool(accept) and bool(jnp.all(hist2[3][0] == inv1))  # the same matrix, not rebuilt
    no_cache = hist1[:3] + (sim.adaptive_hist0()[3],)
    s2_new, _, _, hist2_new, _, _, accept = step(p, cfg, s1, pv1, h1, no_cache, 10.0)
    assert bool(accept) and not bool(jnp.all(hist2_new[3][0] == inv1))
    # both converged to newton_tol (1e-6 of the accelerations): states ~h^2 1e-6 |a| apart at most
    np.testing.assert_allclose(s2.q, s2_new.q, atol=1e-10, rtol=0)
    np.testing.assert_allclose(s2.qd, s2_new.qd, atol=1e-8, rtol=0)
    stale = hist1[:3] + ((3.0 * inv1, *hist1[3][1:]),)
    s3, _, h3, hist3, e3, _, accept = step(p, cfg, s1, pv1, h1, stale, 10.0)
    assert not bool(accept) and float(s3.t) == float(s1.t) and float(e3) == 0.0
    assert float(h3) == float(h1)  # the same step again, not quartered
    assert float(hist3[2]) == float(hist1[2]) == np.inf  # no ceiling
    assert not bool(hist3[3][4])  # and a new matrix for it


def test_an_adaptive_steps_forces_are_newtons_last_and_differentiate_as_the_converged_ones():
    """The adaptive step's dissipated energy and normal-force peak come from Newton's last evaluation of
    the field (at the iterate before its last update): within 1e-4 relative of the forces re-evaluated
    at the converged stages, 20 ms after the initial heel strike (a foot loaded); their forward-mode
    derivative (here along the velocity) is exactly the converged stages' (the stage accelerations'
    implicit tangent chained through the forces)."""
    import importlib

    from jaxwalk.integrator import RADAU_B, stage_states

    sim = importlib.import_module("jaxwalk.simulate")
    p, cfg = default_params(), WalkerConfig(knee="pin")
    # the state of test_a_newton_failure_keeps_the_next_steps_below_half_the_failed_one (its program)
    st = sim._with_stage_guess(p, cfg, simulate_steps(p, initial_state(p, "pin"), cfg, 4, 50).final)
    h = 0.25 * p.dt_max  # where the default Newton converges there
    inv = sim._predicted_newton(p, cfg, st, h, inverse=True)[0]

    def step(qd):
        s = dataclasses.replace(st, qd=qd)
        return sim._advance(p, cfg, s, h, inv, cfg.newton_iters, stop_tol=cfg.newton_tol, estimate=True)

    def converged(qd):
        out = step(qd)
        qs, vs = stage_states(st.q, qd, h, out[6])
        p_diss, grf_n = jax.vmap(lambda q, v: sim._stage_forces(p, cfg, q, v))(qs, vs)
        diss_c = st.dissipated + h * jnp.sum(RADAU_B * p_diss)
        return out[3], diss_c, out[5], jnp.max(grf_n, axis=0), p_diss, out[4]

    diss, diss_c, fmax, fmax_c, p_diss, err = jax.jit(converged)(st.qd)
    assert float(err) <= cfg.newton_tol and float(jnp.max(fmax)) > 10.0
    np.testing.assert_allclose(fmax, fmax_c, rtol=1e-4)
    assert abs(float(diss - diss_c)) <= 1e-4 * float(h * jnp.sum(jnp.abs(p_diss)))
    tangent = jnp.ones_like(st.qd)
    jvp = jax.jit(lambda qd: jax.jvp(converged, (qd,), (tangent,))[1])
    t_diss, t_diss_c, t_fmax, t_fmax_c, *_ = jvp(st.qd)
    assert float(jnp.abs(t_diss)) > 0.0
    np.testing.assert_allclose(t_diss, t_diss_c, rtol=1e-12, atol=0)
    np.testing.assert_allclose(t_fmax, t_fmax_c, rtol=1e-12, atol=0)


def test_a_batch_builds_newton_matrices_only_for_members_that_do_not_keep_theirs():
    """Under ``vmap`` the adaptive step's Newton matrix (inverse, K_q, K_v) is each member's kept one
    where it keeps it and a new one (the single call's) where not; a batch where every member keeps
    its own builds none (the compiled program holds a conditional on the whole batch, not a select
    of both branches only)."""
    import importlib

    sim = importlib.import_module("jaxwalk.simulate")
    p, cfg = default_params(), WalkerConfig(knee="pin")
    st = sim._with_stage_guess(p, cfg, initial_state(p, "pin"))
    h = jnp.asarray(p.dt_max)
    one = jax.jit(lambda keep, kept: sim._kept_or_new_newton(p, cfg, st, h, keep, kept))
    fresh = one(False, tuple(jnp.zeros(s) for s in ((12, 12), (6, 6), (6, 6))))
    kept = tuple(jnp.stack([x + 1.0, x + 2.0, x + 3.0]) for x in fresh)  # three members' own matrices
    batched = jax.jit(jax.vmap(lambda keep, k: sim._kept_or_new_newton(p, cfg, st, h, keep, k)))
    out = batched(jnp.array([True, False, True]), kept)
    for o, k, f in zip(out, kept, fresh, strict=True):
        np.testing.assert_array_equal(o[0], k[0])
        np.testing.assert_array_equal(o[2], k[2])
        np.testing.assert_allclose(o[1], f, rtol=1e-12, atol=1e-12)
    for o, k in zip(batched(jnp.ones(3, bool), kept), kept, strict=True):
        np.testing.assert_array_equal(o, k)
    hlo = batched.lower(jnp.ones(3, bool), kept).as_text()
    assert "stablehlo.case" in hlo or "stablehlo.if" in hlo


def test_adaptive_samples_do_not_change_the_steps_and_several_fit_in_one_step():
    """Samples are written as the steps pass them: a 0.02 ms output grid (up to 250 samples per step in
    free swing) takes the same steps as the 10 ms one, and its every 500th sample is the 10 ms run's. Its
    windows of samples (``SAMPLES_PER_WINDOW``) last 1 ms, so one step can pass several windows: their
    samples are written from that step before a window takes a step of its own."""
    from jaxwalk.simulate import SAMPLES_PER_WINDOW, simulate_adaptive

    p, cfg = default_params(), WalkerConfig(knee="pin")
    s0 = initial_state(p, "pin")
    coarse = simulate_adaptive(p, s0, cfg, 30, 0.01)
    fine = simulate_adaptive(p, s0, cfg, 15000, 2e-5)
    assert SAMPLES_PER_WINDOW * 2e-5 < float(p.dt_max)  # a step as long as dt_max passes a window
    assert int(fine.n_steps.sum()) == int(coarse.n_steps.sum())
    assert np.any(np.asarray(fine.n_steps[1:]) == 0)  # intervals that no step started in
    np.testing.assert_allclose(fine.t[::500], coarse.t, atol=1e-15, rtol=0)
    np.testing.assert_allclose(fine.q[::500], coarse.q, atol=1e-12, rtol=0)
    np.testing.assert_allclose(fine.grf[::500], coarse.grf, atol=1e-6, rtol=1e-9)
    np.testing.assert_allclose(fine.final.q, coarse.final.q, atol=1e-12, rtol=0)


def test_adaptive_step_budget_flags_the_interval_and_freezes_the_rest():
    from jaxwalk.simulate import MAX_STEPS, simulate_adaptive

    p, cfg = default_params(), WalkerConfig(knee="pin", max_steps_per_output=3)
    s0 = initial_state(p, "pin")
    traj = simulate_adaptive(p, s0, cfg, 4, 0.05)  # 50 ms intervals need more than 3 steps
    st = np.asarray(traj.status)
    assert st[0] == 0 and np.all(st[1:] & MAX_STEPS)
    n = np.asarray(traj.n_steps)
    assert n[1] == 3 and np.all(n[2:] == 0)  # the budget, then nothing more was attempted
    q = np.asarray(traj.q)
    assert np.all(np.isfinite(q)) and np.all(q[2:] == q[1])  # frozen at the state where it stopped
    np.testing.assert_allclose(traj.t, [0.0, 0.05, 0.1, 0.15, 0.2], atol=1e-15)


def test_the_adaptive_stage_guess_extrapolates_the_last_steps_collocation_line():
    """The adaptive step's Newton guess: the line through the last step's two stage accelerations (at
    1/3 and 1 of that step), taken at the new step's nodes; exact for a linear a(t), and the constant
    continuation at the first step (no previous step)."""
    import importlib

    sim = importlib.import_module("jaxwalk.simulate")
    alpha, beta = jnp.arange(6.0), jnp.linspace(-2.0, 3.0, 6)
    line = lambda t: alpha + beta * t  # noqa: E731
    t_p, hp, h = 0.4, 0.02, 0.05
    prev = make_state(jnp.zeros(6), jnp.zeros(6), t_p)
    st = make_state(jnp.zeros(6), jnp.zeros(6), t_p + hp)
    st = dataclasses.replace(st, a=jnp.stack([line(t_p + hp / 3), line(t_p + hp)]))
    guess = sim._extrapolated_guess(st, prev, h)
    want = jnp.stack([line(t_p + hp + h / 3), line(t_p + hp + h)])
    np.testing.assert_allclose(guess, want, rtol=1e-13, atol=1e-13)
    first = sim._extrapolated_guess(st, st, h)
    np.testing.assert_allclose(first, jnp.stack([st.a[-1]] * 2), rtol=0, atol=0)
