"""optimize.params: every design assembles, is JK-equivalent at full extension, z = 0 is Table I.

Fast (no simulation): host-side assembly checks, kinematics at phi = 0 and the map's own gradient.
"""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxwalk.fourbar import check_assembly, derive_theta_bt
from jaxwalk.kinematics import leg_pose
from jaxwalk.presets import TABLE_I, TABLE_I_SCALE, default_params
from optimize.params import DesignBounds, diagonal_range, make_parametrization

TABLE_I_RTOL = 1e-14  # z = 0 reproduces Table I up to the sigmoid / logit round trip
POSE_ATOL = 1e-12  # [m] 4B and JK legs at phi = 0 (the knee map's series is exact to ~1e-14)
GRAD_RTOL = 1e-7  # d links / dz against central differences (step 1e-5: truncation ~1e-10)
N_RANDOM = 200


@pytest.fixture(scope="module")
def setup():
    base = default_params(-1.0)
    return base, make_parametrization(base)


def random_designs(n=N_RANDOM, seed=0):
    rng = np.random.default_rng(seed)
    z = rng.normal(scale=3.0, size=(n, 4))
    corners = np.array(list(itertools.product([-30.0, 30.0], repeat=4)))
    return np.concatenate([z, corners, np.zeros((1, 4))])


def test_zero_is_table_i(setup):
    base, par = setup
    p = par.params(np.zeros(4), base)
    for k, v in TABLE_I.items():
        assert float(getattr(p, k)) == pytest.approx(v * TABLE_I_SCALE, rel=TABLE_I_RTOL)
    assert float(p.theta_bt) == pytest.approx(float(base.theta_bt), rel=TABLE_I_RTOL)
    assert float(p.l_1t) == pytest.approx(float(base.l_1t), rel=TABLE_I_RTOL)
    np.testing.assert_allclose(par.z_of([float(getattr(base, k)) for k in TABLE_I]), 0.0, atol=1e-12)


def test_inverse_map_round_trip(setup):
    base, par = setup
    for z in random_designs(20, seed=1)[:20]:
        np.testing.assert_allclose(par.z_of(np.asarray(par.links(z))), z, rtol=1e-9, atol=1e-9)


def test_every_design_assembles_with_its_margins(setup):
    base, par = setup
    bd = par.bounds
    for z in random_designs():
        p = par.params(z, base)
        check_assembly(p)  # raises if the linkage cannot close or its knee series does not converge
        b1, b2, b3, b4 = (float(getattr(p, k)) for k in ("b1", "b2", "b3", "b4"))
        d_min, d_max = (float(x) for x in diagonal_range(b3, b4))
        assert b3 < b4
        assert b1 + b2 >= bd.sum_ratio[0] * d_max * (1 - 1e-12)
        assert abs(b1 - b2) <= bd.diff_ratio * d_min * (1 + 1e-12)
        assert bd.b4[0] <= b4 <= bd.b4[1]
        assert 0.0 < float(p.l_1t) <= b1 and 0.0 < float(p.l_3f) <= b3


def test_every_design_is_the_jk_leg_at_full_extension(setup):
    base, par = setup
    hip = jnp.array([0.1, 0.55])
    jk = leg_pose(hip, jnp.asarray(0.2), jnp.asarray(0.0), base, "pin")
    for z in random_designs(40, seed=2):
        p = par.params(z, base)
        assert float(p.theta_bt) == pytest.approx(float(derive_theta_bt(p)), abs=1e-15)
        fb = leg_pose(hip, jnp.asarray(0.2), jnp.asarray(0.0), p, "fourbar")
        for name in ("knee_t", "ankle", "tibia_com", "femur_com", "theta_t"):
            np.testing.assert_allclose(getattr(fb, name), getattr(jk, name), atol=POSE_ATOL, err_msg=name)


def test_links_gradient_matches_central_differences(setup):
    base, par = setup
    z = np.array([0.3, -0.4, 0.2, 0.5])
    jac = np.asarray(jax.jacfwd(par.links)(jnp.asarray(z)))
    h = 1e-5
    fd = np.stack(
        [(np.asarray(par.links(z + h * e)) - np.asarray(par.links(z - h * e))) / (2 * h) for e in np.eye(4)]
    )
    np.testing.assert_allclose(jac, fd.T, rtol=GRAD_RTOL, atol=1e-12)
    # theta_bt is re-derived smoothly too
    g = jax.jacfwd(lambda zz: par.params(zz, base).theta_bt)(jnp.asarray(z))
    assert np.all(np.isfinite(np.asarray(g)))


def test_bounds_are_validated():
    with pytest.raises(ValueError, match="ratio_34"):
        DesignBounds(ratio_34=(0.3, 1.0))
    with pytest.raises(ValueError, match="sum_ratio"):
        DesignBounds(sum_ratio=(0.9, 2.0))
    with pytest.raises(ValueError, match="diff_ratio"):
        DesignBounds(diff_ratio=1.0)
    base = default_params(-1.0)
    with pytest.raises(ValueError, match="outside DesignBounds.b4"):
        make_parametrization(base, DesignBounds(b4=(0.02, 0.03)))
