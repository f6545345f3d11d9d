"""Slope continuation bookkeeping on hand-made records (the solves themselves: test_periodic)."""

import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from jaxwalk.continuation import last_stable, loss_of_stability

REPO_ROOT = Path(__file__).resolve().parent.parent


def _gait(slope, rho, converged=True, stability=None):
    text = stability or ("stable" if rho < 1 else "unstable: a complex pair outside the unit circle")
    return dict(slope_deg=slope, spectral_radius=rho, converged=converged, stability=text)


def test_loss_of_stability_interpolates_the_crossing_and_names_it():
    gaits = [_gait(-1.0, 0.4), _gait(-0.8, 0.7), _gait(-0.6, 0.9), _gait(-0.4, 1.1), _gait(-0.2, 1.5)]
    lo = loss_of_stability(gaits)
    assert math.isclose(lo["slope_deg"], -0.5) and lo["last_stable_deg"] == -0.6
    assert "complex pair" in lo["how"]
    assert math.isclose(lo["cot"], math.sin(math.radians(0.5)))


def test_loss_of_stability_edge_cases():
    assert loss_of_stability([_gait(-1.0, 0.5), _gait(-0.5, 0.6)])["how"] == "stable over the whole range"
    assert loss_of_stability([_gait(-1.0, 1.2)])["slope_deg"] is None
    # a failed solve ends the branch: the crossing is not extrapolated past it
    lo = loss_of_stability([_gait(-1.0, 0.5), _gait(-0.8, 0.6, converged=False), _gait(-0.6, 1.2)])
    assert lo["slope_deg"] is None and lo["last_stable_deg"] == -1.0 and "did not converge" in lo["how"]


def test_last_stable_walk_is_before_the_first_failure():
    walks = [
        dict(slope_deg=s, stable=ok) for s, ok in ((-1.0, True), (-0.8, True), (-0.6, False), (-0.4, True))
    ]
    assert last_stable(walks)["slope_deg"] == -0.8
    assert last_stable([dict(slope_deg=-1.0, stable=False)]) is None


def test_device_order_deals_neighbours_to_different_devices_and_pads_with_the_last():
    from jaxwalk.continuation import device_order

    assert device_order(5, 2).tolist() == [0, 2, 4, 1, 3, 4]  # device 0: 0, 2, 4; device 1: 1, 3, pad
    assert device_order(4, 1).tolist() == [0, 1, 2, 3]
    assert device_order(1, 3).tolist() == [0, 0, 0]
    with pytest.raises(ValueError, match="n >= 1"):
        device_order(0, 2)


BATCH_ATOL = 1e-11  # [rad, m]: ten times the measured difference (see the test's docstring)
SLOPES = (-1.0, -0.6, -0.8)  # three members: on two devices one is a padding copy
# the quick reproduction's protocol (3 slopes, 10 steps, the pin walker on one device in a test process):
# the in-process walks share that compiled program (tests/test_reproduce.py), whichever runs first
WALK_STEPS = 10

_SPLIT = textwrap.dedent(
    """
    import os, sys
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    import jax
    jax.config.update("jax_compilation_cache_dir", sys.argv[2])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    import numpy as np
    sys.path.insert(0, "tests")
    from test_continuation import _protocol_inputs
    from jaxwalk import continuation as c
    assert len(jax.local_devices()) == 2, jax.local_devices()
    args = _protocol_inputs()
    traj = c.walk_batch(*args)
    recs = c.walk_slopes(*args)
    np.savez(sys.argv[1], q=traj.q, t=traj.t, steps=[r["steps"] for r in recs])
    """
)


def _protocol_inputs():
    """(p, config, slopes, q0, qd0, n_steps) of a short protocol: the pin walker from rest on SLOPES."""
    import numpy as np

    from jaxwalk.initial import initial_state
    from jaxwalk.params import WalkerConfig
    from jaxwalk.presets import default_params

    p, cfg = default_params(-1.0), WalkerConfig(knee="pin")
    s0 = initial_state(p, "pin")
    n = len(SLOPES)
    return (
        p,
        cfg,
        np.array(SLOPES),
        np.tile(np.asarray(s0.q), (n, 1)),
        np.tile(np.asarray(s0.qd), (n, 1)),
        WALK_STEPS,
    )


def test_walk_slopes_members_equal_single_walks_on_one_device_and_split_over_two(tmp_path):
    """The batch over slopes (vmap, the default) runs each member as its own walk with its own step
    sizes: its states equal a single call's to rounding (the batch solves its Newton systems by
    Gauss-Jordan, a single walk by LAPACK: measured 1.1e-12 apart after 10 steps, the last bits grown at
    the impacts; bit for bit with JAXWALK_SMALL_LOOPS, when both use Gauss-Jordan), on one device and
    split over two forced host devices (a subprocess: XLA_FLAGS must be set before jax starts), where
    the members are dealt out and padded."""
    import jax.numpy as jnp
    import numpy as np

    from jaxwalk import continuation as c
    from jaxwalk.simulate import make_state, simulate_adaptive

    p, cfg, slopes, q0, qd0, n_steps = _protocol_inputs()
    out = tmp_path / "split.npz"
    cache = os.environ.get("JAX_COMPILATION_CACHE_DIR", str(REPO_ROOT / ".jax_cache"))
    run = subprocess.Popen(  # runs beside the in-process walks below
        [sys.executable, "-c", _SPLIT, str(out), cache],
        cwd=REPO_ROOT,
        env=dict(os.environ, PYTHONPATH=str(REPO_ROOT)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    recs = c.walk_slopes(p, cfg, slopes, q0, qd0, n_steps)
    assert [r["steps"] for r in recs] == [WALK_STEPS] * 3 and all(r["stable"] for r in recs), recs
    many = c.walk_batch(p, cfg, slopes, q0, qd0, n_steps)
    n_out = int(math.ceil(n_steps * c.SECONDS_PER_STEP / c.WALK_OUT_DT))
    singles = [
        simulate_adaptive(
            p.replace(slope=math.radians(s)), make_state(q0[i], qd0[i]), cfg, n_out, c.WALK_OUT_DT
        )
        for i, s in enumerate(slopes)
    ]
    for i, one in enumerate(singles):
        np.testing.assert_allclose(many.q[i], np.asarray(one.q), rtol=0, atol=BATCH_ATOL)
    _, err = run.communicate()
    assert run.returncode == 0, err[-3000:]
    split = np.load(out)
    assert split["steps"].tolist() == [WALK_STEPS] * 3
    for i, one in enumerate(singles):
        np.testing.assert_allclose(
            split["q"][i], np.asarray(one.q), rtol=0, atol=BATCH_ATOL, err_msg=f"member {i}"
        )
        np.testing.assert_array_equal(split["t"][i], np.asarray(one.t))
    assert jnp.asarray(many.q).shape[0] == len(slopes)


@pytest.mark.slow
def test_follow_gait_secant_predictor_finds_the_same_gaits():
    """The secant guess changes where Newton starts, not where it ends: the same fixed points (to the
    solve's tolerance) and multipliers as starting each slope from the last gait."""
    import numpy as np

    from jaxwalk import continuation as c
    from jaxwalk import periodic
    from jaxwalk.params import WalkerConfig
    from jaxwalk.presets import default_params

    p, cfg = default_params(-1.0), WalkerConfig(knee="pin")
    g0 = periodic.solve(p, cfg)
    slopes = [-0.95, -0.9, -0.85, -0.8]
    a = c.follow_gait(p, cfg, slopes, x0=g0.x, stream=False, predictor=False)
    b = c.follow_gait(p, cfg, slopes, x0=g0.x, stream=False, predictor=True)
    for ra, rb in zip(a, b, strict=True):
        assert ra["converged"] and rb["converged"]
        np.testing.assert_allclose(rb["x"], ra["x"], rtol=0, atol=1e-9)
        assert abs(rb["spectral_radius"] - ra["spectral_radius"]) < 1e-7


def test_protocol_starts_from_the_previous_converged_gait():
    import numpy as np

    from jaxwalk.continuation import protocol_starts

    gaits = [
        dict(converged=True, x=np.array([1.0])),
        dict(converged=False, x=np.array([np.nan])),
        dict(converged=True, x=np.array([3.0])),
        dict(converged=True, x=np.array([4.0])),
    ]
    # slope 0 from its own gait; slope 2 skips the failed solve at slope 1 (its x is NaN)
    assert [float(x[0]) for x in protocol_starts(gaits)] == [1.0, 1.0, 1.0, 3.0]
    with pytest.raises(ValueError, match="first slope"):
        protocol_starts([dict(converged=False, x=np.array([np.nan]))])


def test_follow_gait_until_ends_after_the_first_record_it_holds_for(monkeypatch):
    """``until`` stops the follow after the record it first holds for: the later slopes are not
    solved (a stand-in solver whose gait loses stability at -0.28 deg counts the solves)."""
    import numpy as np

    from jaxwalk import continuation as c
    from jaxwalk import periodic
    from jaxwalk.params import WalkerConfig
    from jaxwalk.presets import default_params

    solved = []

    class Gait:
        def __init__(self, slope_deg):
            self.converged, self.residual = np.bool_(True), 1e-13
            self.spectral_radius = 0.5 if slope_deg < -0.285 else 1.3
            self.multipliers = np.array([self.spectral_radius + 0j])
            self.period = self.advance = self.cot = 0.1
            self.x = np.full(10, slope_deg)

        def stability(self):
            return "stable" if self.spectral_radius < 1 else "unstable"

    def solve(q, config, x):
        solved.append(round(math.degrees(float(q.slope)), 6))
        return Gait(solved[-1])

    monkeypatch.setattr(periodic, "solve", solve)
    p, cfg = default_params(-0.3), WalkerConfig(knee="pin")
    slopes = [-0.3, -0.29, -0.28, -0.27, -0.26]
    recs = c.follow_gait(p, cfg, slopes, np.zeros(10), stream=False, until=lambda r: r["spectral_radius"] > 1)
    assert [r["slope_deg"] for r in recs] == [-0.3, -0.29, -0.28] and solved == [-0.3, -0.29, -0.28]
    assert len(c.follow_gait(p, cfg, slopes, np.zeros(10), stream=False)) == 5  # no until: every slope


def test_follow_gait_progress_lines_give_the_pace_and_an_eta_after_the_compiling_slope(monkeypatch):
    """The first line waits for the compilation; the later ones give seconds per gait from the slopes
    after the first and the ETA of the rest; the last says done (a stand-in solver, a fake clock)."""
    import io

    import numpy as np

    from jaxwalk import continuation as c
    from jaxwalk import periodic
    from jaxwalk.params import WalkerConfig
    from jaxwalk.presets import default_params

    class Gait:
        converged, residual, spectral_radius = np.bool_(True), 1e-13, 0.5
        multipliers = np.array([0.5 + 0j])
        period = advance = cot = 0.1
        x = np.zeros(10)

        def stability(self):
            return "stable"

    clock = iter([0.0, 50.0, 52.0, 54.0, 56.0])  # start; the first slope compiles (50 s), then 2 s each
    monkeypatch.setattr(c, "_clock", lambda: next(clock))
    monkeypatch.setattr(periodic, "solve", lambda q, config, x: Gait())
    out = io.StringIO()
    slopes = [-0.3, -0.29, -0.28, -0.27]
    c.follow_gait(default_params(-0.3), WalkerConfig(knee="pin"), slopes, np.zeros(10), out)
    lines = out.getvalue().splitlines()
    assert len(lines) == 4
    assert lines[0].endswith("(50 s, ETA ? (the first gait includes the compilation))"), lines[0]
    assert lines[1].endswith("(52 s, 2.0 s per gait, ETA 4 s)"), lines[1]
    assert lines[2].endswith("(54 s, 2.0 s per gait, ETA 2 s)"), lines[2]
    assert lines[3].endswith("(56 s, done)"), lines[3]
