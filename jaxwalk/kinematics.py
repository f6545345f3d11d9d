"""Positions of every body of the walker as functions of the generalized coordinates (eq. 1).

``q = [x_h, y_h, theta_1f, theta_1k, theta_2f, theta_2k]`` in the slope frame. Both knees go through
:func:`jaxwalk.fourbar.knee_map`, so nothing here branches on the knee kind except through the static
``knee`` argument.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp

from jaxwalk import feet
from jaxwalk._trig import sincos
from jaxwalk.fourbar import knee_map, unit
from jaxwalk.params import WalkerParams

N_DOF = 6
#: number of inertial coordinates: hip (x, y) and per leg femur (x, y, angle), tibia (x, y, angle)
N_INERTIAL = 14


def normal(a):
    """Forward normal of a link at angle ``a``: ``(cos a, sin a)`` (d unit(a) / da)."""
    s, c = sincos(a)
    return jnp.stack([c, s], axis=-1)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class LegPose:
    """World positions of one leg [m] and its tibia angle [rad]."""

    hip: jax.Array
    knee_f: jax.Array  # femur's knee point (the JK knee; the 4B ICR at phi = 0)
    knee_t: jax.Array  # tibia's knee point (equals knee_f for the pin knee)
    ankle: jax.Array
    femur_com: jax.Array
    tibia_com: jax.Array
    theta_f: jax.Array
    theta_t: jax.Array
    theta_k: jax.Array


def leg_pose(hip, theta_f, theta_k, p: WalkerParams, knee: str) -> LegPose:
    """Pose of one leg from the hip position, femur angle and kneecap angle."""
    theta_t, dk = knee_map(theta_f, theta_k, p, knee)
    knee_f = hip + p.L_f * unit(theta_f)
    knee_t = knee_f + dk
    return LegPose(
        hip=hip,
        knee_f=knee_f,
        knee_t=knee_t,
        ankle=knee_t + p.L_t * unit(theta_t),
        femur_com=hip + (p.L_f - p.l_f) * unit(theta_f),
        tibia_com=knee_t + p.l_ty * unit(theta_t) + p.l_tx * normal(theta_t),
        theta_f=theta_f,
        theta_t=theta_t,
        theta_k=theta_k,
    )


def legs(q, p: WalkerParams, knee: str) -> tuple[LegPose, LegPose]:
    """Poses of leg 1 and leg 2 from ``q`` (shape (6,))."""
    hip = q[0:2]
    return leg_pose(hip, q[2], q[3], p, knee), leg_pose(hip, q[4], q[5], p, knee)


def inertial_coords(q, p: WalkerParams, knee: str):
    """Stacked coordinates of every inertial element, shape (14,).

    Order: hip (x, y); leg 1 femur com (x, y), femur angle, tibia com (x, y), tibia angle; leg 2 the same.
    Paired with :func:`inertial_weights` they give the kinetic energy 0.5 * sum(w * rdot**2).
    """
    l1, l2 = legs(q, p, knee)
    parts = [l1.hip]
    for leg in (l1, l2):
        parts += [leg.femur_com, leg.theta_f[None], leg.tibia_com, leg.theta_t[None]]
    return jnp.concatenate(parts)


def inertial_weights(p: WalkerParams):
    """Masses and inertias matching :func:`inertial_coords`, shape (14,) [kg or kg m^2]."""
    leg = jnp.stack([p.m_f, p.m_f, p.I_f, p.m_t, p.m_t, p.I_t])
    return jnp.concatenate([jnp.stack([p.M, p.M]), leg, leg])


def gravity_vector(p: WalkerParams):
    """Gravity in the slope frame [m/s^2]: (g sin|slope|, -g cos|slope|) for a downhill slope < 0."""
    return jnp.stack([-p.g * jnp.sin(p.slope), -p.g * jnp.cos(p.slope)])


def inertial_gravity(p: WalkerParams):
    """Gravity acceleration per inertial coordinate, shape (14,) (zero on the angles)."""
    g2 = gravity_vector(p)
    z = jnp.zeros(1)
    leg = jnp.concatenate([g2, z, g2, z])
    return jnp.concatenate([g2, leg, leg])


def foot_points(q, psi, p: WalkerParams, knee: str):
    """World positions of the foot material points with normal angles ``psi`` (shape (2,)) [m], (2, 2)."""
    l1, l2 = legs(q, p, knee)
    return jnp.stack(
        [
            feet.foot_point(l1.ankle, l1.theta_t, psi[0], p),
            feet.foot_point(l2.ankle, l2.theta_t, psi[1], p),
        ]
    )


def contact_psis(q, p: WalkerParams, knee: str):
    """Normal angles (tibia frame) of the two feet's lowest points, shape (2,) [rad]."""
    l1, l2 = legs(q, p, knee)
    return jnp.stack([feet.contact_psi(l1.theta_t, p), feet.contact_psi(l2.theta_t, p)])


# jitted (not inlined) for the trace cache, as walker._field: the step map evaluates it at several sites
@functools.partial(jax.jit, static_argnames="knee")
def lowest_points(q, p: WalkerParams, knee: str):
    """World positions of both feet's lowest points, shape (2, 2) [m]."""
    return foot_points(q, contact_psis(q, p, knee), p, knee)
