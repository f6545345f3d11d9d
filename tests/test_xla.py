"""jaxwalk._xla: the XLA_FLAGS workaround and the thread count are set once, never over a user's choice."""

import os

import pytest

from jaxwalk import _xla

SMALL_LOOPS_ATOL = 1e-11  # [rad, m]: 1 s walks, default against JAXWALK_SMALL_LOOPS=1, measured 7.5e-15 apart
SMALL = f"--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold={_xla.SMALL_LOOP_BYTES}"
SMALL_OFF = SMALL.replace(str(_xla.SMALL_LOOP_BYTES), "0")


def test_flag_is_added_to_existing_flags():
    env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    assert _xla.configure(env)
    assert env["XLA_FLAGS"] == "--xla_force_host_platform_device_count=2 " + " ".join(_xla.FLAGS)
    assert not _xla.configure(env)  # idempotent
    assert env["XLA_FLAGS"].count("xla_cpu_use_fusion_emitters") == 1
    assert env["XLA_FLAGS"].count("xla_cpu_experimental_ynn_fusion_type") == 1
    assert not _xla.small_loops_active(env)  # small loops are opt-in


def test_user_choice_and_opt_out_are_respected():
    env = {"XLA_FLAGS": "--xla_cpu_use_fusion_emitters=true"}  # one chosen: kept, the other added
    assert _xla.configure(env)
    assert env["XLA_FLAGS"] == "--xla_cpu_use_fusion_emitters=true --xla_cpu_experimental_ynn_fusion_type="
    both = "--xla_cpu_use_fusion_emitters=true --xla_cpu_experimental_ynn_fusion_type=ynn_fusion_elementwise"
    env = {"XLA_FLAGS": both}
    assert not _xla.configure(env) and env["XLA_FLAGS"] == both
    env = {"JAXWALK_KEEP_XLA_FLAGS": "1", "JAXWALK_SMALL_LOOPS": "1"}
    assert not _xla.configure(env) and "XLA_FLAGS" not in env and "PJRT_NPROC" not in env
    assert not _xla.small_loops_active(env)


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


def test_small_loops_are_opt_in_and_a_bad_value_is_named():
    assert _xla.small_loops({}) == 0 == _xla.small_loops({"JAXWALK_SMALL_LOOPS": "0"})
    assert _xla.small_loops({"JAXWALK_SMALL_LOOPS": "1"}) == _xla.SMALL_LOOP_BYTES
    assert _xla.small_loops({"JAXWALK_SMALL_LOOPS": "262144"}) == 262144
    with pytest.raises(ValueError, match="JAXWALK_SMALL_LOOPS must be"):
        _xla.small_loops({"JAXWALK_SMALL_LOOPS": "yes"})
    env = {"JAXWALK_SMALL_LOOPS": "1"}
    _xla.configure(env)
    assert env["XLA_FLAGS"] == " ".join([*_xla.FLAGS, *_xla.SMALL_LOOP_FLAGS, SMALL])
    assert _xla.small_loops_active(env)
    mine = f"--xla_backend_optimization_level=3 {SMALL_OFF}"
    env = {"JAXWALK_SMALL_LOOPS": "1", "XLA_FLAGS": mine}  # the user's settings win
    _xla.configure(env)
    assert env["XLA_FLAGS"] == " ".join([mine, *_xla.FLAGS]) and not _xla.small_loops_active(env)


def test_small_loops_take_gauss_jordan_for_one_walker(monkeypatch):
    """With small loops on a single walker's solves are Gauss-Jordan (no LAPACK call, which would keep
    XLA from compiling the step loop as one function), with them off (the default) LAPACK; the same
    answers."""
    import jax
    import numpy as np

    from jaxwalk import _linalg
    from jaxwalk.integrator import newton_inverse, newton_matrix

    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(12, 12)) + 12 * np.eye(12), rng.normal(size=12)
    kq, kv, h = 1e4 * rng.normal(size=(6, 6)), 1e2 * rng.normal(size=(6, 6)), 0.004

    def lapack(f, *x):  # a new function each time: jit's trace cache must not answer
        return jax.jit(lambda *y: f(*y)).lower(*x).as_text().count("lapack")

    monkeypatch.setenv("XLA_FLAGS", SMALL_OFF)  # off (read when tracing)
    assert lapack(_linalg.solve, a, b) > 0 and lapack(newton_inverse, kq, kv, h) > 0
    monkeypatch.setenv("XLA_FLAGS", SMALL)
    assert lapack(_linalg.solve, a, b) == 0 and lapack(newton_inverse, kq, kv, h) == 0
    np.testing.assert_allclose(jax.jit(lambda *y: _linalg.solve(*y))(a, b), np.linalg.solve(a, b), rtol=1e-12)
    want = np.linalg.inv(np.asarray(newton_matrix(kq, kv, h)))
    np.testing.assert_allclose(
        jax.jit(lambda *y: newton_inverse(*y))(kq, kv, h), want, rtol=1e-9, atol=1e-12 * np.abs(want).max()
    )


_SMALL_WALK = """
import sys, json
import jaxwalk, jax, numpy as np
from jaxwalk import WalkerConfig, default_params
from jaxwalk.initial import initial_state
from jaxwalk.simulate import simulate_adaptive
p, cfg = default_params(-1.0), WalkerConfig(knee="pin")
s0 = initial_state(p, "pin")
c = simulate_adaptive.lower(p, s0, cfg, 100, 0.01).compile()
tr = c(p, s0, 0.01)
print(json.dumps(dict(q=np.asarray(tr.q).tolist(), steps=int(tr.n_steps.sum()),
                      small_calls=c.as_text().count('xla_cpu_small_call="true"'))))
"""


@pytest.mark.slow  # two walk programs compiled in child processes (~40 s)
def test_small_loops_walk_equals_the_default_one():
    """A 1 s pin walk with JAXWALK_SMALL_LOOPS=1 (its step loop compiled as one function, LLVM at -O1)
    takes the same steps as the default one (472) and stays within rounding of it (Gauss-Jordan instead
    of LAPACK; over 100 steps the impacts amplify such differences to ~1e-5, benchmarks/small_loops.py)."""
    import json
    import subprocess
    import sys

    import numpy as np

    runs = {}
    for small in ("0", "1"):
        env = dict(os.environ, JAXWALK_SMALL_LOOPS=small)
        env.pop("XLA_FLAGS", None)
        out = subprocess.run(
            [sys.executable, "-c", _SMALL_WALK], env=env, capture_output=True, text=True, check=True
        )
        runs[small] = json.loads(out.stdout.splitlines()[-1])
    assert runs["1"]["small_calls"] > runs["0"]["small_calls"]
    assert runs["1"]["steps"] == runs["0"]["steps"]
    np.testing.assert_allclose(runs["1"]["q"], runs["0"]["q"], rtol=0, atol=SMALL_LOOPS_ATOL)


def test_small_loops_trace_a_vmapped_walk(monkeypatch):
    """With small loops on, a vmapped adaptive walk traces (its new Newton matrix, inside a vmapped
    ``lax.cond``, takes the Gauss-Jordan bodies of ``custom_vmap`` functions, which may hold no array
    constants there) and holds no LAPACK call, single or batched."""
    import jax
    import jax.numpy as jnp

    from jaxwalk import WalkerConfig, default_params
    from jaxwalk.initial import initial_state
    from jaxwalk.simulate import simulate_adaptive

    monkeypatch.setenv("XLA_FLAGS", SMALL)  # read when tracing
    p, cfg = default_params(), WalkerConfig(knee="pin")
    s0 = initial_state(p, "pin")
    slopes = jnp.asarray([-0.02, -0.015])
    batched = jax.jit(jax.vmap(lambda s: simulate_adaptive.__wrapped__(p.replace(slope=s), s0, cfg, 3, 0.01)))
    single = jax.jit(lambda s: simulate_adaptive.__wrapped__(p.replace(slope=s), s0, cfg, 3, 0.01))
    for f, x in ((batched, slopes), (single, slopes[0])):
        assert f.lower(x).as_text().count("lapack") == 0
