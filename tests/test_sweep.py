"""sweep: members and axes, vmapped == single calls, failing members, resume, bad results folders, sharding.

Every simulating test uses the pin walker, 1.7 s horizons (two heel strikes: one complete step for the
descriptors) and chunks of CHUNK members, so they share one compiled batch function (module fixtures).
"""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path
from types import SimpleNamespace

import jax
import numpy as np
import pytest

from jaxwalk import fourbar, sweep
from jaxwalk.initial import initial_state
from jaxwalk.params import WalkerConfig, WalkerParams
from jaxwalk.presets import default_params
from jaxwalk.simulate import simulate_adaptive

REPO_ROOT = Path(__file__).resolve().parent.parent

# Batched and unbatched XLA kernels round differently in the last bit (so do batches of 4 and of 1 of the
# same vmapped function): ~1e-15 in q while the motion is smooth, grown ~1000x by the first heel strike.
VMAP_TOL = 1e-12  # [m, rad] batched vs single trajectories before the first heel strike (issue requirement)
IMPACT_TOL = 1e-11  # positions and descriptors after heel and knee strikes (measured <= 2.3e-12)
VEL_TOL = 1e-11  # final velocities, relative to their largest entry (measured 1.5e-12)
FORCE_RTOL = 1e-9  # peak normal forces (k_g = 1e7 N/m^1.5: dF/dpen ~ 5e5 N/m at 1 mm; measured 1.2e-10)
FALL_TOL = 1e-8  # a member after its fall (hip hitting the ground, chaotic contact; measured 2.3e-12)
FIRST_STRIKE = 0.7  # [s] before the default gait's first heel strike (0.76 s)
PLACE_TOL = 1e-15  # [m] place_states vs initial_state: the same formula, traced vs op by op (a few ulp)
FORCES = ("grf_raw", "grf_loading", "grf_raw_std", "grf_loading_std")
T_FINAL = 1.7  # [s] two heel strikes of the default gait (0.76 s, 1.49 s): one complete step
CHUNK = 4
PIN = WalkerConfig(knee="pin")
WALK = sweep.Walk(t_final=T_FINAL)
# members: ok, falls (steep slope), falls (soft kneecap), invalid (|slope| >= 30 deg), ok, ok
K0, C0 = float(default_params().k_knee), float(default_params().c_knee)  # the default kneecap
MIXED_AXES = {
    "slope_deg": [-1.0, -10.0, -1.5, 40.0, -1.2, -0.8],
    "k_knee": [K0, K0, 0.5, K0, K0, K0],
    "c_knee": [C0, C0, 0.01, C0, C0, C0],
}
EXPECTED_STATUS = [sweep.OK, sweep.FELL, sweep.FELL, sweep.INVALID, sweep.OK, sweep.OK]


def _mixed_spec():
    return sweep.SweepSpec.list(default_params(), PIN, MIXED_AXES)


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    """The mixed sweep run uninterrupted into a folder (two chunks: 4 + 2 padded)."""
    out = tmp_path_factory.mktemp("mixed")
    return sweep.run_sweep(_mixed_spec(), WALK, out, chunk_size=CHUNK, progress=False)


# --- axes and members (no simulation) ---------------------------------------------------------------


def test_unknown_axis_names_are_rejected_with_a_suggestion():
    with pytest.raises(ValueError, match=r"unknown sweep axis 'slop'.*did you mean slope"):
        sweep.axis_target("slop")
    with pytest.raises(ValueError, match="not an angle in rad"):
        sweep.axis_target("k_knee_deg")
    with pytest.raises(ValueError, match="state index must be in 0..5"):
        sweep.axis_target("qd[6]")
    p = default_params()
    with pytest.raises(ValueError, match="x_h and y_h are placed"):
        sweep.SweepSpec.grid(p, PIN, {"q[1]": [0.6]})
    with pytest.raises(ValueError, match="sweep axes 'slope' and 'slope_deg' set the same entry"):
        sweep.SweepSpec.grid(p, PIN, {"slope": [0.0], "slope_deg": [1.0]})
    with pytest.raises(ValueError, match="same number of values"):
        sweep.SweepSpec.list(p, PIN, {"slope_deg": [1.0, 2.0], "k_knee": [1.0]})
    with pytest.raises(ValueError, match=r"values must have shape \(n,\) \+ \(2,\)"):
        sweep.SweepSpec.list(p, PIN, {"foot_heel": [[1.0, 2.0, 3.0]]})


def test_grid_members_cartesian_product_last_axis_fastest():
    p = default_params()
    spec = sweep.SweepSpec.grid(p, PIN, {"slope_deg": [-1.0, -2.0], "k_knee": [1.0, 2.0, 3.0], "qd[2]": -8.0})
    assert spec.shape == (2, 3, 1) and spec.n_members == 6
    leaves, q, qd = spec.inputs(np.arange(6))
    np.testing.assert_array_equal(leaves["slope"], np.deg2rad([-1.0, -1.0, -1.0, -2.0, -2.0, -2.0]))
    np.testing.assert_array_equal(leaves["k_knee"], [1.0, 2.0, 3.0] * 2)
    np.testing.assert_array_equal(qd[:, 2], -8.0)
    np.testing.assert_array_equal(leaves["m_f"], float(p.m_f))  # fixed leaves from the base
    np.testing.assert_array_equal(q, np.repeat(spec.q0[None], 6, 0))
    vals = spec.axis_values(np.array([4]))
    assert vals["slope_deg"][0] == -2.0 and vals["k_knee"][0] == 2.0
    indexed = sweep.SweepSpec.list(p, PIN, {"foot_coeffs[2]": [1e-3, 2e-3]})
    np.testing.assert_array_equal(indexed.inputs(np.arange(2))[0]["foot_coeffs"][:, 2], [1e-3, 2e-3])


def test_swept_fourbar_links_keep_the_geometry_consistent():
    """theta_bt re-derived (tibia parallel at phi = 0), l_1t / l_3f keep their fraction of b1 / b3."""
    p = default_params()
    spec = sweep.SweepSpec.list(p, WalkerConfig(knee="fourbar"), {"b1": [0.017, 0.02], "b3": [0.006, 0.009]})
    member, _, _ = spec.member(1)
    assert float(member.theta_bt) == pytest.approx(float(fourbar.derive_theta_bt(member)), abs=1e-15)
    assert float(member.theta_bt) != pytest.approx(float(p.theta_bt), abs=1e-3)
    assert float(member.l_1t) == pytest.approx(0.02 * float(p.l_1t / p.b1), rel=1e-15)
    assert float(member.l_3f) == pytest.approx(0.009 * float(p.l_3f / p.b3), rel=1e-15)
    fixed = sweep.SweepSpec.list(p, WalkerConfig(knee="fourbar"), {"b1": [0.02]}, derive_fourbar=False)
    assert float(fixed.member(0)[0].theta_bt) == float(p.theta_bt)


@pytest.mark.parametrize("knee", ["pin", "fourbar"])
def test_place_states_matches_initial_state(knee):
    spec = sweep.SweepSpec.list(default_params(), WalkerConfig(knee=knee), {"slope_deg": [-1.0, -2.0]})
    leaves, q, qd = spec.inputs(np.arange(2))
    states = sweep.place_states(WalkerParams(**leaves), q, qd, knee)
    for i, slope in enumerate((-1.0, -2.0)):
        ref = initial_state(default_params(slope), knee)
        np.testing.assert_allclose(states.q[i], ref.q, atol=PLACE_TOL, rtol=0)
        np.testing.assert_array_equal(states.qd[i], ref.qd)


# --- a mixed sweep ------------------------------------------------------------------------------------


def _single_call(spec, i):
    """Member i simulated alone (unbatched simulate_adaptive): (host trajectory, summary)."""
    p, q, qd = spec.member(i)
    p1 = jax.tree.map(lambda a: np.asarray(a)[None], p)
    s0 = jax.tree.map(lambda a: a[0], sweep.place_states(p1, q[None], qd[None], "pin"))
    n_seg, n_out = WALK.segments()
    assert n_seg == 1
    traj = simulate_adaptive(p, s0, PIN, n_out, WALK.out_dt)
    host = {n: np.asarray(getattr(traj, n)) for n in sweep._WALK_FIELDS}
    return host, sweep.summarize_walk(SimpleNamespace(**host), p, WALK)


def assert_same_member(got: dict, want: dict, i: int, fell: bool) -> None:
    """Member i's columns agree: integers and texts exactly, floats to the tolerances above."""
    for k, v in want.items():
        a, b = np.asarray(got[k][i]), np.asarray(v)
        msg = f"member {i}: {k}"
        if b.dtype.kind != "f":
            assert a == b, f"{msg}: {a} != {b}"
        elif fell:
            np.testing.assert_allclose(a, b, atol=FALL_TOL, rtol=FALL_TOL, err_msg=msg)
        elif k in FORCES:
            np.testing.assert_allclose(a, b, atol=0, rtol=FORCE_RTOL, err_msg=msg)
        elif k == "qd_end":
            assert np.max(np.abs(a - b)) <= VEL_TOL * np.max(np.abs(b)), msg
        else:
            np.testing.assert_allclose(a, b, atol=IMPACT_TOL, rtol=IMPACT_TOL, err_msg=msg)


def test_vmapped_sweep_equals_a_loop_of_single_calls(mixed):
    spec, d = mixed.spec, mixed.data
    members = np.nonzero(d["status"] != sweep.INVALID)[0]
    singles = {int(i): _single_call(spec, int(i)) for i in members}
    for i, (_, summary) in singles.items():
        assert_same_member(d, summary, i, fell=d["status"][i] == sweep.FELL)
    # the batched trajectories themselves (the sweep's compiled function, a batch of CHUNK valid members)
    batch = np.array([0, 4, 5, 1])
    leaves, q, qd = spec.inputs(batch)
    params = WalkerParams(**leaves)
    traj, keep = WALK.simulate(params, sweep.place_states(params, q, qd, "pin"), PIN)
    assert np.all(keep == traj["t"].shape[1])  # no steps target: every member keeps the horizon
    smooth = traj["t"][0] < FIRST_STRIKE
    for row, i in enumerate(batch):
        single = singles[int(i)][0]
        if EXPECTED_STATUS[i] == sweep.FELL:  # member 1 falls at 0.65 s
            np.testing.assert_allclose(traj["q"][row], single["q"], atol=FALL_TOL, rtol=0)
            continue
        np.testing.assert_allclose(traj["q"][row][smooth], single["q"][smooth], atol=VMAP_TOL, rtol=0)
        np.testing.assert_allclose(traj["q"][row], single["q"], atol=IMPACT_TOL, rtol=0)


def test_count_steps_skips_chatter_and_stance_bounces():
    # a stance bounce at 0.0, two steps, then two feet chattering 20 ms apart as the walker falls
    strikes = [0.0, 0.75, 1.49, 2.0, 2.02, 2.04]
    feet = [0, 1, 0, 1, 0, 1]
    assert sweep.count_steps(strikes, feet, stance0=0, min_step_s=0.2) == 3
    assert sweep.count_steps([], [], stance0=0, min_step_s=0.2) == 0
    assert sweep.count_steps([0.7], [0], stance0=0, min_step_s=0.2) == 0  # the stance foot again


def test_failing_members_get_their_status_and_do_not_poison_the_others(mixed):
    d = mixed.data
    assert mixed.complete and list(d["index"]) == list(range(6))
    assert list(d["status"]) == EXPECTED_STATUS
    assert str(d["status_text"][1]).startswith("fell at step ")
    assert "hip fell below" in str(d["status_text"][1])
    assert "knee angle left" in str(d["status_text"][2])
    assert str(d["status_text"][3]).startswith("invalid parameters: WalkerParams.slope = 40.00 deg")
    assert d["steps_walked"][3] == 0 and np.isnan(d["speed"][3])  # masked, never simulated
    ok = mixed.ok
    assert ok.sum() == 3 and np.all(d["steps_walked"][ok] == 2) and np.all(d["n_steady"][ok] == 1)
    for k, v in d.items():  # no NaN in any float column of an ok member
        if v.dtype.kind == "f":
            assert np.all(np.isfinite(v[ok])), k
    np.testing.assert_array_equal(d["axis.slope_deg"], MIXED_AXES["slope_deg"])
    assert np.all(d["speed"][ok] > 0.3) and np.all(d["int_steps"][ok] > 500)
    assert mixed.status_counts() == {"ok": 3, "fell": 2, "invalid": 1}


def test_walk_with_a_steps_target_stops_at_the_first_segment_end_after_it(mixed):
    walk = sweep.Walk(steps=1, t_final=2 * T_FINAL, segment_s=T_FINAL)  # 2 segments, WALK's samples each
    assert walk.segments() == (2, WALK.segments()[1])
    d = sweep.run_sweep(_mixed_spec(), walk, chunk_size=CHUNK, progress=False).data
    ok = d["status"] == sweep.OK
    assert ok.sum() == 3 and d["stable"][ok].all()
    np.testing.assert_array_equal(d["t_end"][ok], T_FINAL)  # done after one step: the first segment only
    np.testing.assert_array_equal(d["q_end"][ok], mixed.data["q_end"][ok])  # the same computation
    np.testing.assert_array_equal(d["status"], EXPECTED_STATUS)


def test_compaction_runs_only_the_walking_members_once_half_have_stopped():
    from jaxwalk.sweep_run import COMPACT_MIN, _compacted

    run = np.arange(64)
    assert _compacted(run, np.arange(40), 1) is run  # more than half still walking: unchanged
    got = _compacted(run, np.array([3, 9, 17]), 1)  # 3 left: the smallest halving that holds them
    np.testing.assert_array_equal(got, [3, 9, 17] + [17] * (COMPACT_MIN - 3))
    assert len(_compacted(run, np.arange(20), 1)) == 32
    assert len(_compacted(run, np.arange(3), 32)) == 32  # a multiple of the device count
    assert _compacted(np.arange(COMPACT_MIN), np.arange(2), 1).tolist() == list(range(COMPACT_MIN))


def test_a_compacted_walk_equals_the_full_batch(monkeypatch):
    """2 of 4 members fall in the first of two segments; the second segment runs the other 2 alone."""
    import jaxwalk.sweep_run as sr

    axes = {k: [v[i] for i in (0, 1, 2, 4)] for k, v in MIXED_AXES.items()}  # ok, falls, falls, ok
    spec = sweep.SweepSpec.list(default_params(), PIN, axes)
    walk = sweep.Walk(t_final=2 * T_FINAL, segment_s=T_FINAL)
    runs = {}
    seen = []
    full = sr.batched_adaptive

    def spy(config, n_out, devices=()):
        f = full(config, n_out, devices)

        def counted(params, state, out_dt):
            seen.append(len(np.asarray(params.slope)))
            return f(params, state, out_dt)

        return counted

    monkeypatch.setattr(sr, "batched_adaptive", spy)
    for name, least in (("full", 1000), ("compacted", 2)):
        monkeypatch.setattr(sr, "COMPACT_MIN", least)
        seen.clear()
        runs[name] = sweep.run_sweep(spec, walk, chunk_size=4, progress=False).data
        runs[name + " batches"] = list(seen)
    assert runs["full batches"] == [4, 4] and runs["compacted batches"] == [4, 2]
    a, b = runs["full"], runs["compacted"]
    np.testing.assert_array_equal(a["status"], [sweep.OK, sweep.FELL, sweep.FELL, sweep.OK])
    np.testing.assert_array_equal(a["status"], b["status"])
    np.testing.assert_array_equal(a["steps_walked"], b["steps_walked"])
    np.testing.assert_allclose(b["q_end"], a["q_end"], atol=IMPACT_TOL, rtol=0)
    np.testing.assert_allclose(b["t_end"], a["t_end"], atol=1e-12, rtol=0)


def test_unassemblable_fourbar_members_are_never_evaluated():
    """validate's four-bar check masks members; a fake evaluation records what it was given."""
    seen = []

    class Echo:
        def spec(self):
            return {"kind": "echo"}

        def __call__(self, params, state0, config, devices):
            b3 = np.asarray(params.b3)
            seen.append(b3)
            return {"b3": b3, "status": np.zeros(len(b3), np.int8), "status_text": np.array(["ok"] * len(b3))}

    p = default_params()
    b4 = float(p.b4)
    b3 = [float(p.b3), b4, 0.9 * float(p.b3), 3.0 * b4]  # ok, b3 = b4, ok, triangle cannot close
    spec = sweep.SweepSpec.list(p, WalkerConfig(knee="fourbar"), {"b3": b3})
    res = sweep.run_sweep(spec, Echo(), chunk_size=4, progress=False)
    d = res.data
    assert list(d["status"]) == [sweep.OK, sweep.INVALID, sweep.OK, sweep.INVALID]
    assert str(d["status_text"][1]).startswith(
        "not assemblable: four-bar cannot assemble at phi = 0: b3 = b4"
    )
    assert str(d["status_text"][3]).startswith("not assemblable: four-bar (b1..b4 =")
    np.testing.assert_array_equal(d["b3"][[0, 2]], [b3[0], b3[2]])
    assert np.isnan(d["b3"][1]) and np.isnan(d["b3"][3])
    assert not np.isin([b3[1], b3[3]], np.concatenate(seen)).any()


# --- results folders ----------------------------------------------------------------------------------


def test_stop_and_resume_gives_an_identical_results_file(mixed, tmp_path):
    part = sweep.run_sweep(_mixed_spec(), WALK, tmp_path, chunk_size=CHUNK, stop_after=1, progress=False)
    assert not part.complete and len(part.data["index"]) == CHUNK
    assert not (tmp_path / sweep.RESULTS_NAME).exists()
    assert sweep.load_results(tmp_path).complete is False
    full = sweep.run_sweep(_mixed_spec(), WALK, tmp_path, chunk_size=CHUNK, progress=False)
    assert full.complete
    ref = mixed.out / sweep.RESULTS_NAME
    assert (tmp_path / sweep.RESULTS_NAME).read_bytes() == ref.read_bytes()
    for k in range(2):
        name = f"{sweep.CHUNKS_DIR}/chunk_{k:06d}.npz"
        assert (tmp_path / name).read_bytes() == (mixed.out / name).read_bytes()
    loaded = sweep.load_results(tmp_path)
    assert loaded.complete and set(loaded.data) == set(mixed.data)
    assert not list(tmp_path.rglob(".*tmp*")), "temporary files left behind"


def test_mismatched_results_folder_raises_a_clear_error(mixed):
    other = sweep.SweepSpec.list(default_params(), PIN, dict(MIXED_AXES, slope_deg=[-1.0] * 6))
    with pytest.raises(sweep.SweepResultsError, match=r"different sweep \(spec\.axes\.slope_deg: stored"):
        sweep.run_sweep(other, WALK, mixed.out, chunk_size=CHUNK, progress=False)
    knee = sweep.SweepSpec.list(default_params(), WalkerConfig(knee="fourbar"), MIXED_AXES)
    with pytest.raises(sweep.SweepResultsError, match=r"spec\.config\.knee: stored \"pin\", requested"):
        sweep.run_sweep(knee, WALK, mixed.out, chunk_size=CHUNK, progress=False)
    with pytest.raises(sweep.SweepResultsError, match="chunk_size: stored 4, requested 3"):
        sweep.run_sweep(_mixed_spec(), WALK, mixed.out, chunk_size=3, progress=False)
    with pytest.raises(sweep.SweepResultsError, match="evaluation.t_final: stored 1.7, requested 2.0"):
        sweep.run_sweep(_mixed_spec(), sweep.Walk(t_final=2.0), mixed.out, chunk_size=CHUNK, progress=False)


def test_corrupt_results_raise_and_overwrite_starts_again(mixed, tmp_path):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(mixed.out, out)
    chunk = out / sweep.CHUNKS_DIR / "chunk_000001.npz"
    chunk.write_bytes(chunk.read_bytes()[:-100])  # truncated
    with pytest.raises(sweep.SweepResultsError, match=r"chunk_000001\.npz is corrupt or unreadable"):
        sweep.run_sweep(_mixed_spec(), WALK, out, chunk_size=CHUNK, progress=False)
    results = out / sweep.RESULTS_NAME
    results.write_bytes(b"\0" * 1000)  # garbage
    with pytest.raises(sweep.SweepResultsError, match=r"results\.npz is corrupt"):
        sweep.load_results(out)
    (out / sweep.META_NAME).write_text('{"format": "jaxwalk-sweep", "spec": ')
    with pytest.raises(sweep.SweepResultsError, match=r"meta\.json is corrupt"):
        sweep.run_sweep(_mixed_spec(), WALK, out, chunk_size=CHUNK, progress=False)
    # overwrite: our files are deleted, the sweep restarts (stop_after=0 computes nothing)
    (out / "notes.txt").write_text("mine")
    res = sweep.run_sweep(
        _mixed_spec(), WALK, out, chunk_size=CHUNK, overwrite=True, stop_after=0, progress=False
    )
    assert not res.complete and not list((out / sweep.CHUNKS_DIR).iterdir())
    assert not (out / sweep.RESULTS_NAME).exists() and (out / "notes.txt").read_text() == "mine"
    meta = json.loads((out / sweep.META_NAME).read_text())
    assert meta["chunk_size"] == CHUNK and meta["jaxwalk_version"] and "git_revision" in meta
    assert meta["spec"]["base"] == default_params().to_dict() and meta["evaluation"]["kind"] == "walk"
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "data.csv").write_text("1,2\n")
    with pytest.raises(sweep.SweepResultsError, match="not a jaxwalk sweep folder"):
        sweep.run_sweep(_mixed_spec(), WALK, foreign, chunk_size=CHUNK, overwrite=True, progress=False)


def test_progress_line_reports_rates_and_eta(capsys):
    spec = sweep.SweepSpec.list(default_params(), PIN, {"slope_deg": [-1.0, -1.1, -1.2, -1.3, -0.9]})
    sweep.run_sweep(spec, WALK, chunk_size=CHUNK, stream=sys.stderr)
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("[sweep] 4/5 members   80%") and "first chunk incl. compilation" in err[0]
    assert err[1].startswith("[sweep] 5/5 members  100%") and "integration steps/s  done" in err[1]


# --- sharding ------------------------------------------------------------------------------------------

_SHARDED = textwrap.dedent(
    """
    import os, sys
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    import jax
    jax.config.update("jax_compilation_cache_dir", sys.argv[2])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    import numpy as np
    from jaxwalk import sweep
    sys.path.insert(0, "tests")
    from test_sweep import CHUNK, WALK, _mixed_spec
    assert len(jax.local_devices()) == 2, jax.local_devices()
    res = sweep.run_sweep(_mixed_spec(), WALK, chunk_size=CHUNK, progress=False)
    assert res.meta["device"].startswith("cpu: 2 x"), res.meta["device"]
    np.savez(sys.argv[1], **{k: v for k, v in res.data.items() if v.dtype.kind != "U"})
    """
)


def test_sharded_sweep_equals_unsharded(mixed, tmp_path):
    """Two forced host devices (a subprocess: XLA_FLAGS must be set before jax starts)."""
    out = tmp_path / "sharded.npz"
    cache = os.environ.get("JAX_COMPILATION_CACHE_DIR", str(REPO_ROOT / ".jax_cache"))
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT))
    run = subprocess.run(
        [sys.executable, "-c", _SHARDED, str(out), cache],
        cwd=REPO_ROOT,
        env=env,
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    sharded = dict(np.load(out))
    assert set(sharded) == {k for k, v in mixed.data.items() if v.dtype.kind != "U"}
    for i, status in enumerate(EXPECTED_STATUS):
        want = {k: mixed.data[k][i] for k in sharded}
        if status == sweep.INVALID:  # masked: NaN where the unsharded run has NaN
            for k, v in want.items():
                np.testing.assert_array_equal(sharded[k][i], v, err_msg=f"member {i}: {k}")
        else:
            assert_same_member(sharded, want, i, fell=status == sweep.FELL)


# --- jaxwalk sweep ---------------------------------------------------------------------------------------

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _cli(*argv) -> int:
    """``jaxwalk sweep ...`` through a parser of its own (cli_sweep.add_sweep)."""
    import argparse

    from jaxwalk import cli_sweep

    parser = argparse.ArgumentParser(prog="jaxwalk")
    cli_sweep.add_sweep(parser.add_subparsers(dest="command", required=True))
    # --cpu-devices 1: the in-process backend is running already, and XLA_FLAGS must not leak into the
    # subprocesses of other tests
    args = parser.parse_args(["sweep", "--cpu-devices", "1", *map(str, argv)])
    return args.func(args)


def test_cli_sweep_writes_results_summary_and_plot_and_refuses_another_sweep(tmp_path, capsys):
    toml = tmp_path / "s.toml"
    walk = f"[walk]\nt_final = {T_FINAL}\n[run]\nchunk = {CHUNK}\n"
    toml.write_text(f'knee = "pin"\n[axes]\nslope_deg = [-1.0, -1.2]\n{walk}')
    out = tmp_path / "out"
    assert _cli(toml, "--out", out) == 0
    captured = capsys.readouterr()
    head = "sweep: 2 members (grid over slope_deg), pin knee, 1.7 s each, 1 chunks of 4 on 1 cpu device(s)"
    assert head in captured.out
    assert "[sweep] 2/2 members  100%" in captured.err
    summary = (out / "summary.txt").read_text()
    assert summary.splitlines()[0].split()[:3] == ["#", "slope_deg", "steps_walked"]
    assert summary.rstrip().endswith("2 of 2 members: 2 ok")
    assert (out / "sweep.png").read_bytes().startswith(PNG_MAGIC)
    res = sweep.load_results(out)
    assert res.complete and list(res.data["axis.slope_deg"]) == [-1.0, -1.2]
    assert _cli(toml, "--out", out, "--param", "slope_deg=-1,-1.3") == 2
    err = capsys.readouterr().err
    assert "jaxwalk sweep: error:" in err and "holds the results of a different sweep" in err


@pytest.mark.parametrize(
    "toml, argv, message",
    [
        ("[walk]\nspeed = 1\n", [], "unknown key(s) speed in [walk]"),
        ("[axes]\nslope_deg = [-1.0]\n", [], "say how long to walk"),
        ("", ["--steps", "2"], "nothing to sweep"),
        ("", ["--steps", "2", "--param", "slope_deg=a:b"], "bad values 'a:b'"),
        ("", ["--steps", "2", "--param", "slop=-1"], "unknown sweep axis 'slop'"),
        ("knee = [", [], "is not valid TOML"),
    ],
)
def test_cli_sweep_bad_input_exits_2_with_a_message(tmp_path, capsys, toml, argv, message):
    path = tmp_path / "s.toml"
    path.write_text(toml)
    assert _cli(path, "--out", tmp_path / "out", *argv) == 2
    err = capsys.readouterr().err
    assert "jaxwalk sweep: error: " in err and message in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_split_cpu_sets_the_host_device_count_unless_the_user_or_a_running_backend_did(monkeypatch):
    from jaxwalk import _xla
    from jaxwalk import cli_common as cc

    monkeypatch.setattr(_xla, "_backend_running", lambda: False)  # as when a command starts
    monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=/tmp/x")
    cc.split_cpu(3)
    assert os.environ["XLA_FLAGS"] == "--xla_dump_to=/tmp/x --xla_force_host_platform_device_count=3"
    cc.split_cpu(5)  # already set: left alone
    assert os.environ["XLA_FLAGS"].endswith("count=3")
    monkeypatch.delenv("XLA_FLAGS")
    cc.split_cpu(1)
    assert "XLA_FLAGS" not in os.environ
    monkeypatch.setattr(_xla, "_backend_running", lambda: True)  # too late: XLA would ignore it
    cc.split_cpu(4)
    assert "XLA_FLAGS" not in os.environ


def test_example_sweep_file_describes_a_slope_sweep():
    import argparse

    from jaxwalk import cli_sweep

    args = argparse.Namespace(
        config=REPO_ROOT / "examples" / "sweep_slopes.toml",
        knee=None,
        param_set=None,
        param=[],
        fixed=[],
        mode=None,
        steps=None,
        t_final=None,
        out=None,
        chunk=None,
    )
    spec, walk = cli_sweep.build_sweep(cli_sweep.load_config(args))
    assert spec.shape == (9,) and spec.config.knee == "pin" and walk.steps == 20 and walk.horizon == 20.0
    np.testing.assert_allclose(spec.axes["slope_deg"], np.linspace(-0.4, -2.0, 9))


# --- basin of attraction and knee design maps ------------------------------------------------------------


def test_basin_of_attraction_grid_of_state_offsets(mixed, tmp_path):
    from jaxwalk import basin

    offsets = {"qd[4]": [0.0, -6.0], "q[4]": [0.0, 0.05]}
    walk = sweep.Walk(t_final=T_FINAL, steps=2)  # same samples as WALK: the same compiled function
    res = basin.basin_of_attraction(
        default_params(), PIN, offsets, walk=walk, chunk_size=CHUNK, progress=False
    )
    assert res.spec.shape == (2, 2)
    got = basin.offsets_of(res)
    np.testing.assert_allclose(got["qd[4]"], offsets["qd[4]"], atol=1e-15)
    np.testing.assert_allclose(got["q[4]"], offsets["q[4]"], atol=1e-15)
    stable, steps = res.grid("stable"), res.grid("steps_walked")
    # the unperturbed state is mixed's member 0 (same parameters): same walk
    assert stable[0, 0] and steps[0, 0] == mixed.data["steps_walked"][0]
    np.testing.assert_allclose(res.grid("q_end")[0, 0], mixed.data["q_end"][0], atol=IMPACT_TOL, rtol=0)
    # the swing femur 6 rad/s slower: the swing knee hyperextends in the first step
    assert not stable[1, 0] and steps[1, 0] == 0
    assert str(res.grid("status_text")[1, 0]).startswith("fell at step 1 (knee angle left")
    fig_path = tmp_path / "basin.png"
    basin.plot_basin(res, fig_path)
    data = fig_path.read_bytes()
    assert data.startswith(PNG_MAGIC) and len(data) < 150_000
    assert basin.state_label("qd[2]") == "d theta_1f/dt [rad/s]"
    with pytest.raises(ValueError, match="basin offsets are state entries"):
        basin.basin_spec(default_params(), PIN, {"slope": [0.0]})


def test_design_map_links_keep_the_size_and_mask_unassemblable_geometries(tmp_path):
    """Geometry of the slice, masking by reason and the plot, with a fake evaluation (no simulation)."""
    from jaxwalk import design_map as dm
    from jaxwalk.presets import TABLE_I, TABLE_I_SCALE

    r34, r12 = dm.table_i_ratios()
    links = dm.fourbar_links(r34, r12)
    for k, v in TABLE_I.items():
        assert float(links[k]) == pytest.approx(TABLE_I_SCALE * v, rel=1e-14)
    grid = dm.fourbar_links(np.array([0.3, 2.0]), np.array([0.7, 1.4]))
    total = sum(grid.values())
    np.testing.assert_allclose(total, dm.table_i_size()[0], rtol=1e-15)
    np.testing.assert_allclose(grid["b3"] / grid["b4"], [0.3, 2.0], rtol=1e-14)

    class Metrics:
        def spec(self):
            return {"kind": "metrics"}

        def __call__(self, params, state0, config, devices):
            n = len(np.asarray(params.b1))
            ratio = np.asarray(params.b1) / np.asarray(params.b2)
            cols = {name: ratio for name, _ in dm.MAP_METRICS}
            return dict(cols, status=np.zeros(n, np.int8), status_text=np.array(["ok"] * n))

    res = sweep.run_sweep(
        dm.design_map_spec([0.43, 0.6, 0.8, 1.0], [0.5, 0.95]), Metrics(), chunk_size=8, progress=False
    )
    status, text = res.grid("status"), res.grid("status_text")
    assert (status == sweep.INVALID).tolist() == [[True, False], [True, False], [True, True], [True, True]]
    assert dm.reason_category(str(text[0, 0])) == 2 and "P2P4 < |b1 - b2|" in str(text[0, 0])
    assert dm.reason_category(str(text[2, 1])) == 3 and "series does not converge" in str(text[2, 1])
    assert dm.reason_category(str(text[3, 1])) == 0 and "b3 = b4" in str(text[3, 1])
    np.testing.assert_allclose(res.grid("speed")[:2, 1], 0.95, rtol=1e-14)
    got34, got12 = dm.design_map_axes(res)
    np.testing.assert_allclose(got34, [0.43, 0.6, 0.8, 1.0], rtol=1e-14)
    np.testing.assert_allclose(got12, [0.5, 0.95], rtol=1e-14)
    path = tmp_path / "map.png"
    dm.plot_design_map(res, path)
    assert path.read_bytes().startswith(PNG_MAGIC)


@pytest.mark.slow
def test_knee_design_map_walks_the_assemblable_geometries():
    """A real 2 x 2 four-bar map (one four-bar compilation, 40-120 s): two cells cannot assemble."""
    from jaxwalk import design_map as dm

    walk = sweep.Walk(t_final=0.3)
    res = dm.knee_design_map([0.43, 0.6], [0.5, 0.95], walk=walk, chunk_size=4, progress=False)
    status = res.grid("status")
    assert status[0, 0] == sweep.INVALID and status[1, 0] == sweep.INVALID
    assert status[0, 1] == sweep.INCOMPLETE and status[1, 1] == sweep.INCOMPLETE  # no step in 0.3 s
    assert np.all(np.isfinite(res.grid("q_end")[:, 1])) and np.all(res.grid("int_steps")[:, 1] > 10)
    assert np.all(res.grid("sim_status")[:, 1] == 0)


@pytest.mark.slow
def test_multihost_example_two_local_processes_share_one_results_folder(tmp_path):
    """examples/multihost.py --local-test 2: jax.distributed on CPU, each process writes its chunks."""
    out = tmp_path / "mh"
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT))
    env.setdefault("JAX_COMPILATION_CACHE_DIR", str(REPO_ROOT / ".jax_cache"))
    run = subprocess.run(
        [sys.executable, "examples/multihost.py", "--local-test", "2", "--out", str(out), "--wait-s", "300"],
        cwd=REPO_ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    res = sweep.load_results(out)
    assert res.complete and res.spec.n_members == 16
    log = [json.loads(line) for line in (out / sweep.LOG_NAME).read_text().splitlines()]
    assert sorted(e["chunk"] for e in log) == [0, 1, 2, 3]
    assert {e["chunk"] % 2 for e in log if e["process"] == 1} == {1}  # chunk k on process k % 2
    assert all(e["device"].endswith(f"(process {e['process']})") for e in log)


def test_benchmark_counts_accepted_steps_and_lockstep_efficiency():
    """benchmarks/sweep.py's arithmetic on a made-up batch: 2 members x 2 output intervals (after the
    initial sample), in one window of samples."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_sweep", REPO_ROOT / "benchmarks" / "sweep.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    n_steps, n_rejected = np.array([[0, 2, 4], [0, 4, 4]]), np.array([[0, 0, 1], [0, 0, 0]])
    traj = SimpleNamespace(n_steps=n_steps, n_rejected=n_rejected)
    accepted, lockstep = bench._counts(traj)
    # accepted: 14 attempted - 1 rejected; the window's loop ran max(2 + 4, 4 + 4) = 8 iterations, 2 members
    assert accepted == 13 and lockstep == 14 / 16
