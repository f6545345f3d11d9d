"""Equations of motion: structure, an independent Euler-Lagrange check, energy conservation, passivity."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxwalk import dynamics
from jaxwalk.params import WalkerConfig
from jaxwalk.presets import default_params
from jaxwalk.simulate import make_state, simulate_steps

KNEES = ["pin", "fourbar"]
EL_TOL = 1e-9  # Euler-Lagrange residual [N or N m]: both sides are exact autodiff, float64 round-off
# energy drift without contact/kneecap: Radau IIA (order 3) loses energy ~ h^3; at h = 2.5e-4 over 1 s
# the relative drift must be below 1e-8 (issue requirement), and halving h must cut it by ~8x
ENERGY_RTOL = 1e-8
PASSIVITY_TOL = 1e-7  # [J] largest allowed rise of T + V + kneecap elastic energy between samples
# T + V + elastic + dissipated is constant up to the 2-point Radau quadrature of the dissipated power:
# at 6 rad/s the kneecap's engagement width (1e-4 rad) is crossed in less than one step (1e-4 s), so
# that quadrature is only first order across a strike (measured: 0.2 % of the dissipated energy)
BALANCE_RTOL = 1e-2


def _compiled(f):
    """``f(q, qd, p, knee_or_config)`` as one compiled program (the last argument static): op by op,
    the autodiff passes of these checks took most of the file's time."""
    return jax.jit(f, static_argnums=3)


def _airborne_state(knee):
    # legs swinging, high above the ground so that no foot touches it during 1 s of fall
    q = jnp.array([0.0, 8.0, 0.3, 0.2, -0.2, 0.5])
    qd = jnp.array([0.5, 0.0, -2.0, 3.0, 1.5, -2.0])
    return q, qd


@pytest.mark.parametrize("knee", KNEES)
def test_mass_matrix_symmetric_positive_definite_and_kinetic_energy(knee):
    p = default_params()
    rng = np.random.default_rng(0)
    for _ in range(3):
        # knee angles inside the four-bar's working range [-20, 120] deg (where the model is defined)
        q = jnp.asarray(rng.uniform(-0.5, 0.5, 6)).at[jnp.array([3, 5])].set(rng.uniform(-0.3, 1.0, 2))
        qd = jnp.asarray(rng.normal(size=6))
        M, _, _ = _compiled(dynamics.mass_matrix_terms)(q, qd, p, knee)
        np.testing.assert_allclose(M, M.T, atol=1e-14)
        assert np.linalg.eigvalsh(np.asarray(M)).min() > 0
        kinetic = _compiled(dynamics.kinetic_energy)(q, qd, p, knee)
        np.testing.assert_allclose(0.5 * qd @ M @ qd, kinetic, rtol=1e-12)


@pytest.mark.parametrize("knee", KNEES)
def test_equations_of_motion_satisfy_euler_lagrange(knee):
    """qdd from M, b, Q_g solves d/dt dT/dqd - dT/dq + dV/dq = 0 computed independently from T and V."""
    p = default_params()
    q, qd = _airborne_state(knee)
    M, b, Qg = _compiled(dynamics.mass_matrix_terms)(q, qd, p, knee)
    qdd = jnp.linalg.solve(M, Qg - b)
    T = lambda x, v: dynamics.kinetic_energy(x, v, p, knee)  # noqa: E731
    V = lambda x: dynamics.potential_energy(x, p, knee)  # noqa: E731

    @jax.jit
    def residual(q, qd, qdd):
        h_vv = jax.hessian(T, argnums=1)(q, qd)
        h_vq = jax.jacfwd(jax.grad(T, argnums=1), argnums=0)(q, qd)
        return h_vv @ qdd + h_vq @ qd - jax.grad(T, argnums=0)(q, qd) + jax.grad(V)(q)

    el = residual(q, qd, qdd)
    assert np.max(np.abs(el)) < EL_TOL


def _free_run(knee, dt, n_steps):
    p = default_params().replace(dt=dt, c_knee=0.0)
    cfg = WalkerConfig(knee=knee, contact=False, kneecap=False, newton_iters=6, substeps=1)
    return simulate_steps(p, make_state(*_airborne_state(knee)), cfg, 1, n_steps)


def test_energy_drift_falls_at_the_integrator_order():
    """Pin walker in free flight, 0.5 s: halving h cuts the energy drift by ~2^3."""
    drifts = []
    for dt, n in ((1e-3, 500), (5e-4, 1000)):
        e = np.asarray(_free_run("pin", dt, n).kinetic + _free_run("pin", dt, n).potential)
        drifts.append(abs(e[-1] - e[0]) / abs(e[0]))
    ratio = drifts[0] / drifts[1]
    assert 4.0 < ratio < 16.0, drifts


@pytest.mark.parametrize("knee", KNEES)
def test_energy_conserved_without_contact_and_damping(knee):
    """Relative energy drift over 1 s at h = 2.5e-4 below 1e-8 (contact, kneecap, damping off)."""
    tr = _free_run(knee, 2.5e-4, 4000)
    e = np.asarray(tr.kinetic + tr.potential)
    assert abs(e[-1] - e[0]) / abs(e[0]) < ENERGY_RTOL


@pytest.mark.parametrize("knee", KNEES)
def test_passive_with_kneecap_damping_and_no_contact(knee):
    """Kneecap on (damped), no ground: stored + mechanical energy never rises; the balance holds."""
    p = default_params().replace(dt=1e-4)
    cfg = WalkerConfig(knee=knee, contact=False, kneecap=True)
    q = jnp.array([0.0, 8.0, 0.3, 0.05, -0.2, 0.1])
    qd = jnp.array([0.0, 0.0, -2.0, -6.0, 1.5, -4.0])  # both knees driven into their kneecaps
    tr = simulate_steps(p, make_state(q, qd), cfg, 100, 30)
    assert np.asarray(tr.q)[:, [3, 5]].min() < -1e-4  # the kneecaps did engage
    stored = np.asarray(tr.kinetic + tr.potential + tr.elastic_knee)
    assert np.max(np.diff(stored)) < PASSIVITY_TOL
    assert float(tr.dissipated[-1]) > 0.0
    total = np.asarray(tr.total_energy)
    assert np.max(np.abs(total - total[0])) < BALANCE_RTOL * float(tr.dissipated[-1])


# walker.py's one-pass field against the generic assembly (dynamics.mass_matrix_terms and
# contact.generalized_forces, the reference it replaces on the hot path): the same equations written
# differently, so they agree to round-off; the stiff Jacobian drops the O(|F| L) term d J_f^T/dq F
FIELD_RTOL = 1e-11  # accelerations and forces, relative to their largest entry
ROUNDING_RTOL = 1e-13  # one computation in two compiled programs, relative to the largest entry
KQ_RTOL = 0.05  # d qdd/dq: the dropped term, measured 1.2 % of the largest entry at 200 N of contact
KV_RTOL = 1e-10  # d qdd/dqd: nothing dropped


def _contact_states(knee):
    """The stance foot pressed 1 mm into the ground, both knees in their kneecaps, moving."""
    from jaxwalk.initial import initial_state

    p = default_params(-1.0)
    s = initial_state(p, knee)
    q = s.q.at[1].add(-1e-3).at[3].set(-2e-4).at[5].set(-1e-4)
    qd = jnp.array([0.4, -0.2, -1.0, -0.8, 1.2, -0.5])
    return p, q, qd


@pytest.mark.parametrize("knee", KNEES)
def test_one_pass_field_equals_the_generic_assembly(knee):
    from jaxwalk import contact, walker

    p, q, qd = _contact_states(knee)
    cfg = WalkerConfig(knee=knee)
    qdd, aux = _compiled(walker.acceleration)(q, qd, p, cfg)
    M, b, Qg = _compiled(dynamics.mass_matrix_terms)(q, qd, p, knee)
    Q, aux_ref = _compiled(contact.generalized_forces)(q, qd, p, cfg)
    assert float(aux_ref["grf"][:, 1].max()) > 10.0 and float(jnp.abs(aux_ref["knee_torque"]).min()) > 0.1
    ref = jnp.linalg.solve(M, Qg + Q - b)
    np.testing.assert_allclose(qdd, ref, rtol=0, atol=FIELD_RTOL * float(jnp.max(jnp.abs(ref))))
    for k, v in aux_ref.items():
        np.testing.assert_allclose(aux[k], v, rtol=0, atol=FIELD_RTOL * max(float(jnp.max(jnp.abs(v))), 1.0))

    kq, kv = _compiled(walker.stiff_jacobian)(q, qd, p, cfg)
    forces = lambda y: contact.generalized_forces(y[:6], y[6:], p, cfg)[0]  # noqa: E731
    k_ref = jnp.linalg.solve(M, jax.jit(jax.jacfwd(forces))(jnp.concatenate([q, qd])))
    kq_ref, kv_ref = k_ref[:, :6], k_ref[:, 6:]
    np.testing.assert_allclose(kv, kv_ref, rtol=0, atol=KV_RTOL * float(jnp.max(jnp.abs(kv_ref))))
    np.testing.assert_allclose(kq, kq_ref, rtol=0, atol=KQ_RTOL * float(jnp.max(jnp.abs(kq_ref))))
    # the same pass compiled in two programs: XLA may fuse (and contract multiply-adds) differently
    qdd2, _, (kq2, kv2) = _compiled(walker.field_and_jacobian)(q, qd, p, cfg)
    np.testing.assert_allclose(qdd2, qdd, rtol=0, atol=ROUNDING_RTOL * float(jnp.max(jnp.abs(qdd))))
    np.testing.assert_allclose(kq2, kq, rtol=0, atol=ROUNDING_RTOL * float(jnp.max(jnp.abs(kq))))
