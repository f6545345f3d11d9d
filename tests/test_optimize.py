"""optimize: objectives, loop, report and CLI.

Fast tests check the pieces without a walker (the smooth peak's closed form, the penalties, the Adam
loop and its failure handling on a stand-in evaluation, the CLI's settings) and the spectral radius'
first-order gradient formula on a smooth 3-D map, plus the issue's short optimisation run on the
four-bar walker (two Adam iterations of the impact objective, ~10 min: its program compiles for
~5 min). The other four-bar tests are ``slow``: the gradient of each objective part against central
differences of re-solved periodic gaits, and three iterations of the combined objective (its
value-and-gradient program compiles for ~10 min on the 2-core CPU; docs/optimize.md, Running it).
"""

import argparse
import dataclasses
import json
import math
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxwalk.params import WalkerConfig
from jaxwalk.periodic import PeriodicGait
from jaxwalk.presets import default_params
from optimize import cli, loop, objectives
from optimize.objectives import (
    DesignFailure,
    Evaluation,
    ObjectiveSpec,
    combine,
    failure_message,
    follow_slopes,
    gait_guess,
    soft_peak,
)
from optimize.params import make_parametrization

GRAD_RTOL = 1e-5  # issue requirement: IFT gradient vs central differences of re-solved gaits
# [z units] central-difference step of the impact objective (<= 4e-8 m in b1..b4): the discrete step
# map is wrinkled on a fine scale (its fixed steps meet the ground-force ramps at a phase that moves
# with the design; tests/test_periodic.py::check_gradient), so the differences must resolve it.
# Measured on Table I (impact gradient -0.2616 W per unit z_2): <= 1.2e-6 relative at 1e-5; 7.7e-6 at
# 1e-6, where round-off dominates (the impact of gaits re-converged from different starts spread 3e-12).
FD_STEP = 1e-5
# The spectral radius: rho is a function of J at x*, so its difference quotients see J's round-off.
# With the touchdown velocities from the cubic Hermite of (v, a) (jaxwalk.step_map._hermite) rho moves
# by ~5e-12 when x* moves by 1e-14 (before, with the quintic's derivative: ~5e-8, and this check
# reached 3.3e-3 only), i.e. ~5e-12 / h of noise in a difference quotient: 6e-7 of |d rho / dz| =
# 0.09 at h = 1e-4. The check compares equal steps: the radius is curved on this scale (the step
# map's discretisation), so difference quotients at other steps differ by more than the tolerance.
# Measured on Table I (2026-12-20, the push-only walker below): d rho / dz_2 by the gradient at
# RHO_STEP = 1e-4 and by central differences at 1e-4 agree to 6e-7 (-0.107086); central differences
# at 3e-5 / 2e-4 give -0.106584 / -0.108807 (4.7e-3 / 1.6e-2 away).
RHO_FD_STEP = 1e-4
RHO_RTOL = GRAD_RTOL


# --- fast ----------------------------------------------------------------------------------------


def test_soft_peak_closed_forms():
    t = 0.05
    # n equal samples: max + T log n exactly
    np.testing.assert_allclose(float(soft_peak(jnp.full(7, 3.0), t)), 3.0 + t * math.log(7), rtol=1e-15)
    # a single dominant sample: the maximum (other samples are exp(-big) away)
    f = jnp.array([0.0, 1.0, 10.0, 2.0])
    np.testing.assert_allclose(float(soft_peak(f, t)), 10.0, rtol=1e-15)
    # bounds: max <= soft <= max + T log n
    rng = np.random.default_rng(0)
    g = jnp.asarray(rng.normal(size=50))
    s = float(soft_peak(g, t))
    assert float(jnp.max(g)) <= s <= float(jnp.max(g)) + t * math.log(50)


def _toy_map(c3):
    """A 3-D map with a fixed point that moves with z (2,); dominant multiplier a complex pair (c3
    small) or real (c3 = 0.9); the quadratic term makes J depend on x*, so both parts of the
    directional derivative (along dx*/dz and along z) count."""

    def step(x, z):
        a, th = 0.6 + 0.1 * z[0], 0.5 + 0.2 * z[1]
        m = jnp.array(
            [
                [a * jnp.cos(th), -a * jnp.sin(th), 0.0],
                [a * jnp.sin(th), a * jnp.cos(th), 0.0],
                [0.0, 0.0, 0.0],
            ]
        )
        m = m.at[2, 2].set(c3 + 0.05 * z[0] * z[1])
        b = jnp.array([0.1 * z[0], -0.05 * z[1], 0.02 * (z[0] + z[1])])
        return m @ x + b + 0.1 * x**2

    @jax.jit  # one compiled loop: op by op, the 40 iterations took most of the test's time
    def fixed_point(z):
        def newton(_, x):  # on P(x) - x
            j = jax.jacfwd(step)(x, z)
            return x - jnp.linalg.solve(j - jnp.eye(3), step(x, z) - x)

        return jax.lax.fori_loop(0, 40, newton, jnp.zeros(3))

    return step, fixed_point


@pytest.mark.parametrize("c3", [0.1, 0.9], ids=["complex-pair", "real"])
def test_spectral_radius_tangents_match_central_differences_on_a_smooth_map(c3):
    """The first-order route to d rho / dz (central differences of J v at x* +- h dx*, z +- h e_i)
    against central differences of rho itself (re-solved fixed points, h = 1e-6): the toy map is
    smooth, so both converge; O(h^2) truncation at h = 1e-4 gives ~1e-8."""
    from optimize.objectives import spectral_radius_tangents

    step, fixed_point = _toy_map(c3)

    @jax.jit
    def rho(z):
        x = fixed_point(z)
        return jnp.max(jnp.abs(jnp.linalg.eigvals(jax.jacfwd(step)(x, z))))

    z = jnp.array([0.3, -0.2])
    x = fixed_point(z)
    jac = jax.jacfwd(step)(x, z)
    assert float(jnp.max(jnp.abs(step(x, z) - x))) < 1e-14
    p_z = jax.jacfwd(step, argnums=1)(x, z)  # (3, 2)
    dx = jnp.linalg.solve(jnp.eye(3) - jac, p_z).T  # (2, 3): the IFT
    lam = np.linalg.eigvals(np.asarray(jac))
    top = lam[np.argsort(-np.abs(lam))[:2]]
    assert (abs(top[0].imag) > 0.1) == (c3 < 0.5)  # the case the parametrisation names
    got = np.asarray(spectral_radius_tangents(step, x, z, jac, dx, 1e-4))
    h = 1e-6
    fd = np.array([(float(rho(z + h * e)) - float(rho(z - h * e))) / (2 * h) for e in np.eye(2)])
    assert np.linalg.norm(fd) > 1e-2
    np.testing.assert_allclose(got, fd, rtol=0, atol=1e-7 * np.linalg.norm(fd))


def test_combine_penalties_act_above_rho_max_and_below_clearance_min_only():
    spec = ObjectiveSpec.make(
        w_impact=2.0, w_efficiency=3.0, w_stability=10.0, rho_max=0.9, w_clearance=1000.0, clearance_min=4e-5
    )
    ok_clear = jnp.asarray(5e-5)
    obj, pen = combine(jnp.asarray(1.5), jnp.asarray(0.5), ok_clear, spec)
    assert float(pen) == 0.0 and float(obj) == pytest.approx(2.0 * 1.5 + 3.0 * 0.5)
    obj, pen = combine(jnp.asarray(1.5), jnp.asarray(1.0), ok_clear, spec)
    assert float(pen) == pytest.approx(10.0 * 0.1**2)
    g = jax.grad(lambda r: combine(jnp.asarray(1.0), r, ok_clear, spec)[0])(jnp.asarray(0.95))
    assert float(g) == pytest.approx(3.0 + 2 * 10.0 * 0.05)
    # clearance 0.01 mm below the floor: 1000 / mm^2 * (0.01 mm)^2, slope -2 * 1000 * 0.01 per mm
    obj, pen = combine(jnp.asarray(1.5), jnp.asarray(0.5), jnp.asarray(3e-5), spec)
    assert float(pen) == pytest.approx(0.1) and float(obj) == pytest.approx(4.5 + 0.1)
    g = jax.grad(lambda c: combine(jnp.asarray(1.0), jnp.asarray(0.5), c, spec)[0])(jnp.asarray(3e-5))
    assert float(g) == pytest.approx(-2 * 1000.0 * 0.01 * 1e3)
    off = ObjectiveSpec.make(w_clearance=0.0)
    assert float(combine(jnp.asarray(1.0), jnp.asarray(0.5), jnp.asarray(-1e-3), off)[1]) == 0.0


def _fake_evaluation(z, ok=True):
    """A stand-in Evaluation: objective |z - z_opt|^2 + 1 (ok=False: a failed gait)."""
    z = np.asarray(z, float)
    z_opt = np.array([0.5, -0.3, 0.2, 0.1])
    obj = float(np.sum((z - z_opt) ** 2) + 1.0)
    gait = types.SimpleNamespace(
        x=jnp.zeros(10) if ok else jnp.full(10, jnp.nan),
        residual=jnp.asarray(1e-13 if ok else jnp.nan),
        converged=jnp.asarray(ok),
        period=jnp.asarray(0.7),
        cot=jnp.asarray(0.017),
    )
    return Evaluation(
        objective=jnp.asarray(obj),
        impact=jnp.asarray(obj - 0.5),
        impact_max=jnp.asarray(obj - 0.6),
        rigid=jnp.asarray(1.8),
        rho=jnp.asarray(0.5),
        penalty=jnp.asarray(0.0),
        clearance=jnp.asarray(4e-5),
        gait=gait,
        links=jnp.asarray([0.018, 0.019, 0.008, 0.018]),
        theta_bt=jnp.asarray(1.3),
        ok=jnp.asarray(ok),
        grad=jnp.asarray(2 * (z - z_opt)),
        grad_impact=jnp.asarray(2 * (z - z_opt)),
        grad_rigid=jnp.zeros(4),
        grad_rho=jnp.zeros(4),
        grad_clearance=jnp.zeros(4),
        dx_dz=jnp.zeros((4, 10)),
    )


def _parts_evaluation(z, x0, spec):
    """A stand-in for the jitted evaluation: parts that depend on z, x0 and the temperature only,
    weighed under ``spec`` as the real one is."""
    z, x0 = jnp.asarray(z, jnp.float64), jnp.asarray(x0, jnp.float64)
    gait = PeriodicGait(
        x=x0 + 0.01 * jnp.sum(z),
        residual=jnp.asarray(1e-13),
        converged=jnp.asarray(True),
        multipliers=jnp.zeros(10, jnp.complex128),
        period=jnp.asarray(0.7),
        dissipated=jnp.asarray(0.1),
        advance=jnp.asarray(0.3),
        cot=jnp.asarray(0.017),
        jacobian=jnp.zeros((10, 10)),
    )
    ev = Evaluation(
        objective=jnp.asarray(jnp.nan),
        impact=4.0 + jnp.sum(z**2) + spec.temperature,
        impact_max=jnp.asarray(4.0),
        rigid=jnp.asarray(jnp.nan),  # filled in by the rigid-force program
        rho=0.4 + 0.1 * z[0],
        penalty=jnp.asarray(jnp.nan),
        clearance=jnp.asarray(1e-3),
        gait=gait,
        links=jnp.asarray([0.018, 0.019, 0.008, 0.018]),
        theta_bt=jnp.asarray(1.3),
        ok=jnp.asarray(False),
        grad=jnp.full(4, jnp.nan),
        grad_impact=2 * z,
        grad_rigid=jnp.full(4, jnp.nan),
        grad_rho=jnp.asarray([0.1, 0.0, 0.0, 0.0]),
        grad_clearance=jnp.zeros(4),
        dx_dz=jnp.zeros((4, 10)),
    )
    return objectives._weigh(ev, spec)


def test_evaluation_cache_reuses_the_parts_and_reweighs_them(monkeypatch):
    """A hit (same z, guess, walker, flags, temperature and rho_step) is not re-solved and carries
    the objective and gradient of its own weights; anything that changes the parts is a miss."""
    calls = []

    def jitted(par, config, grad, rho_grad):
        def f(z, x0, base, spec):  # without grad, x0 is the solved gait
            calls.append(np.asarray(z))
            return _parts_evaluation(z, x0 if grad else x0.x, spec)

        return f

    solver = lambda config: lambda x0, p: types.SimpleNamespace(x=x0)  # noqa: E731
    monkeypatch.setattr(objectives, "_jitted", jitted)
    monkeypatch.setattr(objectives, "_jitted_params", lambda par: lambda z, base: None)
    monkeypatch.setattr(objectives.periodic, "jitted_solver", solver)
    # the rigid-comparable force's program: a value and its tangents along (dx*, e_j)
    rigid = lambda par, config: lambda z, x, dx, base: (1.5 + jnp.sum(z), jnp.ones(4))  # noqa: E731
    monkeypatch.setattr(objectives, "_rigid_program", rigid)
    base = default_params(-0.4)
    cache = objectives.EvaluationCache()
    a = ObjectiveSpec.make(w_impact=1.0, w_efficiency=0.0)
    b = ObjectiveSpec.make(w_impact=0.25, w_rigid=0.5, w_efficiency=2.0, w_clearance=0.0)
    z, x0 = np.array([0.1, -0.2, 0.3, 0.0]), np.zeros(10)
    args = (base, None, WalkerConfig(knee="fourbar"))
    ev_a = objectives.evaluate(z, x0, base, a, *args[1:], grad=True, cache=cache)
    ev_b = objectives.evaluate(z, x0, base, b, *args[1:], grad=True, cache=cache)
    assert (len(calls), cache.hits, cache.misses) == (1, 1, 1)
    direct = objectives._weigh(
        dataclasses.replace(_parts_evaluation(z, x0, b), rigid=1.5 + jnp.sum(z), grad_rigid=jnp.ones(4)), b
    )
    for field in ("objective", "penalty", "grad", "impact", "rigid", "rho", "ok"):
        np.testing.assert_array_equal(getattr(ev_b, field), getattr(direct, field), err_msg=field)
    assert float(ev_b.objective) != float(ev_a.objective)
    assert float(ev_b.objective) == pytest.approx(
        0.25 * float(ev_b.impact) + 0.5 * (1.5 + np.sum(z)) + 2.0 * float(ev_b.rho)
    )
    np.testing.assert_allclose(ev_b.grad, 0.25 * 2 * z + 0.5 + 2.0 * np.array([0.1, 0, 0, 0]), rtol=1e-15)
    # an unweighted rigid force is left out, NaN or not
    nan_rigid = dataclasses.replace(direct, rigid=jnp.asarray(jnp.nan), grad_rigid=jnp.full(4, jnp.nan))
    unweighted = objectives._weigh(nan_rigid, a)
    assert bool(unweighted.ok) and np.all(np.isfinite(unweighted.grad))
    misses = [
        (z + 1e-12, x0, a, True),  # another design
        (z, x0 + 1e-12, a, True),  # another guess
        (z, x0, ObjectiveSpec.make(temperature=0.04), True),  # another smooth peak
        (z, x0, ObjectiveSpec.make(rho_step=2e-4), True),  # another rho gradient step
        (z, x0, a, False),  # no gradient
    ]
    for zz, xx, spec, grad in misses:
        objectives.evaluate(zz, xx, base, spec, *args[1:], grad=grad, cache=cache)
    assert (len(calls), cache.hits, len(cache)) == (6, 1, 6)
    objectives.evaluate(z, x0, base.replace(slope=-0.01), a, *args[1:], grad=True, cache=cache)
    assert len(calls) == 7  # another walker


def test_loop_descends_logs_and_stops_early(monkeypatch, tmp_path):
    monkeypatch.setattr(loop, "evaluate", lambda z, x0, *a, **k: _fake_evaluation(z))
    settings = loop.LoopSettings(learning_rate=0.1, max_iters=200, grad_tol=1e-3, patience=1000)
    res = loop.run(
        None, None, None, None, jnp.zeros(10), settings=settings, log_path=tmp_path / "l.jsonl", stream=False
    )
    objs = [h["objective"] for h in res.history]
    assert objs[-1] < objs[0] and res.history[0]["objective"] == pytest.approx(1.39)
    assert "gradient norm" in res.stop_reason and len(objs) < 200
    lines = [json.loads(s) for s in (tmp_path / "l.jsonl").read_text().splitlines()]
    assert len(lines) == len(objs) and {"objective", "grad_norm", "b1", "b4", "z"} <= set(lines[0])
    np.testing.assert_allclose(res.z, [0.5, -0.3, 0.2, 0.1], atol=2e-3)


def test_loop_rejects_failed_designs_and_gives_up_with_the_reason(monkeypatch):
    calls = []

    def fake(z, x0, *a, **k):
        calls.append(np.asarray(z))
        return _fake_evaluation(z, ok=len(calls) == 1)  # only the starting design has a gait

    monkeypatch.setattr(loop, "evaluate", fake)
    with pytest.raises(DesignFailure, match="designs failed; the last: the walker fell"):
        loop.run(
            None, None, None, None, jnp.zeros(10), settings=loop.LoopSettings(max_failures=2), stream=False
        )
    monkeypatch.setattr(loop, "evaluate", lambda z, x0, *a, **k: _fake_evaluation(z, ok=False))
    with pytest.raises(DesignFailure, match="starting design has no periodic gait"):
        loop.run(None, None, None, None, jnp.zeros(10), stream=False)


def test_failure_messages():
    assert failure_message(_fake_evaluation(np.zeros(4))) is None
    assert "fell" in failure_message(_fake_evaluation(np.zeros(4), ok=False))
    # a converged gait whose weighted rigid-comparable force has no strike: said so
    ev = _fake_evaluation(np.zeros(4))
    ev = dataclasses.replace(ev, ok=jnp.asarray(False), rigid=jnp.asarray(jnp.nan))
    assert "rigid-comparable force is not finite" in failure_message(ev)


def _args(**kw):
    ap = argparse.ArgumentParser()
    cli._add_arguments(ap)
    ns = ap.parse_args([])
    for k, v in kw.items():
        setattr(ns, k, v)
    return ns


def test_cli_settings_merge_toml_and_flags(tmp_path):
    toml = tmp_path / "o.toml"
    toml.write_text("[walker]\nslope_deg = -0.8\n[loop]\nmax_iters = 5\nlearning_rate = 0.1\n")
    cfg = cli.settings(_args(config=str(toml), lr=0.3))
    assert cfg["walker"]["slope_deg"] == -0.8 and cfg["loop"] == {"max_iters": 5, "learning_rate": 0.3}
    toml.write_text("[walkr]\nslope_deg = -0.8\n")
    with pytest.raises(ValueError, match="unknown section"):
        cli.settings(_args(config=str(toml)))


def test_cli_rejects_unknown_keys_before_simulating(tmp_path, capsys):
    toml = tmp_path / "o.toml"
    toml.write_text("[objective]\nw_impakt = 1.0\n")
    rc = cli.main(["--config", str(toml), "--out", str(tmp_path / "out")])
    assert rc == 2 and "unknown keys ['w_impakt']" in capsys.readouterr().err


@pytest.mark.parametrize("section", ["walker", "report"])
def test_cli_rejects_unknown_walker_and_report_keys(tmp_path, capsys, section):
    toml = tmp_path / "o.toml"
    toml.write_text(f"[{section}]\nguess_form_deg = -1.0\n")
    rc = cli.main(["--config", str(toml), "--out", str(tmp_path / "out")])
    assert rc == 2 and f"[{section}]: unknown keys ['guess_form_deg']" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["optimize.toml", "optimize_shallow.toml"])
def test_example_toml_parses(name):
    cfg = cli.settings(_args(config=str(cli_example(name))))
    assert cfg["report"]["walk_steps"] == 100
    assert set(cfg["walker"]) <= set(cli.DEFAULTS["walker"])
    assert set(cfg["report"]) <= set(cli.DEFAULTS["report"])


def test_follow_slopes_steps_at_most_max_step_and_ends_on_both_slopes():
    assert follow_slopes(-1.0, -0.6) == pytest.approx([-1.0, -0.8, -0.6])
    s = follow_slopes(-1.0, -0.45, 0.2)
    assert s[0] == -1.0 and s[-1] == -0.45 and len(s) == 4
    assert np.all(np.abs(np.diff(s)) <= 0.2 + 1e-12)
    assert follow_slopes(-0.6, -1.0, 0.25) == pytest.approx([-0.6, -0.8, -1.0])
    assert follow_slopes(-1.0, -1.0) == [-1.0]


def cli_example(name="optimize.toml"):
    from pathlib import Path

    return Path(__file__).resolve().parent.parent / "examples" / name


def test_add_optimize_registers_a_subcommand():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers()
    cli.add_optimize(sub)
    ns = ap.parse_args(["optimize", "--iters", "2", "--no-verify"])
    assert ns.iters == 2 and ns.no_verify and callable(ns.func)


# --- slow: the four-bar walker -------------------------------------------------------------------


@pytest.fixture(scope="module")
def fourbar():
    from jaxwalk.params import WalkerConfig
    from jaxwalk.presets import default_params

    base = default_params(-1.0)
    # the push-only walker of the documented runs (examples/optimize.toml, docs/optimize.md), whose
    # figures the regression pins below come from; the objectives' gradients do not depend on the law
    config = WalkerConfig(knee="fourbar", kneecap_pull=False, scuff_gate=True)
    par = make_parametrization(base)
    spec = ObjectiveSpec.make()
    x0 = gait_guess(base, config)
    return base, config, par, spec, x0


@pytest.fixture(scope="module")
def gradient_check(fourbar):
    """Table I's evaluation with its gradient, and central differences of re-solved gaits at two
    steps (16 solves): FD_STEP for the impact, the rigid-comparable force and the clearance,
    RHO_FD_STEP for rho."""
    from optimize.objectives import evaluate

    base, config, par, spec, x0 = fourbar
    z = np.zeros(4)
    ev = evaluate(z, x0, base, spec, par, config, grad=True)
    assert bool(ev.ok), failure_message(ev)
    fd = {}
    for step, keys in ((FD_STEP, ("impact", "clearance", "rigid")), (RHO_FD_STEP, ("rho",))):
        for key in keys:
            fd[key] = []
        for e in np.eye(4):
            plus, minus = (
                evaluate(z + s * step * e, ev.gait.x, base, spec, par, config, grad=False) for s in (1, -1)
            )
            assert bool(plus.ok) and bool(minus.ok)
            assert max(float(plus.gait.residual), float(minus.gait.residual)) <= 1e-11
            for key in keys:
                fd[key].append((float(getattr(plus, key)) - float(getattr(minus, key))) / (2 * step))
    return ev, fd


def _check(grad, fd, rtol, floor):
    g, f = np.asarray(grad), np.asarray(fd)
    assert np.linalg.norm(f) > floor, f  # the objective does depend on the design
    err = np.abs(g - f) / np.linalg.norm(f)
    assert np.all(err <= rtol), (g, f, err)


@pytest.mark.slow
@pytest.mark.parametrize(
    "key,grad,rtol,floor",
    [
        ("impact", "grad_impact", GRAD_RTOL, 1e-3),  # [body weights per unit z]
        ("rigid", "grad_rigid", GRAD_RTOL, 1e-3),  # [body weights per unit z]
        ("rho", "grad_rho", RHO_RTOL, 1e-3),
        ("clearance", "grad_clearance", GRAD_RTOL, 1e-7),  # [m per unit z]
    ],
)
def test_gradients_match_central_differences_of_resolved_gaits(gradient_check, key, grad, rtol, floor):
    ev, fd = gradient_check
    _check(getattr(ev, grad), fd[key], rtol, floor)


@pytest.mark.slow
def test_combined_gradient_is_the_chain_rule_of_its_checked_parts(gradient_check, fourbar):
    """The combined objective is a scalar function of (impact, rho, clearance), so its gradient is
    the chain rule of the three parts checked above (the stability penalty is off: Table I's rho
    0.557 < rho_max 0.9; the clearance penalty acts if Table I's smooth clearance is below the floor)."""
    ev, _ = gradient_check
    spec = fourbar[3]
    assert float(ev.rho) < float(spec.rho_max)
    deficit_mm = max(float(spec.clearance_min) - float(ev.clearance), 0.0) * 1e3
    assert float(ev.penalty) == pytest.approx(float(spec.w_clearance) * deficit_mm**2, abs=1e-15)
    want = (
        float(spec.w_impact) * np.asarray(ev.grad_impact)
        + float(spec.w_efficiency) * np.asarray(ev.grad_rho)
        - 2.0 * float(spec.w_clearance) * deficit_mm * 1e3 * np.asarray(ev.grad_clearance)
    )
    np.testing.assert_allclose(np.asarray(ev.grad), want, rtol=1e-12, atol=1e-15)


def test_protocol_walks_start_each_slope_from_the_last_converged_gait_before_it(monkeypatch):
    from optimize import report

    gaits = [
        dict(slope_deg=-0.6, converged=True, x=np.full(10, 0.6)),
        dict(slope_deg=-0.55, converged=False, x=np.full(10, np.nan)),
        dict(slope_deg=-0.5, converged=True, x=np.full(10, 0.5)),
        dict(slope_deg=-0.45, converged=True, x=np.full(10, 0.45)),
    ]
    seen = {}

    def fake_q(xs, p, config, slopes):
        seen["x"], seen["on"] = np.asarray(xs)[:, 0], list(slopes)
        return np.asarray(xs)[:, :6], np.asarray(xs)[:, :6]

    def fake_walk(p, config, slopes, q0, qd0, n_steps):
        return [
            dict(slope_deg=s, steps=n_steps if s < -0.47 else 3, stable=s < -0.47, status="x") for s in slopes
        ]

    monkeypatch.setattr(report.continuation, "section_states_to_q", fake_q)
    monkeypatch.setattr(report.continuation, "walk_slopes", fake_walk)
    out = report.protocol_walks(None, None, gaits, 100)
    # -0.6 from its own gait, -0.55 and -0.5 from -0.6's (-0.55 failed), -0.45 from -0.5's
    assert [w["start_deg"] for w in out] == [-0.6, -0.6, -0.6, -0.5]
    assert list(seen["x"]) == [0.6, 0.6, 0.6, 0.5] and seen["on"] == [-0.6, -0.55, -0.5, -0.45]
    assert [w["stable"] for w in out] == [True, True, True, False]
    gaits[0]["converged"] = False  # no converged gait before -0.5: not walked, and said so
    out = report.protocol_walks(None, None, gaits, 100)
    assert [w["status"] for w in out[:3]] == ["no gait to start from"] * 3
    assert out[3]["start_deg"] == -0.5 and seen["on"] == [-0.45]


@pytest.mark.parametrize("slopes", [None, [-0.8, -0.7], [-1.0, -0.9]])
def test_verify_walks_the_design_slope_once(monkeypatch, slopes):
    """The plain walk is the protocol's first walk when the continuation starts at the design slope."""
    from optimize import report

    fourbar_p = types.SimpleNamespace(
        b1=0.018, b2=0.019, b3=0.008, b4=0.018, theta_bt=1.0, slope=math.radians(-1.0)
    )
    gait = types.SimpleNamespace(
        x=jnp.zeros(10),
        residual=0.0,
        spectral_radius=0.5,
        stability=lambda: "stable",
        period=0.7,
        speed=0.46,
        cot=0.017,
    )
    ev = types.SimpleNamespace(
        gait=gait, impact=9.8, impact_max=9.7, rigid=1.8, objective=10.4, clearance=4e-5
    )
    calls = []

    def fake_walk_slopes(p, config, sl, q0, qd0, n_steps):
        calls.append(list(sl))
        return [dict(slope_deg=s, steps=n_steps, stable=True, status="ok") for s in sl]

    def follow(p, c, sl, x0, stream=None):
        return [
            dict(
                slope_deg=s, converged=True, spectral_radius=0.5, stability="stable", cot=0.01, x=np.zeros(10)
            )
            for s in sl
        ]

    monkeypatch.setattr(report, "evaluate", lambda *a, **k: ev)
    monkeypatch.setattr(report, "failure_message", lambda e: None)
    monkeypatch.setattr(report, "descriptors", lambda *a: {})
    monkeypatch.setattr(report.continuation, "follow_gait", follow)
    monkeypatch.setattr(report.continuation, "section_states_to_q", lambda xs, *a: (np.zeros(6), np.zeros(6)))
    monkeypatch.setattr(report.continuation, "walk_slopes", fake_walk_slopes)
    par = types.SimpleNamespace(params=lambda z, base: fourbar_p)
    out = report.verify(
        np.zeros(4), None, par, None, np.zeros(10), spec=ObjectiveSpec.make(), slopes_deg=slopes
    )
    assert out["walk"] == dict(slope_deg=-1.0, steps=100, stable=True, status="ok")
    want = {None: [[-1.0]], (-0.8, -0.7): [[-0.8, -0.7], [-1.0]], (-1.0, -0.9): [[-1.0, -0.9]]}
    assert calls == want[tuple(slopes) if slopes else None]


def test_comparison_table_formats_integer_and_missing_values():
    """Regression: the full run's verification died formatting the (integer) steps walked."""
    from optimize.report import comparison_table

    rows = [
        dict(b1=0.0183, impact=9.8153, rho=0.5567, walk=dict(steps=100), loss_of_stability=None),
        dict(b1=0.0090, impact=float("nan"), rho=0.5666, walk=dict(steps=7)),
    ]
    table = comparison_table(*rows)
    assert "| steps walked (plain adaptive walk) | 100 | 7 |" in table
    assert "| b1 [mm] | 18.300 | 9.000 |" in table
    assert "| impact objective: smooth peak F_n [W] | 9.8153 | - |" in table


@pytest.mark.slow
def test_short_optimisation_run_lowers_the_impact(fourbar, tmp_path):
    """Two Adam iterations of the real loop on the four-bar walker lower the impact objective
    (w_efficiency = w_clearance = 0, rho_gradient off: the gradient is then the whole gradient of the
    objective, the stability penalty being zero at rho ~ 0.56 < rho_max). Slow: measured alone on one
    core of the 2-core CPU, cold cache, 47 s of fixture and 500 s of test (the value-and-gradient
    program's compile and two iterations); a third Adam step (lr 0.25) lost the gait (residual 0.028),
    which is why the run stops at two."""
    base, config, par, _, x0 = fourbar
    spec = ObjectiveSpec.make(w_efficiency=0.0, w_clearance=0.0)
    settings = loop.LoopSettings(max_iters=2, patience=10, rho_gradient=False)
    log = tmp_path / "log.jsonl"
    res = loop.run(base, config, par, spec, x0, settings=settings, log_path=log, stream=False)
    hist = [json.loads(line) for line in log.read_text().splitlines()]
    assert [h["ok"] for h in hist] == [True, True], hist
    first, second = hist[0]["objective"], hist[1]["objective"]
    # regression pin: Table I's impact objective, 9.8153 W (docs/optimize.md, Loop, starting gait,
    # verification)
    assert first == pytest.approx(9.8153, abs=1e-3)
    assert second < first - 1e-3, (first, second)  # Adam step 0.25 in each z: predicted ~0.075 W
    assert float(res.evaluation.objective) == pytest.approx(second, rel=1e-12)
    assert res.history[-1]["grad_norm"] > 0.0


@pytest.mark.slow
def test_short_optimisation_lowers_the_objective(fourbar, tmp_path):
    """Three Adam iterations (lr 0.25) of the combined objective with the rho gradient, the
    clearance penalty off (its gradient is checked above). With the default floor (0.04 mm) Table
    I's smooth clearance (0.0386 mm) starts just inside the penalty, whose gradient then dominates
    although the penalty is worth only 0.002: the first steps go up (measured: 10.374 -> 10.382 ->
    10.380 at lr 0.05; 10.374 -> 10.429 -> 10.415 at lr 0.25, below the start from the fifth
    iterate: the run in docs/optimize_run_clearance/, docs/optimize.md). Without it the first step of
    docs/optimize_run/ went 10.37200 -> 10.31857. Its program compiles for ~10 min on the 2-core CPU,
    hence slow."""
    base, config, par, _, x0 = fourbar
    spec = ObjectiveSpec.make(w_clearance=0.0)
    settings = loop.LoopSettings(max_iters=3, patience=10)
    res = loop.run(
        base, config, par, spec, x0, settings=settings, log_path=tmp_path / "log.jsonl", stream=False
    )
    objs = [h["objective"] for h in res.history if h["ok"]]
    assert len(objs) >= 2 and min(objs[1:]) < objs[0], objs
    assert float(res.evaluation.objective) == pytest.approx(min(objs))
