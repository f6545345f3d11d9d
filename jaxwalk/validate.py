"""Host-side validation of parameter sets: clear ``ValueError`` for non-physical input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from jaxwalk import feet, fourbar
from jaxwalk.params import N_FOOT_COEFFS, WalkerConfig, WalkerParams

# ---------------------------------------------------------------------------------------------

_POSITIVE = (
    "M m_f I_f L_f m_t I_t L_t l_ty b1 b2 b3 b4 k_knee knee_width knee_torque_width "
    "foot_a foot_b k_ground mu v_slip pen_width scuff_width g dt rtol atol dt_min dt_max"
).split()
_NONNEGATIVE = "c_knee c_ground l_f l_1t l_3f scuff_angle".split()
MAX_SLOPE = math.radians(30.0)


def validate(params: WalkerParams, config: WalkerConfig | None = None) -> WalkerParams:
    """Check that a single (unbatched) parameter set is physical; raise ``ValueError`` if not.

    Checks: every leaf finite; masses, lengths, inertias, stiffnesses and widths positive; damping
    non-negative; mass positions within their links; |slope| < 30 deg; the foot convex; and, for a
    four-bar knee, that the linkage assembles over the knee's working range.

    Args:
        params: the parameters (no batch dimension).
        config: the static configuration; the four-bar check runs unless ``config.knee == "pin"``.
    Returns:
        ``params`` unchanged, for chaining.
    Raises:
        ValueError: naming the field and the reason.
    """
    for f in dataclasses.fields(params):
        v = np.asarray(getattr(params, f.name), dtype=float)
        if not np.all(np.isfinite(v)):
            raise ValueError(f"WalkerParams.{f.name} is not finite: {v}")
    for name in _POSITIVE:
        v = float(getattr(params, name))
        if not v > 0.0:
            raise ValueError(f"WalkerParams.{name} must be positive, got {v}")
    for name in _NONNEGATIVE:
        v = float(getattr(params, name))
        if v < 0.0:
            raise ValueError(f"WalkerParams.{name} must be non-negative, got {v}")
    if float(params.l_f) > float(params.L_f):
        raise ValueError(f"WalkerParams.l_f = {float(params.l_f)} exceeds the femur length L_f")
    if float(params.l_1t) > float(params.b1):
        raise ValueError("WalkerParams.l_1t must lie on the tibial link b1 (0 <= l_1t <= b1)")
    if float(params.l_3f) > float(params.b3):
        raise ValueError("WalkerParams.l_3f must lie on the femoral link b3 (0 <= l_3f <= b3)")
    if not float(params.dt_min) <= float(params.dt_max):
        raise ValueError("WalkerParams.dt_min must not exceed dt_max")
    if abs(float(params.slope)) >= MAX_SLOPE:
        raise ValueError(
            f"WalkerParams.slope = {math.degrees(float(params.slope)):.2f} deg is out of range "
            f"(|slope| < {math.degrees(MAX_SLOPE):.0f} deg)"
        )
    if np.shape(params.foot_coeffs) != (N_FOOT_COEFFS,) or np.shape(params.foot_heel) != (2,):
        raise ValueError(f"WalkerParams.foot_coeffs must have shape ({N_FOOT_COEFFS},) and foot_heel (2,)")
    feet.check_convex(params)
    if config is None or config.knee == "fourbar":
        fourbar.check_assembly(params)
    return params
