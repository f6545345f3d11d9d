"""Built-in parameter sets (../shared/params/PARAMETERS.md) and the paper's Table I knee."""

from __future__ import annotations

import math

import numpy as np

from jaxwalk.fourbar import derive_theta_bt
from jaxwalk.params import G_STANDARD, N_FOOT_COEFFS, WalkerParams, as_leaf

# ---------------------------------------------------------------------------------------------

#: Table I of the paper, in units of the scale L [m] (L = 0.6).
TABLE_I = {"b1": 0.0305, "b2": 0.0322, "b3": 0.0128, "b4": 0.0299}
TABLE_I_SCALE = 0.6
TABLE_I_THETA_BF_DEG = 25.00
TABLE_I_THETA_BT_DEG = 75.26

#: The lab's nondimensional factors (PARAMETERS.md). Set A: GenerateWorkspaceOfOptimization1.m;
#: set B: GenerateWorkSpace.m (the built robot).
LAB_FACTORS = {
    "A": dict(
        Mall=6.0,
        Lall=0.6,
        mF=0.0304791095281155,
        mT=0.0104235881111389,
        IFF=0.149979704115947,
        ITF=0.157375211083346,
        LFF=0.2727,
        lFF=0.306467156337321,
        lTF=0.552490132578806,
        lTxF=0.0369,
        kF=5.3823,
        bF=0.6430,
        footsize=0.2,
        er=0.3662,
    ),
    "B": dict(
        Mall=6.0468,
        Lall=0.55,
        mF=0.192598373751611,
        mT=0.0530420085765054,
        IFF=0.148744865695891,
        ITF=0.170021068873086,
        LFF=0.294125475047120,
        lFF=0.338330397327836,
        lTF=0.471055812282866,
        lTxF=0.0528879438025841,
        kF=5.3823,
        bF=0.6430,
        footsize=0.2,
        er=0.3662,
    ),
}

#: Default contact and smoothing coefficients; the reasons are in docs/model.md ("Parameters" table,
#: "Where jaxwalk departs from the paper").
CONTACT_DEFAULTS = dict(
    k_ground=1.0e7,  # static penetration of a 60 N walker ~0.33 mm (sub-millimetre)
    c_ground=10.0,  # Hunt-Crossley: restitution 0.25 at the heel's 0.39 m/s (jaxwalk.impact.hc_restitution)
    mu=1.0,  # the lab's rigid model never slips; a high mu keeps the stance foot stuck
    v_slip=1.0e-2,  # regularised Coulomb; slip per stance ~ v_slip * stance time at most
    pen_width=1.0e-5,  # softplus width of the penetration gate (10 um)
    scuff_angle=0.05,  # swing-foot scuffing ignored while the knee is flexed > ~3 deg
    scuff_width=0.01,
)
KNEE_SMOOTHING_DEFAULTS = dict(knee_width=1.0e-4, knee_torque_width=1.0e-2)
# adaptive steps (stiffly filtered error estimate, jaxwalk.simulate): at 1e-4 the pin walker's GRF peak over
# 1.6 s is within 2.0e-4 of the dt = 1.25e-5 fixed-step reference and its hip within 0.9 um; 1e-6 gives
# 1.4e-5 and 0.02 um at 1.8x the cost (benchmarks/integrator.py); dt_max = 2e-2 would save another 20 % of
# the steps but loses 30 um of hip position
ADAPTIVE_DEFAULTS = dict(rtol=1e-4, atol=1e-4, dt_min=1e-6, dt_max=5e-3)
DT_DEFAULT = 1.0e-4  # fixed-step runs: dt = 4e-4 falls, 2e-4 has Newton failures at heel strike


def arc_foot(radius: float, half_angle: float) -> dict:
    """Foot fields for the lab's circular arc: chord from the ankle forward, arc below the chord.

    Args:
        radius: arc radius R [m].
        half_angle: half of the arc's opening angle [rad].
    Returns:
        dict of the ``foot_*`` fields of :class:`WalkerParams`.
    """
    return dict(
        foot_a=radius,
        foot_b=radius,
        foot_coeffs=np.zeros(N_FOOT_COEFFS),
        foot_psi_heel=-half_angle,
        foot_psi_toe=half_angle,
        foot_heel=np.zeros(2),
    )


def from_lab_factors(
    name_or_factors: str | dict = "A",
    *,
    slope_deg: float = -1.0,
    Mall: float | None = None,
    Lall: float | None = None,
) -> WalkerParams:
    """Build dimensional :class:`WalkerParams` from the lab's nondimensional factors.

    The lab measures the femur mass position from the hip (``l_f = lFF L_f``); here it is
    converted to the paper's convention, from the knee: ``l_f = (1 - lFF) L_f``.

    Args:
        name_or_factors: ``"A"`` or ``"B"`` (see :data:`LAB_FACTORS`) or a dict of factors.
        slope_deg: slope in degrees, paper sign (negative = downhill).
        Mall: total mass override [kg]; Lall: total leg length override [m].
    Returns:
        WalkerParams with the paper's Table I knee (scale L = 0.6) and theta_bt derived so that the
        tibia is parallel to the femur at phi = 0.
    """
    f = dict(LAB_FACTORS[name_or_factors]) if isinstance(name_or_factors, str) else dict(name_or_factors)
    if Mall is not None:
        f["Mall"] = Mall
    if Lall is not None:
        f["Lall"] = Lall
    Mall_, Lall_, g = f["Mall"], f["Lall"], G_STANDARD
    m_f, m_t = f["mF"] * Mall_, f["mT"] * Mall_
    L_f = f["LFF"] * Lall_
    L_t = (1.0 - f["LFF"]) * Lall_
    knee_geo = table_i_knee()
    vals = dict(
        M=(1.0 - 2.0 * (f["mF"] + f["mT"])) * Mall_,
        m_f=m_f,
        I_f=f["IFF"] * m_f * L_f**2,
        L_f=L_f,
        l_f=(1.0 - f["lFF"]) * L_f,
        m_t=m_t,
        I_t=f["ITF"] * m_t * L_t**2,
        L_t=L_t,
        l_ty=f["lTF"] * L_t,
        l_tx=f["lTxF"] * L_t,
        k_knee=f["kF"] * Mall_ * g * Lall_,
        c_knee=f["bF"] * Mall_ * math.sqrt(g) * Lall_**1.5,
        slope=math.radians(slope_deg),
        g=g,
        dt=DT_DEFAULT,
        **knee_geo,
        **arc_foot(f["footsize"] * Lall_, f["er"]),
        **CONTACT_DEFAULTS,
        **KNEE_SMOOTHING_DEFAULTS,
        **ADAPTIVE_DEFAULTS,
    )
    params = WalkerParams(**{k: as_leaf(v) for k, v in vals.items()})
    return params.replace(theta_bt=float(derive_theta_bt(params)))


def table_i_knee(scale: float = TABLE_I_SCALE) -> dict:
    """The paper's Table I four-bar (lengths scaled by ``scale`` [m]); theta_bt as printed."""
    b = {k: v * scale for k, v in TABLE_I.items()}
    return dict(
        **b,
        l_1t=b["b1"] / 2.0,
        l_3f=b["b3"] / 2.0,
        theta_bf=math.radians(TABLE_I_THETA_BF_DEG),
        theta_bt=math.radians(TABLE_I_THETA_BT_DEG),
    )


def default_params(slope_deg: float = -1.0, param_set: str = "A") -> WalkerParams:
    """The default walker: set A scaled to Mall = 6 kg, Lall = 0.6 m (chosen by the Fig. 6 timing)."""
    return from_lab_factors(param_set, slope_deg=slope_deg)
