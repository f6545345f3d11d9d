"""Four-bar knee kinematics (paper sec. II-B, eqs. 4-9): invariants, closed forms and gradients."""

import functools
import math
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxwalk import fourbar, presets

LENGTH_TOL = 1e-12  # [m] loop closure of ~2 cm links in float64 (rounding is ~1e-18 m)
ANGLE_TOL = 1e-12  # [rad] identities that hold exactly up to float64 rounding of O(1) angles
POINT_TOL = 1e-12  # [m] coincident points, computed by different routes
FD_STEP = 1e-5  # [rad] central-difference step in phi
FD_TOL = 1e-7  # [-] central difference at FD_STEP: truncation ~ h^2 f''' / 6 ~ 1e-10, rounding ~ 1e-11
FD_STEP_LENGTH = 1e-7  # [m] central-difference step in b1..b4 (~5e-6 of a link)
FD_TOL_LENGTH = 1e-6  # [rel] truncation ~ (h / b)^2 ~ 3e-11, rounding ~ 1e-16 / h * b ~ 2e-11
THETA_BT_TABLE_I_TOL_DEG = 0.01  # Table I prints theta_bt to 0.01 deg
PHI_WORKING_DEG = np.linspace(-20.0, 120.0, 141)  # fourbar.PHI_RANGE_DEG at 1 deg


@pytest.fixture(scope="module")
def p():
    return presets.from_lab_factors("A")


def _phi(deg):
    return jnp.deg2rad(jnp.asarray(deg, dtype=jnp.float64))


def test_loop_closure(p):
    pts = fourbar.points(_phi(PHI_WORKING_DEG), p)

    def dist(a, b):
        return np.asarray(jnp.linalg.norm(pts[a] - pts[b], axis=-1))

    for (a, b), length in {
        ("P1", "P4"): p.b1,
        ("P1", "P2"): p.b2,
        ("P2", "P3"): p.b3,
        ("P3", "P4"): p.b4,
    }.items():
        np.testing.assert_allclose(dist(a, b), float(length), rtol=0, atol=LENGTH_TOL, err_msg=f"{a}{b}")


def test_points_agree_with_eq9(p):
    """The drawn tibial link's direction plus theta_bt is theta_t_rel (eq. 9), mod 2 pi."""
    phi = _phi(PHI_WORKING_DEG)
    pts = fourbar.points(phi, p)
    v = pts["P1"] - pts["P4"]
    direction = jnp.arctan2(v[:, 0], -v[:, 1])  # inverse of fourbar.unit
    diff = np.asarray(direction + p.theta_bt - fourbar.theta_t_rel(phi, p))
    np.testing.assert_allclose(np.angle(np.exp(1j * diff)), 0.0, atol=ANGLE_TOL)


def test_theta_t_continuous_and_differentiable_at_extension(p):
    eps = 1e-9
    values = np.asarray(fourbar.theta_t_rel(jnp.array([-eps, 0.0, eps]), p))
    assert abs(values[1]) < ANGLE_TOL  # theta_bt is derived so that the tibia is parallel at phi = 0
    closed = float(-p.b4 / (p.b4 - p.b3))  # d(P2P4)/dphi = 0 at phi = 0, so dtheta_t/dphi = dpsi/dphi
    np.testing.assert_allclose(np.diff(values), closed * eps, rtol=1e-6)
    # a dense grid straddling 0: steps stay ~|closed| * dphi (a 2 pi jump would be 1e5 times larger)
    grid = _phi(np.linspace(-1.0, 1.0, 2001))
    jumps = np.abs(np.diff(np.asarray(fourbar.theta_t_rel(grid, p))))
    assert jumps.max() < 2.0 * abs(closed) * float(grid[1] - grid[0])

    d_auto = jax.grad(fourbar.theta_t_rel)(0.0, p)
    assert np.isfinite(d_auto)
    d_fd = (fourbar.theta_t_rel(FD_STEP, p) - fourbar.theta_t_rel(-FD_STEP, p)) / (2 * FD_STEP)
    assert abs(d_auto - d_fd) < FD_TOL
    assert abs(d_auto - closed) < ANGLE_TOL
    # one-sided differences agree: the mechanism is smooth through full extension
    right = (fourbar.theta_t_rel(FD_STEP, p) - fourbar.theta_t_rel(0.0, p)) / FD_STEP
    left = (fourbar.theta_t_rel(0.0, p) - fourbar.theta_t_rel(-FD_STEP, p)) / FD_STEP
    assert abs(right - left) < 1e-4  # = h |f''|, f'' = O(1)


def test_paper_eq7_has_branch_cut_at_extension(p):
    """Documents why psi_paper must not be used: atan2's cut sits at phi = 0 for b3 < b4."""
    eps = 1e-9
    jump = fourbar.psi_paper(eps, p.b3, p.b4) - fourbar.psi_paper(-eps, p.b3, p.b4)
    assert abs(abs(jump) - 2 * math.pi) < 1e-6
    continuous = fourbar.psi(eps, p.b3, p.b4) - fourbar.psi(-eps, p.b3, p.b4)
    assert abs(continuous) < 1e-8
    # away from phi = 0 (and for phi > 0) the two branches agree
    phi = _phi([0.5, 10.0, 60.0, 120.0])
    np.testing.assert_allclose(
        fourbar.psi_paper(phi, p.b3, p.b4), fourbar.psi(phi, p.b3, p.b4), atol=ANGLE_TOL
    )


def test_derive_theta_bt_table_i(p):
    q = p.replace(**{**presets.table_i_knee(), "theta_bt": 0.0})
    assert float(q.theta_bf) == pytest.approx(math.radians(25.0))
    theta_bt = math.degrees(float(fourbar.derive_theta_bt(q)))
    assert abs(theta_bt - presets.TABLE_I_THETA_BT_DEG) < THETA_BT_TABLE_I_TOL_DEG


def _segments_intersect(a0, a1, b0, b1, tol=1e-9):
    da, db, r = a1 - a0, b1 - b0, b0 - a0
    den = da[0] * db[1] - da[1] * db[0]
    s = (r[0] * db[1] - r[1] * db[0]) / den
    t = (r[0] * da[1] - r[1] * da[0]) / den
    return -tol <= s <= 1 + tol and -tol <= t <= 1 + tol


def test_crossed_and_tibial_link_below(p):
    phi_deg = np.linspace(0.0, 90.0, 91)
    pts = {k: np.asarray(v) for k, v in fourbar.points(_phi(phi_deg), p).items()}
    rel = np.asarray(fourbar.theta_t_rel(_phi(phi_deg), p))
    for i, deg in enumerate(phi_deg):
        # at phi = 0 the crossing point is P2 itself (b3, b4 collinear): hence the endpoint tolerance
        assert _segments_intersect(pts["P1"][i], pts["P2"][i], pts["P3"][i], pts["P4"][i]), deg
        # in the tibia frame the tibial link b1 lies further down the tibia than the femoral link b3
        down_tibia = np.array([math.sin(rel[i]), -math.cos(rel[i])])
        mid1 = (pts["P1"][i] + pts["P4"][i]) / 2
        mid3 = (pts["P2"][i] + pts["P3"][i]) / 2
        assert (mid1 - mid3) @ down_tibia > 0.0, deg
    # at full extension (femur frame = tibia frame) both ends of b1 are below both ends of b3
    assert max(pts["P1"][0][1], pts["P4"][0][1]) < min(pts["P2"][0][1], pts["P3"][0][1])


def test_icr_at_extension_is_p2(p):
    np.testing.assert_allclose(fourbar.icr(0.0, p), fourbar.points(0.0, p)["P2"], atol=POINT_TOL)


@pytest.mark.parametrize("phi_deg", [0.0, 15.0, 45.0, 90.0])
def test_icr_is_the_zero_velocity_point(p, phi_deg):
    """Tibia-fixed points move as v = omega x (x - C) about the ICR C (femur frame)."""
    phi = math.radians(phi_deg)
    omega = jax.grad(fourbar.theta_t_rel)(phi, p)
    c = fourbar.icr(phi, p)
    for name in ("P1", "P4", "Pt"):
        x = fourbar.points(phi, p)[name]
        v = jax.jacfwd(lambda s, name=name: fourbar.points(s, p)[name])(phi)
        expected = omega * jnp.array([-(x[1] - c[1]), x[0] - c[0]])
        np.testing.assert_allclose(v, expected, atol=1e-12, err_msg=name)  # [m/rad], |v| ~ 1e-2


def test_knee_map_pin():
    p = presets.from_lab_factors("A")
    rng = np.random.default_rng(0)
    theta_f, theta_k = rng.uniform(-1, 1, (2, 7))
    theta_t, dk = fourbar.knee_map(theta_f, theta_k, p, "pin")
    np.testing.assert_array_equal(theta_t, theta_f - theta_k)
    np.testing.assert_array_equal(dk, np.zeros((7, 2)))


def test_knee_map_fourbar_at_extension(p):
    theta_f = np.random.default_rng(1).uniform(-1, 1, 7)
    theta_t, dk = fourbar.knee_map(theta_f, np.zeros(7), p, "fourbar")
    np.testing.assert_allclose(theta_t, theta_f, atol=ANGLE_TOL)
    np.testing.assert_allclose(dk, np.zeros((7, 2)), atol=POINT_TOL)


def test_knee_map_tibia_knee_point_is_tibia_fixed(p):
    """K_t = K_f + dk moves rigidly with the tibia (femur frame: K_f is the phi = 0 ICR)."""
    phi = _phi([-10.0, 20.0, 60.0, 110.0])
    theta_t, dk = fourbar.knee_map(0.0, phi, p, "fourbar")
    k_t = fourbar.icr(0.0, p) + dk
    in_tibia_frame = fourbar.rot(-theta_t, k_t - fourbar.points(phi, p)["P1"])
    at_extension = fourbar.icr(0.0, p) - fourbar.points(0.0, p)["P1"]
    np.testing.assert_allclose(in_tibia_frame, np.broadcast_to(at_extension, (4, 2)), atol=POINT_TOL)


def test_leg_lengths_4b_keep_the_leg_length(p):
    """Hip->Pf + Pf->Pt (vertical, at phi = 0) + Pt->ankle = L_f + L_t of the JK leg."""
    legs = fourbar.leg_lengths_4b(p)
    pts = fourbar.points(0.0, p)
    total = legs["L_f"] + (pts["Pf"][1] - pts["Pt"][1]) + legs["L_t"]
    assert abs(total - (p.L_f + p.L_t)) < LENGTH_TOL
    assert float(legs["L_t"] - legs["l_ty"]) == pytest.approx(float(p.L_t - p.l_ty), abs=LENGTH_TOL)


def test_closed_form_antiparallelogram(p):
    """Crossed four-bar with b1 = b3 = a, b2 = b4 = b (b > a): an antiparallelogram.

    Reflection in the symmetry axis of the isosceles trapezoid P1P3P4P2 (perpendicular to P2P4)
    maps P3 -> P1 and P2 -> P4, so the tibial link turns twice as fast as the diagonal P2P4. With
    eps(phi) = atan2(b sin phi, b cos phi - a), the angle of P2->P4 from the extension of P3->P2,
    and theta_bt = 2 pi - theta_bf (tibia parallel at phi = 0):
        theta_t_rel(phi) = -2 eps(phi)            for 0 < phi < pi.
    The crossing point C of the long links is on the symmetry axis, so |CP2| = |CP4| and
    |CP3| = |CP1|: C lies on the ellipses |CP2| + |CP3| = b and |CP1| + |CP4| = b (the fixed and
    moving centrodes of the antiparallelogram).
    """
    a, b = 0.01, 0.02
    q = p.replace(b1=a, b2=b, b3=a, b4=b, theta_bt=2 * math.pi - float(p.theta_bf))
    phi = _phi(np.linspace(5.0, 150.0, 30))
    closed = -2.0 * jnp.arctan2(b * jnp.sin(phi), b * jnp.cos(phi) - a)
    np.testing.assert_allclose(fourbar.theta_t_rel(phi, q), closed, atol=1e-10)  # acos near +-1: ~1e-12
    pts = fourbar.points(phi, q)
    c = fourbar.icr(phi, q)

    def dist(x, y):
        return jnp.linalg.norm(x - y, axis=-1)

    np.testing.assert_allclose(dist(c, pts["P2"]) + dist(c, pts["P3"]), b, atol=POINT_TOL)
    np.testing.assert_allclose(dist(c, pts["P1"]) + dist(c, pts["P4"]), b, atol=POINT_TOL)


@pytest.mark.parametrize("phi_deg", [0.0, 30.0, 90.0])
@pytest.mark.parametrize("rederive_theta_bt", [False, True])
def test_gradient_wrt_links(p, phi_deg, rederive_theta_bt):
    """d theta_t_rel / d(b1..b4), forward and reverse mode, against central differences.

    With ``rederive_theta_bt`` theta_bt follows the links (the optimiser's chain, DESIGN sec. 7).
    """
    phi = math.radians(phi_deg)

    def f(b):
        q = p.replace(b1=b[0], b2=b[1], b3=b[2], b4=b[3])
        if rederive_theta_bt:
            q = q.replace(theta_bt=fourbar.derive_theta_bt(q))
        return fourbar.theta_t_rel(phi, q)

    b0 = jnp.array([p.b1, p.b2, p.b3, p.b4])
    fd = np.array(
        [
            (f(b0.at[i].add(FD_STEP_LENGTH)) - f(b0.at[i].add(-FD_STEP_LENGTH))) / (2 * FD_STEP_LENGTH)
            for i in range(4)
        ]
    )
    scale = np.abs(fd).max()  # [rad/m], ~1e2; entries are 0 exactly at phi = 0 when theta_bt follows
    for grad in (jax.grad(f)(b0), jax.jacfwd(f)(b0)):
        assert np.all(np.isfinite(grad))
        np.testing.assert_allclose(grad, fd, rtol=0, atol=FD_TOL_LENGTH * max(scale, 1.0))


@pytest.mark.parametrize(
    "links, message",
    [
        ((0.010, 0.010), r"P2P4 > b1 \+ b2"),  # b1 + b2 = 20 mm < P2P4(120 deg) = 22.8 mm
        ((0.030, 0.010), r"P2P4 < \|b1 - b2\|"),  # |b1 - b2| = 20 mm > P2P4(0) = b4 - b3 = 10.3 mm
    ],
)
def test_check_assembly_rejects_triangle_p1p2p4(p, links, message):
    with pytest.raises(ValueError, match=message):
        fourbar.check_assembly(p.replace(b1=links[0], b2=links[1]))


def test_check_assembly_rejects_equal_b3_b4(p):
    with pytest.raises(ValueError, match="b3 = b4"):
        fourbar.check_assembly(p.replace(b4=p.b3))


def test_check_assembly_accepts_table_i(p):
    fourbar.check_assembly(p)


# --- the Chebyshev series of the knee map (what the dynamics evaluate) ---------------------------

SERIES_TOL = (1e-12, 1e-11, 1e-8)  # value, first and third phi-derivative, on the walking range


@functools.cache
def _series_and_linkage(order: int):
    """The ``order``-th phi-derivative of the knee curve from its series and from the linkage, each one
    compiled program over a vector of angles (op by op, the linkage's third derivative took most of
    the test's time), shared by the parametrisations (coefficients and parameters are arguments)."""
    fs, fe = fourbar.knee_curve_series, fourbar.knee_curve
    for _ in range(order):
        fs, fe = jax.jacfwd(fs), jax.jacfwd(fe)
    return jax.jit(jax.vmap(fs, in_axes=(0, None))), jax.jit(jax.vmap(fe, in_axes=(0, None)))


@pytest.mark.parametrize("scale_b3", [1.0, 0.8, 1.3])
def test_knee_series_equals_the_linkage_with_derivatives(scale_b3):
    p = presets.default_params()
    p = p.replace(b3=float(p.b3) * scale_b3)
    p = p.replace(theta_bt=float(fourbar.derive_theta_bt(p)))
    fourbar.check_assembly(p)
    phi = jnp.deg2rad(jnp.linspace(-10.0, 110.0, 241))
    coeffs = fourbar.knee_series(p)

    for order, tol in zip((0, 1, 3), SERIES_TOL, strict=True):
        fs, fe = _series_and_linkage(order)
        err = jnp.max(jnp.abs(fs(phi, coeffs) - fe(phi, p)))
        assert float(err) <= tol, (order, float(err))
    # the knee map built from it: equal to the exact map, and differentiable in the links
    for knee_args in ((0.3, 0.4), (-0.1, 1.2)):
        a = fourbar.knee_map(*knee_args, p, "fourbar")
        b = fourbar.knee_map(*knee_args, p, "fourbar", exact=True)
        np.testing.assert_allclose(a[0], b[0], atol=1e-12)
        np.testing.assert_allclose(a[1], b[1], atol=1e-12)

    def tibia(b1, exact):
        q = p.replace(b1=b1)
        return fourbar.knee_map(0.2, 0.7, q, "fourbar", exact=exact)[0]

    ga = jax.grad(tibia)(p.b1, False)
    gb = jax.grad(tibia)(p.b1, True)
    np.testing.assert_allclose(ga, gb, rtol=1e-9)


# the pieces against the series they interpolate, per derivative level (the levels are ~1-10 in size):
# values and first derivatives to rounding, the third to 1e-11 (tests against the linkage allow 1e-8)
PIECES_TOL = (1e-13, 1e-13, 1e-12, 1e-11, 1e-9)


@pytest.mark.parametrize("scale_b3", [1.0, 1.3])
def test_knee_series_pieces_equal_the_series_and_stay_differentiable_in_the_links(scale_b3):
    p = presets.default_params()
    p = p.replace(b3=float(p.b3) * scale_b3)
    p = p.replace(theta_bt=float(fourbar.derive_theta_bt(p)))
    levels = fourbar.knee_series_levels(p)
    table = fourbar.knee_series_table(levels)
    # every piece, its ends included (a piece boundary is where the lookup switches)
    edges = np.linspace(*fourbar.PHI_RANGE_DEG, fourbar.KNEE_PIECES + 1)
    phi = jnp.deg2rad(jnp.asarray(np.unique(np.concatenate([np.linspace(-20.0, 120.0, 2801), edges]))))
    got = jax.jit(fourbar.knee_curve_levels)(phi, table)
    want = jax.jit(fourbar.knee_curve_levels)(phi, levels)
    for level, tol in enumerate(PIECES_TOL):
        err = float(jnp.max(jnp.abs(got[:, level] - want[:, level])))
        assert err <= tol, (level, err)
    # under vmap the pieces' local basis is the Chebyshev recurrence instead of cos(k arccos u)
    vmapped = jax.jit(jax.vmap(fourbar.knee_curve_levels, in_axes=(0, None)))
    assert "cosine" not in vmapped.lower(phi, table).as_text()
    # the Radau step's two stages (a vmap of 2) keep the cosines, a batch of walkers around them not
    stages = jax.vmap(fourbar.knee_curve_levels, in_axes=(0, None))
    assert "cosine" in jax.jit(stages).lower(phi[:2], table).as_text()
    walkers = jax.jit(jax.vmap(stages, in_axes=(0, None)))
    assert "cosine" not in walkers.lower(phi[:10].reshape(5, 2), table).as_text()
    batched = vmapped(phi, table)
    for level, tol in enumerate(PIECES_TOL):
        err = float(jnp.max(jnp.abs(batched[:, level] - want[:, level])))
        assert err <= tol, ("vmap", level, err)

    # d/db1 of the knee map through the pieces equals that through the series
    def tibia(b1, pieces):
        q = p.replace(b1=b1)
        lv = fourbar.knee_series_levels(q)
        return fourbar.knee_curve_series(0.7, fourbar.knee_series_table(lv) if pieces else lv)[0]

    ga, gb = jax.grad(tibia)(p.b1, True), jax.grad(tibia)(p.b1, False)
    np.testing.assert_allclose(ga, gb, rtol=1e-11)


def test_series_params_replace_recomputes_the_coefficients():
    p = fourbar.with_knee_series(presets.default_params())
    q = p.replace(b1=float(p.b1) * 1.05)
    assert isinstance(q, fourbar.SeriesParams)
    want = fourbar.knee_series_table(fourbar.knee_series_levels(fourbar.plain_params(q)))
    np.testing.assert_allclose(q.knee_coeffs, want, atol=0)
    assert float(jnp.max(jnp.abs(q.knee_coeffs - p.knee_coeffs))) > 1e-6


def _gather_widths(hlo: str) -> set[tuple[int, ...]]:
    """Slice sizes of the (dynamic-)slices and gathers that read the knee table in an optimized HLO text."""
    sizes = re.findall(r"(?:dynamic_)?slice_sizes=\{([\d,]+)\}", hlo)
    return {tuple(int(x) for x in s.split(",")) for s in sizes}


def test_a_simulation_gathers_only_the_field_levels_of_the_knee_table():
    """The field and its stiff Jacobian read the knee table's first FIELD_LEVELS levels (9 of 15 columns
    per row: the mass matrix and the velocity terms need the map and two derivatives), for one walker
    and under ``vmap``; a derivative of the field in q (implicit gradients) reads the rest too, and that
    derivative equals central differences."""
    from jaxwalk import walker
    from jaxwalk.initial import initial_state
    from jaxwalk.params import WalkerConfig

    p0 = presets.default_params(-1.0)
    p, cfg = fourbar.with_knee_series(p0), WalkerConfig(knee="fourbar")
    s0 = initial_state(p0, "fourbar")
    lo = 3 * fourbar.FIELD_LEVELS
    hi = 3 * (fourbar.SERIES_LEVELS - fourbar.FIELD_LEVELS)
    row = lambda n: (1, fourbar.PIECE_TERMS, n)  # noqa: E731  one piece's rows of n columns

    def compiled(f, *args):
        c = jax.jit(f).lower(*args).compile()
        return c, _gather_widths(c.as_text())

    field = lambda q, qd: walker.field_and_jacobian(q, qd, p, cfg)[::2]  # noqa: E731
    _, single = compiled(field, s0.q, s0.qd)
    step = 1e-6
    ends = jnp.concatenate([s0.q + step * jnp.eye(6), s0.q - step * jnp.eye(6)])  # central differences
    many, batched = compiled(jax.vmap(field), ends, jnp.broadcast_to(s0.qd, (12, 6)))
    for got in (single, batched):
        assert row(lo) in got, got
        assert row(hi) not in got, got

    acc = lambda q: walker.acceleration(q, s0.qd, p, cfg)[0]  # noqa: E731
    jac_fn, widths = compiled(jax.jacfwd(acc), s0.q)
    assert row(hi) in widths
    jac = np.asarray(jac_fn(s0.q))
    qdd = np.asarray(many(ends, jnp.broadcast_to(s0.qd, (12, 6)))[0])
    fd = ((qdd[:6] - qdd[6:]) / (2 * step)).T  # column k: the central difference in q_k
    np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-4 * np.max(np.abs(jac)))
