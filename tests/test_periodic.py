"""Periodic gaits of the default walkers at -1 deg: residual, drift, energy identity, IFT gradients.

Two compiled functions per knee: the solver of ``jaxwalk gait`` (:func:`jaxwalk.periodic.solve`, shared
with the command's test) for the gait and the re-solves of the central differences, and ``jax.jvp`` of
the periodic-gait solve along a parameter direction for the implicit derivative of the step period.
The pin walker's gait, drift, energy and command tests run in the default suite (one solver
compilation, about a minute with a cold cache); the implicit-gradient checks and the four-bar walker are
``slow`` (``python -m pytest -q -m slow``): each adds compilations of 2-4 min on 2 cores.
"""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxwalk import periodic
from jaxwalk.params import WalkerConfig
from jaxwalk.presets import default_params

RESIDUAL_TOL = 1e-9  # issue requirement
DRIFT_TOL = 1e-6  # 20 steps from the fixed point stay within this of it
ENERGY_RTOL = 1e-3  # COT = sin|slope| on a periodic gait
GRAD_RTOL = 1e-5  # implicit gradient vs central differences of re-solved fixed points
# central-difference steps [rad], [m]: small enough to resolve the discrete map (see check_gradient)
FD_STEPS = {"slope": 3e-7, "b1": 1e-8}


@functools.cache
def derivative(cfg):
    """jit of (x0, p, direction) -> d period / d p along direction (implicit, forward mode)."""

    def run(x0, p, direction):
        f = lambda q: periodic.periodic_gait(x0, q, cfg).period  # noqa: E731
        return jax.jvp(f, (p,), (direction,))[1]

    return jax.jit(run)


def direction(p, name):
    zero = jax.tree.map(jnp.zeros_like, p)
    return zero.replace(**{name: 1.0})


def check_gait(g, p):
    assert bool(g.converged) and float(g.residual) <= RESIDUAL_TOL
    lam = np.asarray(g.multipliers)
    assert lam.shape == (10,) and np.all(np.isfinite(lam))
    assert float(g.spectral_radius) < 1.0 and g.stability() == "stable"
    # the section removes translation and the section constraint: no multiplier at 1 remains
    assert np.min(np.abs(np.abs(lam) - 1.0)) > 1e-3
    sin = math.sin(abs(float(p.slope)))
    assert abs(float(g.cot) / sin - 1.0) <= ENERGY_RTOL, (float(g.cot), sin)
    assert 0.6 < float(g.period) < 0.9 and 0.25 < float(g.advance) < 0.45


def check_drift(g, p, cfg):
    xs = periodic.iterate(g.x, p, cfg, 20)
    assert np.all(np.isfinite(xs))
    assert np.max(np.abs(xs - np.asarray(g.x))) <= DRIFT_TOL


def check_gradient(g, p, cfg, name):
    """The IFT derivative of the period along ``name`` and central differences of re-solved gaits.

    The implicit derivative is the exact derivative of the discrete (fixed-step) step map. That map
    is smooth but wrinkled on a fine scale: the ground force ramps up (and, at toe-off, down) with an
    e-fold time of ~2e-5 s, shorter than the 1e-4 s step, so the map's value depends on where a ramp
    falls on the time grid, with a small amplitude (the period ripples by ~4e-8 s) but a short period.
    Measured on the fixed-step map (0.1 ms throughout; the graded map takes the same 0.1 ms steps
    through the strikes) on the pin walker along the slope: central differences of re-solved gaits are 0.85 %,
    0.17 %, 0.05 %, 0.015 % off the implicit derivative at h = 1e-4, 3e-5, 1e-5, 1e-6 rad and
    7e-8, 1e-7, 5e-7, 2e-6 at 3e-7, 1e-7, 3e-8, 1e-8 (the last ones limited by the re-solves' 1e-13
    residuals); on the push-only four-bar walker along b1 (-14.0009 s/m): 2.4e-5, 2.6e-6, 1.2e-6 at
    h = 1e-7, 3e-8, 1e-8 m, and on the default one (the paper's kneecap law, -9.03922 s/m): 1.3e-4,
    1.2e-5, 1.0e-6. So the differences use h = 3e-7 rad (slope) and 1e-8 m (b1), where they resolve the
    discrete map.
    """
    grad = derivative(cfg)(g.x, p, direction(p, name))
    val = float(getattr(p, name))
    h = FD_STEPS[name]
    plus = periodic.solve(p.replace(**{name: val + h}), cfg, g.x)
    minus = periodic.solve(p.replace(**{name: val - h}), cfg, g.x)
    assert bool(plus.converged) and bool(minus.converged)
    return float(grad), (float(plus.period) - float(minus.period)) / (2 * h)


@pytest.fixture(scope="module")
def pin():
    p = default_params(-1.0)
    cfg = WalkerConfig(knee="pin")
    return p, cfg, periodic.solve(p, cfg)


def test_pin_periodic_gait_residual_stability_energy(pin):
    p, cfg, g = pin
    check_gait(g, p)


def test_pin_twenty_steps_from_the_fixed_point_stay_on_it(pin):
    p, cfg, g = pin
    check_drift(g, p, cfg)


def test_pin_graded_steps_match_fixed_steps(pin):
    """The step map's graded steps (:func:`jaxwalk.step_map.step_size`) against fixed 0.1 ms steps from
    the gait's fixed point. Measured: 1143 against 7768 integration steps, the fixed-step map 4.5e-7 from
    the fixed point (its period 6e-8 s), the Jacobians' spectral radii 0.3018 / 0.3087 (both 0.1 ms
    through the heel strike; with 0.05 / 0.025 ms fixed steps it is 0.3032 / 0.3037)."""
    from jaxwalk import step_map as sm

    p, cfg, g = pin
    fixed = jax.jit(lambda x, p: sm.step_record(x, p, cfg, sm.FIXED_STEPS, graded=False))(g.x, p)
    graded = periodic.jitted_step_record(cfg)(g.x, p)
    assert bool(fixed["found"]) and int(fixed["status"]) == 0
    assert float(jnp.max(jnp.abs(fixed["x_next"] - g.x))) < 5e-6
    assert abs(float(fixed["period"]) - float(g.period)) < 1e-6
    assert int(graded["steps"]) < 0.2 * int(fixed["steps"])


def test_pin_step_map_is_smooth_in_the_slope(pin):
    """The step period over slopes 2e-6 rad apart is a parabola to rounding (measured: 1.7e-12 s fit
    residual). With the section at y = 0 (inside the ground force's steep ramp) it was 1e-9..4e-9 s
    (with either touchdown interpolation): a roughness that broke central differences."""
    p, cfg, g = pin
    rec = periodic.jitted_step_record(cfg)
    ds = 2e-6 * np.arange(-3, 4)
    period = np.array([float(rec(g.x, p.replace(slope=float(p.slope) + d))["period"]) for d in ds])
    fit = np.polyval(np.polyfit(ds, period, 2), ds)
    assert np.max(np.abs(period - fit)) < 1e-10


@pytest.mark.slow  # the jvp of the solve is a second large compilation (100 s at e4ef46a, one process)
def test_pin_implicit_gradient_wrt_slope_and_b1(pin):
    p, cfg, g = pin
    grad, fd = check_gradient(g, p, cfg, "slope")
    assert abs(grad) > 1e-2  # the period does depend on the slope
    assert abs(grad / fd - 1.0) <= GRAD_RTOL, (grad, fd)
    # the pin knee has no four-bar: the derivative along b1 is exactly zero
    assert float(derivative(cfg)(g.x, p, direction(p, "b1"))) == 0.0


def test_gait_command_prints_and_writes_the_gait(pin, tmp_path, capsys):
    import json

    from jaxwalk import cli

    p, cfg, g = pin
    assert cli.main(["gait", "--knee", "pin", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "spectral radius" in out and "stable" in out and "energy identity" in out
    s = json.loads((tmp_path / "gait_pin.json").read_text())
    assert s["converged"] and s["residual"] <= RESIDUAL_TOL and len(s["multiplier_abs"]) == 10
    np.testing.assert_allclose(s["period"], float(g.period), rtol=1e-9)
    d = s["descriptors"]
    assert all(np.isfinite(v) for v in d.values())
    # the simulated steps repeat the periodic gait: their period is the map's, to the 1 ms sampling
    assert abs(d["period"] - s["period"]) < 2e-3 and abs(d["cot"] / s["sin_slope"] - 1) < 1e-2


@pytest.mark.slow
def test_fourbar_periodic_gait_drift_energy_and_gradients():
    """~4 min on 2 cores at e4ef46a, mostly compilation (237 s in one process). Before jaxwalk/_xla.py
    switched XLA:CPU's fusion emitters off, six runs in a row died by SIGSEGV (a stack overflow in XLA's
    JIT linker, found with gdb); with the flag it passed (1021 s, before the solver's program shrank)."""
    p = default_params(-1.0)
    cfg = WalkerConfig(knee="fourbar")
    g = periodic.solve(p, cfg)
    check_gait(g, p)
    check_drift(g, p, cfg)
    for name in ("slope", "b1"):
        grad, fd = check_gradient(g, p, cfg, name)
        assert abs(grad) > 1e-3, (name, grad)
        assert abs(grad / fd - 1.0) <= GRAD_RTOL, (name, grad, fd)
