"""Design variables of the four-bar knee: unconstrained ``z`` (4,) -> links b1..b4 that always assemble.

The map is built so that *every* ``z`` gives a linkage that closes over the whole knee range
(:data:`jaxwalk.fourbar.PHI_RANGE_DEG`) with a margin, so the optimiser never needs a constraint
for assembly and never proposes a walker that :func:`jaxwalk.fourbar.check_assembly` rejects:

- ``b4`` (the femur-side crossing link, the linkage's size) in ``b4_bounds`` [m];
- ``b3 = r b4`` with ``r`` in ``ratio_34`` (upper bound < 1: keeps b3 < b4, the Table I branch,
  and away from b3 = b4 where P2P4 vanishes at phi = 0);
- the diagonal P2P4(phi) = sqrt(b3^2 + b4^2 - 2 b3 b4 cos phi) (eq. 4) runs, over phi in
  [-20, 120] deg, between ``d_min = b4 - b3`` (phi = 0) and ``d_max = P2P4(120 deg)``. The triangle
  P1P2P4 closes iff |b1 - b2| <= P2P4 <= b1 + b2, so with ``S = b1 + b2 = s d_max``, ``s`` in
  ``sum_ratio`` (lower bound > 1) and ``D = b1 - b2 = v d_min``, |v| <= ``diff_ratio`` < 1, it closes
  at every phi with the margins ``s - 1`` and ``1 - |v|``.

Each coordinate is a sigmoid (``v``: a tanh) between its bounds, shifted so that ``z = 0`` is the
base design (the paper's Table I knee by default) exactly. ``theta_bt`` is re-derived for every
candidate (tibia parallel to the femur at phi = 0, eq. 9) and the attachment points Pt, Pf keep their
fraction of b1, b3; the JK-equivalence at full extension (the phi = 0 ICR on the pin knee) is built
into :func:`jaxwalk.fourbar.knee_map`, so every candidate is a valid walker equivalent to the JK leg at
phi = 0 (tests/test_optimize_params.py checks both claims on random and extreme ``z``).

``theta_bf`` stays at its base value: a fifth tangent would add 25 % to every gradient, and the
paper's design question is the link lengths.

Rejected alternative: optimising b1..b4 directly with penalty terms for assembly. A penalty lets
the optimiser step outside the assembly region (the walker then cannot even be simulated, so the
penalty's gradient is undefined there); a map into the feasible set makes infeasibility impossible.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxwalk.fourbar import PHI_RANGE_DEG, check_assembly, derive_theta_bt
from jaxwalk.params import WalkerParams

N_DESIGN = 4
NAMES = ("b1", "b2", "b3", "b4")
CORNER_Z = 40.0  # |z| at which every sigmoid sits on its bound to ~1e-17
#: cos of the largest knee angle of the assembly range: P2P4 is largest there
_COS_PHI_MAX = math.cos(math.radians(max(abs(a) for a in PHI_RANGE_DEG)))


def _logit(u):
    return math.log(u / (1.0 - u))


@dataclasses.dataclass(frozen=True)
class DesignBounds:
    """User-settable bounds of the four-bar design (defaults bracket the paper's Table I knee).

    Attributes:
        b4: (lo, hi) of the crossing link b4 [m] (Table I: 0.01794 m at L = 0.6 m).
        ratio_34: (lo, hi) of b3 / b4 [-]; hi < 1 (Table I: 0.428). Above ~0.6 the knee map's
            Chebyshev series stops converging to 1e-12 (check_assembly rejects such knees).
        sum_ratio: (lo, hi) of (b1 + b2) / max_phi P2P4 [-]; lo > 1 (Table I: 1.65).
        diff_ratio: largest |b1 - b2| / min_phi P2P4 [-]; < 1 (Table I: 0.099).
    """

    b4: tuple[float, float] = (0.012, 0.027)
    ratio_34: tuple[float, float] = (0.2, 0.55)
    sum_ratio: tuple[float, float] = (1.12, 2.4)
    diff_ratio: float = 0.75

    def __post_init__(self):
        def ordered(name, lo, hi):
            if not lo < hi:
                raise ValueError(f"DesignBounds.{name}: lower bound {lo} must be below upper bound {hi}")

        ordered("b4", *self.b4)
        ordered("ratio_34", *self.ratio_34)
        ordered("sum_ratio", *self.sum_ratio)
        if not self.b4[0] > 0.0:
            raise ValueError(f"DesignBounds.b4 must be positive, got {self.b4}")
        if not (0.0 < self.ratio_34[0] and self.ratio_34[1] < 1.0):
            raise ValueError(
                f"DesignBounds.ratio_34 = {self.ratio_34} must lie in (0, 1): b3 = b4 cannot assemble "
                "(P2P4 vanishes at phi = 0) and b3 > b4 is the other linkage branch"
            )
        if not self.sum_ratio[0] > 1.0:
            raise ValueError(
                f"DesignBounds.sum_ratio lower bound {self.sum_ratio[0]} must exceed 1 "
                "(b1 + b2 must exceed the longest diagonal P2P4 with a margin)"
            )
        if not 0.0 < self.diff_ratio < 1.0:
            raise ValueError(
                f"DesignBounds.diff_ratio = {self.diff_ratio} must lie in (0, 1) "
                "(|b1 - b2| must stay below the shortest diagonal P2P4 with a margin)"
            )


def diagonal_range(b3, b4):
    """(min, max) of the diagonal P2P4 over the knee range [m]: at phi = 0 and at the largest phi."""
    return b4 - b3, jnp.sqrt(b3**2 + b4**2 - 2.0 * b3 * b4 * _COS_PHI_MAX)


@dataclasses.dataclass(frozen=True)
class Parametrization:
    """``z`` (4,) -> b1..b4 (always assembled), centred so that ``z = 0`` is ``base``'s knee.

    Build with :func:`make_parametrization`; the offsets are host floats (static), ``z`` is traced.

    Attributes:
        bounds: the :class:`DesignBounds`.
        offsets: (4,) sigmoid / atanh offsets that put ``z = 0`` on the base design.
        frac_1t, frac_3f: attachment fractions l_1t / b1 and l_3f / b3 of the base design.
    """

    bounds: DesignBounds
    offsets: tuple[float, float, float, float]
    frac_1t: float
    frac_3f: float

    def coordinates(self, z):
        """(b4 [m], r, s, v) of the design ``z`` (see the module docstring)."""
        z = jnp.asarray(z, jnp.float64)
        c = self.offsets
        bd = self.bounds

        def between(lo_hi, zz, off):
            lo, hi = lo_hi
            return lo + (hi - lo) * jax.nn.sigmoid(zz + off)

        b4 = between(bd.b4, z[0], c[0])
        r = between(bd.ratio_34, z[1], c[1])
        s = between(bd.sum_ratio, z[2], c[2])
        v = bd.diff_ratio * jnp.tanh(z[3] + c[3])
        return b4, r, s, v

    def links(self, z):
        """b1..b4 [m] of the design ``z`` (4,) (traceable, smooth)."""
        b4, r, s, v = self.coordinates(z)
        b3 = r * b4
        d_min, d_max = diagonal_range(b3, b4)
        total, diff = s * d_max, v * d_min
        return jnp.stack([0.5 * (total + diff), 0.5 * (total - diff), b3, b4])

    def params(self, z, base: WalkerParams) -> WalkerParams:
        """``base`` with the knee of design ``z``: b1..b4, attachments, theta_bt re-derived (traceable)."""
        b = self.links(z)
        p = base.replace(
            b1=b[0], b2=b[1], b3=b[2], b4=b[3], l_1t=self.frac_1t * b[0], l_3f=self.frac_3f * b[2]
        )
        return p.replace(theta_bt=derive_theta_bt(p))

    def z_of(self, links) -> np.ndarray:
        """Inverse map (host side): the ``z`` of links b1..b4 [m] (ValueError outside the bounds)."""
        b1, b2, b3, b4 = (float(x) for x in links)
        d_min, d_max = (float(x) for x in diagonal_range(b3, b4))
        coords = (b4, b3 / b4, (b1 + b2) / d_max)
        bd = self.bounds
        z = []
        for name, y, (lo, hi), off in zip(
            ("b4", "ratio_34", "sum_ratio"),
            coords,
            (bd.b4, bd.ratio_34, bd.sum_ratio),
            self.offsets,
            strict=False,
        ):
            u = (y - lo) / (hi - lo)
            if not 0.0 < u < 1.0:
                raise ValueError(f"design outside DesignBounds.{name}: {y:.6g} not in ({lo}, {hi})")
            z.append(_logit(u) - off)
        w = (b1 - b2) / d_min / bd.diff_ratio
        if not abs(w) < 1.0:
            raise ValueError(
                f"design outside DesignBounds.diff_ratio: |b1 - b2| / d_min = {abs(w * bd.diff_ratio):.4g}"
            )
        z.append(math.atanh(w) - self.offsets[3])
        return np.asarray(z)


def make_parametrization(base: WalkerParams, bounds: DesignBounds | None = None) -> Parametrization:
    """The parametrization centred on ``base``'s knee (z = 0 reproduces it; ValueError if outside bounds)."""
    bounds = DesignBounds() if bounds is None else bounds
    b1, b2, b3, b4 = (float(getattr(base, k)) for k in NAMES)
    if not b3 < b4:
        raise ValueError(f"the base knee must have b3 < b4 (the Table I branch), got b3 = {b3}, b4 = {b4}")
    zero = Parametrization(bounds, (0.0, 0.0, 0.0, 0.0), 0.5, 0.5)
    offsets = tuple(float(x) for x in zero.z_of((b1, b2, b3, b4)))
    par = Parametrization(bounds, offsets, float(base.l_1t) / b1, float(base.l_3f) / b3)
    # the assembly inequalities hold by construction; the knee map's Chebyshev series converges
    # slowest at the bounds' corners (largest b3 / b4 above all), so check those once here
    for corner in itertools.product((-CORNER_Z, CORNER_Z), repeat=N_DESIGN):
        try:
            check_assembly(par.params(np.asarray(corner), base))
        except ValueError as err:
            raise ValueError(f"DesignBounds too wide: the corner z = {corner} is rejected: {err}") from None
    return par


def describe(p: WalkerParams) -> dict:
    """Host-side knee summary: b1..b4 [m], theta_bt [deg], and the margins of the assembly inequalities."""
    b1, b2, b3, b4 = (float(getattr(p, k)) for k in NAMES)
    d_min, d_max = (float(x) for x in diagonal_range(b3, b4))
    return dict(
        b1=b1,
        b2=b2,
        b3=b3,
        b4=b4,
        theta_bt_deg=math.degrees(float(p.theta_bt)),
        sum_margin=(b1 + b2) / d_max - 1.0,
        diff_margin=1.0 - abs(b1 - b2) / d_min,
    )
