"""Both default walkers walk 20 steps on the paper's -1 deg slope (issue requirement, runs in CI)."""

import numpy as np
import pytest

from jaxwalk.events import count_steps
from jaxwalk.initial import initial_state
from jaxwalk.params import WalkerConfig
from jaxwalk.presets import default_params
from jaxwalk.simulate import FATAL, simulate

MIN_STEPS = 20
T_FINAL = 16.0  # [s] 20 steps of ~0.75 s plus margin


@pytest.mark.parametrize("knee", ["pin", "fourbar"])
def test_default_walker_walks_20_steps(knee):
    p = default_params(slope_deg=-1.0)
    tr = simulate(p, initial_state(p, knee), WalkerConfig(knee=knee), t_final=T_FINAL, out_dt=0.005)
    assert (int(tr.status[-1]) & FATAL) == 0
    assert count_steps(tr) >= MIN_STEPS
    assert np.all(np.isfinite(np.asarray(tr.q)))
