"""jaxwalk against MuJoCo: the default pin-knee (JK) walker built in both, walked for the same time.

The MuJoCo model is an MJCF string built from ``presets.default_params()`` (:func:`build_mjcf`):

* **Frame.** jaxwalk's slope-aligned frame: a flat plane z = 0 and gravity tilted to
  ``g (sin|slope|, 0, -cos|slope|)`` (``<option gravity>``). MuJoCo's x is jaxwalk's x, MuJoCo's z is
  jaxwalk's y; the walker moves in the x-z plane.
* **Bodies.** A planar root (slide x, slide z) carrying the hip point mass ``M``; two femur bodies on
  hinges at the hip; a tibia body on a knee hinge at the end of each femur. Masses, inertias about the
  mass centres and the mass-centre offsets (``L_f - l_f`` below the hip; ``l_ty`` below the knee and
  ``l_tx`` forward) are jaxwalk's. MuJoCo rejects a moving body without rotational inertia, so the hip
  body gets ``HIP_INERTIA`` (1e-9 kg m^2); it has no rotational degree of freedom, so the value never
  enters the dynamics. Only the inertia about the hinge axis (y) matters; the other two diagonal
  entries repeat it.
* **Coordinates.** The hinge axes are chosen so that ``qpos`` *is* jaxwalk's ``q`` and ``qvel`` its
  ``qd``: femur hinges about -y (an angle about -y is jaxwalk's counter-clockwise angle from the
  downward normal), knee hinges about +y, so the knee angle is ``theta_f - theta_t = theta_k`` (eq. 2),
  kneecap side ``theta_k < 0``. :func:`kinematics_error` checks every body against jaxwalk's kinematics
  and tests/test_vs_mujoco.py checks the free dynamics (MuJoCo's ``qacc`` against jaxwalk's).
* **Kneecap** = the knee joint's lower limit at ``theta_k = 0`` (``range = [0, 120 deg]``).
  ``mimic``: ``solreflimit`` in MuJoCo's direct form with a small constant impedance
  (``KNEE_IMPEDANCE``), so that the limit force *is* jaxwalk's law ``k_knee pen - c_knee theta_k_dot``
  (:func:`kneecap_solref`; the run prints the largest deviation); a MuJoCo limit only pushes, which is
  jaxwalk's push-only clamp. MuJoCo applies the law's damping explicitly: c_knee times the knee's
  inverse inertia is ~7700 1/s, so a step of 2e-4 s reverses the knee's velocity (1 - 7700 dt < 0).
  The stance knee starts at -10 rad/s into its kneecap (initial_state is just after heel strike), is
  flung out of it in the first step, and the walker collapses at 1.05 s; 1e-4 s is safe.
  ``stiff``: a near-rigid limit (``solreflimit = (2 timestep, 1)``, impedance 0.99) that walks at
  5e-4 and 1e-3 s.
* **Feet.** jaxwalk's default foot is a circular arc of radius R = 0.12 m fixed to the tibia, spanning
  normal angles +-0.366 rad about the tibia axis, heel at the ankle, so its centre sits at
  ``R (sin 0.366, cos 0.366)`` (forward, up) from the ankle in the tibia frame. MuJoCo's foot is a
  *sphere* of radius R at that centre: its section in the x-z plane is the arc's circle, and
  sphere-plane is MuJoCo's exact one-point contact. Its lowest point is the arc's lowest point while the
  tibia angle is within the arc's range; jaxwalk's stance tibia stays within [-0.367, 0.197] rad, so only
  in the last few milliseconds before toe-off would jaxwalk pivot on the toe corner where the sphere keeps
  rolling. A cylinder or a capsule along y would give two contact points per foot for the same rolling
  surface, a convex mesh of the arc a polygonal one. Feet collide with the floor only.
* **Swing-foot scuffing.** jaxwalk switches a foot's ground contact off while its knee is flexed by
  more than ``scuff_angle`` (contact.py). MuJoCo has no state-dependent contact switch; the recorded
  loop sets the foot's ``geom_conaffinity`` to 0 before a step while its knee is flexed beyond
  ``scuff_angle`` (a hard switch where jaxwalk's is a sigmoid; ``--no-scuff-gate`` leaves contact on).
  The bare ``mj_step(nstep)`` run has no gate; the run prints how far its end state is from the recorded
  run's (0 when the gate never changed a contact).
* **Ground.** Friction ``FRICTION`` = jaxwalk's mu with an elliptic cone and ``impratio`` 10 (with the
  default pyramidal cone and impratio 1 the stance foot creeps ~0.35 mm per step and the walker is
  2.5 % slower; jaxwalk's regularised Coulomb creeps ~0.05 mm). Contact ``solref = (CONTACT_TIMECONST,
  CONTACT_DAMPRATIO)`` with the default impedance: a 1 ms time constant (at 5 ms the stance foot sinks
  1.7 mm and the walker is 7 % slower; 0.5 ms changes speed and step length by 0.5 % more). At damping
  ratio 1 the heel rebounds after its 5 ms impact pulse and is off the ground for ~13 ms; at 2 it stays
  down, like jaxwalk's Hunt-Crossley contact (plastic above 0.15 m/s). A soft constraint's force jumps
  at touch-down (its damping term acts at once) where Hunt-Crossley's starts from zero, so the raw impact
  peaks are not expected to agree.
* **Time step.** Euler with MuJoCo's Newton solver; per run ``kneecap:timestep`` (default
  ``MUJOCO_RUNS``), chosen by measuring (benchmarks/README.md "jaxwalk against MuJoCo").

Both engines start from ``initial.initial_state(p, "pin")`` (see :func:`mujoco_initial_state` for the
two adjustments) and run for the same simulated time. Both are sampled every ``OUT_DT`` (5 ms; a
descriptor's resolution is the output interval, so the same interval keeps the definitions the same;
``--mj-out-dt`` records MuJoCo finer, which shows how much of the spread is sampling). A MuJoCo sample
holds the state, each foot's contact force (``mj_contactForce`` rotated to the world frame) and the
mechanical energy (the ``energy`` flag) at that state, and the largest normal force over the steps
since the previous sample. Its descriptors come from :func:`jaxwalk.gait.step_descriptors` on a
Trajectory-like record whose feet's lowest points and material-point velocities are computed by
jaxwalk's own kinematics from the MuJoCo states, so every definition is shared. MuJoCo's
``dissipated`` is the loss of mechanical energy ``E(0) - E(t)`` (including the small elastic energy a
soft constraint holds at that moment; jaxwalk's excludes its stored elastic energies).

Speed is wall seconds per simulated second, all measured in this process: jaxwalk's adaptive
``simulate`` (compiled first; median of ``REPEATS`` runs after ``block_until_ready``), MuJoCo's
recorded loop (the run the descriptors come from: Python around every ``mj_step``), and a bare
``mj_step(model, data, nstep)`` over the same steps (MuJoCo's own loop in C). This machine's speed
drifts by up to 1.5x within minutes, so the headline ratio comes from ``--paired`` rounds of one
jaxwalk run and one bare MuJoCo run back to back (the first MuJoCo run of the list, the mimic kneecap
by default): the median of the rounds' ratios.

Run ``python benchmarks/vs_mujoco.py [--quick] [--t-final S] [--mujoco mimic:1e-4 stiff:5e-4]
[--mj-out-dt S] [--no-scuff-gate]``; needs ``pip install -e '.[bench]'`` (mujoco).
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import platform
import statistics
import sys
import time
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np

from jaxwalk import gait
from jaxwalk.contact import contact_state
from jaxwalk.events import count_steps
from jaxwalk.feet import foot_point
from jaxwalk.initial import initial_state, static_penetration
from jaxwalk.kinematics import legs
from jaxwalk.params import WalkerConfig, WalkerParams
from jaxwalk.presets import default_params
from jaxwalk.simulate import HIP_LOW_FRACTION, KNEE_RANGE, simulate, status_summary

SLOPE_DEG = -1.0
OUT_DT = 0.005  # [s] output interval of both engines (MuJoCo: --mj-out-dt)
T_FULL = 15.0  # [s] default horizon: about 20 steps of 0.74 s
T_QUICK = 3.0  # [s] --quick: about 4 steps
REPEATS = 3  # timed runs per engine (median reported)
TARGET_VS_MUJOCO = 3.0  # jaxwalk per simulated second against MuJoCo's C loop (issue 14)
#: MuJoCo runs as kneecap:timestep. 1e-4 s: the mimic kneecap's step period moves by 0.1 % from 1e-4 to
#: 5e-5 s, by 3 % at 1.5e-4 s, and the walker falls at 2e-4 s (explicit kneecap damping). The stiff
#: kneecap walks at 5e-4 s; its period is then within 2 % of its 1e-4 and 5e-5 s runs, which are
#: themselves not quite periodic (std ~3 ms over 4 steps).
MUJOCO_RUNS = ("mimic:1e-4", "stiff:5e-4")
CONTACT_TIMECONST = 1e-3  # [s] ground solref time constant (MuJoCo raises it to 2 timestep if smaller)
CONTACT_DAMPRATIO = 2.0  # ground solref damping ratio: no heel rebound (docstring)
CONE, IMPRATIO = "elliptic", 10.0  # friction cone; impratio > 1 stiffens friction against creep
FRICTION = 1.0  # jaxwalk's mu
KNEE_IMPEDANCE = 1e-3  # constant impedance of the mimic kneecap: its force law holds to O(this)
STIFF_KNEE_IMPEDANCE = 0.99
HIP_INERTIA = 1e-9  # [kg m^2] MuJoCo needs rotational inertia on the hip body (no rotational dof)
DESCRIPTOR_ROWS = (  # (gait key, label, unit, scale)
    ("period", "step period", "s", 1.0),
    ("length", "step length", "m", 1.0),
    ("speed", "speed", "m/s", 1.0),
    ("grf_raw", "peak GRF, raw (impact)", "N", 1.0),
    ("grf_loading", "peak GRF, loading", "N", 1.0),
    ("damped", "damped energy / step", "J", 1.0),
    ("cot", "COT", "-", 1.0),
    ("clearance", "swing-foot clearance", "mm", 1e3),
    ("slip", "stance-foot slip / step", "mm", 1e3),
    ("penetration", "stance penetration", "mm", 1e3),
    ("double_stance", "double stance", "-", 1.0),
)


def _f(x) -> str:
    return f"{float(x):.9g}"


# ---------------------------------------------------------------------------------------------
# The MuJoCo model
# ---------------------------------------------------------------------------------------------


def build_mjcf(
    p: WalkerParams,
    timestep: float,
    kneecap: str = "mimic",
    contact_timeconst: float = CONTACT_TIMECONST,
    contact_dampratio: float = CONTACT_DAMPRATIO,
    friction: float = FRICTION,
    cone: str = CONE,
    impratio: float = IMPRATIO,
) -> str:
    """MJCF of the JK walker with jaxwalk's parameters (the module docstring gives each choice).

    The mimic kneecap's ``solreflimit`` needs the compiled model's ``dof_invweight0``:
    :func:`build_model` sets it; the string carries a placeholder.
    """
    slope, g = float(p.slope), float(p.g)
    gx, gz = -g * math.sin(slope), -g * math.cos(slope)  # kinematics.gravity_vector
    R = float(p.foot_a)
    if float(p.foot_b) != R or np.any(np.asarray(p.foot_coeffs) != 0):
        raise ValueError("build_mjcf supports circular-arc feet only (foot_a == foot_b, no coefficients)")
    # arc centre relative to the ankle, tibia frame: heel - R e(psi_heel), e(psi) = (sin psi, -cos psi)
    heel = np.asarray(p.foot_heel, dtype=float)
    cx = heel[0] - R * math.sin(float(p.foot_psi_heel))
    cz = heel[1] + R * math.cos(float(p.foot_psi_heel))
    if kneecap == "mimic":
        d = KNEE_IMPEDANCE
        limit = f'solreflimit="-1 -1" solimplimit="{d} {d} 0.001 0.5 1"'
    elif kneecap == "stiff":
        d = STIFF_KNEE_IMPEDANCE
        limit = f'solreflimit="{_f(2 * timestep)} 1" solimplimit="{d} {d} 0.001 0.5 1"'
    else:
        raise ValueError(f"kneecap must be 'mimic' or 'stiff', got {kneecap!r}")
    solref = f"{_f(contact_timeconst)} {_f(contact_dampratio)}"
    contact = f'condim="3" friction="{_f(friction)} 0 0" solref="{solref}"'
    If, It = _f(p.I_f), _f(p.I_t)

    def leg(i: int) -> str:
        return f"""
      <body name="femur{i}">
        <joint name="theta_{i}f" type="hinge" axis="0 -1 0"/>
        <inertial pos="0 0 {_f(-(p.L_f - p.l_f))}" mass="{_f(p.m_f)}" diaginertia="{If} {If} {If}"/>
        <body name="tibia{i}" pos="0 0 {_f(-p.L_f)}">
          <joint name="theta_{i}k" type="hinge" axis="0 1 0" limited="true"
                 range="0 {_f(KNEE_RANGE[1])}" {limit}/>
          <inertial pos="{_f(p.l_tx)} 0 {_f(-p.l_ty)}" mass="{_f(p.m_t)}" diaginertia="{It} {It} {It}"/>
          <geom name="foot{i}" type="sphere" size="{_f(R)}" pos="{_f(cx)} 0 {_f(-p.L_t + cz)}"
                contype="0" conaffinity="1" {contact}/>
        </body>
      </body>"""

    return f"""<mujoco model="jaxwalk_jk">
  <compiler angle="radian"/>
  <option timestep="{_f(timestep)}" gravity="{_f(gx)} 0 {_f(gz)}" integrator="Euler"
          cone="{cone}" impratio="{_f(impratio)}">
    <flag energy="enable"/>
  </option>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" contype="1" conaffinity="0" {contact}/>
    <body name="hip">
      <joint name="x_h" type="slide" axis="1 0 0"/>
      <joint name="y_h" type="slide" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="{_f(p.M)}" diaginertia="{HIP_INERTIA} {HIP_INERTIA} {HIP_INERTIA}"/>
{leg(1)}
{leg(2)}
    </body>
  </worldbody>
</mujoco>
"""


def kneecap_solref(invweight: float, p: WalkerParams, impedance: float = KNEE_IMPEDANCE):
    """Direct-form ``solreflimit`` that makes the limit force jaxwalk's kneecap law.

    MuJoCo's limit row has reference acceleration ``aref = -B v - K d r`` with ``K = -solref[0] / d^2``,
    ``B = -solref[1] / d`` (d the impedance, constant here) and regulariser ``R = A0 (1 - d) / d``, with
    ``A0`` the row's diagonal approximation (``dof_invweight0``, the knee's inverse inertia at qpos0).
    The solver's force on an active row is ``f = (aref - a) / R``, ``a`` the knee's resulting
    acceleration. With ``solref = -(1 - d) A0 (k_knee, c_knee)`` that is
    ``f = -(k_knee r + c_knee v) - d a / ((1 - d) A0)``: jaxwalk's ``k pen - c theta_k_dot`` plus a term
    that vanishes with d.

    Returns:
        (solref[0], solref[1]).
    """
    s = (1.0 - impedance) * invweight
    return -float(p.k_knee) * s, -float(p.c_knee) * s


def build_model(p: WalkerParams, timestep: float, kneecap: str = "mimic", **kw):
    """Compiled ``mujoco.MjModel`` and a namespace of ids (knee joints and qpos indices, foot geoms)."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(build_mjcf(p, timestep, kneecap, **kw))
    ids = SimpleNamespace(
        knees=[model.joint(f"theta_{i}k").id for i in (1, 2)],
        feet=[model.geom(f"foot{i}").id for i in (1, 2)],
    )
    ids.knee_qpos = [int(model.jnt_qposadr[j]) for j in ids.knees]
    if kneecap == "mimic":
        for j in ids.knees:
            model.jnt_solref[j] = kneecap_solref(float(model.dof_invweight0[model.jnt_dofadr[j]]), p)
    return model, ids


def mujoco_initial_state(p: WalkerParams, s0, kneecap: str = "mimic"):
    """(qpos, qvel) for MuJoCo from jaxwalk's initial state: ``q`` and ``qd`` with two adjustments.

    * The hip is raised by jaxwalk's static penetration (``initial.static_penetration``, 0.33 mm) so
      that the stance foot *touches* the ground: ``initial_state`` rests the foot at the static
      penetration of jaxwalk's compliant ground, which MuJoCo's stiffer contact would answer with a
      ~1 kN kick; MuJoCo's own static penetration is reached within a few milliseconds.
    * ``kneecap="stiff"`` only: knee angles below 0 (jaxwalk's elastic kneecap compression, -0.0064 rad
      on the trailing leg) are set to 0: a near-rigid limit resolves them within two time steps and
      flings the leg (the walker then falls at about 1.5 s with a 1e-4 s step).
    """
    q = np.array(s0.q, dtype=float)
    q[1] += static_penetration(p)
    if kneecap == "stiff":
        q[[3, 5]] = np.maximum(q[[3, 5]], 0.0)
    return q, np.array(s0.qd, dtype=float)


def kinematics_error(model, p: WalkerParams, q) -> float:
    """Largest distance [m] between MuJoCo's and jaxwalk's mass centres, knees and feet' lowest points.

    The sphere's lowest point is compared with jaxwalk's foot point of normal angle ``-theta_t`` (the
    arc's lowest point when that lies within the arc).
    """
    import mujoco

    data = mujoco.MjData(model)
    data.qpos[:] = np.asarray(q)
    mujoco.mj_kinematics(model, data)
    l1, l2 = legs(jnp.asarray(q), p, "pin")
    R = float(p.foot_a)

    def dist(mj_xyz, jw_xy):
        return float(np.hypot(mj_xyz[0] - float(jw_xy[0]), mj_xyz[2] - float(jw_xy[1])))

    err = [dist(data.xipos[model.body("hip").id], l1.hip)]
    for i, leg in ((1, l1), (2, l2)):
        femur, tibia = model.body(f"femur{i}").id, model.body(f"tibia{i}").id
        low = data.geom_xpos[model.geom(f"foot{i}").id] - np.array([0.0, 0.0, R])
        err += [
            dist(data.xipos[femur], leg.femur_com),
            dist(data.xipos[tibia], leg.tibia_com),
            dist(data.xpos[tibia], leg.knee_t),
            dist(low, foot_point(leg.ankle, leg.theta_t, -leg.theta_t, p)),
        ]
    return max(err)


# ---------------------------------------------------------------------------------------------
# Running MuJoCo
# ---------------------------------------------------------------------------------------------


def _foot_forces(model, data, feet, out: np.ndarray) -> None:
    """Ground force on each foot, world (x, z) = (F_t, F_n) [N], summed over its contacts, into out."""
    import mujoco

    out[:] = 0.0
    f6 = np.zeros(6)
    for i in range(data.ncon):
        c = data.contact[i]
        for k, g in enumerate(feet):
            if g == c.geom1 or g == c.geom2:
                mujoco.mj_contactForce(model, data, i, f6)
                world = c.frame.reshape(3, 3).T @ f6[:3]  # the force of geom1 on geom2
                sign = 1.0 if c.geom2 == g else -1.0
                out[k, 0] += sign * world[0]
                out[k, 1] += sign * world[2]


def run_mujoco(
    model, ids, p: WalkerParams, q0, qd0, t_final: float, scuff_gate: bool = True, out_dt: float = OUT_DT
) -> dict:
    """Walk the MuJoCo model from (q0, qd0) for ``t_final`` seconds, recording every ``out_dt`` [s].

    MuJoCo computes forces and energy at the start of a step, so those of a sample come from the
    first step after it (and one extra step for the last sample).

    Returns:
        dict of numpy arrays ``t, q, qd, grf (n, 2, 2), grf_max (n, 2), energy (n,), knee_torque (n, 2)``,
        and ``wall`` (loop time [s]), ``n_steps`` (to the last sample), ``fell`` (time [s] or None),
        ``why``, ``end_qpos`` (the last sample's). A run stops at a fall (hip below 70 % of the leg
        length, a knee at its 120 deg limit, or a non-finite state: jaxwalk's fatal flags).
    """
    import mujoco

    data = mujoco.MjData(model)
    data.qpos[:] = np.asarray(q0)
    data.qvel[:] = np.asarray(qd0)
    dt = float(model.opt.timestep)
    per_out = max(1, round(out_dt / dt))
    n_out = math.ceil(round(t_final / (per_out * dt), 6))
    n = n_out + 1
    rec = dict(
        t=np.zeros(n),
        q=np.zeros((n, 6)),
        qd=np.zeros((n, 6)),
        grf=np.zeros((n, 2, 2)),
        grf_max=np.zeros((n, 2)),
        energy=np.zeros(n),
        knee_torque=np.zeros((n, 2)),
    )
    hip_low = HIP_LOW_FRACTION * float(p.L_f + p.L_t)
    scuff, kq, feet, knees = float(p.scuff_angle), ids.knee_qpos, ids.feet, ids.knees
    conaff = model.geom_conaffinity
    limit_type = mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT
    forces = np.zeros((2, 2))
    fell, why, last = None, "", n_out
    t0 = time.perf_counter()
    for k in range(n):
        rec["t"][k] = data.time
        rec["q"][k] = data.qpos
        rec["qd"][k] = data.qvel
        # a fallen sample is dropped: its forces and energy were never computed
        if not np.all(np.isfinite(data.qpos)) or data.qpos[1] < hip_low:
            fell, why, last = (
                float(data.time),
                "hip below 70 % of the leg length (or non-finite)",
                max(k - 1, 0),
            )
            break
        if max(data.qpos[kq[0]], data.qpos[kq[1]]) > KNEE_RANGE[1] - 1e-3:
            fell, why, last = float(data.time), "a knee reached its 120 deg limit", max(k - 1, 0)
            break
        for j in range(per_out if k < n_out else 1):
            if scuff_gate:
                conaff[feet[0]] = 0 if data.qpos[kq[0]] > scuff else 1
                conaff[feet[1]] = 0 if data.qpos[kq[1]] > scuff else 1
            mujoco.mj_step(model, data)
            _foot_forces(model, data, feet, forces)
            if j == 0:
                rec["grf"][k] = forces
                rec["energy"][k] = data.energy[0] + data.energy[1]
                for r in np.nonzero(data.efc_type[: data.nefc] == limit_type)[0]:
                    if data.efc_id[r] in knees:
                        rec["knee_torque"][k, knees.index(data.efc_id[r])] = data.efc_force[r]
            if k < n_out:
                np.maximum(rec["grf_max"][k + 1], forces[:, 1], out=rec["grf_max"][k + 1])
    wall = time.perf_counter() - t0
    conaff[feet] = 1
    # The stance foot starts touching with zero force (mujoco_initial_state) where jaxwalk's starts
    # loaded; the first sample takes the second's forces so that the start is no heel strike.
    rec["grf"][0] = rec["grf"][min(1, last)]
    out = {key: v[: last + 1] for key, v in rec.items()}
    out.update(wall=wall, n_steps=int(round(out["t"][-1] / dt)), fell=fell, why=why, end_qpos=out["q"][-1])
    return out


def bare_mujoco(model, q0, qd0, n_steps: int) -> tuple[float, np.ndarray]:
    """(wall [s], end qpos) of ``mj_step(model, data, nstep=n_steps)`` from (q0, qd0): MuJoCo's C loop."""
    import mujoco

    data = mujoco.MjData(model)
    data.qpos[:] = np.asarray(q0)
    data.qvel[:] = np.asarray(qd0)
    t0 = time.perf_counter()
    mujoco.mj_step(model, data, nstep=n_steps)
    return time.perf_counter() - t0, data.qpos.copy()


def mujoco_trajectory(rec: dict, p: WalkerParams) -> SimpleNamespace:
    """A Trajectory-like namespace of numpy arrays that jaxwalk.gait and jaxwalk.events accept.

    The feet's lowest points and the velocities of their material points there come from jaxwalk's
    kinematics (``contact.contact_state``) on the MuJoCo states; ``dissipated`` is the loss of
    mechanical energy since t = 0; ``elastic_knee`` is jaxwalk's 0.5 k_knee pen^2 of the MuJoCo knees.
    """
    _, pos, vel = jax.jit(jax.vmap(lambda a, b: contact_state(a, b, p, "pin")))(
        jnp.asarray(rec["q"]), jnp.asarray(rec["qd"])
    )
    pen = np.minimum(rec["q"][:, [3, 5]], 0.0)
    return SimpleNamespace(
        t=rec["t"],
        q=rec["q"],
        qd=rec["qd"],
        grf=rec["grf"],
        grf_max=rec["grf_max"],
        contact_pos=np.asarray(pos),
        contact_vel=np.asarray(vel),
        dissipated=rec["energy"][0] - rec["energy"],
        elastic_knee=0.5 * float(p.k_knee) * (pen**2).sum(axis=1),
        knee_torque=rec["knee_torque"],
    )


def kneecap_law_deviation(rec: dict, p: WalkerParams) -> tuple[float, float]:
    """(largest |MuJoCo limit torque - jaxwalk law| [N m], largest law torque [N m]) over the samples.

    The law is jaxwalk's push-only ``max(0, -k_knee theta_k - c_knee theta_k_dot)`` for theta_k < 0
    (without its 1e-4 rad smoothing).
    """
    th, w = rec["q"][:, [3, 5]], rec["qd"][:, [3, 5]]
    law = np.where(th < 0, np.maximum(0.0, -float(p.k_knee) * th - float(p.c_knee) * w), 0.0)
    return float(np.max(np.abs(rec["knee_torque"] - law))), float(np.max(law))


# ---------------------------------------------------------------------------------------------
# jaxwalk and the tables
# ---------------------------------------------------------------------------------------------


def run_jaxwalk(p: WalkerParams, s0, t_final: float, repeats: int = REPEATS):
    """(compile + first run [s], median wall [s], trajectory) of jaxwalk's adaptive ``simulate``.

    The push-only kneecap with the scuffing gate: the law a MuJoCo joint limit can express (it only
    pushes) and the contact switch the MuJoCo loop applies (``--no-scuff-gate`` aside)."""
    cfg = WalkerConfig(knee="pin", kneecap_pull=False, scuff_gate=True)

    def once():
        return jax.block_until_ready(simulate(p, s0, cfg, t_final=t_final, out_dt=OUT_DT))

    t0 = time.perf_counter()
    traj = once()
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        traj = once()
        times.append(time.perf_counter() - t0)
    return first, statistics.median(times), traj


def parse_run(spec: str) -> tuple[str, float]:
    """``"mimic:1e-4"`` -> ("mimic", 1e-4)."""
    kneecap, _, dt = spec.partition(":")
    if kneecap not in ("mimic", "stiff") or not dt:
        raise argparse.ArgumentTypeError(f"expected mimic:<timestep> or stiff:<timestep>, got {spec!r}")
    return kneecap, float(dt)


def speed_table(rows: list[tuple[str, float, int, str]]) -> str:
    """Rows (engine, wall per simulated second, integration steps, notes, wall [s]); ratios to row 0."""
    base = rows[0][1]
    lines = [
        f"{'engine / run':42s} {'wall/sim-s':>10s} {'ratio':>7s} {'steps':>8s} {'steps/s':>9s}  notes",
        f"{'':42s} {'[s/s]':>10s}",
        "-" * 100,
    ]
    for name, w, steps, note, wall in rows:
        lines.append(f"{name:42s} {w:10.4f} {w / base:7.2f} {steps:8d} {steps / wall:9.3g}  {note}")
    return "\n".join(lines)


def descriptor_table(desc: dict[str, dict], steps: dict[str, int], last: int) -> str:
    """Side-by-side steady-state descriptors (mean +- std over the last ``last`` steps) per engine."""
    names = list(desc)
    width = max(20, *(len(n) for n in names))
    lines = [f"{'descriptor':26s} {'unit':4s} " + " ".join(f"{n:>{width}s}" for n in names)]
    lines.append("-" * len(lines[0]))
    for key, label, unit, scale in DESCRIPTOR_ROWS:
        cells = []
        for n in names:
            m, s = gait.steady_state(desc[n], last)[key]
            cell = f"{m * scale:.4g} +- {s * scale:.1g}" if np.isfinite(m) else "n/a"
            cells.append(f"{cell:>{width}s}")
        lines.append(f"{label:26s} {unit:4s} " + " ".join(cells))
    lines.append(f"{'steps walked':26s} {'':4s} " + " ".join(f"{steps[n]:>{width}d}" for n in names))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help=f"short run: {T_QUICK} s simulated, 1 timed run")
    ap.add_argument("--t-final", type=float, default=None, help=f"simulated time [s] (default {T_FULL})")
    ap.add_argument(
        "--mujoco",
        nargs="+",
        type=parse_run,
        default=[parse_run(s) for s in MUJOCO_RUNS],
        help="MuJoCo runs as kneecap:timestep (default: %(default)s)",
        metavar="KNEECAP:DT",
    )
    ap.add_argument("--mj-out-dt", type=float, default=OUT_DT, help="MuJoCo recording interval [s]")
    ap.add_argument("--no-scuff-gate", action="store_true", help="MuJoCo: keep swing-foot contact on")
    ap.add_argument("--last", type=int, default=None, help="steps averaged (default 4; quick: 2)")
    ap.add_argument(
        "--paired", type=int, default=None, help="paired jaxwalk / MuJoCo rounds (default 7; quick: 2)"
    )
    args = ap.parse_args(argv)
    try:
        import mujoco
    except ImportError as e:  # the 'bench' extra
        print(f"missing benchmark dependency ({e}); pip install -e '.[bench]'")
        return 2
    t_final = args.t_final if args.t_final is not None else (T_QUICK if args.quick else T_FULL)
    repeats = 1 if args.quick else REPEATS
    last = args.last if args.last is not None else (2 if args.quick else 4)
    paired = args.paired if args.paired is not None else (2 if args.quick else 7)
    scuff_gate = not args.no_scuff_gate

    print(f"date: {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC")
    print(
        f"jax {jax.__version__} on {jax.devices()[0].platform}; mujoco {mujoco.__version__}; "
        f"host {platform.machine()}, {os.cpu_count()} CPUs; python {platform.python_version()}"
    )
    p = default_params(slope_deg=SLOPE_DEG)
    s0 = initial_state(p, "pin")
    weight = float(p.M + 2 * (p.m_f + p.m_t)) * float(p.g)
    print(
        f"walker: default_params(slope_deg={SLOPE_DEG}), pin knee, {t_final} s simulated; jaxwalk adaptive, "
        f"output every {OUT_DT} s; MuJoCo Euler + Newton solver, recorded every {args.mj_out_dt} s, ground "
        f"solref ({CONTACT_TIMECONST}, {CONTACT_DAMPRATIO}), {CONE} cone, impratio {IMPRATIO}, "
        f"friction {FRICTION}, scuff gate {'on' if scuff_gate else 'off'}"
    )
    sys.stdout.flush()

    first, jw_wall, traj = run_jaxwalk(p, s0, t_final, repeats)
    jw_steps = int(np.sum(traj.n_steps))
    speed_rows = [
        (
            "jaxwalk simulate (adaptive Radau IIA)",
            jw_wall / t_final,
            jw_steps,
            f"compile + first run {first:.1f} s; {int(np.sum(traj.n_rejected))} rejected; "
            f"{status_summary(traj)}",
            jw_wall,
        )
    ]
    desc = {"jaxwalk": gait.step_descriptors(traj, weight)}
    steps = {"jaxwalk": count_steps(traj)}
    notes = []
    pair = None
    for kneecap, dt in args.mujoco:
        label = f"MuJoCo {kneecap} dt={dt:g}"
        t0 = time.perf_counter()
        model, ids = build_model(p, dt, kneecap, contact_timeconst=max(CONTACT_TIMECONST, 2 * dt))
        build_s = time.perf_counter() - t0
        q0, qd0 = mujoco_initial_state(p, s0, kneecap)
        runs = [
            run_mujoco(model, ids, p, q0, qd0, t_final, scuff_gate, args.mj_out_dt) for _ in range(repeats)
        ]
        rec = runs[-1]
        t_mj = float(rec["t"][-1])
        wall = statistics.median(r["wall"] for r in runs)
        fell = f"; fell at t = {rec['fell']:.2f} s" if rec["fell"] is not None else ""
        speed_rows.append(
            (
                f"{label}, recorded loop",
                wall / max(t_mj, 1e-9),
                rec["n_steps"],
                f"Python around each mj_step (gate, mj_contactForce); build {build_s * 1e3:.0f} ms{fell}",
                wall,
            )
        )
        n_bare = rec["n_steps"]
        if pair is None:
            pair = (label, model, q0, qd0, n_bare)
        bare = [bare_mujoco(model, q0, qd0, n_bare) for _ in range(repeats)]
        bare_wall = statistics.median(b[0] for b in bare)
        dq = float(np.max(np.abs(bare[-1][1] - rec["end_qpos"])))
        speed_rows.append(
            (
                f"{label}, mj_step(nstep)",
                bare_wall / max(t_mj, 1e-9),
                n_bare,
                f"MuJoCo's C loop, no gate, no recording; end state vs recorded: max|dq| = {dq:.1e}",
                bare_wall,
            )
        )
        mtraj = mujoco_trajectory(rec, p)
        desc[label] = gait.step_descriptors(mtraj, weight)
        steps[label] = count_steps(mtraj)
        notes.append(f"{label}: kinematics vs jaxwalk at q0 {kinematics_error(model, p, q0):.1e} m")
        if kneecap == "mimic":
            dev, top = kneecap_law_deviation(rec, p)
            notes[-1] += f"; kneecap torque - jaxwalk's law: max {dev:.2g} N m (law's peak {top:.3g} N m)"
        if rec["fell"] is not None:
            notes[-1] += f"; FELL at t = {rec['fell']:.3f} s ({rec['why']}) after {steps[label]} steps"

    print()
    print(
        f"speed: wall seconds per simulated second ({t_final} s simulated, median of {repeats} run(s)); "
        "ratio to jaxwalk in this process"
    )
    print(speed_table(speed_rows))
    print()
    print(
        f"gait descriptors (jaxwalk.gait.step_descriptors), mean +- std over the last {last} complete steps; "
        f"COT of a periodic gait = sin|slope| = {math.sin(abs(float(p.slope))):.4f}"
    )
    print(descriptor_table(desc, steps, last))
    print()
    print("\n".join(notes))
    if pair is not None and paired > 0:
        label, model, q0, qd0, n_bare = pair
        ratios = paired_ratios(p, s0, t_final, model, q0, qd0, n_bare, paired)
        med = statistics.median(ratios)
        print(
            f"paired rounds (jaxwalk simulate, then {label} mj_step(nstep), {paired} rounds): MuJoCo / "
            f"jaxwalk wall {' '.join(f'{r:.2f}' for r in ratios)}; median {med:.2f}x "
            f"(target >= {TARGET_VS_MUJOCO:g}x: {'met' if med >= TARGET_VS_MUJOCO else 'missed'})"
        )
    return 0


def paired_ratios(p: WalkerParams, s0, t_final: float, model, q0, qd0, n_bare: int, rounds: int) -> list:
    """MuJoCo's C loop wall / jaxwalk's wall of ``rounds`` back-to-back pairs (jaxwalk compiled already)."""
    cfg = WalkerConfig(knee="pin", kneecap_pull=False, scuff_gate=True)
    out = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        jax.block_until_ready(simulate(p, s0, cfg, t_final=t_final, out_dt=OUT_DT))
        jw = time.perf_counter() - t0
        out.append(bare_mujoco(model, q0, qd0, n_bare)[0] / jw)
    return out


if __name__ == "__main__":
    sys.exit(main())
