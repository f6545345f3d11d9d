"""Smoothed, differentiable kneecap and ground contact (DESIGN sec. 1 and 3).

Kneecap (one-sided viscoelastic stop on theta_k < 0, both knees): with the smooth penetration
``pen = w softplus(-theta_k / w)`` and the engagement gate ``s = sigmoid(-theta_k / w)``,

    tau = s * (k pen - c s theta_k_dot)                         (the paper's law, the default),
    tau = s * wt * softplus((k pen - c s theta_k_dot) / wt)     (push-only: >= 0, it never pulls).

The paper's (and the lab's) law lets the damper pull while the knee leaves the stop
(``WalkerConfig.kneecap_pull=True``); the push-only variant clamps the torque at zero, so a
fast-leaving knee separates from the stop.

Ground (Hunt-Crossley on the foot's lowest point, y = 0 is the ground):

    F_n = k_g s^1.5 * wn softplus((1 - c_g v_n) / wn),   s = pen_width softplus(-y / pen_width),
    F_t = -mu F_n tanh(v_t / v_slip),

with (v_t, v_n) the velocity of the foot's *material* point at contact.

Optionally (``WalkerConfig.scuff_gate``, off by default) swing-foot scuffing is ignored, as in the
rigid model's event logic (a foot can only strike after its knee has extended; Garcia et al. 1998 and
McGeer ignore scuffing the same way): each foot's contact force is multiplied by
``sigmoid((scuff_angle - theta_k) / scuff_width)``, i.e. it is off while that leg's knee is flexed by
more than ``scuff_angle``. The stance leg's knee rests in the kneecap (theta_k <= 0), so stance and heel
strike are untouched. With the paper's kneecap law the swing feet clear the ground and the gate changes
nothing measurable; the push-only four-bar walker's swing foot grazes the ground and trips without it.

F_n >= 0 always and vanishes with the penetration; the friction is regularised Coulomb. The softplus
arguments are floored before the fractional power (a ``safe power``) so that no derivative is NaN
when softplus underflows to 0.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxwalk.kinematics import contact_psis, foot_points
from jaxwalk.params import WalkerConfig, WalkerParams

HC_SMOOTH = 1e-2  # dimensionless softplus width of the Hunt-Crossley factor (1 - c v_n)
_TINY = 1e-30  # floor before fractional powers


def _softpos(x, w):
    return w * jax.nn.softplus(x / w)


def kneecap_torque(theta_k, theta_k_dot, p: WalkerParams, pull: bool = True):
    """Kneecap torque on theta_k [N m] and its conservative part -d(kneecap_energy)/d theta_k.

    The conservative part is exactly the derivative of :func:`kneecap_energy`, so that the energy
    bookkeeping (dissipated power = -(tau - elastic) * theta_k_dot) balances to integration error.
    ``pull=True`` (the paper's and the lab's law, :class:`WalkerConfig`'s default) lets the damper pull
    the knee back towards the stop while it leaves; ``pull=False`` clamps the torque at zero (>= 0).
    """
    pen = _softpos(-theta_k, p.knee_width)
    gate = jax.nn.sigmoid(-theta_k / p.knee_width)  # = -d pen / d theta_k
    elastic = p.k_knee * pen * gate
    raw = p.k_knee * pen - p.c_knee * gate * theta_k_dot
    tau = gate * (raw if pull else _softpos(raw, p.knee_torque_width))
    return tau, elastic


def kneecap_energy(theta_k, p: WalkerParams):
    """Elastic energy stored in a kneecap, 0.5 k pen^2 [J]."""
    return 0.5 * p.k_knee * _softpos(-theta_k, p.knee_width) ** 2


def ground_penetration(y, p: WalkerParams):
    """Smooth penetration depth of a point at height y [m] (>= 0)."""
    return jnp.maximum(_softpos(-y, p.pen_width), _TINY)


def ground_force(y, v, p: WalkerParams):
    """Ground force on a foot point at height ``y`` moving at ``v = (v_t, v_n)`` [N], and F_elastic.

    Returns:
        (force (2,) = (F_t, F_n), conservative normal part -d(ground_energy)/dy [N]).
    """
    s = ground_penetration(y, p)
    # s^1.5 as s sqrt(s) (s >= _TINY > 0): XLA:CPU vectorises sqrt across a batch but calls libm's pow
    # per element (pow was 7 % of a vmapped batch of 20 pin walkers under perf); alternating rounds
    # at e2ab8e1: 64 pin walkers over 2 s 0.87x the time, 40 four-bar 0.96x, single walks 0.93-0.97x
    spring = p.k_ground * (s * jnp.sqrt(s))
    f_n = spring * _softpos(1.0 - p.c_ground * v[1], HC_SMOOTH)
    elastic = spring * jax.nn.sigmoid(-y / p.pen_width)  # = -d ground_energy / dy
    f_t = -p.mu * f_n * jnp.tanh(v[0] / p.v_slip)
    return jnp.stack([f_t, f_n]), elastic


def ground_energy(y, p: WalkerParams):
    """Elastic energy of the ground spring, (2/5) k s^2.5 [J]."""
    return 0.4 * p.k_ground * ground_penetration(y, p) ** 2.5


def contact_state(q, qd, p: WalkerParams, knee: str):
    """Both feet's contact: material-point Jacobians, positions and velocities.

    Returns:
        (jac (2, 2, 6), pos (2, 2), vel (2, 2)) for foot 1 and foot 2.
    """
    psi = contact_psis(q, p, knee)
    fp = lambda x: foot_points(x, psi, p, knee)  # noqa: E731  material points: psi held fixed
    jac = jax.jacfwd(fp)(q)
    return jac, fp(q), jac @ qd


def generalized_forces(q, qd, p: WalkerParams, config: WalkerConfig):
    """Generalized kneecap and ground forces, with what descriptors need.

    Returns:
        (Q (6,), aux dict: grf (2, 2) per foot (F_t, F_n) [N]; knee_torque (2,) [N m];
        contact_pos (2, 2) and contact_vel (2, 2); p_diss: dissipated power [W] (>= 0 up to smoothing)).
    """
    Q = jnp.zeros(6)
    p_diss = jnp.zeros(())
    grf = jnp.zeros((2, 2))
    tau = jnp.zeros(2)
    pos = vel = jnp.zeros((2, 2))
    knee = config.knee
    if config.kneecap:
        tk, tkd = q[jnp.array([3, 5])], qd[jnp.array([3, 5])]
        tau, tau_el = kneecap_torque(tk, tkd, p, pull=config.kneecap_pull)
        Q = Q.at[jnp.array([3, 5])].add(tau)
        p_diss = p_diss - jnp.sum((tau - tau_el) * tkd)
    if config.contact:
        jac, pos, vel = contact_state(q, qd, p, knee)
        grf, f_el = jax.vmap(lambda y, v: ground_force(y, v, p))(pos[:, 1], vel)
        if config.scuff_gate:
            gate = jax.nn.sigmoid((p.scuff_angle - q[jnp.array([3, 5])]) / p.scuff_width)
            grf, f_el = grf * gate[:, None], f_el * gate
        Q = Q + jnp.einsum("fi,fij->j", grf, jac)
        p_diss = p_diss - jnp.sum((grf[:, 1] - f_el) * vel[:, 1] + grf[:, 0] * vel[:, 0])
    return Q, dict(grf=grf, knee_torque=tau, contact_pos=pos, contact_vel=vel, p_diss=p_diss)
