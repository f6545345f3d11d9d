"""Bad command-line input: exit status 2, one line ``jaxwalk CMD: error: ...`` naming the flag, no traceback.

Every case is caught before anything is simulated or compiled: the functions that would simulate are
replaced by ones that fail the test, so the whole file runs in seconds.
"""

import subprocess
import sys
from pathlib import Path

import pytest

from jaxwalk import cli
from jaxwalk import cli_common as cc

REPO_ROOT = Path(__file__).resolve().parent.parent
SUBPROCESS_TIMEOUT_S = 120  # a cold interpreter start with JAX takes ~5 s on the 2-core CI machine


@pytest.fixture(autouse=True)
def no_simulation(monkeypatch):
    """Any simulation, gait solve, sweep run or optimisation fails the test."""
    import jaxwalk.periodic
    import jaxwalk.reproduce
    import jaxwalk.sweep
    import optimize.objectives

    def forbidden(*args, **kwargs):
        raise AssertionError("bad input reached a simulation")

    monkeypatch.setattr(cli, "simulate_chunked", forbidden)
    monkeypatch.setattr(jaxwalk.periodic, "solve", forbidden)
    monkeypatch.setattr(jaxwalk.sweep, "run_sweep", forbidden)
    monkeypatch.setattr(jaxwalk.reproduce, "knee_numbers", forbidden)
    monkeypatch.setattr(jaxwalk.reproduce, "walk_descriptors", forbidden)
    monkeypatch.setattr(optimize.objectives, "gait_guess", forbidden)
    monkeypatch.setattr(optimize.objectives, "followed_guess", forbidden)


def _run(argv, capsys) -> str:
    """Run ``jaxwalk ARGV`` in process; assert exit status 2 and one error line; return that line."""
    try:
        rc = cli.main([str(a) for a in argv])
    except SystemExit as e:  # argparse's own errors (cli_common.Parser)
        rc = e.code
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"jaxwalk {argv[0]}: error: "), lines[0]
    return lines[0]


@pytest.fixture
def a_file(tmp_path):
    path = tmp_path / "a_file.txt"
    path.write_text("not a folder\n")
    return path


# --- output folders --------------------------------------------------------------------------------


@pytest.mark.parametrize("command", ["knee", "walk", "gait", "reproduce", "sweep", "optimize"])
def test_out_is_an_existing_file(command, a_file, capsys):
    extra = {"sweep": ["--param", "slope_deg=-1,-1.2", "--steps", "2"]}.get(command, [])
    line = _run([command, "--out", a_file, *extra], capsys)
    assert f"--out {a_file}: exists and is not a folder" in line


@pytest.mark.skipif(not Path("/etc/passwd").is_file(), reason="no /etc/passwd here")
def test_walk_out_etc_passwd(capsys):
    assert "--out /etc/passwd: exists and is not a folder" in _run(["walk", "--out", "/etc/passwd"], capsys)


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="no /proc here")
@pytest.mark.parametrize("command", ["knee", "walk", "gait"])
def test_out_not_writable(command, capsys):
    assert "--out /proc/x: cannot write there" in _run([command, "--out", "/proc/x"], capsys)


def test_out_below_a_file(a_file, capsys):
    line = _run(["walk", "--out", a_file / "sub"], capsys)
    assert f"--out {a_file / 'sub'}: {a_file} is not a folder" in line


def test_a_bad_input_leaves_no_output_folder(tmp_path, capsys):
    _run(["walk", "--steps", "0", "--out", tmp_path / "w"], capsys)
    assert not (tmp_path / "w").exists()


# --- counts and numbers ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv, message",
    [
        (["walk", "--steps", "0"], "--steps must be at least 1, got 0"),
        (["walk", "--steps", "-3"], "--steps must be at least 1, got -3"),
        (["walk", "--dt", "0"], "--dt must be in (0, 0.005] s, got 0.0"),
        (["walk", "--dt", "nan"], "--dt must be in (0, 0.005] s, got nan"),
        (["walk", "--t-final", "-1"], "--t-final must be a positive number [s], got -1.0"),
        (["walk", "--steps", "many"], "argument --steps: invalid int value: 'many'"),
        (["walk", "--slope", "40"], "--slope 40: WalkerParams.slope = 40.00 deg is out of range"),
        (["walk", "--slope", "nan"], "--slope nan: WalkerParams.slope is not finite"),
        (["gait", "--slope", "-35"], "--slope -35: WalkerParams.slope = -35.00 deg is out of range"),
        (["optimize", "--iters", "0"], "--iters must be at least 1, got 0"),
        (["optimize", "--iters", "-2"], "--iters must be at least 1, got -2"),
        (["optimize", "--walk-steps", "0"], "--walk-steps must be at least 1, got 0"),
        (["optimize", "--cpu-devices", "0"], "--cpu-devices must be at least 1, got 0"),
        (["optimize", "--lr", "0"], "--lr must be a positive number, got 0.0"),
        (["optimize", "--w-impact", "-1"], "--w-impact must be a finite number >= 0, got -1.0"),
        (["optimize", "--slope-deg", "inf"], "--slope-deg must be finite, got inf"),
        (["optimize", "--slope-deg", "40", "--no-verify"], "--slope-deg 40: WalkerParams.slope = 40.00 deg"),
        (["sweep", "--param", "slope_deg=-1,-2", "--steps", "0"], "--steps must be at least 1, got 0"),
        (["sweep", "--param", "slope_deg=-1,-2", "--t-final", "0"], "--t-final must be a positive number"),
        (["sweep", "--param", "slope_deg=-1,-2", "--steps", "2", "--chunk", "0"], "--chunk: the chunk size"),
        (["sweep", "--param", "slope_deg=-1,-2", "--steps", "2", "--cpu-devices", "0"], "--cpu-devices must"),
        (["reproduce", "--quick", "--cpu-devices", "0"], "--cpu-devices must"),
    ],
)
def test_counts_and_numbers(argv, message, capsys):
    assert message in _run(argv, capsys)


def test_optimize_loop_settings_from_the_file(tmp_path, capsys):
    toml = tmp_path / "o.toml"
    toml.write_text("[loop]\nmax_iters = 0\n")
    line = _run(["optimize", "--config", toml, "--out", tmp_path / "o"], capsys)
    assert "LoopSettings.max_iters ([loop] max_iters) must be an integer >= 1, got 0" in line


def test_optimize_missing_config(tmp_path, capsys):
    assert f"--config {tmp_path / 'no.toml'}: no such file" in _run(
        ["optimize", "--config", tmp_path / "no.toml"], capsys
    )


def test_optimize_loop_settings_refuse_zero_iterations():
    from optimize.loop import LoopSettings

    with pytest.raises(ValueError, match="max_iters"):
        LoopSettings(max_iters=0)


# --- the walker options ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv, message",
    [
        (["walk", "--param", "slop=1"], "--param slop=1: unknown parameter 'slop'"),
        (["walk", "--param", "k_kne=10"], "did you mean k_knee"),
        (["gait", "--param", "theta_bf_dg=20"], "did you mean theta_bf_deg"),
        (["walk", "--param", "k_knee"], "--param expects NAME=VALUE, got 'k_knee'"),
        (["walk", "--param", "k_knee=soft"], "--param k_knee=soft: bad values 'soft'"),
        (["walk", "--param", "k_knee=1:2:3"], "--param k_knee=1:2:3: give one value"),
        (["walk", "--param", "k_knee=1,2"], "k_knee takes one value, got 2"),
        (["walk", "--param", "k_knee=inf"], "--param k_knee must be finite"),
        (
            ["walk", "--knee", "pin", "--param", "k_knee=-5"],
            "--param k_knee=-5: WalkerParams.k_knee must be positive",
        ),
        (["walk", "--param", "slope_deg=-2"], "--param slope_deg=-2: set the slope with --slope"),
        (["walk", "--param", "q[2]=0.1"], "unknown parameter 'q[2]'"),
        (["walk", "--knee", "fourbar", "--param", "b1=0.001"], "--param b1=0.001: WalkerParams.l_1t"),
        (["walk", "--kneecap", "pull"], "argument --kneecap: invalid choice: 'pull'"),
        (["walk", "--set", "C"], "argument --set: invalid choice: 'C'"),
        (["gait", "--param", "k_knee=0"], "--param k_knee=0: WalkerParams.k_knee must be positive"),
        (["reproduce", "--param", "slope=0.1"], "--param slope=0.1: reproduce walks the paper's slopes"),
        (
            ["reproduce", "--param", "c_knee=-1"],
            "--param c_knee=-1: WalkerParams.c_knee must be non-negative",
        ),
        (["reproduce", "--kneecap", "soft"], "argument --kneecap: invalid choice"),
        (["sweep", "--param", "slop=1", "--steps", "2"], "unknown sweep axis 'slop'"),
        (["sweep", "--param", "slope_deg=-1,x", "--steps", "2"], "bad values '-1,x'"),
        (["sweep", "--fixed", "k_knee=1,2", "--param", "slope_deg=-1,-2", "--steps", "2"], "takes one value"),
        (["sweep", "--steps", "2", "--param", "k_knee=150"], "nothing to sweep"),
        (
            ["sweep", "--steps", "2", "--param", "slope_deg=-1,-2", "--fixed", "k_knee=-1"],
            "k_knee must be positive",
        ),
        (
            ["sweep", "--steps", "2", "--param", "slope_deg=-1,-2", "--param", "c_knee=-1"],
            "c_knee must be non-neg",
        ),
        (["params", "--set", "C"], "argument --set: invalid choice: 'C'"),
    ],
)
def test_walker_options(argv, message, capsys):
    assert message in _run(argv, capsys)


def test_sweep_kneecap_in_the_file(tmp_path, capsys):
    toml = tmp_path / "s.toml"
    toml.write_text('kneecap = "soft"\n[axes]\nslope_deg = [-1.0, -1.2]\n[walk]\nsteps = 2\n')
    assert "kneecap must be one of 'paper', 'push-only', got 'soft'" in _run(["sweep", toml], capsys)


def test_an_unknown_command_and_a_missing_one(capsys):
    line = _run_top(["walkk"], capsys)
    assert "invalid choice: 'walkk'" in line
    assert "knee" in _run_top([], capsys)


def _run_top(argv, capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert err.startswith("jaxwalk: error: ")
    return err


# --- status codes in words -------------------------------------------------------------------------


def test_gait_failure_names_the_command_and_the_status_in_words(monkeypatch, tmp_path, capsys):
    """``jaxwalk gait --slope 20``: the walker falls while walking for a guess (solve raises)."""
    import jaxwalk.periodic

    def fell(p, config):
        raise ValueError("no periodic gait guess: the walker fell while settling (4)")

    monkeypatch.setattr(jaxwalk.periodic, "solve", fell)
    assert cli.main(["gait", "--slope", "20", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    line = err.strip().splitlines()[-1]  # after the progress line of the walk for a guess
    assert line == (
        "jaxwalk gait: error: pin knee: no periodic gait guess: the walker fell while settling "
        "(hip fell below 70 % of the leg length)"
    )


def test_status_words():
    assert (
        cc.status_words("fell (12)")
        == "fell (hip fell below 70 % of the leg length; knee angle left [-20, 120] deg)"
    )
    assert cc.status_words("no code (here) at all") == "no code (here) at all"


# --- a real process ----------------------------------------------------------------------------------


def test_no_traceback_from_a_real_process():
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "jaxwalk",
            "walk",
            "--out",
            "/etc/passwd" if Path("/etc/passwd").is_file() else "-",
        ],
        capture_output=True,
        text=True,
        cwd=REPO_ROOT,
        timeout=SUBPROCESS_TIMEOUT_S,
    )
    if Path("/etc/passwd").is_file():
        assert run.returncode == 2 and "Traceback" not in run.stderr
        assert run.stderr.strip() == "jaxwalk walk: error: --out /etc/passwd: exists and is not a folder"
