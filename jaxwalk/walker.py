"""The walker's vector field in one pass per leg: kinematics -> mass matrix -> forces -> accelerations.

The walker is a hip point with two legs hanging from it, and each leg's inertial elements (femur and
tibia mass centres and angles) and its foot's contact point depend on the hip position and on that
leg's two angles ``x = (theta_f, theta_k)`` only. So instead of differentiating the 14 stacked inertial
coordinates with respect to all six ``q`` (what :mod:`jaxwalk.dynamics` does, kept as the reference
the tests compare with), one ``jax.jacfwd`` over the leg's two angles of a ``jax.jvp`` along the leg's
angular velocity ``u`` gives, for both legs at once (``vmap`` over the legs):

* the coordinates ``r(x)`` and their velocities ``J u``;
* the Jacobian ``J = dr/dx`` (8 x 2) - the mass matrix blocks and the contact Jacobian;
* ``H u = d(J u)/dx`` - the convective term ``gamma = (H u) u`` and the velocity's position derivative
  that the stiff contact Jacobian needs.

The hip enters every position additively, so the mass matrix has the block structure
``[[m I, C_1, C_2], [C_1^T, A_1, 0], [C_2^T, 0, A_2]]`` (m the total mass, ``A_l`` 2 x 2 SPD, ``C_l`` the
leg's mass-weighted position Jacobian) and is solved by its Schur complement with closed-form 2 x 2
inverses: no LAPACK call, nothing that ``vmap`` turns into a loop. The four-bar knee map's derivatives
come from precomputed derivative series (:func:`jaxwalk.fourbar.knee_series_levels`), so no level of
autodiff re-differentiates the series.

Kneecap and ground forces are those of :mod:`jaxwalk.contact`; the Newton matrix's stiff Jacobian
(:func:`stiff_jacobian`) comes from the same pass (the force model's own derivatives chained with
``J`` and ``H u``).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from jaxwalk import contact, dynamics, feet
from jaxwalk.fourbar import knee_lookup, knee_map, rot, series_of, unit
from jaxwalk.kinematics import gravity_vector, lowest_points, normal
from jaxwalk.params import WalkerConfig, WalkerParams

# rows of a leg's coordinates r(x) (relative to the hip): femur com (x, y), theta_f, tibia com (x, y),
# theta_t, foot contact point (x, y)
_FEM, _TIB, _FOOT = slice(0, 2), slice(3, 5), slice(6, 8)


def _leg_coords(x, foot_v, p: WalkerParams, knee: str, lookup=None):
    """One leg's coordinates relative to the hip as a function of ``x = (theta_f, theta_k)``, shape (8,).

    ``foot_v`` is the foot's contact point in the tibia frame relative to the ankle (the boundary
    point of the contact normal angle psi, :func:`jaxwalk.feet.foot_point`), held fixed: the foot row
    is the *material* point that is in contact, whose velocity the friction and damping act on.
    ``lookup``: the four-bar's series lookup at ``x[1]``'s value (:func:`jaxwalk.fourbar.knee_lookup`).
    """
    theta_f, phi = x[0], x[1]
    theta_t, dk = knee_map(theta_f, phi, p, knee, lookup=lookup)
    knee_t = p.L_f * unit(theta_f) + dk
    femur = (p.L_f - p.l_f) * unit(theta_f)
    tibia = knee_t + p.l_ty * unit(theta_t) + p.l_tx * normal(theta_t)
    foot = knee_t + p.L_t * unit(theta_t) + rot(theta_t, foot_v)
    return jnp.concatenate([femur, theta_f[None], tibia, theta_t[None], foot])


def _leg_pass(x, u, p: WalkerParams, knee: str):
    """(r (8,), J u (8,), J (8, 2), H u (8, 2)) of one leg at angles ``x`` and angular velocity ``u``."""
    # the four-bar's series is looked up once at this angle, for the contact angle and every
    # derivative below (the lookup is taken at a stop_gradient'ed angle: its derivatives are levels)
    lookup = knee_lookup(x[1], series_of(p)) if knee == "fourbar" else None
    psi = feet.contact_psi(knee_map(x[0], x[1], p, knee, lookup=lookup)[0], p)
    foot_v = feet.origin(p) + feet.boundary_point(psi, p)  # outside the derivatives: psi is held fixed

    def tangent(y):
        out = jax.jvp(lambda z: _leg_coords(z, foot_v, p, knee, lookup), (y,), (u,))
        return out, out

    (jac, hu), (r, rd) = jax.jacfwd(tangent, has_aux=True)(x)
    return r, rd, jac, hu


def _mv(a, b):
    """Batched small matrix product ``a @ b`` over the last two axes as multiply + sum (fuses in XLA)."""
    return jnp.sum(a[..., :, :, None] * b[..., None, :, :], axis=-2)


def _inv2(a):
    """Closed-form inverse of (..., 2, 2) matrices."""
    det = a[..., 0, 0] * a[..., 1, 1] - a[..., 0, 1] * a[..., 1, 0]
    row0 = jnp.stack([a[..., 1, 1], -a[..., 0, 1]], axis=-1)
    row1 = jnp.stack([-a[..., 1, 0], a[..., 0, 0]], axis=-1)
    return jnp.stack([row0, row1], axis=-2) / det[..., None, None]


def _solve_blocks(m_total, C, A, r_hip, r_ang):
    """Solve ``M x = r`` for the walker's block mass matrix by the Schur complement of the leg blocks.

    Args:
        m_total: total mass (the hip block is ``m_total I``).
        C: (2 legs, 2 hip, 2 angles) coupling blocks; A: (2 legs, 2, 2) leg blocks (SPD).
        r_hip: (2, k) and r_ang: (2 legs, 2, k) right-hand sides (k columns).
    Returns:
        (x_hip (2, k), x_ang (2 legs, 2, k)).
    """
    a_inv = _inv2(A)
    ca = _mv(C, a_inv)  # C_l A_l^-1
    schur = m_total * jnp.eye(2) - jnp.sum(_mv(ca, jnp.swapaxes(C, -1, -2)), axis=0)
    x_hip = _mv(_inv2(schur), r_hip - jnp.sum(_mv(ca, r_ang), axis=0))
    x_ang = _mv(a_inv, r_ang - _mv(jnp.swapaxes(C, -1, -2), x_hip[None]))
    return x_hip, x_ang


# a (non-inlined) jit so that the field is traced once per configuration and its JVP and batched
# forms are cached (JAX caches a jitted function's jaxpr and its transformations): a step traces it at
# a dozen sites. XLA inlines the call, so the compiled programs keep their kernels; the periodic-gait
# solver's trace took half the time with it (benchmarks/README.md, "Periodic-gait solver compile").
@functools.partial(jax.jit, static_argnames=("config", "with_jacobian"))
def _field(q, qd, p: WalkerParams, config: WalkerConfig, with_jacobian: bool):
    """Accelerations, force aux and (optionally) the stiff Jacobian, from one pass over both legs."""
    knee = config.knee
    hip_d = qd[:2]
    x, u = q[2:].reshape(2, 2), qd[2:].reshape(2, 2)
    r, rd, jac, hu = jax.vmap(lambda a, b: _leg_pass(a, b, p, knee))(x, u)
    gamma = jnp.sum(hu * u[:, None, :], axis=-1)  # (2, 8)
    w = jnp.stack([p.m_f, p.m_f, p.I_f, p.m_t, p.m_t, p.I_t])[None, :, None]
    j6 = jac[:, :6]
    A = jnp.sum(j6[:, :, :, None] * (w * j6)[:, :, None, :], axis=1)  # J^T W J per leg (2, 2, 2)
    C = p.m_f * jac[:, _FEM] + p.m_t * jac[:, _TIB]  # (2 legs, 2 hip, 2 angles)
    m_total = p.M + 2.0 * (p.m_f + p.m_t)
    g2 = gravity_vector(p)
    b_ang = jnp.sum(w * j6 * gamma[:, :6, None], axis=1)  # (2, 2)
    b_hip = jnp.sum(p.m_f * gamma[:, _FEM] + p.m_t * gamma[:, _TIB], axis=0)
    r_hip = m_total * g2 - b_hip
    r_ang = jnp.sum(C * g2[None, :, None], axis=1) - b_ang

    zero2, zeros22 = jnp.zeros(2), jnp.zeros((2, 2, 2))
    tau, p_diss = zero2, jnp.zeros(())
    grf, pos, vel = jnp.zeros((2, 2)), q[:2] + r[:, _FOOT], hip_d + rd[:, _FOOT]
    phi, phid = x[:, 1], u[:, 1]
    # stiff force Jacobian blocks (only with_jacobian): ground force F_l of foot l w.r.t. the hip and
    # the leg's own angles, in q and qd; and the leg's angle rows' own block (kneecap, J_f^T dF)
    fq_hip = fq_leg = fv_hip = fv_leg = zeros22
    knee_q = knee_v = zeros22
    if config.kneecap:
        tau_fn = lambda a, b: contact.kneecap_torque(a, b, p, pull=config.kneecap_pull)[0]  # noqa: E731
        tau, tau_el = contact.kneecap_torque(phi, phid, p, pull=config.kneecap_pull)
        r_ang = r_ang + jnp.stack([zero2, tau], axis=1)
        p_diss = p_diss - jnp.sum((tau - tau_el) * phid)
        if with_jacobian:
            d_phi = jax.jvp(tau_fn, (phi, phid), (jnp.ones(2), zero2))[1]
            d_phid = jax.jvp(tau_fn, (phi, phid), (zero2, jnp.ones(2)))[1]
            corner = jnp.array([[0.0, 0.0], [0.0, 1.0]])  # the (theta_k, theta_k) entry of the leg block
            knee_q, knee_v = d_phi[:, None, None] * corner, d_phid[:, None, None] * corner
    jf = jac[:, _FOOT]  # (2 feet, 2 xy, 2 angles): contact Jacobian of the leg angles
    if config.contact:
        force = lambda y, v: contact.ground_force(y, v, p)  # noqa: E731
        g_raw, f_el = jax.vmap(force)(pos[:, 1], vel)
        if config.scuff_gate:
            gate_fn = lambda a: jax.nn.sigmoid((p.scuff_angle - a) / p.scuff_width)  # noqa: E731
            gate, dgate = jax.jvp(gate_fn, (phi,), (jnp.ones(2),))
        else:
            gate, dgate = jnp.ones(2), zero2
        grf, f_el = g_raw * gate[:, None], f_el * gate
        r_hip = r_hip + jnp.sum(grf, axis=0)
        r_ang = r_ang + jnp.sum(jf * grf[:, :, None], axis=1)
        p_diss = p_diss - jnp.sum((grf[:, 1] - f_el) * vel[:, 1] + grf[:, 0] * vel[:, 0])
        if with_jacobian:
            # d grf / d (y, v_t, v_n) per foot (2, 2, 3), chained with d pos / dq = [I, J_f] and
            # d vel / dq = [0, H_f u], d vel / dqd = [I, J_f]. Left out: d J_f^T / dq times the force
            # (O(|F| L), against O(k_contact L^2) kept): an approximate Newton matrix only slows
            # simplified Newton, it never changes the converged step.
            def g_of(z):
                return force(z[0], z[1:])[0]

            dg = jax.vmap(jax.jacfwd(g_of))(jnp.concatenate([pos[:, 1:2], vel], axis=1)) * gate[:, None, None]
            dg_dy, dg_dv = dg[:, :, 0], dg[:, :, 1:]
            fq_hip = dg_dy[:, :, None] * jnp.array([0.0, 1.0])  # (2, 2, 2)
            gate_col = jnp.stack([jnp.zeros((2, 2)), g_raw * dgate[:, None]], axis=2)
            fq_leg = dg_dy[:, :, None] * jf[:, 1][:, None, :] + _mv(dg_dv, hu[:, _FOOT]) + gate_col
            fv_hip, fv_leg = dg_dv, _mv(dg_dv, jf)

    if with_jacobian:
        jft = jnp.swapaxes(jf, 1, 2)
        z = jnp.zeros((2, 2))

        def assemble(f_hip, f_leg, knee_block):
            # rows: hip, leg 1 angles, leg 2 angles; columns the same (the legs do not couple directly)
            ang_hip, ang_leg = _mv(jft, f_hip), _mv(jft, f_leg) + knee_block
            return jnp.block(
                [
                    [f_hip[0] + f_hip[1], f_leg[0], f_leg[1]],
                    [ang_hip[0], ang_leg[0], z],
                    [ang_hip[1], z, ang_leg[1]],
                ]
            )

        dq, dv = assemble(fq_hip, fq_leg, knee_q), assemble(fv_hip, fv_leg, knee_v)  # (6, 6) each
        rhs_hip = jnp.concatenate([r_hip[:, None], dq[:2], dv[:2]], axis=1)  # (2, 13)
        ang_cols = [r_ang[:, :, None], dq[2:].reshape(2, 2, 6), dv[2:].reshape(2, 2, 6)]
        rhs_ang = jnp.concatenate(ang_cols, axis=2)  # (2 legs, 2, 13)
    else:
        rhs_hip, rhs_ang = r_hip[:, None], r_ang[:, :, None]
    x_hip, x_ang = _solve_blocks(m_total, C, A, rhs_hip, rhs_ang)
    sol = jnp.concatenate([x_hip, x_ang.reshape(4, -1)], axis=0)  # (6, k)
    aux = dict(grf=grf, knee_torque=tau, contact_pos=pos, contact_vel=vel, p_diss=p_diss)
    kq, kv = (sol[:, 1:7], sol[:, 7:13]) if with_jacobian else (None, None)
    return sol[:, 0], aux, (kq, kv)


def acceleration(q, qd, p: WalkerParams, config: WalkerConfig):
    """Generalized accelerations qdd (6,) and the force aux dict (as :func:`contact.generalized_forces`).

    aux: grf (2, 2) per foot (F_t, F_n) [N]; knee_torque (2,) [N m]; contact_pos (2, 2) and contact_vel
    (2, 2) of the feet's contact points [m, m/s]; p_diss: dissipated power [W].
    """
    qdd, aux, _ = _field(q, qd, p, config, with_jacobian=False)
    return qdd, aux


def stiff_jacobian(q, qd, p: WalkerParams, config: WalkerConfig):
    """Approximate (d qdd/dq, d qdd/dqd) for the Newton matrix: M^-1 times the stiff force Jacobians.

    Only the kneecap and contact forces are stiff; the derivatives of M^-1, of the velocity-product
    terms and of gravity are O(1) and enter the Newton matrix multiplied by h^2, so leaving them out
    slows simplified Newton by a factor of order h^2 |d(M^-1 b)/dq| (about 1e-6 here). The force
    Jacobians come from the same pass as :func:`acceleration` (see :func:`_field`).
    """
    return _field(q, qd, p, config, with_jacobian=True)[2]


def field_and_jacobian(q, qd, p: WalkerParams, config: WalkerConfig):
    """(qdd, aux, (K_q, K_v)) in one pass: :func:`acceleration` and :func:`stiff_jacobian` together."""
    return _field(q, qd, p, config, with_jacobian=True)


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
