"""Where an adaptive step's time goes: the compiled walk's kernels, and (with ``--perf``) a CPU profile.

What is measured, for the default walker at -1 deg (``--knee pin`` or ``fourbar``):

* **Kernels** of the compiled ``simulate_adaptive`` program (XLA's optimized HLO, no run needed): per
  computation the top-level operations XLA:CPU executes one by one (a fusion, a ``dot``, a LAPACK
  ``custom-call``, a ``copy``, a loop; what a fusion computes inside does not count), for the step loop's
  body and the Newton loop's body; how many loops XLA compiled into one function instead
  (``xla_cpu_small_call``: only loops without custom calls, below a size threshold, qualify); and the
  transcendental functions' element count per Newton iteration and per step body (XLA duplicates an
  elementwise producer into each fusion that consumes it, so a sine of one angle can be evaluated many
  times).
* **Profile** (``--perf``, needs Linux ``perf`` on PATH): a child process runs 15 s walks in a loop
  after compilation; ``perf record`` samples it for ``--seconds``; the samples are split by shared object
  (``libjax_common.so``: XLA's runtime, thunk executor included; ``[JIT]``: the compiled kernels;
  ``libm``: sin, cos, pow; ``libc``: malloc and free; the BLAS / LAPACK libraries) with the top symbols.

    python benchmarks/kernels.py                 # kernel counts, pin and four-bar (~40 s)
    python benchmarks/kernels.py --perf          # and a 6 s profile of each (~1.5 min)

Results in benchmarks/README.md ("Kernels and profile").
"""

from __future__ import annotations

import argparse
import collections
import importlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SKIP = {"parameter", "constant", "get-tuple-element", "tuple", "bitcast"}
TRANSCENDENTAL = ("sine", "cosine", "power", "exponential", "log-plus-one", "log", "tanh", "atan2")


def _computations(hlo: str) -> dict[str, list[str]]:
    comps, cur = {}, None
    for line in hlo.splitlines():
        m = re.match(r"^(ENTRY )?%?([\w.\-]+) .*\{$", line)
        if m and not line.startswith(" "):
            cur = m.group(2)
            comps[cur] = []
        elif line.strip() == "}":
            cur = None
        elif cur and "=" in line:
            comps[cur].append(line)
    return comps


def _opcode(line: str) -> str:
    m = re.search(r"\s([a-z][a-z0-9\-]*)\(", line.split("=", 1)[1])
    return m.group(1) if m else "?"


def _elements(line: str) -> int:
    dims = re.search(r"= \w+\[([\d,]*)\]", line)
    n = 1
    for d in dims.group(1).split(",") if dims else []:
        if d:
            n *= int(d)
    return n


def kernel_report(hlo: str) -> dict:
    """Kernels of the step loop and the Newton loop, small calls, custom calls, transcendentals."""
    comps = _computations(hlo)
    inner = set()  # computations XLA does not execute op by op: fusion bodies and reducers
    for lines in comps.values():
        for line in lines:
            inner.update(re.findall(r"(?:calls|to_apply)=%?([\w.\-]+)", line))
    loops = {}
    for name, lines in comps.items():
        if name in inner:
            continue
        ops = collections.Counter(_opcode(line) for line in lines if _opcode(line) not in SKIP)
        loops[name] = ops

    def transcendental(name, acc):
        for line in comps.get(name, []):
            op = _opcode(line)
            if op in TRANSCENDENTAL:
                acc[op] += _elements(line)
            if op == "fusion":
                for sub in re.findall(r"calls=%?([\w.\-]+)", line):
                    transcendental(sub, acc)
        return acc

    # the step loop's body is the largest while-loop body, the Newton loop's the next one; the new
    # Newton matrix of a step that does not reuse the last one is the largest conditional branch
    ranked = sorted(loops, key=lambda k: -sum(loops[k].values()))
    while_bodies = set(re.findall(r"\bbody=%?([\w.\-]+)", hlo))
    branches = set()
    for group in re.findall(r"branch_computations=\{([^}]*)\}", hlo):
        branches.update(x.strip().lstrip("%") for x in group.split(","))
    branches.update(re.findall(r"(?:true|false)_computation=%?([\w.\-]+)", hlo))
    bodies = [k for k in ranked if k in while_bodies]
    step = bodies[0] if bodies else None
    newton = next((k for k in bodies[1:] if sum(loops[k].values()) > 10), None)
    matrix = next((k for k in ranked if k in branches and loops[k]["custom-call"]), None)
    out = dict(
        custom_calls=collections.Counter(re.findall(r'custom_call_target="([^"]+)"', hlo)),
        small_calls=hlo.count('xla_cpu_small_call="true"'),
        dots=sum(ops["dot"] for ops in loops.values()),
    )
    for label, name in (("step body", step), ("Newton body", newton), ("new Newton matrix", matrix)):
        if name is None:
            continue
        out[label] = dict(
            kernels=sum(loops[name].values()),
            by_kind=dict(loops[name].most_common(6)),
            transcendental_elements=dict(transcendental(name, collections.Counter())),
        )
    return out


def _walker(knee: str):
    sys.path.insert(0, str(REPO))
    importlib.import_module("jaxwalk")  # first: it sets XLA_FLAGS before JAX's backend starts
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxwalk.initial import initial_state
    from jaxwalk.params import WalkerConfig
    from jaxwalk.presets import default_params
    from jaxwalk.simulate import prepare, simulate_adaptive

    p, cfg = default_params(-1.0), WalkerConfig(knee=knee)
    p = prepare(p, cfg)
    return jax, simulate_adaptive, p, cfg, initial_state(p, knee)


def kernels(knee: str) -> dict:
    jax, sim, p, cfg, st = _walker(knee)
    f = jax.jit(lambda p, st: sim(p, st, cfg, 1500, 0.01))
    t0 = time.perf_counter()
    hlo = f.lower(p, st).compile().as_text()
    return dict(knee=knee, compile_s=time.perf_counter() - t0, **kernel_report(hlo))


def _loop_walks(knee: str, ready: str) -> None:
    """Child: compile, signal ``ready``, then walk 15 s walks until killed."""
    jax, sim, p, cfg, st = _walker(knee)
    f = jax.jit(lambda p, st: sim(p, st, cfg, 1500, 0.01))
    jax.block_until_ready(f(p, st))
    Path(ready).write_text("1")
    while True:
        jax.block_until_ready(f(p, st))


def profile(knee: str, seconds: float) -> dict:
    perf = shutil.which("perf")
    if perf is None:
        return dict(knee=knee, error="perf is not on PATH")
    with tempfile.TemporaryDirectory() as tmp:
        ready, data = os.path.join(tmp, "ready"), os.path.join(tmp, "perf.data")
        child = subprocess.Popen([sys.executable, __file__, "--child", knee, ready])
        try:
            while not os.path.exists(ready):
                if child.poll() is not None:
                    return dict(knee=knee, error=f"the walk process exited with {child.returncode}")
                time.sleep(0.2)
            rec = subprocess.run(
                [perf, "record", "-F", "2000", "-p", str(child.pid), "-o", data, "--", "sleep", str(seconds)],
                capture_output=True,
                text=True,
            )
        finally:
            child.kill()
            child.wait()
        if rec.returncode != 0:
            return dict(knee=knee, error=f"perf record failed: {rec.stderr.strip()[-300:]}")
        rows = {}
        for sort in ("dso", "dso,sym"):
            rep = subprocess.run(
                [perf, "report", "-i", data, "--no-children", "--sort", sort, "--stdio"],
                capture_output=True,
                text=True,
            )
            lines = rep.stdout.splitlines()
            rows[sort] = [line for line in lines if line.strip() and not line.startswith("#")]
    return dict(knee=knee, by_object=rows["dso"][:8], top_symbols=rows["dso,sym"][:14])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--knee", choices=["pin", "fourbar", "both"], default="both")
    ap.add_argument("--perf", action="store_true", help="also profile a loop of walks with Linux perf")
    ap.add_argument("--seconds", type=float, default=6.0, help="perf sampling time per knee [s]")
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        _loop_walks(*args.child)
        return 0
    knees = ["pin", "fourbar"] if args.knee == "both" else [args.knee]
    for knee in knees:
        r = kernels(knee)
        print(f"== {knee}: compiled walk (15 s, 10 ms samples) in {r['compile_s']:.1f} s")
        calls = dict(r["custom_calls"])
        print(f"   custom calls {calls}, dots {r['dots']}, loops compiled as one function {r['small_calls']}")
        for label in ("step body", "Newton body", "new Newton matrix"):
            if label in r:
                b = r[label]
                print(f"   {label}: {b['kernels']} kernels {b['by_kind']}")
                print(f"      transcendental elements {b['transcendental_elements']}")
    if args.perf:
        for knee in knees:
            r = profile(knee, args.seconds)
            print(f"== {knee}: perf, {args.seconds:.0f} s of walks")
            if "error" in r:
                print("   " + r["error"])
                continue
            for line in r["by_object"] + ["   top symbols:"] + r["top_symbols"]:
                print("   " + line.strip()[:140])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
