"""Crossed four-bar knee kinematics (paper sec. II-B, eqs. 4-9) and the knee map for both knees.

Geometry, in the femur frame (coordinates equal world coordinates when theta_f = 0; x forward, y up):
b3 = P2P3 is fixed to the femur at Pf (P3Pf = l_3f) at angle theta_bf to the femur; b1 = P1P4 is fixed
to the tibia at Pt (P1Pt = l_1t) at angle theta_bt; the crossing links are b2 = P1P2 and b4 = P3P4.
phi is the angle at P3 between b3 and b4 (eq. 3: the 4B kneecap angle); phi = 0 is full extension.

A direction angle ``a`` means the unit vector ``e(a) = (sin a, -cos a)`` (the link convention of the
walker). With that convention eq. (9) reads: direction(P3->P2) = theta_f + theta_bf,
direction(P2->P4) = that + pi + psi, direction(P4->P1) = theta_f + theta_bf + psi + xi, and
theta_t = direction(P4->P1) + theta_bt. This is the orientation for which the tibial link lies below
the femoral link and b2, b4 cross (tests check both).

**The atan2 branch cut.** Eq. (7), ``psi = atan2(b4 sin phi, b3 - b4 cos phi)``, has its second
argument negative at phi = 0 whenever b3 < b4 (Table I), so phi = 0 sits exactly on atan2's cut and psi
jumps by 2 pi there. The mechanism is smooth: :func:`psi` measures the same angle relative to its
value at phi = 0, which is continuous and differentiable through phi = 0. At phi = 0 the diagonal
P2P4 is stationary (d(P2P4)/dphi = 0), so d xi/d phi = 0 and
``d theta_t / d phi = d psi / d phi = -b4 / (b4 - b3)`` exactly: the derivative is finite and non-zero.

**Leg equivalence (DESIGN sec. 1).** The ICR (intersection of b2 and b4) at phi = 0 is placed where
the pin knee of the JK leg is: the femur's knee point K_f = hip + L_f e(theta_f), and the tibia's
virtual knee point K_t (a tibia-fixed point that coincides with K_f at phi = 0). Below K_t the tibia
is the JK tibia, so at phi = 0 the two legs are identical. :func:`leg_lengths_4b` reports the paper's
4B lengths (hip to Pf, Pt to ankle, Pt to tibia mass) implied by this placement.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_batching import custom_vmap
from jax.custom_derivatives import SymbolicZero

from jaxwalk._trig import sincos
from jaxwalk.params import WalkerParams

TWO_PI = 2.0 * math.pi
PHI_RANGE_DEG = (-20.0, 120.0)  # knee working range checked by check_assembly [deg]


def unit(a):
    """Unit vector of direction angle ``a``: ``(sin a, -cos a)`` (shape (..., 2))."""
    s, c = sincos(a)
    return jnp.stack([s, -c], axis=-1)


def rot(theta, v):
    """Rotate the 2-vector(s) ``v`` counter-clockwise by ``theta`` [rad]."""
    s, c = sincos(theta)
    return jnp.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def diagonal(phi, b3, b4):
    """Length P2P4 [m], eq. (4). Stationary at phi = 0."""
    return jnp.sqrt(b3**2 + b4**2 - 2.0 * b3 * b4 * jnp.cos(phi))


def psi_paper(phi, b3, b4):
    """Angle psi exactly as printed in eq. (7) (with atan2's branch cut at phi = 0 when b3 < b4)."""
    return jnp.arctan2(b4 * jnp.sin(phi), b3 - b4 * jnp.cos(phi))


def psi(phi, b3, b4):
    """Angle psi of eq. (7) on the branch that is continuous through phi = 0 [rad].

    The vector (b3 - b4 cos phi, b4 sin phi) is measured relative to its direction at phi = 0,
    ``sign(b3 - b4) * (1, 0)``, so atan2's cut lies opposite to it (never reached for |phi| < pi).
    """
    s = jnp.sign(b3 - b4)
    ref = jnp.where(s > 0, 0.0, math.pi)
    return ref + jnp.arctan2(s * b4 * jnp.sin(phi), s * (b3 - b4 * jnp.cos(phi)))


def xi(phi, b1, b2, b3, b4):
    """Angle xi of eq. (8) at P4 in the triangle P1P2P4 [rad], 0 <= xi <= pi.

    The acos argument is clipped to [-1, 1] so that traced code never returns NaN; the host-side
    :func:`check_assembly` rejects geometries where the clip would bind.
    """
    d = diagonal(phi, b3, b4)
    arg = (b1**2 + d**2 - b2**2) / (2.0 * b1 * d)
    return jnp.arccos(jnp.clip(arg, -1.0 + 1e-15, 1.0 - 1e-15))


def _raw_sum(phi, p: WalkerParams):
    return p.theta_bf + psi(phi, p.b3, p.b4) + xi(phi, p.b1, p.b2, p.b3, p.b4) + p.theta_bt


def derive_theta_bt(p: WalkerParams):
    """theta_bt [rad] in [0, 2 pi) that makes the tibia parallel to the femur at phi = 0 (eq. 9)."""
    s = p.theta_bf + psi(0.0, p.b3, p.b4) + xi(0.0, p.b1, p.b2, p.b3, p.b4)
    return jnp.remainder(-s, TWO_PI)


def theta_t_rel(phi, p: WalkerParams):
    """Tibia angle relative to the femur, theta_t - theta_f [rad], eq. (9).

    The multiple of 2 pi is fixed from phi = 0 (a piecewise-constant offset, so gradients are
    untouched), giving a continuous function that is ~0 at phi = 0 and negative in flexion.
    """
    turns = jnp.round(_raw_sum(0.0, p) / TWO_PI)
    return _raw_sum(phi, p) - TWO_PI * turns


def points(phi, p: WalkerParams) -> dict:
    """Joint points of the linkage in the femur frame, relative to Pf (theta_f = 0) [m].

    Returns:
        dict with keys P1, P2, P3, P4, Pf, Pt (each shape (..., 2)).
    """
    phi = jnp.asarray(phi)
    u = unit(p.theta_bf + 0.0 * phi)  # direction P3 -> P2
    pf = jnp.zeros_like(u)
    p3 = pf - p.l_3f * u
    p2 = p3 + p.b3 * u
    ps = psi(phi, p.b3, p.b4)
    p4 = p2 + diagonal(phi, p.b3, p.b4)[..., None] * unit(p.theta_bf + math.pi + ps)
    dir41 = p.theta_bf + ps + xi(phi, p.b1, p.b2, p.b3, p.b4)
    p1 = p4 + p.b1 * unit(dir41)
    pt = p1 - p.l_1t * unit(dir41)
    return dict(P1=p1, P2=p2, P3=p3, P4=p4, Pf=pf, Pt=pt)


def _line_intersection(a0, a1, b0, b1):
    da, db = a1 - a0, b1 - b0
    den = da[..., 0] * db[..., 1] - da[..., 1] * db[..., 0]
    r = b0 - a0
    s = (r[..., 0] * db[..., 1] - r[..., 1] * db[..., 0]) / den
    return a0 + s[..., None] * da


def icr(phi, p: WalkerParams):
    """Instantaneous centre of rotation of the tibia w.r.t. the femur: b2 x b4 (femur frame) [m]."""
    pts = points(phi, p)
    return _line_intersection(pts["P1"], pts["P2"], pts["P3"], pts["P4"])


def knee_curve(phi, p: WalkerParams):
    """The four-bar's effect on the leg as three functions of phi, from the linkage (eqs. 4-9).

    Returns:
        (..., 3): ``theta_t_rel`` [rad] and the femur-frame vector (x, y) [m] from the femur's knee
        point K_f to the tibia's knee point K_t (both zero at phi = 0).
    """
    rel = theta_t_rel(phi, p)
    c0 = icr(0.0, p)
    local = (points(phi, p)["P1"] - c0) + rot(rel, c0 - points(0.0, p)["P1"])
    return jnp.concatenate([rel[..., None], local], axis=-1)


# Chebyshev series of knee_curve on the assembly range: the knee map of the dynamics. The linkage is
# analytic in phi wherever it assembles, so the series converges geometrically: with 64 terms it
# matches the linkage to ~1e-14 (values), ~6e-13 (first) and ~5e-9 (third derivative, of ~3) on the
# Table I knee and with b3 scaled by 0.5..1.3 (tests/test_fourbar.py); check_assembly rejects a
# geometry whose series has not converged (a linkage too close to its assembly limits). The
# coefficients are a fixed linear map of the linkage at the 64 Chebyshev nodes, so they stay
# differentiable in b1..b4, theta_bf, while derivatives in phi (mass matrix, velocity terms, Newton
# Jacobians) differentiate a cosine series instead of three levels of atan2 / acos geometry: the
# compiled four-bar acceleration shrinks from 2.7x to 1.45x the pin's (optimized HLO lines). 56 terms
# pass the tests above but leave a tail of 2e-12 at a corner of optimize's DesignBounds; 48 fail the
# third-derivative test at b3 x 1.3 (3.8e-8 > 1e-8).
SERIES_TERMS = 64
_SERIES_LO, _SERIES_HI = (math.radians(a) for a in PHI_RANGE_DEG)
_SERIES_THETA = np.pi * (np.arange(SERIES_TERMS) + 0.5) / SERIES_TERMS  # Chebyshev nodes (first kind)
_SERIES_NODES = _SERIES_LO + 0.5 * (np.cos(_SERIES_THETA) + 1.0) * (_SERIES_HI - _SERIES_LO)
_SERIES_DCT = 2.0 / SERIES_TERMS * np.cos(np.outer(np.arange(SERIES_TERMS), _SERIES_THETA))
_SERIES_DCT[0] *= 0.5
_SERIES_K = np.arange(SERIES_TERMS, dtype=float)
_SERIES_EDGE = 1e-9  # the basis' argument stays this far inside [-1, 1] (arccos' derivative is singular)
SERIES_TAIL_TOL = 1e-12  # largest allowed |coefficient| among the last four (convergence check)


#: derivative levels of the series kept by :func:`knee_series_levels`: the knee map and its first four
#: phi-derivatives (the vector field needs two, its Jacobians - Newton, implicit gradients - three, and
#: one more keeps second derivatives of those exact)
SERIES_LEVELS = 5
#: levels looked up together: the field's (0 .. FIELD_LEVELS - 1) and the rest, which only a derivative
#: of the field reads (:func:`knee_lookup`), so that a simulation gathers and multiplies 9 of the 15 columns
FIELD_LEVELS = 3


def _chebyshev_derivative_matrix(n: int) -> np.ndarray:
    """(n, n) matrix taking the coefficients of sum_k c_k T_k(s) to those of its derivative in s."""
    d = np.zeros((n, n))
    for j in range(n):
        c = np.zeros(n)
        c[j] = 1.0
        out = np.zeros(n + 1)  # recurrence d_{k-1} = d_{k+1} + 2 k c_k, then d_0 halved
        for k in range(n - 1, 0, -1):
            out[k - 1] = out[k + 1] + 2.0 * k * c[k]
        out[0] *= 0.5
        d[:, j] = out[:n]
    return d


#: d/dphi of a series on PHI_RANGE_DEG, as a linear map of its coefficients
_SERIES_DPHI = _chebyshev_derivative_matrix(SERIES_TERMS) * 2.0 / (_SERIES_HI - _SERIES_LO)


def knee_series(p: WalkerParams):
    """Chebyshev coefficients (SERIES_TERMS, 3) of :func:`knee_curve` on phi in PHI_RANGE_DEG."""
    return jnp.asarray(_SERIES_DCT) @ knee_curve(jnp.asarray(_SERIES_NODES), p)


#: :func:`knee_series` as one compiled call, for host-side checks (op by op it took ~10 ms)
_knee_series_compiled = jax.jit(knee_series)


def knee_series_levels(p_or_coeffs):
    """Coefficients of :func:`knee_curve` and of its first SERIES_LEVELS - 1 phi-derivatives.

    Args:
        p_or_coeffs: parameters, or the (SERIES_TERMS, 3) coefficients of :func:`knee_series`.
    Returns:
        (SERIES_TERMS, SERIES_LEVELS * 3): columns ``3 l .. 3 l + 2`` are the series of
        d^l knee_curve / d phi^l, so that one product with the basis evaluates them all.
    """
    c = p_or_coeffs if isinstance(p_or_coeffs, jax.Array | np.ndarray) else knee_series(p_or_coeffs)
    levels = [c]
    for _ in range(SERIES_LEVELS - 1):
        levels.append(jnp.asarray(_SERIES_DPHI) @ levels[-1])
    return jnp.concatenate(levels, axis=1)


def _series_argument(phi):
    """phi mapped to the series' argument s in [-1, 1], clipped _SERIES_EDGE inside its ends."""
    s = (2.0 * phi - (_SERIES_LO + _SERIES_HI)) / (_SERIES_HI - _SERIES_LO)
    return jnp.clip(s, -1.0 + _SERIES_EDGE, 1.0 - _SERIES_EDGE)


def _series_basis(phi):
    """Chebyshev polynomials T_k(s) = cos(k arccos s) of phi mapped to s in [-1, 1], (..., SERIES_TERMS).

    One fused elementwise kernel (the recurrence T_{k+1} = 2 s T_k - T_{k-1} has fewer flops but XLA
    emits one kernel per term: measured 58 kernels and slower). Only evaluated at stop_gradient'ed
    angles by the simulations (:func:`knee_lookup`), so arccos' singular derivative at the ends is
    never taken there. Outside the range the argument is clipped (simulations flag a knee there).
    """
    return jnp.cos(jnp.arccos(_series_argument(phi))[..., None] * _SERIES_K)


# The derivative levels as piecewise series for the simulations: KNEE_PIECES equal pieces of the series'
# argument s in [-1, 1], on each a Chebyshev series of PIECE_TERMS terms in the local u in [-1, 1]
# (interpolating the levels at the piece's Chebyshev nodes). Evaluating one is a table lookup, 12
# cosines and a (12 x 9) product for the field's levels (:func:`knee_lookup`), where the whole range's
# series costs 64 cosines (XLA:CPU's f64 cos, ~15 ns each: the basis was ~20 % of the four-bar
# acceleration, libm's cos 17 % of a four-bar walk's time under perf) and a (64 x 15) product. Against
# that series on the assembly range (Table I knee): 7.5e-15, 5.1e-15, 7.8e-15, 1.2e-12, 1.7e-10 for the
# map and its first four derivatives (the levels are ~1-10; 32 pieces of 16 terms: 1.4e-14, 8e-15,
# 6e-15, 5e-13, 5e-11, for 0.86x / 0.88x the vmapped acceleration's time with a shared / batched table
# and 0.95x a vmapped walk's, 21 rounds alternating; 64 pieces of 10 terms and 48 of 12 miss the tests'
# 1e-11 on the third derivative). Local monomials evaluated by Horner ran as fast but made the four-bar
# periodic-gait solver's compile 20 s longer (more operations per evaluation in a program that evaluates
# the field in many places). The table is a fixed linear map of the levels, so it stays differentiable in
# the links.
KNEE_PIECES = 64
PIECE_TERMS = 12


def _piece_matrix() -> np.ndarray:
    """(KNEE_PIECES, PIECE_TERMS, SERIES_TERMS): each T_k's local Chebyshev coefficients on each piece."""
    theta = np.pi * (np.arange(PIECE_TERMS) + 0.5) / PIECE_TERMS
    u = np.cos(theta)  # the local Chebyshev nodes
    dct = 2.0 / PIECE_TERMS * np.cos(np.outer(np.arange(PIECE_TERMS), theta))
    dct[0] *= 0.5
    out = np.empty((KNEE_PIECES, PIECE_TERMS, SERIES_TERMS))
    for j in range(KNEE_PIECES):
        s = -1.0 + (2 * j + 1 + u) / KNEE_PIECES
        out[j] = dct @ np.cos(np.arccos(np.clip(s, -1.0, 1.0))[:, None] * _SERIES_K[None, :])
    return out


_PIECES = _piece_matrix()
_PIECE_K = np.arange(PIECE_TERMS, dtype=float)


def knee_series_table(levels):
    """The derivative levels (:func:`knee_series_levels`, (SERIES_TERMS, 3 SERIES_LEVELS)) in pieces,
    each a local Chebyshev series: (KNEE_PIECES, PIECE_TERMS, 3 SERIES_LEVELS), what simulations carry."""
    return jnp.einsum("jdk,kc->jdc", jnp.asarray(_PIECES), levels)


#: the smallest ``vmap`` that takes the recurrence: the Radau step evaluates its two stages as a ``vmap``
#: of 2, which keeps the cosines, so a single walker's programs (the periodic-gait solver's among them,
#: whose compile time is a target) are the ones measured before the recurrence
_MIN_BATCH = 3


@custom_vmap
def _local_basis(u):
    """T_0..T_{PIECE_TERMS-1}(u) of the local argument u in [-1, 1], (..., PIECE_TERMS): unbatched
    ``cos(k arccos u)`` (one fused kernel); under ``vmap`` of a batch of walkers (at least
    ``_MIN_BATCH``, not the Radau step's two stages) the three-term recurrence
    ``T_{k+1} = 2 u T_k - T_{k-1}``: multiply-adds that vectorise across the batch, where XLA:CPU calls
    libm's cos per element (``cos`` was 17 % of a vmapped batch of 20 four-bar walkers under ``perf``).
    Alternating rounds: 40 vmapped four-bar walkers 0.93x the time (0.87x with the stages' vmap taking
    it too; left to the walkers' vmap, see ``_MIN_BATCH``). Not differentiated
    (``custom_vmap``; the simulations' phi-derivatives come from the derivative levels)."""
    return jnp.cos(jnp.arccos(u)[..., None] * _PIECE_K)


@_local_basis.def_vmap
def _local_basis_vmap(axis_size, in_batched, u):
    if not in_batched[0]:
        return _local_basis(u), False
    if axis_size < _MIN_BATCH:
        # the Radau step's two stages: as unbatched (elementwise in u), and a batch of walkers around
        # them still reaches this rule with its own axis
        return _local_basis(u), True
    t = [jnp.ones_like(u), u]
    for _ in range(2, PIECE_TERMS):
        t.append(2.0 * u * t[-1] - t[-2])
    return jnp.stack(t, axis=-1), True


def knee_curve_levels(phi, levels):
    """:func:`knee_curve` and its phi-derivatives 0..SERIES_LEVELS-1 at ``phi``, (..., SERIES_LEVELS, 3).

    Args:
        levels: :func:`knee_series_levels` (evaluated as the series) or :func:`knee_series_table`
            (the same functions in pieces, what simulations use).
    """
    if levels.ndim == 3:
        _, basis, rows = knee_lookup(phi, levels)
        out = jnp.concatenate([_levels_product(basis, r) for r in rows], axis=-1)
    else:
        out = _series_basis(phi) @ levels
    return out.reshape(out.shape[:-1] + (SERIES_LEVELS, 3))


def knee_lookup(phi, levels):
    """What evaluating the levels at ``phi0 = stop_gradient(phi)`` needs: ``(phi0, basis, rows)``.

    ``basis`` (..., n) are the Chebyshev polynomials at phi0 and ``rows`` the coefficients they multiply
    (the piece holding phi0 of :func:`knee_series_table`, or the whole range's :func:`knee_series_levels`)
    in two groups: ``(levels 0 .. FIELD_LEVELS - 1, the rest)``, (..., n, 3 FIELD_LEVELS) and
    (..., n, 3 (SERIES_LEVELS - FIELD_LEVELS)), so that level ``l < FIELD_LEVELS`` is
    ``basis @ rows[0][..., 3 l : 3 l + 3]``. A simulation's field reads the first group only, so the
    second is never gathered there (vmap 256, in one process against one group of all levels: the
    four-bar acceleration 0.87x / 0.90x the time with a shared / batched table, 256 walkers 0.91x);
    derivatives of the field (implicit gradients) read both.
    Computed once per angle and shared by every derivative taken there (:func:`knee_curve_jet`). Not
    differentiated in ``phi`` (the phi-derivatives come from the levels): the pieces' local ``arccos``
    has a singular derivative at each piece's ends. Derivatives in ``levels`` (the links b1..b4) pass
    through ``rows``.
    """
    phi0 = jax.lax.stop_gradient(jnp.asarray(phi))
    cut = 3 * FIELD_LEVELS
    if levels.ndim == 2:
        return phi0, _series_basis(phi0), (levels[:, :cut], levels[:, cut:])
    x = (_series_argument(phi0) + 1.0) * (0.5 * KNEE_PIECES)
    j = jnp.clip(jnp.floor(x), 0, KNEE_PIECES - 1).astype(jnp.int32)
    u = jnp.clip(2.0 * (x - j) - 1.0, -1.0, 1.0)
    # two gathers of column ranges (not one gather sliced): the second is dead code in a simulation
    return phi0, _local_basis(u), (levels[j, :, :cut], levels[j, :, cut:])


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _jet_level(level, d, basis, rows):
    """Level ``level`` of the knee curve at ``phi0 + d``, for ``d = phi - phi0`` whose value is zero.

    The value is the level at phi0 (``d`` only carries derivatives); its derivative in ``d`` is the
    next level (zero past the last), and in ``rows`` (the links' derivatives) the same product, so
    every order of autodiff costs a slice of one shared product (per group of levels, :func:`knee_lookup`)
    and one multiply per tangent."""
    del d
    return _level_of(level, basis, rows)


def _level_of(level, basis, rows):
    """Level ``level`` from the product of its group of ``rows`` (:func:`knee_lookup`)."""
    group, at = (0, level) if level < FIELD_LEVELS else (1, level - FIELD_LEVELS)
    return _levels_product(basis, rows[group])[..., 3 * at : 3 * at + 3]


def _levels_product(basis, rows):
    """The levels of one group at the lookup's angle (:func:`knee_lookup`): one product (a ``dot``, which XLA
    does not fuse with its operands, so the basis' cosines are computed once; the levels' calls share
    it by XLA's common-subexpression elimination). Multiply-and-sum per level let XLA fuse the basis
    into each level's kernel: 204 cosine elements per four-bar Newton iteration against 76."""
    spec = "...d,...dc->...c" if rows.ndim == basis.ndim + 1 else "...d,dc->...c"
    return jnp.einsum(spec, basis, rows)


def _jet_level_jvp(level, primals, tangents):
    d, basis, rows = primals
    dd, _, drows = tangents  # basis is a function of phi0 = stop_gradient(phi): its tangent is zero
    out = _jet_level(level, d, basis, rows)
    tan = jnp.zeros_like(out)
    if type(drows[0 if level < FIELD_LEVELS else 1]) is not SymbolicZero:
        # the same product with the links' tangents of the level's group (the other group is not read)
        tan = tan + _level_of(level, basis, drows)
    if type(dd) is not SymbolicZero and level + 1 < SERIES_LEVELS:
        tan = tan + _jet_level(level + 1, d, basis, rows) * jnp.asarray(dd)[..., None]
    return out, tan


_jet_level.defjvp(_jet_level_jvp, symbolic_zeros=True)


def knee_curve_jet(phi, lookup):
    """:func:`knee_curve` at ``phi`` from a :func:`knee_lookup` taken at ``phi``'s value.

    Its value is level 0 at phi0 and its phi-derivatives of every order are the next levels exactly
    (zero past SERIES_LEVELS - 1), while each costs a slice of one product and a multiply per tangent:
    no level of autodiff (mass matrix, convective terms, Newton and implicit-gradient Jacobians)
    differentiates the series. Derivatives in the links b1..b4 pass through the coefficients.
    ``phi`` must have the value the lookup was taken at (callers take both from the same angle).
    """
    phi0, basis, rows = lookup
    return _jet_level(0, jnp.asarray(phi) - phi0, basis, rows)


def knee_curve_series(phi, coeffs):
    """:func:`knee_curve` from its series (``phi`` scalar or (n,)) (..., 3).

    Args:
        phi: four-bar angle [rad].
        coeffs: (SERIES_TERMS, 3) coefficients (:func:`knee_series`), the derivative levels of
            :func:`knee_series_levels`, or their pieces (:func:`knee_series_table`, what simulations
            carry): all give the same values (to ~1e-14); with the levels or pieces, derivatives in phi
            are evaluated from the derivative series (:func:`knee_curve_jet`).
    """
    if coeffs.shape[-1] == 3:
        return _series_basis(phi) @ coeffs
    return knee_curve_jet(phi, knee_lookup(phi, coeffs))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SeriesParams(WalkerParams):
    """:class:`~jaxwalk.params.WalkerParams` carrying the four-bar's knee series (as pieces).

    Made by :func:`with_knee_series` once at the entry of a simulation, so that the series is
    computed once per call instead of once per kinematics evaluation (it halves the four-bar's
    compiled acceleration). ``replace`` recomputes the coefficients, so they never go stale.
    """

    knee_coeffs: jax.Array = None  # (KNEE_PIECES, PIECE_TERMS, 3 SERIES_LEVELS): knee_series_table

    def replace(self, **changes) -> SeriesParams:
        return with_knee_series(WalkerParams.replace(plain_params(self), **changes))


def plain_params(p: WalkerParams) -> WalkerParams:
    """The :class:`WalkerParams` part of ``p`` (drops derived coefficients)."""
    if type(p) is WalkerParams:
        return p
    names = [f.name for f in dataclasses.fields(WalkerParams)]
    return WalkerParams(**{n: getattr(p, n) for n in names})


def with_knee_series(p: WalkerParams) -> SeriesParams:
    """``p`` with its knee series attached as pieces (:func:`knee_series_table`; traceable, recomputed
    from ``p``'s links)."""
    base = plain_params(p)
    names = [f.name for f in dataclasses.fields(WalkerParams)]
    table = knee_series_table(knee_series_levels(base))
    return SeriesParams(**{n: getattr(base, n) for n in names}, knee_coeffs=table)


def series_of(p: WalkerParams):
    """The knee series a simulation evaluates: ``p``'s attached pieces (:func:`with_knee_series`), or
    the whole range's levels computed from ``p`` where none are attached."""
    coeffs = getattr(p, "knee_coeffs", None)
    return knee_series_levels(p) if coeffs is None else coeffs


def knee_map(theta_f, theta_k, p: WalkerParams, knee: str, exact: bool = False, lookup=None):
    """Tibia angle and knee offset for either knee, the single interface downstream code uses.

    Args:
        theta_f: femur angle [rad].
        theta_k: kneecap angle [rad] (JK: theta_f - theta_t, eq. 2; 4B: phi, eq. 3).
        p: parameters.
        knee: static ``"pin"`` or ``"fourbar"``.
        exact: static; four-bar only: evaluate the linkage itself instead of its Chebyshev series
            (:func:`knee_series`, equal to ~1e-14 on the assembly range; the dynamics use the series).
            Outside PHI_RANGE_DEG only ``exact`` is meaningful (simulations flag the knee there).
        lookup: four-bar only, optional: :func:`knee_lookup` of ``p``'s series taken at ``theta_k``'s
            value, shared by several evaluations at the same angle (the field's derivatives).
    Returns:
        (theta_t [rad], dk [m] shape (..., 2)): dk is the world vector from the femur's knee point
        K_f = hip + L_f e(theta_f) to the tibia's knee point K_t (zero for the pin knee and at phi = 0).
    """
    if knee == "pin":
        theta_t = theta_f - theta_k
        return theta_t, jnp.zeros(jnp.shape(theta_t) + (2,))
    if knee != "fourbar":
        raise ValueError(f"knee must be 'pin' or 'fourbar', got {knee!r}")
    if exact:
        g = knee_curve(theta_k, p)
    elif lookup is not None:
        g = knee_curve_jet(theta_k, lookup)
    else:
        g = knee_curve_series(theta_k, series_of(p))
    return theta_f + g[..., 0], rot(theta_f, g[..., 1:])


def leg_lengths_4b(p: WalkerParams) -> dict:
    """The paper's 4B leg lengths implied by placing the phi = 0 ICR at the JK knee [m].

    Returns:
        dict: L_f (hip to Pf along the femur), L_t (Pt to ankle along the tibia), l_ty (Pt to the
        tibia mass along the tibia), and the lateral (forward) offsets of Pf and Pt from the leg axis.
    """
    c0 = icr(0.0, p)
    pts = points(0.0, p)
    # femur axis points along -y in the femur frame; "along" = distance downwards
    pf_rel, pt_rel = pts["Pf"] - c0, pts["Pt"] - c0
    return dict(
        L_f=p.L_f - pf_rel[1],  # hip->Pf = L_f + (Pf - C0) . e with e = (0, -1)
        L_t=p.L_t + pt_rel[1],  # Pt->ankle = L_t - (Pt - C0) . e
        l_ty=p.l_ty + pt_rel[1],
        Pf_forward_offset=pf_rel[0],
        Pt_forward_offset=pt_rel[0],
    )


def check_assembly(p: WalkerParams, phi_range_deg=PHI_RANGE_DEG, n: int = 1401) -> None:
    """Raise ``ValueError`` unless the four-bar assembles for every phi in ``phi_range_deg``.

    The triangle P2P3P4 always closes (eq. 4) unless b3 = b4 (P2P4 vanishes at phi = 0); the
    triangle P1P2P4 closes iff |b1 - b2| <= P2P4 <= b1 + b2. The message names the failing
    inequality and the first angle at which it fails.
    """
    b1, b2, b3, b4 = (float(getattr(p, k)) for k in ("b1", "b2", "b3", "b4"))
    if min(b1, b2, b3, b4) <= 0.0:
        raise ValueError(f"four-bar links must be positive, got b1..b4 = {b1, b2, b3, b4}")
    if abs(b3 - b4) < 1e-9 * max(b3, b4):
        raise ValueError("four-bar cannot assemble at phi = 0: b3 = b4 makes P2P4 vanish (eq. 4)")
    phis = np.deg2rad(np.linspace(*phi_range_deg, n))
    d = np.sqrt(b3**2 + b4**2 - 2 * b3 * b4 * np.cos(phis))
    for bad, what in (
        (d > b1 + b2, "P2P4 > b1 + b2 (triangle P1P2P4 cannot close: links too short)"),
        (d < abs(b1 - b2), "P2P4 < |b1 - b2| (triangle P1P2P4 cannot close: b1, b2 too unequal)"),
    ):
        if bad.any():
            at = np.rad2deg(phis[np.argmax(bad)])
            raise ValueError(
                f"four-bar (b1..b4 = {b1:.5g}, {b2:.5g}, {b3:.5g}, {b4:.5g} m) cannot assemble at "
                f"phi = {at:.1f} deg: {what}"
            )
    tail = float(np.max(np.abs(np.asarray(_knee_series_compiled(p))[-4:])))
    if not tail <= SERIES_TAIL_TOL:
        raise ValueError(
            f"four-bar (b1..b4 = {b1:.5g}, {b2:.5g}, {b3:.5g}, {b4:.5g} m) is too close to its assembly "
            f"limits over phi in {phi_range_deg} deg: the knee map's Chebyshev series does not converge "
            f"(tail coefficient {tail:.1e} > {SERIES_TAIL_TOL:.0e})"
        )
