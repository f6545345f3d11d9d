"""Both default walkers walk 20 steps on the paper's -1 deg slope (issue requirement, runs in CI).

The walk runs in the 1 s chunks of ``jaxwalk walk`` (:func:`jaxwalk.cli.simulate_chunked`), so its
compiled simulation is the one ``jaxwalk reproduce --quick`` (tests/test_reproduce.py) uses too.
"""

import io
from types import SimpleNamespace

import numpy as np
import pytest

from jaxwalk.cli import simulate_chunked
from jaxwalk.events import count_steps
from jaxwalk.initial import initial_state
from jaxwalk.params import WalkerConfig
from jaxwalk.presets import default_params
from jaxwalk.simulate import FATAL

MIN_STEPS = 20
T_FINAL = 16.0  # [s] 20 steps of ~0.75 s plus margin


@pytest.mark.parametrize("knee", ["pin", "fourbar"])
def test_default_walker_walks_20_steps(knee):
    p = default_params(slope_deg=-1.0)
    tr = simulate_chunked(p, initial_state(p, knee), WalkerConfig(knee=knee), T_FINAL, knee, io.StringIO())
    assert (int(tr["status"][-1]) & FATAL) == 0
    assert count_steps(SimpleNamespace(**tr)) >= MIN_STEPS
    assert np.all(np.isfinite(tr["q"]))
