"""jaxwalk._xla: the XLA_FLAGS workaround is added once, never over a user's choice."""

import os

from jaxwalk import _xla


def test_flag_is_added_to_existing_flags():
    env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    assert _xla.configure(env)
    assert env["XLA_FLAGS"] == f"--xla_force_host_platform_device_count=2 {_xla.FLAG}"
    assert not _xla.configure(env)  # idempotent
    assert env["XLA_FLAGS"].count("xla_cpu_use_fusion_emitters") == 1


def test_user_choice_and_opt_out_are_respected():
    env = {"XLA_FLAGS": "--xla_cpu_use_fusion_emitters=true"}
    assert not _xla.configure(env) and env["XLA_FLAGS"] == "--xla_cpu_use_fusion_emitters=true"
    env = {"JAXWALK_KEEP_XLA_FLAGS": "1"}
    assert not _xla.configure(env) and "XLA_FLAGS" not in env


def test_this_process_runs_with_the_flag():
    """conftest imports jaxwalk before JAX starts its backend, so the tests run with the workaround."""
    assert _xla.FLAG in os.environ.get("XLA_FLAGS", "") or os.environ.get("JAXWALK_KEEP_XLA_FLAGS")
