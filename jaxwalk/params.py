"""Walker parameters (a pytree of float leaves) and the static configuration.

Conventions (see docs/model.md, "Conventions and units"):

* slope-aligned frame: x along the ground, downhill-forward; y along the ground normal, up.
* ``slope`` uses the paper's sign: a downhill walk has ``slope < 0`` (the paper's alpha = -1 deg).
  Gravity in the slope frame is ``g * (sin|slope|, -cos|slope|)``.
* angles are measured from the downward ground normal, counter-clockwise positive; a link at angle
  ``theta`` points along ``(sin theta, -cos theta)``, so a positive femur angle puts the foot ahead.
* ``l_f`` is measured from the knee (the paper's convention). The lab's code measures it from the hip;
  :func:`from_lab_factors` converts.

Every float that a sweep or the optimiser may touch is an array leaf of :class:`WalkerParams`
(link lengths, masses, slope, contact coefficients, smoothing widths and the time step ``dt``), so a
sweep over any of them never recompiles. Sizes, iteration budgets and the knee kind are static fields
of :class:`WalkerConfig`.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

G_STANDARD = 9.80665  # [m/s^2], the value the lab's code uses
N_FOOT_COEFFS = 5  # polynomial correction terms of the foot's support function (static size)

KneeKind = Literal["pin", "fourbar"]


def _field(doc: str, **kw):
    return dataclasses.field(metadata={"doc": doc}, **kw)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class WalkerParams:
    """All physical and numerical floats of a walker. Every field is a pytree leaf.

    Units are SI (m, kg, s, rad). Fields are documented by the ``doc`` entry of their metadata;
    :func:`describe` prints them.
    """

    # --- bodies (paper Fig. 1) ---
    M: jax.Array = _field("hip point mass [kg]")
    m_f: jax.Array = _field("femur mass [kg]")
    I_f: jax.Array = _field("femur moment of inertia about its mass centre [kg m^2]")
    L_f: jax.Array = _field("femur length, hip to (JK) knee [m]")
    l_f: jax.Array = _field("femur mass position, measured from the knee towards the hip [m]")
    m_t: jax.Array = _field("tibia mass (foot included) [kg]")
    I_t: jax.Array = _field("tibia moment of inertia about its mass centre [kg m^2]")
    L_t: jax.Array = _field("tibia length, (JK) knee to ankle [m]")
    l_ty: jax.Array = _field("tibia mass position along the tibia from the knee [m]")
    l_tx: jax.Array = _field("tibia mass offset forward of the tibia axis [m]")
    # --- four-bar knee (paper Table I, Fig. 2) ---
    b1: jax.Array = _field("tibial link P1P4 [m]")
    b2: jax.Array = _field("crossing link P1P2 [m]")
    b3: jax.Array = _field("femoral link P2P3 [m]")
    b4: jax.Array = _field("crossing link P3P4 [m]")
    l_1t: jax.Array = _field("P1 to the tibial attachment Pt along b1 [m]")
    l_3f: jax.Array = _field("P3 to the femoral attachment Pf along b3 [m]")
    theta_bf: jax.Array = _field("angle of b3 to the femur at Pf [rad]")
    theta_bt: jax.Array = _field(
        "angle of b1 to the tibia at Pt [rad]; use fourbar.derive_theta_bt for a parallel tibia"
    )
    # --- kneecap (one-sided viscoelastic stop on theta_k < 0) ---
    k_knee: jax.Array = _field("kneecap stiffness [N m/rad]")
    c_knee: jax.Array = _field("kneecap damping [N m s/rad]")
    knee_width: jax.Array = _field("kneecap engagement smoothing width [rad]")
    knee_torque_width: jax.Array = _field("smoothing width of the push-only clamp on the torque [N m]")
    # --- feet: support function h(psi) = sqrt(a^2 sin^2 psi + b^2 cos^2 psi) + sum_j c_j psi^j ---
    foot_a: jax.Array = _field("foot semi-axis along the forward tibia normal [m] (arc: radius R)")
    foot_b: jax.Array = _field("foot semi-axis along the tibia [m] (arc: radius R)")
    foot_coeffs: jax.Array = _field(f"({N_FOOT_COEFFS},) polynomial correction of h(psi) [m]")
    foot_psi_heel: jax.Array = _field("normal angle of the heel end, relative to the tibia [rad]")
    foot_psi_toe: jax.Array = _field("normal angle of the toe end, relative to the tibia [rad]")
    foot_heel: jax.Array = _field("(2,) heel end relative to the ankle, tibia frame [m]")
    # --- ground contact (smoothed, compliant) ---
    k_ground: jax.Array = _field("normal contact stiffness [N/m^1.5] (Hunt-Crossley)")
    c_ground: jax.Array = _field("Hunt-Crossley damping [s/m]")
    mu: jax.Array = _field("friction coefficient [-]")
    v_slip: jax.Array = _field("velocity scale of regularised Coulomb friction [m/s]")
    pen_width: jax.Array = _field("softplus width of the penetration gate [m]")
    scuff_angle: jax.Array = _field("a foot has no ground contact while its knee is flexed beyond this [rad]")
    scuff_width: jax.Array = _field("smoothing width of the scuffing gate [rad]")
    # --- environment and numerics ---
    slope: jax.Array = _field("ground slope [rad], paper sign: negative is downhill")
    g: jax.Array = _field("gravitational acceleration [m/s^2]")
    dt: jax.Array = _field("integrator time step [s] (fixed-step runs; first step of adaptive runs)")
    rtol: jax.Array = _field("relative local error tolerance of adaptive runs [-]")
    atol: jax.Array = _field("absolute local error tolerance of adaptive runs [m, m/s, rad, rad/s]")
    dt_min: jax.Array = _field("smallest adaptive step [s]; a step that fails there is flagged")
    dt_max: jax.Array = _field("largest adaptive step [s]")

    def replace(self, **changes) -> WalkerParams:
        """Return a copy with some fields replaced (floats are converted to float64 arrays)."""
        return dataclasses.replace(self, **{k: as_leaf(v) for k, v in changes.items()})

    def weight(self):
        """Total weight of the walker [N]: ``(M + 2 (m_f + m_t)) g`` (the four-bar links are massless)."""
        return (self.M + 2.0 * (self.m_f + self.m_t)) * self.g

    def to_dict(self) -> dict:
        """Host-side dict of plain floats / lists (for JSON side files)."""
        return {f.name: np.asarray(getattr(self, f.name)).tolist() for f in dataclasses.fields(self)}


@dataclasses.dataclass(frozen=True)
class WalkerConfig:
    """Static configuration: changing any of it recompiles.

    Attributes:
        knee: ``"pin"`` (JK, eq. 2) or ``"fourbar"`` (4B, eqs. 3-9).
        newton_iters: Newton iterations per implicit step at most (fixed steps stop early once the
            update is below 1e-10 relative, adaptive ones once converged to ``newton_tol``).
        newton_tol: Newton error above which a step counts as unconverged (and is flagged, or
            rejected in adaptive runs): the relative size of the last update (fixed steps), the
            estimated relative error left after it (adaptive steps; ``integrator.radau_step``).
        jac_every: rebuild the Newton Jacobian every this many steps (1 = every step).
        substeps: a step whose simplified Newton did not converge is redone as this many substeps
            with full Newton (the matrix rebuilt at every iterate; 1 = no fallback).
        retry_same_step: first retry such a step by full Newton at the same step size, substeps
            only if that fails too (keeps fixed-step results smooth in the parameters; the step map
            of :mod:`jaxwalk.step_map` sets it).
        max_steps_per_output: adaptive runs: step budget per output interval (exceeding it is
            flagged as an integrator failure).
        contact: ground contact on (tests switch it off to check energy conservation).
        kneecap: kneecaps on.
        kneecap_pull: the kneecap law. True (default): the paper's and the lab's law, whose damper may
            pull while the knee leaves its stop; False: push-only (the torque clamped at zero).
        scuff_gate: switch a foot's ground contact off while its knee is flexed beyond
            ``WalkerParams.scuff_angle`` (swing-foot scuffing ignored, as rigid walkers' event logic
            does). Off by default: with the paper's kneecap law the swing feet clear the ground
            (3-4.5 mm at -1 deg) and the gate changes period, speed and step length by < 1e-4
            relative (docs/model.md). The push-only walker needs it: its four-bar swing foot grazes
            the ground and trips without it.
    """

    knee: KneeKind = "fourbar"
    newton_iters: int = 6
    newton_tol: float = 1e-6
    jac_every: int = 1
    substeps: int = 4
    retry_same_step: bool = False
    max_steps_per_output: int = 4000
    contact: bool = True
    kneecap: bool = True
    kneecap_pull: bool = True
    scuff_gate: bool = False

    def __post_init__(self):
        if self.knee not in ("pin", "fourbar"):
            raise ValueError(f"WalkerConfig.knee must be 'pin' or 'fourbar', got {self.knee!r}")
        if self.newton_iters < 1:
            raise ValueError("WalkerConfig.newton_iters must be >= 1")
        if self.jac_every < 1:
            raise ValueError("WalkerConfig.jac_every must be >= 1")


def as_leaf(v):
    return jnp.asarray(v, dtype=jnp.float64)


def describe() -> str:
    """A table of every WalkerParams field and its documentation."""
    return "\n".join(f"{f.name:18s} {f.metadata['doc']}" for f in dataclasses.fields(WalkerParams))
