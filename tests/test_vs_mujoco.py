"""benchmarks/vs_mujoco.py: the MuJoCo model is jaxwalk's walker (skipped without mujoco).

Fast checks: qpos is jaxwalk's q (kinematics), the free dynamics agree, the mimic kneecap's limit force
is jaxwalk's law, and a short MuJoCo walk gives descriptors through jaxwalk.gait. The ``--quick`` run
end to end is ``@pytest.mark.slow`` (~20 s: it compiles jaxwalk's simulate).
"""

import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from jaxwalk.events import count_steps  # noqa: E402
from jaxwalk.gait import step_descriptors  # noqa: E402
from jaxwalk.initial import initial_state  # noqa: E402
from jaxwalk.params import WalkerConfig  # noqa: E402
from jaxwalk.presets import default_params  # noqa: E402
from jaxwalk.walker import acceleration  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parent.parent
SCRIPT = REPO_ROOT / "benchmarks" / "vs_mujoco.py"
KINEMATICS_TOL = 1e-9  # [m] both evaluate the same closed-form positions in float64
QACC_TOL = 1e-8  # [rad/s^2, m/s^2] Lagrangian (jaxwalk) vs recursive Newton-Euler (MuJoCo), float64
KNEECAP_REL_TOL = 2e-3  # law + d a / ((1 - d) A0): ~d = 1e-3 of f when the stop drives a free shin
PERIOD_RANGE = (0.70, 0.77)  # [s] the push-only walker (a MuJoCo limit only pushes) steps every 0.72-0.75 s
COT_REL_TOL = 0.15  # early steps are not yet periodic, so COT is only near sin|slope|
QUICK_TIMEOUT_S = 300


def _load():
    spec = importlib.util.spec_from_file_location("bench_vs_mujoco", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def vm():
    return _load()


@pytest.fixture(scope="module")
def walker():
    p = default_params(slope_deg=-1.0)
    return p, initial_state(p, "pin")


def _random_states(s0, n=4, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = np.asarray(s0.q) + np.r_[0.0, 0.05, rng.normal(0.0, 0.3, 4)]
        q[[3, 5]] = np.abs(q[[3, 5]])
        yield q, rng.normal(0.0, 2.0, 6)


def test_qpos_is_jaxwalks_q(vm, walker):
    p, s0 = walker
    model, _ = vm.build_model(p, 1e-4)
    assert vm.kinematics_error(model, p, np.asarray(s0.q)) < KINEMATICS_TOL
    for q, _ in _random_states(s0):
        assert vm.kinematics_error(model, p, q) < KINEMATICS_TOL


def test_free_dynamics_equal_jaxwalks(vm, walker):
    p, s0 = walker
    model, _ = vm.build_model(p, 1e-4)
    model.opt.disableflags = mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_LIMIT
    cfg = WalkerConfig(knee="pin", contact=False, kneecap=False)
    data = mujoco.MjData(model)
    for q, qd in _random_states(s0):
        data.qpos[:], data.qvel[:] = q, qd
        mujoco.mj_forward(model, data)
        expected = np.asarray(acceleration(jnp.asarray(q), jnp.asarray(qd), p, cfg)[0])
        np.testing.assert_allclose(data.qacc, expected, atol=QACC_TOL)


def test_mimic_kneecap_force_is_jaxwalks_law(vm, walker):
    p, s0 = walker
    model, ids = vm.build_model(p, 1e-4, "mimic")
    model.opt.disableflags = mujoco.mjtDisableBit.mjDSBL_CONTACT
    data = mujoco.MjData(model)
    for theta_k, theta_k_dot in ((-0.01, 0.0), (-0.005, -0.5), (-0.02, 0.3)):
        q = np.asarray(s0.q).copy()
        q[1] += 0.1  # feet in the air
        q[3] = theta_k
        data.qpos[:], data.qvel[:] = q, 0.0
        data.qvel[3] = theta_k_dot
        mujoco.mj_forward(model, data)
        rows = [
            r
            for r in range(data.nefc)
            if data.efc_type[r] == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT and data.efc_id[r] == ids.knees[0]
        ]
        assert len(rows) == 1
        law = max(0.0, -float(p.k_knee) * theta_k - float(p.c_knee) * theta_k_dot)
        assert data.efc_force[rows[0]] == pytest.approx(law, rel=KNEECAP_REL_TOL)


def test_short_mujoco_walk_through_jaxwalk_gait(vm, walker):
    p, s0 = walker
    model, ids = vm.build_model(p, 1e-4, "mimic")
    q0, qd0 = vm.mujoco_initial_state(p, s0)
    rec = vm.run_mujoco(model, ids, p, q0, qd0, 2.4)
    assert rec["fell"] is None
    weight = float(p.M + 2 * (p.m_f + p.m_t)) * float(p.g)
    # mid-stance of the first step: the stance foot carries about the weight, the swing foot nothing
    i = np.searchsorted(rec["t"], 0.3)
    assert rec["grf"][i, 0, 1] == pytest.approx(weight, rel=0.1)
    assert rec["grf"][i, 1, 1] == 0.0
    traj = vm.mujoco_trajectory(rec, p)
    assert count_steps(traj) == 3  # strikes at ~0.73, 1.46, 2.2 s; the start is no strike
    d = step_descriptors(traj, weight)
    assert len(d["period"]) == 2
    assert np.all((d["period"] > PERIOD_RANGE[0]) & (d["period"] < PERIOD_RANGE[1]))
    np.testing.assert_allclose(d["cot"], math.sin(abs(float(p.slope))), rtol=COT_REL_TOL)


def test_stiff_kneecap_start_has_no_hyperextension(vm, walker):
    p, s0 = walker
    q, _ = vm.mujoco_initial_state(p, s0, "stiff")
    assert q[3] >= 0.0 and q[5] >= 0.0
    q_mimic, _ = vm.mujoco_initial_state(p, s0, "mimic")
    assert q_mimic[5] == pytest.approx(float(s0.q[5]))


@pytest.mark.slow
def test_quick_mode_prints_both_tables():
    res = subprocess.run(
        [sys.executable, str(SCRIPT), "--quick"],
        capture_output=True,
        text=True,
        timeout=QUICK_TIMEOUT_S,
        cwd=REPO_ROOT,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    out = res.stdout
    assert "wall/sim-s" in out and "mj_step(nstep)" in out
    assert "steps walked" in out and "FELL" not in out
