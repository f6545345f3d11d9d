"""Basin of attraction: which perturbations of a gait state still walk (issue 5, item 5).

A grid of offsets is added to chosen entries of a state right after heel strike (default: the near-gait
guess ``initial.RIGID_GAIT_GUESS``; pass the periodic gait's state from ``jaxwalk.continuation`` when
you have it), every perturbed state is walked with :class:`jaxwalk.sweep.Walk` for ``steps`` steps
(``jax.vmap``-ped in chunks, like any sweep), and the result says, per perturbation, how many steps it
walked and whether it reached ``steps`` without falling (``stable``).

State entries are named as sweep axes: ``"q[i]"`` / ``"qd[i]"`` with
``q = [x_h, y_h, theta_1f, theta_1k, theta_2f, theta_2k]`` (leg 1 in stance). x_h and y_h are placed
from the feet (the stance foot at its static penetration), so only ``q[2..5]`` and ``qd[0..5]`` can be
perturbed.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from jaxwalk import sweep
from jaxwalk.initial import RIGID_GAIT_GUESS
from jaxwalk.params import WalkerConfig, WalkerParams

STATE_LABELS = ("x_h", "y_h", "theta_1f", "theta_1k", "theta_2f", "theta_2k")
STATE_UNITS = ("m", "m", "rad", "rad", "rad", "rad")


def state_label(name: str) -> str:
    """Axis label of a state entry name (``"qd[2]"`` -> ``"d theta_1f/dt [rad/s]"``)."""
    t = sweep.axis_target(name)
    if t.kind not in ("q", "qd") or t.index is None:
        raise ValueError(f"{name!r} is not a state entry q[i] / qd[i]")
    base, unit = STATE_LABELS[t.index], STATE_UNITS[t.index]
    return f"{base} [{unit}]" if t.kind == "q" else f"d {base}/dt [{unit}/s]"


def basin_spec(
    params: WalkerParams,
    config: WalkerConfig,
    offsets: dict[str, Sequence[float]],
    q0=None,
    qd0=None,
) -> sweep.SweepSpec:
    """A grid sweep over ``offsets`` (state entry name -> 1-D offsets) added to the state (q0, qd0).

    Args:
        params, config: the walker (unbatched) and its static configuration.
        offsets: e.g. ``{"qd[2]": np.linspace(-0.3, 0.3, 7), "q[4]": ...}`` [rad, rad/s, m/s].
        q0, qd0: the state to perturb (6,) each; default the knee's near-gait guess.
    """
    gq, gqd = RIGID_GAIT_GUESS[config.knee]
    base = {
        "q": np.array(gq if q0 is None else q0, float),
        "qd": np.array(gqd if qd0 is None else qd0, float),
    }
    axes = {}
    for name, off in offsets.items():
        t = sweep.axis_target(name)
        if t.kind not in ("q", "qd") or t.index is None:
            raise ValueError(f"basin offsets are state entries q[i] / qd[i], got {name!r}")
        axes[name] = base[t.kind][t.index] + np.asarray(off, float)
    return sweep.SweepSpec.grid(params, config, axes, q0=base["q"], qd0=base["qd"])


def basin_of_attraction(
    params: WalkerParams,
    config: WalkerConfig,
    offsets: dict[str, Sequence[float]],
    steps: int = 20,
    q0=None,
    qd0=None,
    walk: sweep.Walk | None = None,
    out=None,
    **run_kw,
) -> sweep.SweepResult:
    """Walk every perturbed state; ``result.grid("stable")`` says which walked ``steps`` steps.

    Args:
        params, config, offsets, q0, qd0: see :func:`basin_spec`.
        steps: steps a perturbation must walk to count as inside the basin (the paper's criterion for
            stability is 100).
        walk: the evaluation (default ``Walk(steps=steps)``).
        out, **run_kw: passed to :func:`jaxwalk.sweep.run_sweep` (results folder, chunk_size, ...).
    """
    walk = sweep.Walk(steps=steps) if walk is None else walk
    return sweep.run_sweep(basin_spec(params, config, offsets, q0, qd0), walk, out, **run_kw)


def offsets_of(result: sweep.SweepResult) -> dict[str, np.ndarray]:
    """The offsets of a basin result's axes (axis values minus the perturbed state)."""
    spec = result.spec
    out = {}
    for name, values in spec.axes.items():
        t = sweep.axis_target(name)
        ref = (spec.q0 if t.kind == "q" else spec.qd0)[t.index]
        out[name] = values - ref
    return out


def plot_basin(result: sweep.SweepResult, path=None):
    """Steps walked over one or two perturbed entries; the stable perturbations outlined, the state starred.

    Returns the figure (a small PNG at ``path`` when given).
    """
    from jaxwalk import plots

    offs = offsets_of(result)
    names = [n for n, v in offs.items() if len(v) > 1] or list(offs)[:1]
    if len(names) > 2:
        raise ValueError("plot_basin draws one or two perturbed entries")
    steps = result.grid("steps_walked").astype(float).reshape([len(offs[n]) for n in offs])
    stable = result.grid("stable").reshape(steps.shape)
    target = result.meta["evaluation"].get("steps")
    fig = plots.new_figure((5.5, 4.2))
    ax = fig.subplots()
    if len(names) == 1:
        x = offs[names[0]]
        ax.plot(x, steps.ravel(), "o-", color="tab:blue")
        ax.plot(x[stable.ravel()], steps.ravel()[stable.ravel()], "o", color="tab:green", label="stable")
        ax.set_xlabel(f"offset of {state_label(names[0])}")
        ax.set_ylabel("steps walked")
        ax.legend(fontsize=8)
    else:
        from jaxwalk.design_map import heatmap

        y, x = offs[names[0]], offs[names[1]]
        grid = steps.reshape(len(y), len(x))
        ok = stable.reshape(len(y), len(x))
        heatmap(ax, x, y, grid, np.where(ok, sweep.OK, sweep.FELL), "steps walked", mark=(0.0, 0.0))
        ax.set_xlabel(f"offset of {state_label(names[1])}")
        ax.set_ylabel(f"offset of {state_label(names[0])}")
    title = "basin of attraction" + (f" (x: fewer than {target} steps)" if target and len(names) == 2 else "")
    ax.set_title(title, fontsize=9)
    if path is not None:
        plots.save(fig, path, dpi=100)
    return fig
