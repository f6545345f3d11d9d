"""A walker that must fall is flagged with the step at which it fell; its descriptors have no NaN."""

import jax
import numpy as np

from jaxwalk import cli
from jaxwalk.gait import DESCRIPTORS, step_descriptors
from jaxwalk.initial import initial_state
from jaxwalk.params import WalkerConfig
from jaxwalk.presets import default_params
from jaxwalk.simulate import FATAL, simulate


def test_steep_slope_fall_is_flagged_with_its_step_and_no_nan():
    # -10 deg is ten times the paper's slope: the walker gains speed at every step and falls
    p = default_params(-10.0)
    cfg = WalkerConfig(knee="pin")
    tr = simulate(p, initial_state(p, "pin"), cfg, t_final=3.0, out_dt=0.005)
    traj = {k: np.asarray(v) for k, v in vars(jax.tree.map(np.asarray, tr)).items() if k != "final"}
    assert int(traj["status"][-1]) & FATAL
    assert np.all(np.isfinite(traj["q"]))  # frozen at the last good state, never NaN
    summary = cli.step_table(traj)
    assert summary["fell"] and summary["fell_at_step"] == summary["steps_walked"] + 1
    assert summary["status"].startswith(f"fell at step {summary['fell_at_step']} (")
    d = step_descriptors(tr, float(p.weight()))
    for name in DESCRIPTORS:
        assert np.all(np.isfinite(d[name])), name
