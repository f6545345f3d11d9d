"""Periodic gaits of the default walkers at -1 deg: residual, drift, energy identity, IFT gradients.

One compiled function per knee serves every check: ``jax.jvp`` of the periodic-gait solve along a
parameter direction returns the gait (fixed point, multipliers, period, energy) and the implicit
derivative of its period; the central differences re-solve with the same function. The pin walker runs
in the default suite (a few minutes of compilation with a cold cache); the four-bar walker is
``slow`` (its solver compiles for much longer; ``python -m pytest -q -m slow``).
"""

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
FD_STEPS = {"slope": 5e-6, "b1": 5e-7}  # [rad], [m] central-difference steps h (and 2h, Richardson)


def solver(cfg):
    """jit of (x0, p, direction) -> (gait, d period / d p along direction) by forward mode."""

    def run(x0, p, direction):
        f = lambda q: periodic.periodic_gait(x0, q, cfg)  # noqa: E731
        g, dg = jax.jvp(f, (p,), (direction,))
        return g, dg.period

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


def check_gradient(run, g, p, name):
    """The IFT derivative of the period along ``name`` and central differences of re-solved gaits.

    Richardson extrapolation of the central differences at h and 2h, (4 D(h) - D(2h)) / 3, removes
    their O(h^2) error (measured on the pin walker along the slope: D(1e-4) is 4e-3 and D(1e-5)
    7e-6 away from the implicit derivative), leaving O(h^4) and the re-solves' residual (1e-11) / h.
    """
    d = direction(p, name)
    _, grad = run(g.x, p, d)
    val = float(getattr(p, name))

    def central(h):
        plus, _ = run(g.x, p.replace(**{name: val + h}), d)
        minus, _ = run(g.x, p.replace(**{name: val - h}), d)
        assert bool(plus.converged) and bool(minus.converged)
        return (float(plus.period) - float(minus.period)) / (2 * h)

    h = FD_STEPS[name]
    return float(grad), (4.0 * central(h) - central(2 * h)) / 3.0


@pytest.fixture(scope="module")
def pin():
    p = default_params(-1.0)
    cfg = WalkerConfig(knee="pin")
    run = solver(cfg)
    g, _ = run(periodic.section_guess(p, cfg), p, direction(p, "slope"))
    return p, cfg, run, g


def test_pin_periodic_gait_residual_stability_energy(pin):
    p, cfg, _, g = pin
    check_gait(g, p)


def test_pin_twenty_steps_from_the_fixed_point_stay_on_it(pin):
    p, cfg, _, g = pin
    check_drift(g, p, cfg)


def test_pin_implicit_gradient_wrt_slope_and_b1(pin):
    p, cfg, run, g = pin
    grad, fd = check_gradient(run, g, p, "slope")
    assert abs(grad) > 1e-2  # the period does depend on the slope
    assert abs(grad / fd - 1.0) <= GRAD_RTOL, (grad, fd)
    # the pin knee has no four-bar: the derivative along b1 is exactly zero
    _, db1 = run(g.x, p, direction(p, "b1"))
    assert float(db1) == 0.0


@pytest.mark.slow
def test_fourbar_periodic_gait_drift_energy_and_gradients():
    p = default_params(-1.0)
    cfg = WalkerConfig(knee="fourbar")
    run = solver(cfg)
    g, _ = run(periodic.section_guess(p, cfg), p, direction(p, "slope"))
    check_gait(g, p)
    check_drift(g, p, cfg)
    for name in ("slope", "b1"):
        grad, fd = check_gradient(run, g, p, name)
        assert abs(grad) > 1e-3, (name, grad)
        assert abs(grad / fd - 1.0) <= GRAD_RTOL, (name, grad, fd)
