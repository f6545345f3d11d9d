"""Sweep reports: the text summary table of a :class:`~jaxwalk.sweep_store.SweepResult`.

Part of :mod:`jaxwalk.sweep` (which re-exports every public name). The figure of a sweep is
``jaxwalk.cli_sweep.plot_sweep``.
"""

from __future__ import annotations

from collections.abc import Sequence

from jaxwalk.sweep_store import RESULTS_NAME, SweepResult

SUMMARY_COLUMNS = ("steps_walked", "speed", "period", "length", "grf_loading", "clearance")


def summary_table(result: SweepResult, columns: Sequence[str] = SUMMARY_COLUMNS, max_rows: int = 200) -> str:
    """A text table: one row per member (axis values, chosen columns, status), then counts per status."""
    d = result.data
    axes = [k for k in d if k.startswith("axis.") and d[k].ndim == 1]
    cols = [c for c in columns if c in d]
    head = ["#", *(a[5:] for a in axes), *cols, "status"]
    rows = []
    for r in range(min(len(d["index"]), max_rows)):
        vals = [str(int(d["index"][r]))]
        vals += [f"{float(d[a][r]):.6g}" for a in axes]
        vals += [f"{d[c][r]:.4g}" if d[c].dtype.kind == "f" else str(d[c][r]) for c in cols]
        rows.append([*vals, str(d["status_text"][r])])
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head[:-1])] if rows else []
    lines = ["  ".join(f"{h:>{w}}" for h, w in zip(head[:-1], widths, strict=True)) + "  " + head[-1]]
    for r in rows:
        lines.append("  ".join(f"{v:>{w}}" for v, w in zip(r[:-1], widths, strict=True)) + "  " + r[-1])
    if len(d["index"]) > max_rows:
        lines.append(f"... ({len(d['index']) - max_rows} more members in {RESULTS_NAME})")
    counts = ", ".join(f"{v} {k}" for k, v in result.status_counts().items())
    lines.append(f"{len(d['index'])} of {result.spec.n_members} members: {counts}")
    return "\n".join(lines)
