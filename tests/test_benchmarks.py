"""benchmarks/integrator.py: the scoring and table logic (fast), and the --quick run end to end (slow)."""

import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
SCRIPT = REPO_ROOT / "benchmarks" / "integrator.py"
# --quick compiles four programs (reference, jaxwalk, diffrax, scipy's rhs + Jacobian): ~90 s on the
# 2-core CI machine without a compilation cache; the limit leaves room for a slower machine
QUICK_TIMEOUT_S = 400


def _load():
    spec = importlib.util.spec_from_file_location("bench_integrator", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def test_scoring_picks_the_cheapest_jaxwalk_run_within_the_target_and_formats_the_table():
    b = _load()
    ref = b.Row("reference jaxwalk", "dt=1.25e-05", grf_peak=100.0, hip_end=np.zeros(2))
    rows = [
        b.Row("jaxwalk Radau IIA", "dt=0.0004", wall=0.1, steps=4000, grf_peak=101.0, hip_end=np.zeros(2)),
        b.Row("jaxwalk Radau IIA", "dt=0.0001", wall=0.4, steps=16000, grf_peak=100.05, hip_end=np.ones(2)),
        b.Row("jaxwalk Radau IIA", "dt=5e-05", wall=0.8, steps=32000, grf_peak=100.01, hip_end=np.zeros(2)),
        b.Row("scipy Radau", "rtol=atol=1e-06", wall=2.0, steps=700, grf_peak=100.0, hip_end=np.zeros(2)),
        b.Row("scipy BDF", "rtol=atol=1e-08", notes=["timeout (> 120 s)"]),
    ]
    b.score(rows, ref)
    assert rows[0].grf_err == pytest.approx(1e-2)  # misses the 1e-3 target
    assert rows[1].hip_err == pytest.approx(math.sqrt(2.0))
    assert math.isnan(rows[4].grf_err)  # a timed-out run is not scored
    base, why = b.pick_baseline(rows)
    assert base is rows[1] and "cheapest" in why
    for r in rows:
        r.cost_ratio = r.wall / base.wall
    table = b.format_table(rows, t_final=1.6)
    assert "GRF err" in table and "timeout" in table
    assert table.count("\n") == len(rows) + 2  # header, units, rule, one line per row
    lines = b.targets(rows, base, t_final=1.6)
    assert "5.00x" in lines[0] and "missed" in lines[0]  # 2.0 s / 0.4 s
    assert f"{0.4 / 1.6 * 75:.1f} s" in lines[1]


@pytest.mark.slow
def test_quick_mode_prints_the_table():
    pytest.importorskip("diffrax")
    pytest.importorskip("scipy")
    res = subprocess.run(
        [sys.executable, str(SCRIPT), "--quick"],
        capture_output=True,
        text=True,
        timeout=QUICK_TIMEOUT_S,
        cwd=REPO_ROOT,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    out = res.stdout
    assert "devices:" in out and "jax " in out
    for method in ("jaxwalk Radau IIA", "diffrax Kvaerno5+PID", "scipy Radau"):
        line = next(ln for ln in out.splitlines() if ln.startswith(method))
        fields = line.split()
        assert all(f != "-" for f in fields[:12]), line  # every figure present
    assert "100-step walk" in out and "speed-up vs scipy Radau" in out


def test_kernel_report_counts_the_loops_kernels_lapack_calls_and_sines():
    """benchmarks/kernels.py's HLO reading on a small compiled program: a loop whose body solves a
    system (LAPACK) and runs an inner loop with a sine of 6 elements and a solve of its own (a loop
    without custom calls would be compiled into one function, its body not executed op by op)."""
    import jax
    import jax.numpy as jnp

    spec = importlib.util.spec_from_file_location("bench_kernels", REPO_ROOT / "benchmarks" / "kernels.py")
    k = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(k)

    def inner(x):
        def body(c):
            i, y = c
            return i + 1, jnp.sin(y) * 0.5 + jnp.linalg.solve(jnp.eye(6) * (2.0 + y[1] ** 2), y)

        return jax.lax.while_loop(lambda c: c[0] < (x[0] > -1e9) * 3, body, (0, x))[1]

    def outer(m, x):
        def body(c):
            i, y = c
            y = jnp.linalg.solve(m + jnp.eye(6) * (1.0 + y[0] ** 2), inner(y))
            return i + 1, y

        return jax.lax.while_loop(lambda c: c[0] < (x[0] > -1e9) * 5, body, (0, x))[1]

    m, x = jnp.eye(6) * 3.0, jnp.linspace(0.1, 0.6, 6)
    r = k.kernel_report(jax.jit(outer).lower(m, x).compile().as_text())
    assert "lapack_dgetrf_ffi" in r["custom_calls"]
    assert r["step body"]["kernels"] > 0
    sines = [r[b]["transcendental_elements"].get("sine", 0) for b in ("step body", "Newton body") if b in r]
    assert max(sines) >= 6
