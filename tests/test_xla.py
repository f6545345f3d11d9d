"""jaxwalk._xla: the XLA_FLAGS workaround and the thread count are set once, never over a user's choice."""

import os

from jaxwalk import _xla


def test_flag_is_added_to_existing_flags():
    env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    assert _xla.configure(env)
    assert env["XLA_FLAGS"] == "--xla_force_host_platform_device_count=2 " + " ".join(_xla.FLAGS)
    assert not _xla.configure(env)  # idempotent
    assert env["XLA_FLAGS"].count("xla_cpu_use_fusion_emitters") == 1
    assert env["XLA_FLAGS"].count("xla_cpu_experimental_ynn_fusion_type") == 1


def test_user_choice_and_opt_out_are_respected():
    env = {"XLA_FLAGS": "--xla_cpu_use_fusion_emitters=true"}  # one chosen: kept, the other added
    assert _xla.configure(env)
    assert env["XLA_FLAGS"] == "--xla_cpu_use_fusion_emitters=true --xla_cpu_experimental_ynn_fusion_type="
    both = "--xla_cpu_use_fusion_emitters=true --xla_cpu_experimental_ynn_fusion_type=ynn_fusion_elementwise"
    env = {"XLA_FLAGS": both}
    assert not _xla.configure(env) and env["XLA_FLAGS"] == both
    env = {"JAXWALK_KEEP_XLA_FLAGS": "1"}
    assert not _xla.configure(env) and "XLA_FLAGS" not in env and "PJRT_NPROC" not in env


def test_one_thread_per_device_unless_the_user_chose():
    env = {}
    _xla.configure(env)
    assert env["PJRT_NPROC"] == _xla.THREADS == "1"
    env = {"PJRT_NPROC": "4", "XLA_FLAGS": "--xla_cpu_use_fusion_emitters=true"}
    _xla.configure(env)
    assert env["PJRT_NPROC"] == "4"


def test_this_process_runs_with_the_flag():
    """conftest imports jaxwalk before JAX starts its backend, so the tests run with the workaround."""
    flags = os.environ.get("XLA_FLAGS", "")
    assert all(f in flags for f in _xla.FLAGS) or os.environ.get("JAXWALK_KEEP_XLA_FLAGS")
    assert os.environ.get("PJRT_NPROC") or os.environ.get("JAXWALK_KEEP_XLA_FLAGS")
