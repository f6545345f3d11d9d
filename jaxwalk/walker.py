"""The walker's vector field: kinematics -> dynamics -> contact -> accelerations (brax-style pipeline)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxwalk import contact, dynamics
from jaxwalk.kinematics import lowest_points
from jaxwalk.params import WalkerConfig, WalkerParams


def acceleration(q, qd, p: WalkerParams, config: WalkerConfig):
    """Generalized accelerations qdd (6,) and the force aux dict of :func:`contact.generalized_forces`."""
    M, bias, Qg = dynamics.mass_matrix_terms(q, qd, p, config.knee)
    Q, aux = contact.generalized_forces(q, qd, p, config)
    qdd = jnp.linalg.solve(M, Qg + Q - bias)
    return qdd, aux


def stiff_jacobian(q, qd, p: WalkerParams, config: WalkerConfig):
    """Approximate (d qdd/dq, d qdd/dqd) for the Newton matrix: M^-1 times the force Jacobians.

    Only the kneecap and contact forces are stiff; the derivatives of M^-1, of the velocity-product
    terms and of gravity are O(1) and enter the Newton matrix multiplied by h^2, so leaving them out
    slows simplified Newton by a factor of order h^2 |d(M^-1 b)/dq| (about 1e-6 here) while costing a
    fraction of the exact ``jax.jacfwd`` of the whole vector field (nested three levels deep).
    """
    M = dynamics.mass_matrix(q, p, config.knee)

    def forces(y):
        return contact.generalized_forces(y[:6], y[6:], p, config)[0]

    k = jnp.linalg.solve(M, jax.jacfwd(forces)(jnp.concatenate([q, qd])))
    return k[:, :6], k[:, 6:]


def energies(q, qd, p: WalkerParams, config: WalkerConfig) -> dict:
    """Kinetic, gravitational, kneecap-elastic and ground-elastic energies [J]."""
    out = dict(
        kinetic=dynamics.kinetic_energy(q, qd, p, config.knee),
        potential=dynamics.potential_energy(q, p, config.knee),
        elastic_knee=jnp.zeros(()),
        elastic_ground=jnp.zeros(()),
    )
    if config.kneecap:
        out["elastic_knee"] = jnp.sum(contact.kneecap_energy(q[jnp.array([3, 5])], p))
    if config.contact:
        out["elastic_ground"] = jnp.sum(contact.ground_energy(lowest_points(q, p, config.knee)[:, 1], p))
    return out
