"""Convex feet by support function: geometry, lowest point, fitting a point set, convexity checks."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxwalk import feet, presets
from jaxwalk.fourbar import rot, unit

POINT_TOL = 1e-14  # [m] identities of ~0.1 m vectors, exact up to float64 rounding
N_DENSE = 20001  # outline samples for the brute-force minimum (d psi ~ 4e-5 rad)
# Brute force vs closed form: the nearest sample is within d psi / 2 of the true lowest point, so its
# height differs by <= rho (d psi / 2)^2 / 2 ~ 1e-10 m and its position by <= rho d psi / 2 ~ 3e-6 m.
LOWEST_Y_TOL = 1e-9  # [m]
LOWEST_X_TOL = 1e-5  # [m]
FIT_TOL = 1e-9  # [m] fitting points that lie exactly on a circle: exact up to least-squares rounding
# [m] the end normals are extrapolated from the last two edges: exact for even spacing, second order
# otherwise (~4e-8 m for 40 randomly spaced points on the lab's arc)
FIT_END_TOL = 1e-6
FD_STEP = 1e-6  # [m] central-difference step in foot_a (~1e-5 of it)
FD_TOL = 1e-8  # [m/m] truncation ~ h^2 / R^2 ~ 1e-10, rounding ~ 1e-17 / h ~ 1e-11
ANKLE = jnp.array([0.13, 0.41])  # an arbitrary ankle position [m]


@pytest.fixture(scope="module")
def circle():
    """The lab's foot: circular arc R = 0.12 m, half-angle 0.3662 rad, heel at the ankle."""
    return presets.from_lab_factors("A")


@pytest.fixture(scope="module")
def ellipse(circle):
    return circle.replace(**feet.ellipse_foot(0.15, 0.07, 0.5))


def _arc_points(radius, half_angle, psis):
    """Points of the lab's arc at normal angles ``psis``: centre chosen so the heel is the ankle."""
    centre = -radius * np.array([math.sin(-half_angle), -math.cos(-half_angle)])
    return centre, centre + radius * np.column_stack([np.sin(psis), -np.cos(psis)])


def test_circle_boundary_and_heel_at_ankle(circle):
    R = float(circle.foot_a)
    psis = jnp.linspace(circle.foot_psi_heel, circle.foot_psi_toe, 33)
    pts = jax.vmap(lambda s: feet.boundary_point(s, circle))(psis)
    np.testing.assert_allclose(jnp.linalg.norm(pts, axis=-1), R, atol=POINT_TOL)
    # the outward normal at p(psi) is e(psi): for a circle p = R e(psi)
    np.testing.assert_allclose(pts, R * unit(psis), atol=POINT_TOL)
    heel = feet.origin(circle) + feet.boundary_point(circle.foot_psi_heel, circle)
    np.testing.assert_allclose(heel, circle.foot_heel, atol=POINT_TOL)
    np.testing.assert_allclose(circle.foot_heel, [0.0, 0.0])  # the lab's ankle sits at the heel end


def _brute_force_lowest(p, theta_t):
    world = ANKLE + rot(theta_t, feet.outline(p, N_DENSE))
    return np.asarray(world[int(jnp.argmin(world[:, 1]))]), float(world[:, 1].min())


@pytest.mark.parametrize("foot", ["circle", "ellipse"])
@pytest.mark.parametrize("theta_t", [-0.3, -0.1, 0.0, 0.15, 0.35, -0.7, 0.9])
def test_lowest_point_is_the_minimum_height(foot, theta_t, request):
    """Within the arc (|theta_t| < half-angle) the tangent point; outside it, the heel or toe corner."""
    p = request.getfixturevalue(foot)
    lowest = np.asarray(feet.lowest_point(ANKLE, theta_t, p))
    sample, y_min = _brute_force_lowest(p, theta_t)
    assert lowest[1] <= y_min + POINT_TOL  # nothing on the outline is lower
    assert abs(lowest[1] - y_min) < LOWEST_Y_TOL
    assert abs(lowest[0] - sample[0]) < LOWEST_X_TOL


def test_ellipse_boundary_is_an_ellipse(ellipse):
    psis = jnp.linspace(ellipse.foot_psi_heel, ellipse.foot_psi_toe, 33)
    pts = jax.vmap(lambda s: feet.boundary_point(s, ellipse))(psis)
    a, b = float(ellipse.foot_a), float(ellipse.foot_b)
    np.testing.assert_allclose((pts[:, 0] / a) ** 2 + (pts[:, 1] / b) ** 2, 1.0, atol=1e-13)


@pytest.mark.parametrize("spacing", ["uniform", "random"])
def test_foot_from_points_recovers_a_circle_arc(circle, spacing):
    R, half = 0.12, 0.3662
    if spacing == "uniform":
        psis = np.linspace(-half, half, 40)
    else:
        psis = np.sort(np.r_[-half, np.random.default_rng(2).uniform(-half, half, 38), half])
    centre, pts = _arc_points(R, half, psis)
    fields = feet.foot_from_points(pts)
    q = circle.replace(**fields)
    assert abs(float(q.foot_a) - R) < FIT_TOL
    np.testing.assert_allclose(feet.origin(q), centre, atol=FIT_TOL)
    # the fitted curve is the circle, from the first point to the last
    outline = np.asarray(feet.outline(q, 200))
    np.testing.assert_allclose(np.hypot(*(outline - centre).T), R, atol=FIT_TOL)
    np.testing.assert_allclose(outline[[0, -1]], pts[[0, -1]], rtol=0, atol=FIT_END_TOL)


def test_foot_from_points_rejects_zigzag():
    x = np.linspace(0.0, 0.1, 9)
    y = -0.01 * (np.arange(9) % 2)
    with pytest.raises(ValueError, match="not convex"):
        feet.foot_from_points(np.column_stack([x, y]))


def test_foot_from_points_rejects_nan():
    _, pts = _arc_points(0.12, 0.3662, np.linspace(-0.3662, 0.3662, 10))
    pts[4, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        feet.foot_from_points(pts)


def test_check_convex_rejects_negative_curvature(circle):
    bad = circle.replace(foot_coeffs=[0.0, 0.0, -0.12, 0.0, 0.0])  # rho = h + h'' = 0.12 - 0.24 < 0
    with pytest.raises(ValueError, match="not convex"):
        feet.check_convex(bad)
    feet.check_convex(circle)


@pytest.mark.parametrize("theta_t", [-0.2, 0.1])
def test_lowest_point_gradient_wrt_foot_a(circle, theta_t):
    def f(a):
        return feet.lowest_point(ANKLE, theta_t, circle.replace(foot_a=a))

    a0 = float(circle.foot_a)
    fd = (f(a0 + FD_STEP) - f(a0 - FD_STEP)) / (2 * FD_STEP)
    for grad in (jax.jacfwd(f)(a0), jax.jacrev(f)(a0)):
        assert np.all(np.isfinite(grad))
        np.testing.assert_allclose(grad, fd, atol=FD_TOL)
    assert np.abs(fd).max() > 1e-3  # the check is not vacuous
