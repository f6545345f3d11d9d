"""Equations of motion by automatic differentiation (paper eq. 12 without constraints).

With ``r(q)`` the stacked coordinates of every inertial element and ``w`` their masses/inertias
(:mod:`jaxwalk.kinematics`), velocities are ``rdot = J qd`` with ``J = dr/dq`` and accelerations
``rddot = J qdd + gamma`` with the convective term ``gamma = d^2 r/dq^2 [qd, qd]`` (a forward-over-
forward derivative). Projecting Newton's law on J (Kane's method) gives

    M(q) qdd + b(q, qd) = Q_gravity + Q,   M = J^T W J,   b = J^T W gamma,   Q_gravity = J^T W g,

which is exactly Lagrange's equations for T = 0.5 rdot^T W rdot. No equation is derived by hand.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxwalk.kinematics import inertial_coords, inertial_gravity, inertial_weights
from jaxwalk.params import WalkerParams


def mass_matrix_terms(q, qd, p: WalkerParams, knee: str):
    """Mass matrix, velocity-product (Coriolis/centrifugal) and gravity terms.

    Args:
        q, qd: generalized coordinates and velocities, shape (6,).
    Returns:
        (M (6, 6) [kg, kg m, kg m^2], bias b (6,) such that M qdd + b = forces, Q_gravity (6,)).
    """
    r = lambda x: inertial_coords(x, p, knee)  # noqa: E731
    jac = jax.jacfwd(r)(q)
    gamma = jax.jvp(lambda x: jax.jvp(r, (x,), (qd,))[1], (q,), (qd,))[1]
    w = inertial_weights(p)
    wj = w[:, None] * jac
    return jac.T @ wj, wj.T @ gamma, wj.T @ inertial_gravity(p)


def mass_matrix(q, p: WalkerParams, knee: str):
    """Mass matrix M(q) = J^T W J alone (6, 6), without the velocity-product term's second derivatives."""
    jac = jax.jacfwd(lambda x: inertial_coords(x, p, knee))(q)
    return jac.T @ (inertial_weights(p)[:, None] * jac)


def kinetic_energy(q, qd, p: WalkerParams, knee: str):
    """Kinetic energy [J]."""
    rdot = jax.jvp(lambda x: inertial_coords(x, p, knee), (q,), (qd,))[1]
    return 0.5 * jnp.sum(inertial_weights(p) * rdot**2)


def potential_energy(q, p: WalkerParams, knee: str):
    """Gravitational potential energy in the slope frame [J] (zero at the origin)."""
    return -jnp.sum(inertial_weights(p) * inertial_gravity(p) * inertial_coords(q, p, knee))
