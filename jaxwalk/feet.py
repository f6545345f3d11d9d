"""Convex feet described by a support function, with closed-form lowest-point contact.

A foot is a convex arc rigidly fixed to the tibia. In the tibia frame (coordinates equal world
coordinates when theta_t = 0: x forward, y up, tibia along -y) its outward normal at the boundary point
``p(psi)`` has direction angle ``psi`` (``e(psi) = (sin psi, -cos psi)``; psi = 0 points down the tibia,
positive psi rotates towards the toe). With the support function

    h(psi) = sqrt(a^2 sin^2 psi + b^2 cos^2 psi) + sum_j c_j psi^j,

the boundary point is ``p(psi) = h e(psi) + h'(psi) e'(psi)`` and the radius of curvature is
``rho = h + h''`` (convex iff rho > 0). A circle (a = b = R, c = 0) and an ellipse (c = 0) are special
cases; a user's point set is fitted by a circle plus the polynomial (:func:`foot_from_points`).

The foot spans psi in [psi_heel, psi_toe]; it is placed so that its heel end sits at ``foot_heel``
relative to the ankle (the lab's arc: chord from the ankle forward, arc below the chord). On a ground
of normal (0, 1) the lowest foot point of a tibia at angle theta_t has normal angle ``-theta_t``, so the
contact point is ``p(clip(-theta_t, psi_heel, psi_toe))`` - in closed form, and differentiable in the
foot's parameters. Outside the arc's range the contact is the heel or toe corner.
"""

from __future__ import annotations

from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np

from jaxwalk._trig import sincos
from jaxwalk.fourbar import rot
from jaxwalk.params import N_FOOT_COEFFS, WalkerParams


def support(psi, p: WalkerParams):
    """Support function h(psi) of the foot about its origin [m]."""
    s, c = sincos(psi)
    ellipse = jnp.sqrt((p.foot_a * s) ** 2 + (p.foot_b * c) ** 2)
    return ellipse + jnp.polyval(p.foot_coeffs[::-1], psi)


def boundary_point(psi, p: WalkerParams):
    """Boundary point p(psi) of the foot relative to its origin, tibia frame [m], shape (2,)."""
    h, dh = jax.jvp(lambda s: support(s, p), (psi,), (jnp.ones_like(psi),))
    s, c = sincos(psi)
    return h * jnp.stack([s, -c], axis=-1) + dh * jnp.stack([c, s], axis=-1)  # h unit(psi) + h' unit'(psi)


def radius_of_curvature(psi, p: WalkerParams):
    """rho(psi) = h + h'' [m]; the foot is convex iff rho > 0 on its range."""
    d2 = jax.grad(jax.grad(lambda s: support(s, p)))
    return support(psi, p) + jax.vmap(d2)(jnp.atleast_1d(psi)).reshape(jnp.shape(psi))


def origin(p: WalkerParams):
    """Support-function origin relative to the ankle in the tibia frame [m] (heel at foot_heel)."""
    return p.foot_heel - boundary_point(p.foot_psi_heel, p)


def contact_psi(theta_t, p: WalkerParams):
    """Normal angle (tibia frame) of the foot's lowest point for tibia angle theta_t [rad]."""
    return jnp.clip(-theta_t, p.foot_psi_heel, p.foot_psi_toe)


def foot_point(ankle, theta_t, psi, p: WalkerParams):
    """World position of the foot's material point with normal angle ``psi`` [m]."""
    return ankle + rot(theta_t, origin(p) + boundary_point(psi, p))


def lowest_point(ankle, theta_t, p: WalkerParams):
    """World position of the foot's lowest point (closest to the ground) [m], shape (2,)."""
    return foot_point(ankle, theta_t, contact_psi(theta_t, p), p)


def outline(p: WalkerParams, n: int = 41):
    """(n, 2) boundary points heel to toe in the tibia frame, relative to the ankle (for drawing)."""
    s = jnp.linspace(p.foot_psi_heel, p.foot_psi_toe, n)
    return origin(p) + jax.vmap(lambda x: boundary_point(x, p))(s)


# ---------------------------------------------------------------------------------------------
# Constructors and checks (host side)
# ---------------------------------------------------------------------------------------------


def ellipse_foot(a: float, b: float, half_angle: float) -> dict:
    """Foot fields for an elliptic arc (semi-axis a forward, b along the tibia), heel at the ankle."""
    return dict(
        foot_a=a,
        foot_b=b,
        foot_coeffs=np.zeros(N_FOOT_COEFFS),
        foot_psi_heel=-half_angle,
        foot_psi_toe=half_angle,
        foot_heel=np.zeros(2),
    )


def _check_polyline_convex(pts: np.ndarray) -> None:
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3:
        raise ValueError("a foot point set must be an (N, 2) array with N >= 3, heel to toe")
    if not np.all(np.isfinite(pts)):
        raise ValueError("the foot point set contains NaN or inf")
    edges = np.diff(pts, axis=0)
    if np.any(np.hypot(*edges.T) == 0):
        raise ValueError("the foot point set has repeated consecutive points")
    cross = edges[:-1, 0] * edges[1:, 1] - edges[:-1, 1] * edges[1:, 0]
    if np.any(cross <= 0):
        i = int(np.argmax(cross <= 0)) + 1
        raise ValueError(
            f"foot point set is not convex at point {i} {pts[i].tolist()}: walking heel to toe the "
            "sole must turn counter-clockwise (bulge towards the ground) at every point"
        )
    ang = np.unwrap(np.arctan2(edges[:, 1], edges[:, 0]))
    if ang[-1] - ang[0] >= np.pi:
        raise ValueError("foot point set turns by more than 180 deg: not the sole of a foot")


def _vertex_normal_angles(pts: np.ndarray) -> np.ndarray:
    """Outward normal angle at every point of a convex polyline (heel to toe) [rad].

    An edge's normal bisects the arc between its end points; a point's normal is the average of its
    two edges' normals, each weighted by the *other* edge's length, and the end points' normals are
    extrapolated the same way. All three are exact for points on a circle, however spaced.
    """
    edges = np.diff(pts, axis=0)
    lengths = np.hypot(*edges.T)
    normals = np.column_stack([edges[:, 1], -edges[:, 0]])  # edge rotated clockwise = outward
    psi_e = np.unwrap(np.arctan2(normals[:, 0], -normals[:, 1]))
    psi_v = np.empty(len(pts))
    psi_v[1:-1] = (lengths[1:] * psi_e[:-1] + lengths[:-1] * psi_e[1:]) / (lengths[:-1] + lengths[1:])
    psi_v[0] = psi_e[0] - (psi_e[1] - psi_e[0]) * lengths[0] / (lengths[0] + lengths[1])
    psi_v[-1] = psi_e[-1] + (psi_e[-1] - psi_e[-2]) * lengths[-1] / (lengths[-1] + lengths[-2])
    return psi_v


def foot_from_points(points, degree: int = N_FOOT_COEFFS - 1) -> dict:
    """Fit a smooth convex foot to a user's point set.

    The support function is taken about the points' best-fit circle centre: a circle of that radius
    plus a polynomial in psi, fitted to the support values at the points' own normal angles. The heel
    end is the fitted curve's point with the first point's normal (it coincides with the first point
    for points on a circle).

    Args:
        points: (N, 2) sole points heel to toe, in the tibia frame relative to the ankle [m]
            (x forward, y up; the tibia points along -y).
        degree: degree of the polynomial correction of the support function (<= 4; at most N - 1
            is used).
    Returns:
        dict of the ``foot_*`` fields of :class:`~jaxwalk.params.WalkerParams`.
    Raises:
        ValueError: if the points are not a convex sole, or if the fitted curve is not convex.
    """
    pts = np.asarray(points, dtype=float)
    _check_polyline_convex(pts)
    if not 0 <= degree < N_FOOT_COEFFS:
        raise ValueError(f"degree must be in [0, {N_FOOT_COEFFS - 1}]")
    # algebraic circle fit: x^2 + y^2 = 2 cx x + 2 cy y + k
    A = np.column_stack([2 * pts[:, 0], 2 * pts[:, 1], np.ones(len(pts))])
    cx, cy, k = np.linalg.lstsq(A, (pts**2).sum(1), rcond=None)[0]
    centre = np.array([cx, cy])
    radius = float(np.sqrt(k + cx**2 + cy**2))
    # Support values at the points' own normals (not the max over points on a grid of angles: that
    # underestimates h by R (1 - cos(dpsi / 2)) between points).
    psi_v = _vertex_normal_angles(pts)
    e = np.column_stack([np.sin(psi_v), -np.cos(psi_v)])
    h = ((pts - centre) * e).sum(axis=1)
    V = np.vander(psi_v, min(degree, len(pts) - 1) + 1, increasing=True)
    c = np.linalg.lstsq(V, h - radius, rcond=None)[0]
    coeffs = np.zeros(N_FOOT_COEFFS)
    coeffs[: len(c)] = c
    fields = dict(
        foot_a=radius,
        foot_b=radius,
        foot_coeffs=coeffs,
        foot_psi_heel=float(psi_v[0]),
        foot_psi_toe=float(psi_v[-1]),
    )
    # place the support-function origin at the fitted centre: heel = centre + p(psi_heel)
    shape = SimpleNamespace(**{name: jnp.asarray(v, dtype=jnp.float64) for name, v in fields.items()})
    fields["foot_heel"] = centre + np.asarray(boundary_point(shape.foot_psi_heel, shape))
    _check_convex_fields(fields)
    return fields


def _check_convex_fields(f: dict) -> None:
    check_convex(SimpleNamespace(**{k: jnp.asarray(v, dtype=jnp.float64) for k, v in f.items()}))


@jax.jit
def _curvature_samples(heel, toe, a, b, coeffs):
    """(psi, rho) on 257 points of [heel, toe]: one compiled call (op by op this took ~20 ms, most of
    a parameter validation)."""
    s = jnp.linspace(heel, toe, 257)
    return s, radius_of_curvature(s, SimpleNamespace(foot_a=a, foot_b=b, foot_coeffs=coeffs))


def check_convex(p) -> None:
    """Raise ``ValueError`` unless the foot is a convex arc (rho > 0 on [psi_heel, psi_toe])."""
    heel, toe = float(p.foot_psi_heel), float(p.foot_psi_toe)
    if not heel < toe:
        raise ValueError(f"foot_psi_heel ({heel:.4g}) must be smaller than foot_psi_toe ({toe:.4g})")
    if toe - heel >= np.pi:
        raise ValueError("the foot's normal range (psi_toe - psi_heel) must be below 180 deg")
    s, rho = _curvature_samples(
        jnp.float64(heel),
        jnp.float64(toe),
        jnp.asarray(p.foot_a),
        jnp.asarray(p.foot_b),
        jnp.asarray(p.foot_coeffs),
    )
    s, rho = np.asarray(s), np.asarray(rho)
    if not np.all(np.isfinite(rho)) or np.any(rho <= 0):
        i = int(np.argmax(~(rho > 0)))
        raise ValueError(
            f"foot (foot_a, foot_b, foot_coeffs) is not convex: radius of curvature h + h'' = "
            f"{rho[i]:.3g} m <= 0 at psi = {float(s[i]):.3f} rad"
        )
