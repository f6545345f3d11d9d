"""Figures of the four-bar knee (paper Figs. 3 and 4) and the numbers behind them.

Matplotlib is used through its object-oriented API on an Agg canvas (``Figure`` + ``FigureCanvasAgg``),
so no display is needed and pyplot's global state and backend are left alone.

The rate ``|d theta_k / d theta_t|`` of Fig. 4 is computed two ways:

* :func:`rate_autodiff`: the mechanism's rate, ``1 / |d theta_t_rel / d phi|`` by automatic
  differentiation of :func:`jaxwalk.fourbar.theta_t_rel` (continuous through phi = 0);
* :func:`rate_paper_procedure`: the paper's procedure, central finite differences of pairs
  (theta_t, theta_k) computed with eq. (9) and the raw eq. (7) (:func:`jaxwalk.fourbar.psi_paper`),
  whose atan2 branch cut at phi = 0 makes theta_t jump by 2 pi there.
"""

from __future__ import annotations

import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from jaxwalk import fourbar
from jaxwalk.params import WalkerParams

FIG_DPI = 110  # small PNGs (a few tens of kB) that still read well on screen
FIG3_PHI_DEG = (0.0, 20.0, 45.0, 90.0)  # paper Fig. 3 (a)-(d): full extension, then flexion
ICR_PATH_PHI_DEG = (0.0, 120.0)  # range of the drawn ICR path (curve C of Fig. 3 d)
FIG4_PHI_DEG = (-20.0, 120.0)  # theta_k range of Fig. 4 (= fourbar.PHI_RANGE_DEG)
PAPER_GRID_STEP_DEG = 1.0  # grid of the paper-procedure finite differences; it contains phi = 0
STUB_MM = 12.0  # drawn length of the femur and tibia stubs [mm]
FIG3_LIMITS_MM = ((-28.0, 16.0), (-29.0, 15.0))  # (x, y) limits that hold every stub of FIG3_PHI_DEG
MM = 1e3  # the knee is drawn in millimetres

# ---------------------------------------------------------------------------------------------
# The numbers behind Fig. 4
# ---------------------------------------------------------------------------------------------

# jitted once per grid size: eager vmap/grad would dispatch every primitive separately (~10x slower)
_dtheta_t_rel_dphi = jax.jit(jax.vmap(jax.grad(fourbar.theta_t_rel), in_axes=(0, None)))


def rate_autodiff(phi, p: WalkerParams):
    """|d theta_k / d theta_t| of the 4B knee at fixed femur, by autodiff [-], shape of ``phi``.

    theta_k = phi (eq. 3) and theta_t = theta_f + theta_t_rel(phi), so
    d theta_k / d theta_t = 1 / (d theta_t_rel / d phi).
    """
    phi = jnp.asarray(phi, dtype=jnp.float64)
    return (1.0 / jnp.abs(_dtheta_t_rel_dphi(phi.ravel(), p))).reshape(phi.shape)


def rate_closed_form_at_extension(p: WalkerParams):
    """|d theta_k / d theta_t| at phi = 0 in closed form: (b4 - b3) / b4 [-].

    At phi = 0 the diagonal P2P4 is stationary, so d xi / d phi = 0 and
    d theta_t / d phi = d psi / d phi = -b4 / (b4 - b3).
    """
    return jnp.abs(p.b4 - p.b3) / p.b4


@jax.jit
def theta_t_paper(phi, p: WalkerParams, theta_f=0.0):
    """theta_t by eq. (9) with the raw eq. (7) as printed (branch cut at phi = 0) [rad]."""
    return (
        theta_f
        + p.theta_bf
        + fourbar.psi_paper(phi, p.b3, p.b4)
        + fourbar.xi(phi, p.b1, p.b2, p.b3, p.b4)
        + p.theta_bt
    )


def paper_grid(step_deg: float = PAPER_GRID_STEP_DEG, range_deg=FIG4_PHI_DEG) -> np.ndarray:
    """A grid of phi [rad] with spacing ``step_deg`` that contains phi = 0 exactly."""
    n_lo, n_hi = round(range_deg[0] / step_deg), round(range_deg[1] / step_deg)
    return np.deg2rad(np.arange(n_lo, n_hi + 1) * step_deg)


def rate_paper_procedure(phi_grid, p: WalkerParams):
    """The paper's Fig. 4 procedure: central differences of (theta_t, theta_k) pairs.

    Args:
        phi_grid: (N,) increasing kneecap angles [rad].
        p: parameters.
    Returns:
        (phi, rate): the N - 2 interior grid points [rad] and
        ``|(theta_k[i+1] - theta_k[i-1]) / (theta_t[i+1] - theta_t[i-1])|`` there.
    """
    phi = np.asarray(phi_grid, dtype=float)
    theta_t = np.asarray(theta_t_paper(jnp.asarray(phi), p))
    return phi[1:-1], np.abs((phi[2:] - phi[:-2]) / (theta_t[2:] - theta_t[:-2]))


def rate_table(p: WalkerParams, theta_k_deg, step_deg: float = PAPER_GRID_STEP_DEG) -> list[dict]:
    """Rows of the CLI's rate table: autodiff, closed form (phi = 0 only) and the paper procedure.

    Args:
        p: parameters.
        theta_k_deg: kneecap angles [deg]; each must be a multiple of ``step_deg``.
        step_deg: grid spacing of the paper procedure [deg].
    Returns:
        list of dicts with keys theta_k_deg, autodiff, closed_form (None away from 0), paper_fd.
    """
    auto = np.asarray(rate_autodiff(np.deg2rad(np.asarray(theta_k_deg, dtype=float)), p))
    lo, hi = min(theta_k_deg) - step_deg, max(theta_k_deg) + step_deg
    grid_phi, grid_rate = rate_paper_procedure(paper_grid(step_deg, (lo, hi)), p)
    closed = float(rate_closed_form_at_extension(p))
    rows = []
    for deg, a in zip(theta_k_deg, auto, strict=True):
        i = int(np.argmin(np.abs(grid_phi - math.radians(deg))))
        if not math.isclose(math.degrees(grid_phi[i]), deg, abs_tol=1e-9):
            raise ValueError(f"theta_k = {deg} deg is not on the {step_deg} deg grid")
        rows.append(
            dict(
                theta_k_deg=float(deg),
                autodiff=float(a),
                closed_form=closed if deg == 0 else None,
                paper_fd=float(grid_rate[i]),
            )
        )
    return rows


# ---------------------------------------------------------------------------------------------
# Drawing
# ---------------------------------------------------------------------------------------------


def new_figure(figsize) -> Figure:
    """A matplotlib Figure on an Agg canvas (no display, no pyplot state)."""
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save(fig: Figure, path, dpi: int = FIG_DPI) -> Path:
    """Write ``fig`` as PNG to ``path`` (parent folders created); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


_LINK_STYLE = {  # (points, colour, width) of the four links, Table I names
    "b1": (("P1", "P4"), "tab:orange", 3.0),
    "b2": (("P1", "P2"), "tab:green", 1.8),
    "b3": (("P2", "P3"), "tab:blue", 3.0),
    "b4": (("P3", "P4"), "tab:purple", 1.8),
}


def plot_fourbar(p: WalkerParams, ax, phi_deg: float = 0.0, icr_path: bool = True):
    """Draw the four-bar knee at kneecap angle ``phi_deg`` with the femur fixed at theta_f = 0.

    Femur frame, millimetres, origin at the femoral attachment Pf. Draws the femur stub (up from Pf),
    the tibia stub (from Pt along the tibia), the links b1..b4 labelled, the joints P1..P4, the ICR
    (intersection of the crossing links b2, b4) and, optionally, its path for phi in
    :data:`ICR_PATH_PHI_DEG` (curve C of paper Fig. 3 d).

    Args:
        p: parameters (the knee fields are used).
        ax: a matplotlib Axes.
        phi_deg: kneecap angle phi [deg] (eq. 3).
        icr_path: overlay the ICR path.
    Returns:
        ax.
    """
    path_phi = np.deg2rad(np.linspace(*ICR_PATH_PHI_DEG, 121))
    pts, rel, c, path = jax.tree_util.tree_map(np.asarray, _drawing_data(math.radians(phi_deg), path_phi, p))
    pts = {k: v * MM for k, v in pts.items()}
    c, path = c * MM, path * MM
    tibia_dir = np.array([math.sin(rel), -math.cos(rel)])  # fourbar.unit(rel)
    femur_top = pts["Pf"] + np.array([0.0, STUB_MM])
    ax.plot(*np.array([pts["Pf"], femur_top]).T, color="0.6", lw=6, solid_capstyle="round", zorder=1)
    ax.text(*(femur_top + [1.5, -3.0]), "femur", color="0.3", fontsize=8, clip_on=True)
    tibia_end = pts["Pt"] + STUB_MM * tibia_dir
    ax.plot(*np.array([pts["Pt"], tibia_end]).T, color="0.8", lw=6, solid_capstyle="round", zorder=1)
    ax.text(*(tibia_end + [1.5, 0.0]), "tibia", color="0.3", fontsize=8, clip_on=True)
    centroid = np.mean([pts[k] for k in ("P1", "P2", "P3", "P4")], axis=0)
    for name, ((a, b), colour, lw) in _LINK_STYLE.items():
        seg = np.array([pts[a], pts[b]])
        ax.plot(*seg.T, color=colour, lw=lw, zorder=3)
        mid = seg.mean(axis=0)
        away = mid - centroid
        away = away / (np.linalg.norm(away) + 1e-12)
        ax.text(
            *(mid + 2.5 * away),
            name,
            color=colour,
            fontsize=9,
            ha="center",
            va="center",
            zorder=5,
            bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none", alpha=0.8),
        )
    for k in ("P1", "P2", "P3", "P4"):
        ax.plot(*pts[k], "o", ms=4, mfc="white", mec="k", zorder=4)
    ax.plot(*pts["Pf"], "s", ms=4, color="0.3", zorder=4)
    ax.plot(*pts["Pt"], "s", ms=4, color="0.3", zorder=4)
    if icr_path:
        ax.plot(*path.T, "--", color="tab:red", lw=1.2, zorder=2, label="ICR path C")
    ax.plot(*c, "*", color="tab:red", ms=10, zorder=6, label="ICR")
    ax.set_aspect("equal")
    ax.set_title(f"phi = {phi_deg:g} deg", fontsize=10)
    ax.set_xlabel("x [mm]")
    return ax


@jax.jit
def _drawing_data(phi, path_phi, p: WalkerParams):
    """Everything plot_fourbar draws, in one compiled call: points, theta_t_rel, ICR, ICR path."""
    return fourbar.points(phi, p), fourbar.theta_t_rel(phi, p), fourbar.icr(phi, p), fourbar.icr(path_phi, p)


def fig3_fourbar(p: WalkerParams, phis_deg=FIG3_PHI_DEG) -> Figure:
    """Paper Fig. 3: the knee at several phi, femur fixed at theta_f = 0, ICR path overlaid."""
    fig = new_figure((3.0 * len(phis_deg), 3.6))
    axes = fig.subplots(1, len(phis_deg), sharex=True, sharey=True)
    for i, (ax, phi_deg) in enumerate(zip(axes, phis_deg, strict=True)):
        plot_fourbar(p, ax, phi_deg)
        ax.set_title(f"({'abcdefgh'[i]}) phi = {phi_deg:g} deg", fontsize=10)
    axes[0].set_xlim(*FIG3_LIMITS_MM[0])
    axes[0].set_ylim(*FIG3_LIMITS_MM[1])
    axes[0].set_ylabel("y [mm] (femur frame, theta_f = 0)")
    axes[-1].legend(loc="lower right", fontsize=7)
    fig.suptitle("Four-bar knee of Table I (femur fixed)", fontsize=11)
    return fig


def plot_dthetak_dthetat(p: WalkerParams, ax, step_deg: float = PAPER_GRID_STEP_DEG):
    """Paper Fig. 4: |d theta_k / d theta_t| against theta_k for JK (= 1) and 4B.

    Solid: the mechanism's rate by autodiff; dashed: the paper's procedure (finite differences of
    eq. (9) with the raw eq. (7)) on a grid of ``step_deg`` containing phi = 0, which shows the
    spurious zero at theta_k = 0; marker: the closed form (b4 - b3) / b4 at phi = 0.

    Returns:
        ax.
    """
    phi = np.deg2rad(np.linspace(*FIG4_PHI_DEG, 561))
    ax.axhline(1.0, color="k", lw=1.5, label="JK (eq. 2): 1")
    ax.plot(
        np.rad2deg(phi),
        np.asarray(rate_autodiff(phi, p)),
        color="tab:blue",
        lw=2.0,
        label="4B, autodiff of eq. (9), continuous branch",
    )
    fd_phi, fd_rate = rate_paper_procedure(paper_grid(step_deg), p)
    ax.plot(
        np.rad2deg(fd_phi),
        fd_rate,
        "--",
        color="tab:red",
        lw=1.3,
        label=f"4B, paper procedure: FD of raw eq. (7), step {step_deg:g} deg",
    )
    closed = float(rate_closed_form_at_extension(p))
    ax.plot([0.0], [closed], "o", mfc="none", mec="k", ms=8, label=f"closed form (b4-b3)/b4 = {closed:.4f}")
    ax.annotate(
        "spurious zero:\natan2 branch cut\nof eq. (7) at phi = 0",
        xy=(0.0, 0.02),
        xytext=(8.0, 0.22),
        fontsize=8,
        arrowprops=dict(arrowstyle="->", lw=0.8),
    )
    ax.set_xlim(*FIG4_PHI_DEG)
    ax.set_ylim(0.0, 1.1)
    ax.set_xlabel("theta_k [deg]")
    ax.set_ylabel("|d theta_k / d theta_t|")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=7)
    return ax


def fig4_dthetak_dthetat(p: WalkerParams) -> Figure:
    """Paper Fig. 4 as a Figure (femur fixed at theta_f = 0)."""
    fig = new_figure((6.4, 4.2))
    plot_dthetak_dthetat(p, fig.add_subplot())
    fig.suptitle("Rate of the kneecap angle w.r.t. the tibia angle (femur fixed)", fontsize=10)
    return fig
