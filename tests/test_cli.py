"""The command line: ``jaxwalk knee`` and ``jaxwalk params``, in process and as ``python -m jaxwalk``."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from jaxwalk import cli

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
REPO_ROOT = Path(__file__).resolve().parent.parent
SUBPROCESS_TIMEOUT_S = 120  # a cold start (no compilation cache) takes ~10 s on the 2-core CI machine


def _assert_pngs(folder):
    for name in (cli.FIG3_NAME, cli.FIG4_NAME):
        data = (folder / name).read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 5_000, name


def test_knee_writes_figures_and_prints_the_table(tmp_path, capsys):
    assert cli.main(["knee", "--out", str(tmp_path / "knee")]) == 0
    _assert_pngs(tmp_path / "knee")
    out = capsys.readouterr().out
    assert "theta_bt (tibia parallel to femur at phi = 0) = 75.26" in out
    for name in ("L_f", "L_t", "l_ty"):
        assert f"\n  {name} " in out  # the 4B leg lengths
    rows = [line.split() for line in out.splitlines() if line.split()[:1] and _is_number(line.split()[0])]
    assert [float(r[0]) for r in rows] == list(cli.RATE_TABLE_THETA_K_DEG)
    zero = next(r for r in rows if float(r[0]) == 0.0)
    assert zero[1] == zero[2] == "0.571906"  # autodiff == closed form (b4 - b3) / b4
    assert float(zero[3]) < 0.01  # the paper procedure's spurious zero
    assert "artifact of the formula, not of the mechanism" in out


def _is_number(s):
    try:
        float(s)
    except ValueError:
        return False
    return True


@pytest.mark.parametrize("param_set, expected", [("A", "190.016"), ("B", "175.54")])
def test_params_prints_the_set_with_units(param_set, expected, capsys):
    assert cli.main(["params", "--set", param_set]) == 0
    out = capsys.readouterr().out
    k_line = next(line for line in out.splitlines() if line.startswith("k_knee"))
    assert expected in k_line and "N m/rad" in k_line
    assert next(line for line in out.splitlines() if line.startswith("theta_bf")).count("25 deg") == 1


def test_a_command_is_required(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main([])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("jaxwalk: error:") and "knee" in err and len(err.strip().splitlines()) == 1


COMMANDS = ("knee", "params", "walk", "gait", "reproduce", "sweep", "optimize", "optimize-front")
WALKER_COMMANDS = ("walk", "gait", "reproduce", "sweep")


@pytest.mark.parametrize("command", COMMANDS)
def test_every_help_shows_an_example(command, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main([command, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "examples:" in out and f"\n  jaxwalk {command} " in out
    if command in WALKER_COMMANDS:  # the shared walker options
        for flag in ("--set", "--param", "--kneecap"):
            assert flag in out, flag


def test_the_help_examples_parse():
    import argparse
    import shlex

    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    examples = [
        line.strip()
        for p in sub.choices.values()
        for line in (p.epilog or "").splitlines()
        if line.startswith("  ")
    ]
    assert len(examples) >= len(COMMANDS)
    for example in examples:
        args = parser.parse_args(shlex.split(example)[1:])  # parsed, not run
        assert callable(args.func), example


def test_walker_options_map_to_params_and_config():
    from jaxwalk import cli_common as cc
    from jaxwalk.params import WalkerConfig

    args = cli.build_parser().parse_args(
        ["walk", "--set", "B", "--param", "k_knee=150", "--param", "theta_bf_deg=20", "--kneecap", "paper"]
    )
    p, blame = cc.walker_params(args, -0.5)
    base = cli.presets.default_params(-0.5, "B")
    assert float(p.k_knee) == 150.0 and abs(float(p.theta_bf) - 20.0 * 3.141592653589793 / 180) < 1e-15
    assert float(p.c_knee) == float(base.c_knee) and float(p.slope) == float(base.slope)
    assert blame == {"k_knee": "--param k_knee=150", "theta_bf": "--param theta_bf_deg=20"}
    assert cc.walker_config(args, "pin").kneecap_pull is True
    assert cc.walker_config(args, "pin").scuff_gate is False
    push = cli.build_parser().parse_args(["walk", "--kneecap", "push-only"])
    pc = cc.walker_config(push, "pin")
    assert (pc.kneecap_pull, pc.scuff_gate) == (False, True)
    # no --kneecap: WalkerConfig's default (the paper's law)
    default = cli.build_parser().parse_args(["gait"])
    assert cc.walker_config(default, "pin") == WalkerConfig(knee="pin")
    assert cc.default_kneecap() == "paper"


def test_python_dash_m_entry_point(tmp_path):
    env = dict(os.environ, JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    env.setdefault("JAX_COMPILATION_CACHE_DIR", str(REPO_ROOT / ".jax_cache"))  # as tests/conftest.py
    run = subprocess.run(
        [sys.executable, "-m", "jaxwalk", "knee", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        env=env,
        timeout=SUBPROCESS_TIMEOUT_S,
    )
    assert run.returncode == 0, run.stderr
    _assert_pngs(tmp_path)
    assert "paper FD" in run.stdout
