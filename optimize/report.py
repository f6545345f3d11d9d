"""Verification and report: the optimum against the paper's Table I knee, checked by plain simulation.

For each design (:func:`verify`): the periodic gait (:func:`optimize.objectives.evaluate`), a plain
100-step adaptive walk from it (:func:`jaxwalk.continuation.walk_slopes`, the paper's protocol,
steps counted by :func:`jaxwalk.events.count_steps`), its gait descriptors over two steps
(:func:`jaxwalk.gait.step_descriptors`: GRF peaks, speed, clearance, COT) and, on request, the slope
continuation of its periodic gait (:func:`jaxwalk.continuation.follow_gait`) with the slope where
it loses stability. :func:`comparison_table` puts the two side by side (markdown);
:func:`plot_convergence` draws the optimisation history.
"""

from __future__ import annotations

import json
import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxwalk import continuation
from jaxwalk import step_map as sm
from jaxwalk.gait import step_descriptors
from jaxwalk.io import atomic
from jaxwalk.params import WalkerConfig, WalkerParams
from jaxwalk.simulate import make_state, simulate_adaptive
from optimize.objectives import DesignFailure, ObjectiveSpec, evaluate, failure_message
from optimize.params import Parametrization

#: samples of the descriptor walk: the shape section_guess compiles (t = 3 s, 2 ms), so no new compile
DESCRIPTOR_SAMPLES = 1500
DESCRIPTOR_STEPS = 2


def descriptors(x, period: float, p: WalkerParams, config: WalkerConfig) -> dict:
    """Mean gait descriptors over two steps walked (adaptive) from the periodic gait's section state."""
    q, qd = sm.full_state(jnp.asarray(x), p, config.knee)
    t_final = period * (DESCRIPTOR_STEPS + 0.05)
    traj = simulate_adaptive(p, make_state(q, qd), config, DESCRIPTOR_SAMPLES, t_final / DESCRIPTOR_SAMPLES)
    d = step_descriptors(jax.tree.map(np.asarray, traj), float(p.weight()))
    return {
        k: float(np.mean(v)) if len(v) else float("nan")
        for k, v in d.items()
        if k not in ("strikes", "stance_foot")
    }


def walk(x, p: WalkerParams, config: WalkerConfig, n_steps: int = 100) -> dict:
    """The plain n-step walk from the section state x (adaptive steps): steps, stable, status."""
    slope_deg = math.degrees(float(p.slope))
    q0, qd0 = continuation.section_states_to_q(np.asarray(x)[None], p, config, [slope_deg])
    return continuation.walk_slopes(p, config, [slope_deg], q0, qd0, n_steps)[0]


def protocol_walks(
    p: WalkerParams, config: WalkerConfig, gaits: list[dict], n_steps: int = 100
) -> list[dict]:
    """The paper's protocol on the continuation's slopes: walk ``n_steps`` on each slope from the
    periodic gait of the slope before it (the first slope from its own gait).

    The start state of slope k is the fixed point of the last converged gait before it in ``gaits``
    (:func:`jaxwalk.continuation.follow_gait`'s records), so a walk can succeed on a slope where the
    periodic gait was not found (or fail where it was: the gait exists, the previous one lies outside
    its basin). All slopes walk in one batched call (:func:`jaxwalk.continuation.walk_slopes`).

    Returns:
        one dict per slope: ``slope_deg``, ``steps``, ``stable``, ``status`` and ``start_deg`` (the
        slope whose gait it started from; None and not walked if no gait before it converged).
    """
    starts, last = [], None
    for k, g in enumerate(gaits):
        starts.append(last if k else (g if g["converged"] else None))
        if g["converged"]:
            last = g
    idx = [k for k, st in enumerate(starts) if st is not None]
    out = [
        dict(slope_deg=g["slope_deg"], steps=0, stable=False, status="no gait to start from", start_deg=None)
        for g in gaits
    ]
    if idx:
        slopes = [gaits[k]["slope_deg"] for k in idx]
        xs = np.stack([starts[k]["x"] for k in idx])
        # the start section state put on the walked slope, as jaxwalk.reproduce's slope protocol does
        q0, qd0 = continuation.section_states_to_q(xs, p, config, slopes)
        for k, w in zip(idx, continuation.walk_slopes(p, config, slopes, q0, qd0, n_steps), strict=True):
            out[k] = dict(w, start_deg=starts[k]["slope_deg"])
    return out


def verify(
    z,
    base: WalkerParams,
    par: Parametrization,
    config: WalkerConfig,
    x0,
    *,
    spec: ObjectiveSpec | None = None,
    n_steps: int = 100,
    slopes_deg=None,
    stream=None,
) -> dict:
    """Everything the report shows about design ``z`` (host side).

    The periodic gait and the objectives come from the same compiled
    :func:`optimize.objectives.evaluate` as the optimisation (no further compilation).

    Args:
        z: design (4,); base: the walker; par: parametrization; config: static configuration;
        x0: section-state guess of the design's periodic gait.
        spec: objective settings; n_steps: length of the plain walk.
        slopes_deg: slopes of the continuation (None: skip it).
    Returns:
        dict: links, theta_bt_deg, the gait (residual, rho, stability, period, speed, COT), the
        impact objective, the walk's steps / status, the descriptors and the continuation.
    Raises:
        DesignFailure: no periodic gait.
    """
    spec = ObjectiveSpec.make() if spec is None else spec
    p = par.params(jnp.asarray(z, jnp.float64), base)
    ev = evaluate(z, x0, base, spec, par, config, grad=False)
    msg = failure_message(ev)
    if msg is not None:
        raise DesignFailure(f"verification of design z = {np.asarray(z).tolist()}: {msg}")
    gait = ev.gait
    out = dict(
        b1=float(p.b1),
        b2=float(p.b2),
        b3=float(p.b3),
        b4=float(p.b4),
        theta_bt_deg=math.degrees(float(p.theta_bt)),
        slope_deg=math.degrees(float(p.slope)),
        residual=float(gait.residual),
        rho=float(gait.spectral_radius),
        stability=gait.stability(),
        period=float(gait.period),
        speed=float(gait.speed),
        cot=float(gait.cot),
        impact=float(ev.impact),
        impact_max=float(ev.impact_max),
        rigid=float(ev.rigid),
        objective=float(ev.objective),
        clearance_soft=float(ev.clearance),
        x=np.asarray(gait.x).tolist(),
    )
    out["descriptors"] = descriptors(gait.x, float(gait.period), p, config)
    if slopes_deg is not None:
        gaits = continuation.follow_gait(p, config, list(slopes_deg), gait.x, stream=stream)
        out["continuation"] = [
            {k: g[k] for k in ("slope_deg", "converged", "spectral_radius", "stability", "cot", "x")}
            for g in gaits
        ]
        out["loss_of_stability"] = continuation.loss_of_stability(gaits)
        out["protocol"] = protocol_walks(p, config, gaits, n_steps)
        walked = continuation.last_stable(out["protocol"])
        out["last_walked"] = (
            dict(slope_deg=walked["slope_deg"], cot=abs(math.sin(math.radians(walked["slope_deg"]))))
            if walked
            else dict(slope_deg=None, cot=None)
        )
    # the plain walk: the protocol's first walk when that one already started from this gait
    first = out.get("protocol", [{}])[0]
    own = first.get("start_deg") is not None and first["start_deg"] == first["slope_deg"]
    if own and math.isclose(first["slope_deg"], out["slope_deg"], abs_tol=1e-9):
        out["walk"] = {k: first[k] for k in ("slope_deg", "steps", "stable", "status")}
    else:
        out["walk"] = walk(gait.x, p, config, n_steps)
    return out


def jsonable(v):
    """``json.dumps``'s ``default``: arrays (NumPy or JAX) as lists, NumPy scalars as numbers, complex
    numbers as ``[re, im]``."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, complex | np.complexfloating):
        return [float(np.real(v)), float(np.imag(v))]
    if isinstance(v, np.generic):
        return v.item()
    if hasattr(v, "__array__"):
        return np.asarray(v).tolist()
    raise TypeError(f"not JSON serialisable: {type(v).__name__}")


def write_json(path, obj) -> None:
    """``obj`` as indented JSON at ``path``, written atomically (:func:`jaxwalk.io.atomic`): a result
    file rewritten as a run goes never holds half a write."""
    with atomic(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=1, default=jsonable))


def _fmt(v, fmt):
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def comparison_table(table_i: dict, optimum: dict) -> str:
    """Markdown table: Table I knee against the optimum (rows of :func:`verify`)."""

    def row(name, key, fmt, scale=None, sub=None):
        vals = []
        for r in (table_i, optimum):
            v = (r.get(sub) or {}).get(key) if sub else r.get(key)
            vals.append(_fmt(v if v is None or scale is None else v * scale, fmt))
        return f"| {name} | {vals[0]} | {vals[1]} |"

    lines = ["| quantity | Table I | optimum |", "| --- | --- | --- |"]
    lines += [row(f"{k} [mm]", k, ".3f", 1e3) for k in ("b1", "b2", "b3", "b4")]
    lines += [
        row("theta_bt [deg]", "theta_bt_deg", ".2f"),
        row("impact objective: smooth peak F_n [W]", "impact", ".4f"),
        row("sampled peak F_n, 50 ms after touchdown [W]", "impact_max", ".4f"),
        row("rigid-comparable force, 2 ms after the strike [W]", "rigid", ".4f"),
        row("GRF raw peak (all stages) [N]", "grf_raw", ".1f", sub="descriptors"),
        row("GRF loading peak [N]", "grf_loading", ".1f", sub="descriptors"),
        row("spectral radius at the design slope", "rho", ".4f"),
        row("COT at the design slope", "cot", ".5f"),
        row("speed [m/s]", "speed", ".4f"),
        row("period [s]", "period", ".4f"),
        row(
            "foot clearance, sampled minimum (two walked steps) [mm]",
            "clearance",
            ".4f",
            1e3,
            sub="descriptors",
        ),
        row("foot clearance, smooth minimum (objective) [mm]", "clearance_soft", ".4f", 1e3),
        row("steps walked (plain adaptive walk)", "steps", "d", sub="walk"),
    ]
    if "loss_of_stability" in table_i or "loss_of_stability" in optimum:
        lines.append(row("loss of stability at slope [deg]", "slope_deg", ".3f", sub="loss_of_stability"))
        lines.append(
            row("last stable slope followed [deg]", "last_stable_deg", ".3f", sub="loss_of_stability")
        )
        lines.append(row("COT at loss of stability", "cot", ".5f", sub="loss_of_stability"))
    if "last_walked" in table_i or "last_walked" in optimum:
        lines.append(
            row("shallowest slope walked, paper's protocol [deg]", "slope_deg", ".3f", sub="last_walked")
        )
        lines.append(row("COT there (sin|slope|)", "cot", ".5f", sub="last_walked"))
    return "\n".join(lines)


def plot_convergence(history: list[dict], path) -> None:
    """Objective, impact, spectral radius, gradient norm and b1..b4 against iteration (small PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [h for h in history if h["ok"]]
    it = [h["iter"] for h in ok]
    fig, ax = plt.subplots(1, 3, figsize=(10, 3), dpi=90)
    ax[0].plot(it, [h["objective"] for h in ok], "o-", label="objective")
    ax[0].plot(it, [h["impact"] for h in ok], "s--", label="impact [W]")
    if any(math.isfinite(h.get("rigid", math.nan)) for h in ok):
        ax[0].plot(it, [h.get("rigid", math.nan) for h in ok], "v--", label="rigid-comparable [W]")
    ax[0].plot(it, [h["rho"] for h in ok], "^--", label="spectral radius")
    ax[0].set_xlabel("iteration")
    ax[0].legend(fontsize=7)
    ax[1].semilogy(it, [h["grad_norm"] for h in ok], "o-")
    ax[1].set_xlabel("iteration")
    ax[1].set_ylabel("|gradient|")
    for k in ("b1", "b2", "b3", "b4"):
        ax[2].plot(it, [h[k] * 1e3 for h in ok], "o-", label=k)
    ax[2].set_xlabel("iteration")
    ax[2].set_ylabel("link length [mm]")
    ax[2].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
