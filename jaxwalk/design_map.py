"""Knee design maps: walk descriptors over a 2-D slice of four-bar geometries (issue 5, item 4).

The slice: the ratios ``r34 = b3 / b4`` (rows) and ``r12 = b1 / b2`` (columns) at a fixed total size
``b1 + b2 + b3 + b4`` and a fixed share ``(b1 + b2) / total`` of the two links b1, b2 (both default to
the paper's Table I knee at L = 0.6), so that::

    b1 = s12 r12 / (1 + r12),  b2 = s12 / (1 + r12),  b3 = s34 r34 / (1 + r34),  b4 = s34 / (1 + r34)

with ``s12 = share * total`` and ``s34 = total - s12``. Table I sits at r34 = 0.428, r12 = 0.947. Every
other parameter is the base walker's; theta_bt, l_1t and l_3f follow the links as in
:class:`jaxwalk.sweep.SweepSpec` (tibia parallel to the femur at phi = 0, attachments at the links'
middles), so the leg at full extension is the same JK-equivalent leg for every cell.

Geometries that cannot assemble over the knee's working range are masked with their reason
(:func:`reason_category`) and never simulated. The map's descriptors come from a :class:`jaxwalk.sweep.Walk`
per cell: peak GRF after the impact (``grf_loading``), steps walked, speed and foot clearance.
The last stable slope and the largest Floquet multiplier need a slope continuation / periodic gait per
cell (``jaxwalk.continuation``) and plug in as another sweep evaluation.
"""

from __future__ import annotations

import numpy as np

from jaxwalk import presets, sweep
from jaxwalk.params import WalkerConfig, WalkerParams

MAP_METRICS = (
    ("grf_loading", "peak GRF after impact [N]"),
    ("steps_walked", "steps walked"),
    ("speed", "speed [m/s]"),
    ("clearance", "foot clearance [m]"),
)
#: short names of validate's four-bar messages (substring -> label), for legends
REASONS = (
    ("b3 = b4", "b3 = b4 (P2P4 vanishes)"),
    ("P2P4 > b1 + b2", "P2P4 > b1 + b2"),
    ("P2P4 < |b1 - b2|", "P2P4 < |b1 - b2|"),
    ("too close to its assembly limits", "near its assembly limits (knee-map series diverges)"),
)
INVALID_GREYS = ("0.55", "0.7", "0.85", "0.45", "0.3")  # one grey per reason (the last: any other)


def table_i_ratios() -> tuple[float, float]:
    """(b3 / b4, b1 / b2) of the paper's Table I knee."""
    t = presets.TABLE_I
    return t["b3"] / t["b4"], t["b1"] / t["b2"]


def table_i_size(scale: float = presets.TABLE_I_SCALE) -> tuple[float, float]:
    """(total b1 + b2 + b3 + b4 [m], share (b1 + b2) / total [-]) of the Table I knee."""
    t = presets.TABLE_I
    total = scale * sum(t.values())
    return total, scale * (t["b1"] + t["b2"]) / total


def fourbar_links(r34, r12, total: float | None = None, share: float | None = None) -> dict[str, np.ndarray]:
    """Link lengths b1..b4 [m] for ratios b3/b4 = ``r34`` and b1/b2 = ``r12`` (broadcast together).

    Args:
        r34, r12: ratios [-] (positive).
        total: b1 + b2 + b3 + b4 [m] (default Table I's).
        share: (b1 + b2) / total [-] (default Table I's).
    """
    t0, s0 = table_i_size()
    total = t0 if total is None else total
    share = s0 if share is None else share
    r34, r12 = np.broadcast_arrays(np.asarray(r34, float), np.asarray(r12, float))
    if np.any(r34 <= 0) or np.any(r12 <= 0) or not (total > 0 and 0 < share < 1):
        raise ValueError("ratios and the total size must be positive and the share in (0, 1)")
    s12 = share * total
    s34 = total - s12
    return dict(b1=s12 * r12 / (1 + r12), b2=s12 / (1 + r12), b3=s34 * r34 / (1 + r34), b4=s34 / (1 + r34))


def design_map_spec(
    r34, r12, base: WalkerParams | None = None, total: float | None = None, share: float | None = None
) -> sweep.SweepSpec:
    """A four-bar :class:`~jaxwalk.sweep.SweepSpec` over the grid ``r34`` (rows) x ``r12`` (columns)."""
    base = presets.default_params() if base is None else base
    r34, r12 = np.asarray(r34, float), np.asarray(r12, float)
    g34, g12 = np.meshgrid(r34, r12, indexing="ij")
    links = fourbar_links(g34.ravel(), g12.ravel(), total, share)
    return sweep.SweepSpec.list(base, WalkerConfig(knee="fourbar"), links, shape=(len(r34), len(r12)))


def knee_design_map(
    r34,
    r12,
    walk: sweep.Walk | None = None,
    base: WalkerParams | None = None,
    total: float | None = None,
    share: float | None = None,
    out=None,
    **run_kw,
) -> sweep.SweepResult:
    """Walk every geometry of the grid ``r34`` x ``r12`` (see the module docstring).

    Args:
        r34, r12: 1-D ratio values [-].
        walk: the evaluation (default ``Walk(steps=10)``).
        base: fixed parameters (default ``presets.default_params()``, slope -1 deg).
        total, share: the slice's fixed size (default Table I's).
        out, **run_kw: passed to :func:`jaxwalk.sweep.run_sweep` (results folder, chunk_size, ...).
    Returns:
        :class:`~jaxwalk.sweep.SweepResult` with shape ``(len(r34), len(r12))`` (``result.grid(name)``).
    """
    walk = sweep.Walk(steps=10) if walk is None else walk
    return sweep.run_sweep(design_map_spec(r34, r12, base, total, share), walk, out, **run_kw)


def reason_category(text: str) -> int:
    """Index into :data:`REASONS` of an invalid member's status text (len(REASONS): any other)."""
    for i, (key, _) in enumerate(REASONS):
        if key in text:
            return i
    return len(REASONS)


def heatmap(ax, x, y, z, status, label: str, mark=None, reasons=None):
    """Draw ``z[i, j]`` at (x[j], y[i]): invalid cells grey (by reason), other failures marked with a red x.

    Args:
        ax: matplotlib axes.
        x, y: cell centres (ascending or descending; spacing may vary).
        z: (len(y), len(x)) values; status: their sweep status codes.
        label: colour bar label.
        mark: optional (x, y) point to mark with a star (e.g. the Table I design).
        reasons: optional (len(y), len(x)) :func:`reason_category` of the invalid cells (one grey each).
    """
    x, y = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
    z = np.asarray(z, float)
    status = np.asarray(status)
    shown = np.where(status != sweep.INVALID, z, np.nan)
    mesh = ax.pcolormesh(_edges(x), _edges(y), np.ma.masked_invalid(shown), cmap="viridis", shading="flat")
    ax.figure.colorbar(mesh, ax=ax, label=label)
    invalid = status == sweep.INVALID
    if invalid.any():
        from matplotlib.colors import ListedColormap

        cat = np.zeros(z.shape) if reasons is None else np.asarray(reasons, float)
        greys = ListedColormap(INVALID_GREYS)
        n = len(INVALID_GREYS)
        ax.pcolormesh(
            _edges(x), _edges(y), np.ma.masked_where(~invalid, cat), cmap=greys, vmin=-0.5, vmax=n - 0.5
        )
    failed = (status != sweep.OK) & ~invalid
    for i, j in zip(*np.nonzero(failed), strict=True):
        ax.plot(x[j], y[i], marker="x", color="red", ms=5, mew=1.2)
    if mark is not None:
        ax.plot(*mark, marker="*", color="white", mec="black", ms=13)
    return mesh


def _edges(c: np.ndarray) -> np.ndarray:
    """Cell edges around centres ``c`` (midpoints; the outer ones mirrored)."""
    if len(c) == 1:
        return np.array([c[0] - 0.5, c[0] + 0.5]) if c[0] == 0 else c[0] * np.array([0.9, 1.1])
    mid = 0.5 * (c[1:] + c[:-1])
    return np.concatenate([[2 * c[0] - mid[0]], mid, [2 * c[-1] - mid[-1]]])


def plot_design_map(result: sweep.SweepResult, path=None, metrics=MAP_METRICS):
    """Heat maps of a complete design map, the Table I design starred, invalid geometries named.

    Invalid cells are grey (the legend lists the reasons found); members that were simulated but are
    not OK (fell, or incomplete) carry a red x: their values cover only the steps walked. Returns the
    figure (a small PNG at ``path`` when given).
    """
    from matplotlib.patches import Patch

    from jaxwalk import plots

    r34, r12 = design_map_axes(result)
    status = result.grid("status")
    fig = plots.new_figure((10, 7.5))
    axs = fig.subplots(2, 2)
    cats = np.vectorize(lambda t: reason_category(str(t)))(result.grid("status_text"))
    for ax, (col, label) in zip(axs.flat, metrics, strict=True):
        heatmap(ax, r12, r34, result.grid(col), status, label, mark=table_i_ratios()[::-1], reasons=cats)
        ax.set_xlabel("b1 / b2")
        ax.set_ylabel("b3 / b4")
    found = sorted(set(cats[status == sweep.INVALID].tolist()))
    labels = [*(r[1] for r in REASONS), "other invalid parameters"]
    handles = [Patch(color=INVALID_GREYS[i], label=f"not assemblable: {labels[i]}") for i in found]
    handles.append(Patch(facecolor="white", edgecolor="red", label="x: fell / incomplete"))
    fig.legend(handles=handles, loc="outside lower center", ncols=min(4, len(handles)), fontsize=8)
    fig.suptitle("four-bar knee design map (star: paper Table I)", fontsize=10)
    if path is not None:
        plots.save(fig, path)
    return fig


def design_map_axes(result: sweep.SweepResult) -> tuple[np.ndarray, np.ndarray]:
    """The (r34, r12) axes of a design map's result, recovered from its links."""
    b = {k: result.grid(f"axis.{k}") for k in ("b1", "b2", "b3", "b4")}
    return (b["b3"] / b["b4"])[:, 0], (b["b1"] / b["b2"])[0, :]
