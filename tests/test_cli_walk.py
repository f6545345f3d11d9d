"""``jaxwalk walk``: files written, the per-step table, chunked simulation and bad input."""

import json
from types import SimpleNamespace

import numpy as np
import pytest

from jaxwalk import cli, events, presets, runner
from jaxwalk.simulate import FATAL, HIP_LOW

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
GIF_MAGIC = b"GIF89a"
T_FINAL = "0.6"  # hidden --t-final horizon [s]: past the first heel strike (~0.76 s) would cost more
CHUNK_S = 0.3  # two chunks per test run, so the chunk joining is exercised; both tests share a compile
MAX_PNG_BYTES = 300_000
MAX_GIF_BYTES = 2_000_000
TIME_TOL = 1e-9  # [s] accumulated float error of t over a few thousand steps


@pytest.fixture
def two_chunks(monkeypatch):
    monkeypatch.setattr(runner, "CHUNK_S", CHUNK_S)


def _walk(out, *extra):
    argv = ["walk", "--knee", "pin", "--steps", "1", "--t-final", T_FINAL, "--out", str(out), *extra]
    return cli.main(argv)


def test_walk_writes_trajectory_json_and_figures(tmp_path, capsys, two_chunks):
    assert _walk(tmp_path, "--no-gif") == 0
    captured = capsys.readouterr()
    assert "pin: walked 0 steps, status" in captured.out
    assert "[pin] 0.6/0.6 s  100%" in captured.err
    for name in (cli.FIG5_NAME, cli.FIG6_NAME):
        data = (tmp_path / name).read_bytes()
        assert data.startswith(PNG_MAGIC) and 5_000 < len(data) < MAX_PNG_BYTES, name
    assert not (tmp_path / "walk_pin.gif").exists()
    assert not list(tmp_path.glob(".*tmp*")), "temporary files left behind"

    traj = np.load(tmp_path / "traj_pin.npz")
    assert "final" not in traj.files and {"t", "q", "qd", "grf", "grf_max", "status"} <= set(traj.files)
    t = traj["t"]
    assert traj["q"].shape == (len(t), 6) and traj["grf"].shape == (len(t), 2, 2)
    # chunks joined without a repeated sample: uniform output interval over the whole horizon
    np.testing.assert_allclose(np.diff(t), cli.WALK_OUT_DT, atol=TIME_TOL)
    assert t[0] == 0.0 and abs(t[-1] - float(T_FINAL)) < TIME_TOL
    assert np.all(np.isfinite(traj["q"]))

    meta = json.loads((tmp_path / "traj_pin.json").read_text())
    assert meta["knee"] == "pin" and meta["slope_deg"] == -1.0 and meta["dt"] == 1e-4
    assert meta["params"] == presets.default_params(-1.0).to_dict()
    assert meta["jaxwalk_version"] and "status" in meta and meta["fell"] is False


def test_walk_writes_a_gif(tmp_path, two_chunks):
    assert _walk(tmp_path) == 0
    data = (tmp_path / "walk_pin.gif").read_bytes()
    assert data.startswith(GIF_MAGIC) and len(data) < MAX_GIF_BYTES
    assert not (tmp_path / cli.WALKS_GIF_NAME).exists()  # one knee: no side-by-side GIF


FAKE_SAMPLES = 4  # samples of the stand-in walk, FAKE_DT apart: 0.15 s, a GIF of 4 frames at 20 frames/s
FAKE_DT = 0.05  # [s]


def _fake_walk(params, state0, config, t_final, label, stream=None):
    """Stand-in for ``simulate_chunked`` (no compilation): the initial pose sliding forward, foot 1 loaded."""
    t = np.arange(FAKE_SAMPLES) * FAKE_DT
    q = np.tile(np.asarray(state0.q, dtype=float), (FAKE_SAMPLES, 1))
    q[:, 0] += 0.4 * t
    grf = np.zeros((FAKE_SAMPLES, 2, 2))
    grf[:, 0] = [2.0, 60.0]
    contact_pos = np.zeros((FAKE_SAMPLES, 2, 2))
    contact_pos[:, :, 0] = q[:, :1] + [0.0, 0.3]
    return dict(
        t=t,
        q=q,
        qd=np.zeros_like(q),
        grf=grf,
        grf_max=grf[:, :, 1].copy(),
        contact_pos=contact_pos,
        status=np.zeros(FAKE_SAMPLES, dtype=np.int32),
        newton_err=np.zeros(FAKE_SAMPLES),
    )


def test_walk_with_both_knees_writes_them_side_by_side(tmp_path, capsys, monkeypatch):
    from PIL import Image

    from jaxwalk import plots

    monkeypatch.setattr(cli, "simulate_chunked", _fake_walk)
    assert cli.main(["walk", "--knee", "both", "--steps", "1", "--out", str(tmp_path)]) == 0
    path = tmp_path / cli.WALKS_GIF_NAME
    assert f"wrote {path}" in capsys.readouterr().out
    assert {"walk_pin.gif", "walk_fourbar.gif"} <= {f.name for f in tmp_path.iterdir()}
    assert not list(tmp_path.glob(".*tmp*")), "temporary files left behind"
    data = path.read_bytes()
    assert data.startswith(GIF_MAGIC) and len(data) < MAX_GIF_BYTES
    panel = [round(s * plots.GIF_DPI) for s in plots.GIF_FIGSIZE]  # 640 x 480 px
    with Image.open(path) as im:
        assert im.size == (2 * panel[0], panel[1]) and im.n_frames == FAKE_SAMPLES  # two panels, animated

    assert cli.main(["walk", "--knee", "both", "--steps", "1", "--out", str(tmp_path / "n"), "--no-gif"]) == 0
    assert not list((tmp_path / "n").glob("*.gif"))


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--slope", "40"], "--slope 40: WalkerParams.slope = 40.00 deg is out of range (|slope| < 30 deg)"),
        (["--steps", "0"], "--steps must be at least 1"),
        (["--dt=0"], "--dt must be in (0, 0.005] s, got 0.0"),
    ],
)
def test_bad_input_exits_nonzero_with_a_message(tmp_path, capsys, argv, message):
    rc = cli.main(["walk", "--knee", "pin", "--out", str(tmp_path / "w"), *argv])
    err = capsys.readouterr().err
    assert rc != 0
    assert f"jaxwalk walk: error: {message}" in err and "Traceback" not in err
    assert not (tmp_path / "w").exists()


# --- the per-step table on a synthetic trajectory (steps known in closed form) -----------------

OUT_DT = 0.001
STRIKES = ((0.7, 1), (1.45, 0), (2.2, 1))  # (time [s], foot) of the heel strikes after t = 0
STEP_LENGTH = 0.3  # [m] each foot lands this far ahead of the other


def _synthetic(t_final=3.0, fall_at=None):
    """Feet alternately loaded (foot 0 from t = 0), each landing STEP_LENGTH ahead of the other.

    A lifted foot's contact point jumps to its next landing point at once, so that the interpolation
    at the (between-sample) heel strike reads the landing point exactly.
    """
    t = np.arange(0.0, t_final + OUT_DT / 2, OUT_DT)
    n = len(t)
    grf = np.zeros((n, 2, 2))
    cpos = np.zeros((n, 2, 2))
    grf[:, 0, 1] = 50.0
    cpos[:, 1, 0] = STEP_LENGTH  # where foot 1 lands first
    for k, (ts, foot) in enumerate(STRIKES):
        after = t >= ts
        grf[after, foot, 1] = 50.0 + 10.0 * (k + 1)
        grf[after, 1 - foot, 1] = 0.0
        cpos[after, 1 - foot, 0] = (k + 2) * STEP_LENGTH  # the lifted foot's next landing point
    status = np.zeros(n, dtype=np.int32)
    if fall_at is not None:
        status[t >= fall_at] = HIP_LOW
    return dict(
        t=t, grf=grf, grf_max=grf[:, :, 1].copy(), contact_pos=cpos, status=status, newton_err=np.zeros(n)
    )


def test_step_table_periods_lengths_and_peaks():
    traj = _synthetic()
    assert events.count_steps(SimpleNamespace(**traj)) == len(STRIKES)
    summary = cli.step_table(traj)
    starts = [0.0] + [s for s, _ in STRIKES]
    rows = summary["rows"]
    assert summary["steps_walked"] == len(rows) == len(STRIKES) and summary["status"] == "ok"
    assert [r["stance"] for r in rows] == [1, 2, 1]
    # heel strikes are interpolated between samples: within one output interval
    np.testing.assert_allclose([r["period"] for r in rows], np.diff(starts), atol=OUT_DT)
    np.testing.assert_allclose([r["length"] for r in rows], STEP_LENGTH, atol=1e-12)
    np.testing.assert_allclose([r["peak_grf"] for r in rows], [50.0, 60.0, 70.0])


def test_step_table_reports_the_fall(capsys):
    summary = cli.step_table(_synthetic(fall_at=1.8))
    assert summary["fell"] and summary["steps_walked"] == 2 and summary["fell_at_step"] == 3
    assert summary["rows"][-1]["status"] == "fell at step 3: hip fell below 70 % of the leg length"
    assert summary["status"].startswith("fell at step 3 (hip fell below")
    cli._print_step_table("fourbar", summary)
    out = capsys.readouterr().out
    assert "fourbar: fell at step 3 (hip fell below 70 % of the leg length, t = 1.800 s)" in out
    assert FATAL & HIP_LOW
