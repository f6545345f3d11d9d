"""Figures: the four-bar knee (paper Figs. 3 and 4) and the numbers behind them, the walking figures
(Figs. 5 and 6) and the walk animations (GIFs, several walkers side by side, the knee in an inset).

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
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from jaxwalk import feet, fourbar, kinematics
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


# ---------------------------------------------------------------------------------------------
# Walking figures (paper Figs. 5 and 6) and the walk animation
# ---------------------------------------------------------------------------------------------

KNEE_COLOURS = {"pin": "tab:blue", "fourbar": "tab:red"}
KNEE_LABELS = {"pin": "JK (pin knee)", "fourbar": "4B (four-bar knee)"}
FIG6_LAST_STEPS = 4  # steps shown by Fig. 6
GIF_FPS = 20
GIF_FIGSIZE = (6.4, 4.8)  # [in] one walker's panel: 640 x 480 px at GIF_DPI
GIF_DPI = 100
GIF_MAX_FRAMES = 120  # longer walks are shown at a lower frame rate (still real time): GIFs stay < ~2 MB
GIF_GREYS = 12  # grey levels of the GIF palette (with 5 shades of each of the 5 drawn colours: 37 colours)
GIF_VIEW_HEIGHT = 1.3  # camera window that follows the hip: height in leg lengths (width: the panel shape)
INSET_BOX = (0.63, 0.36, 0.36, 0.52)  # knee inset in its panel: left, bottom, width, height (fractions)
INSET_PAD_MM = 3.0  # margin of the knee inset around everything it draws [mm]
GRF_ARROW_M_PER_N = 0.004  # drawn GRF arrow length per newton (60 N -> 0.24 m)
GRF_COLOUR = "tab:green"
GRF_ARROW_MAX_M = 0.5  # longest drawn GRF arrow [m]: the heel-strike spike (~600 N) is drawn capped
GRF_DRAW_THRESHOLD = 0.3  # draw a foot's GRF above this normal force [N] (= events.CONTACT_THRESHOLD)


@partial(jax.jit, static_argnames="knee")
def tibia_angles(q, qd, p: WalkerParams, knee: str):
    """Tibia angle theta_t and its rate of both legs, by forward-mode autodiff of the knee map.

    Args:
        q, qd: (n, 6) coordinates and velocities.
        p: parameters.
        knee: ``"pin"`` (theta_t = theta_f - theta_k) or ``"fourbar"`` (theta_f + theta_t_rel(theta_k)).
    Returns:
        (theta_t, theta_t_dot), each (n, 2) [rad], [rad/s].
    """

    def theta_t(x):
        return jnp.stack([fourbar.knee_map(x[2], x[3], p, knee)[0], fourbar.knee_map(x[4], x[5], p, knee)[0]])

    def one(qi, vi):
        return jax.jvp(theta_t, (qi,), (vi,))

    return jax.vmap(one)(q, qd)


def _leg1_angles(traj, p: WalkerParams, knee: str) -> dict:
    q, qd = np.asarray(traj["q"]), np.asarray(traj["qd"])
    theta_t, theta_t_dot = (np.asarray(a)[:, 0] for a in tibia_angles(q, qd, p, knee))
    return dict(
        t=np.asarray(traj["t"]),
        theta_f=q[:, 2],
        theta_f_dot=qd[:, 2],
        theta_t=theta_t,
        theta_t_dot=theta_t_dot,
        flexion=q[:, 2] - theta_t,
        flexion_dot=qd[:, 2] - theta_t_dot,
    )


def fig5_phase(runs: dict) -> Figure:
    """Paper Fig. 5: phase portraits of leg 1, theta_f vs its rate and theta_t vs its rate.

    Args:
        runs: ``{knee: (traj, params)}`` with ``traj`` a mapping of trajectory arrays (t, q, qd) cut at
            the end of the last good sample; every knee in it is overlaid.
    Returns:
        the Figure.
    """
    fig = new_figure((8.0, 3.8))
    ax_f, ax_t = fig.subplots(1, 2)
    for knee, (traj, p) in runs.items():
        a = _leg1_angles(traj, p, knee)
        style = dict(color=KNEE_COLOURS[knee], lw=0.9, label=KNEE_LABELS[knee])
        ax_f.plot(np.rad2deg(a["theta_f"]), np.rad2deg(a["theta_f_dot"]), **style)
        ax_t.plot(np.rad2deg(a["theta_t"]), np.rad2deg(a["theta_t_dot"]), **style)
        for ax, k in ((ax_f, "theta_f"), (ax_t, "theta_t")):
            ax.plot(np.rad2deg(a[k][0]), np.rad2deg(a[k + "_dot"][0]), "o", ms=4, color=KNEE_COLOURS[knee])
    for ax, name in ((ax_f, "theta_1f (femur)"), (ax_t, "theta_1t (tibia)")):
        ax.set_xlabel(f"{name} [deg]")
        ax.set_ylabel(f"d {name.split()[0]} / dt [deg/s]")
        ax.grid(alpha=0.3)
        ax.axhline(0.0, color="0.5", lw=0.5)
    ax_f.set_title("(a) femur", fontsize=10)
    ax_t.set_title("(b) tibia", fontsize=10)
    ax_f.legend(fontsize=7, loc="best")
    fig.suptitle("Phase portraits of leg 1 over all steps (dot: t = 0)", fontsize=10)
    return fig


def fig6_knee(runs: dict, strikes: dict, n_last: int = FIG6_LAST_STEPS) -> Figure:
    """Paper Fig. 6: knee flexion theta_f - theta_t of leg 1 and its rate over the last steps.

    Top row: the last ``n_last`` steps (time from the first heel strike shown). Bottom row: zoom on
    the last complete stance phase of leg 1 (its heel strike to the other foot's), where the kneecap
    holds the knee locked (pin) or lets the four-bar flex slightly.

    Args:
        runs: ``{knee: (traj, params)}`` as for :func:`fig5_phase`.
        strikes: ``{knee: (times [s], foot index)}`` from :func:`jaxwalk.events.heel_strikes`.
        n_last: number of steps shown in the top row.
    Returns:
        the Figure.
    """
    fig = new_figure((8.0, 6.0))
    (ax_k, ax_r), (zx_k, zx_r) = fig.subplots(2, 2)
    for knee, (traj, p) in runs.items():
        a = _leg1_angles(traj, p, knee)
        t = a["t"]
        times, foot = (np.asarray(x) for x in strikes.get(knee, ((), ())))
        starts = np.concatenate([[t[0]], times])
        t0 = starts[max(0, len(starts) - 1 - n_last)]
        sel = t >= t0
        style = dict(color=KNEE_COLOURS[knee], lw=1.0, label=KNEE_LABELS[knee])
        ax_k.plot(t[sel] - t0, np.rad2deg(a["flexion"][sel]), **style)
        ax_r.plot(t[sel] - t0, np.rad2deg(a["flexion_dot"][sel]), **style)
        for ts in times[times >= t0]:
            ax_k.axvline(ts - t0, color=KNEE_COLOURS[knee], lw=0.5, ls=":")
        # the last complete stance of leg 1: from t = 0 (leg 1 starts in stance) or a foot-0 strike
        # to the next strike
        stance_starts = np.concatenate([[t[0]], times[foot == 0]])
        stance = None
        for s0 in stance_starts[::-1]:
            later = times[times > s0 + 1e-9]
            if len(later):
                stance = (s0, later[0])
                break
        if stance is not None:
            pad = 0.05 * (stance[1] - stance[0])
            z = (t >= stance[0] - pad) & (t <= stance[1] + pad)
            zx_k.plot(t[z] - stance[0], np.rad2deg(a["flexion"][z]), **style)
            zx_r.plot(t[z] - stance[0], np.rad2deg(a["flexion_dot"][z]), **style)
            for ax in (zx_k, zx_r):
                ax.axvline(stance[1] - stance[0], color=KNEE_COLOURS[knee], lw=0.5, ls=":")
    ax_k.set_title(f"(a) knee flexion, last {n_last} steps (dotted: heel strikes)", fontsize=9)
    ax_r.set_title("(b) knee flexion rate", fontsize=9)
    zx_k.set_title("(c) zoom: one stance phase of leg 1", fontsize=9)
    zx_r.set_title("(d) zoom: its rate", fontsize=9)
    for ax in (ax_k, zx_k):
        ax.set_ylabel("theta_1f - theta_1t [deg]")
    for ax in (ax_r, zx_r):
        ax.set_ylabel("d/dt (theta_1f - theta_1t) [deg/s]")
    for ax in (ax_k, ax_r):
        ax.set_xlabel("t - t(first strike shown) [s]")
    for ax in (zx_k, zx_r):
        ax.set_xlabel("t - t(stance heel strike) [s]")
    for ax in (ax_k, ax_r, zx_k, zx_r):
        ax.grid(alpha=0.3)
    ax_k.legend(fontsize=7, loc="best")
    fig.suptitle("Knee motion of leg 1 (paper Fig. 6)", fontsize=10)
    return fig


@partial(jax.jit, static_argnames="knee")
def walker_drawing(q, p: WalkerParams, knee: str) -> dict:
    """World coordinates (slope frame) of everything the animation draws, for (n, 6) samples ``q``.

    Returns:
        dict of arrays with a leading (n, 2) axis (sample, leg) unless said otherwise: ``hip`` (n, 2),
        ``knee_f``, ``knee_t``, ``ankle`` (..., 2), ``foot`` (n, 2, m, 2) outlines, and for the
        four-bar ``links`` (n, 2, 4, 2, 2): the links b1..b4 as (start, end) points, placed with the
        ICR at phi = 0 on the femur's knee point K_f (world = K_f + rot(theta_f, P - ICR(0))).
    """
    outline_local = feet.outline(p)
    c0 = fourbar.icr(0.0, p)

    def leg(pose):
        foot = pose.ankle + fourbar.rot(pose.theta_t, outline_local)
        out = dict(knee_f=pose.knee_f, knee_t=pose.knee_t, ankle=pose.ankle, foot=foot)
        if knee == "fourbar":
            pts = fourbar.points(pose.theta_k, p)
            world = {k: pose.knee_f + fourbar.rot(pose.theta_f, v - c0) for k, v in pts.items()}
            out["links"] = jnp.stack(
                [jnp.stack([world[a], world[b]]) for (a, b), _, _ in _LINK_STYLE.values()]
            )
        return out

    def one(qi):
        l1, l2 = kinematics.legs(qi, p, knee)
        d1, d2 = leg(l1), leg(l2)
        res = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), d1, d2)
        res["hip"] = l1.hip
        return res

    return jax.vmap(one)(q)


@partial(jax.jit, static_argnames="knee")
def knee_inset_drawing(phi, p: WalkerParams, knee: str) -> dict:
    """Femur-frame drawing of one knee at kneecap angles ``phi`` (n,), for the animation's inset [m].

    Femur fixed at theta_f = 0, origin at the femoral attachment Pf (the frame of
    :func:`jaxwalk.fourbar.points` and paper Fig. 3). The pin knee is drawn at the four-bar's ICR at
    phi = 0, where jaxwalk places the JK knee.

    Returns:
        dict: ``flexion`` (n,) knee flexion theta_f - theta_t [rad]; ``knee`` (n, 2) the femur's knee
        point (pin: the joint; four-bar: the ICR at phi = 0); ``tibia`` (n, 2, 2) the tibia stub as
        (start, end), from Pt (four-bar) or the joint (pin); and for the four-bar ``links``
        (n, 4, 2, 2) b1..b4 as (start, end), ``joints`` (n, 4, 2) P1..P4, ``pf_pt`` (n, 2, 2) the
        attachments Pf and Pt, ``icr`` (n, 2).
    """
    phi = jnp.asarray(phi)
    c0 = fourbar.icr(0.0, p)
    knee_pt = jnp.broadcast_to(c0, (*phi.shape, 2))
    if knee == "pin":
        rel = -phi  # theta_k = theta_f - theta_t (eq. 2)
        start = knee_pt
    else:
        rel = fourbar.theta_t_rel(phi, p)
        pts = fourbar.points(phi, p)
        start = pts["Pt"]
    tibia_dir = jnp.stack([jnp.sin(rel), -jnp.cos(rel)], axis=-1)
    out = dict(
        knee=knee_pt, tibia=jnp.stack([start, start + STUB_MM / MM * tibia_dir], axis=-2), flexion=-rel
    )
    if knee == "fourbar":
        out["links"] = jnp.stack(
            [jnp.stack([pts[a], pts[b]], axis=-2) for (a, b), _, _ in _LINK_STYLE.values()], axis=-3
        )
        out["joints"] = jnp.stack([pts[k] for k in ("P1", "P2", "P3", "P4")], axis=-2)
        out["pf_pt"] = jnp.stack([pts["Pf"], pts["Pt"]], axis=-2)
        out["icr"] = fourbar.icr(phi, p)
    return out


def _inset_limits(k: dict, aspect: float):
    """(x, y) limits [mm] of the knee inset: every drawn point of every frame, padded, at ``aspect``
    (width / height) with equal scales."""
    pts = [k["knee"] + [0.0, STUB_MM], k["tibia"].reshape(-1, 2)]
    if "links" in k:
        pts += [k["links"].reshape(-1, 2), k["icr"], k["pf_pt"][:, 0] + [0.0, STUB_MM]]
    pts = np.concatenate([np.reshape(a, (-1, 2)) for a in pts])
    lo, hi = pts.min(axis=0) - INSET_PAD_MM, pts.max(axis=0) + INSET_PAD_MM
    centre, size = (lo + hi) / 2, hi - lo
    size = np.maximum(size, [size[1] * aspect, size[0] / aspect])
    return tuple(zip(centre - size / 2, centre + size / 2, strict=True))


class _WalkPanel:
    """One walker of an animation: the walk in the slope frame and an inset on the knee of leg 1.

    Args:
        fig: the Figure; ``box`` (left, bottom, width, height) its part of it, in figure fractions.
        traj: mapping of trajectory arrays (t, q, grf, contact_pos); p: parameters; knee: its kind.
        times: (n_frames,) animation times [s]: each frame shows the last sample at or before it.
    """

    def __init__(self, fig: Figure, box, traj, p: WalkerParams, knee: str, times):
        t = np.asarray(traj["t"])
        self.t, self.knee = t, knee
        idx = np.searchsorted(t, np.asarray(times) + 1e-9, side="right") - 1
        self.idx = idx.clip(0, len(t) - 1)
        q = np.asarray(traj["q"])
        # the drawing of every sample an animation frame shows, computed in two compiled calls
        used, where = np.unique(self.idx, return_inverse=True)
        self.row = where.reshape(-1)
        self.grf = np.asarray(traj["grf"])[used]
        self.cpos = np.asarray(traj["contact_pos"])[used]
        self.phi = q[used, 3]
        self.d = jax.tree_util.tree_map(np.asarray, walker_drawing(q[used], p, knee))
        k = knee_inset_drawing(q[used, 3], p, knee)
        self.flexion = np.asarray(k.pop("flexion"))
        self.k = {name: np.asarray(a) * MM for name, a in k.items()}
        self._build_main(fig, box, p)
        self._build_inset(fig, box)

    def _build_main(self, fig, box, p):
        x0, y0, w, h = box
        ax = fig.add_axes((x0 + 0.005 * w, y0 + 0.01 * h, 0.99 * w, 0.86 * h))
        ax.set_axis_off()
        self.ax = ax
        leg_h, depth = float(p.L_f + p.L_t), 0.1  # [m] leg length; the ground band shown below y = 0
        ax.set_ylim(-depth, GIF_VIEW_HEIGHT * leg_h)
        # equal scales: the window's width follows from the axes' shape (the camera only pans)
        (w_in, h_in) = fig.get_size_inches() * (0.99 * w, 0.86 * h)
        self.half_width = 0.5 * (GIF_VIEW_HEIGHT * leg_h + depth) * w_in / h_in
        hip = self.d["hip"]
        x_lo, x_hi = float(np.min(hip[:, 0])) - 2.0, float(np.max(hip[:, 0])) + 2.0
        ax.fill_between([x_lo, x_hi], [-depth, -depth], [0.0, 0.0], color="0.92", lw=0)
        ax.plot([x_lo, x_hi], [0.0, 0.0], color="0.3", lw=1.2)
        ticks = np.arange(np.floor(x_lo * 10) / 10, x_hi, 0.1)
        ax.plot(np.repeat(ticks, 3), np.tile([0.0, -0.025, np.nan], len(ticks)), color="0.5", lw=0.6)
        fig.text(
            x0 + 0.5 * w,
            y0 + 0.975 * h,
            f"{KNEE_LABELS[self.knee]}, slope {math.degrees(float(p.slope)):g} deg",
            ha="center",
            va="top",
            fontsize=11,
            color=KNEE_COLOURS[self.knee],
            weight="bold",
        )
        self.time_text = ax.text(0.01, 0.97, "", transform=ax.transAxes, fontsize=9, va="top")

        def line(**kw):
            (ln,) = ax.plot([], [], solid_capstyle="round", **kw)
            return ln

        colours = ("0.15", "0.6")  # leg 1, leg 2
        self.femur = [line(color=c, lw=4.0) for c in colours]
        self.tibia = [line(color=c, lw=3.0) for c in colours]
        self.foot = [line(color=c, lw=1.5) for c in colours]
        self.links = [[line(color=_LINK_STYLE[k][1], lw=1.2) for k in _LINK_STYLE] for _ in range(2)]
        (self.hip,) = ax.plot([], [], "o", color="k", ms=7, zorder=5)
        # the knee the inset shows, ringed
        (self.ring,) = ax.plot([], [], "o", ms=16, mfc="none", mec="tab:red", mew=1.0, zorder=6)
        self.arrows = []

    def _build_inset(self, fig, box):
        x0, y0, w, h = box
        ax = fig.add_axes((x0 + INSET_BOX[0] * w, y0 + INSET_BOX[1] * h, INSET_BOX[2] * w, INSET_BOX[3] * h))
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        for s in ax.spines.values():
            s.set_edgecolor("tab:red")
        slot = fig.get_size_inches() * (INSET_BOX[2] * w, INSET_BOX[3] * h)
        (x_lo, x_hi), (y_lo, y_hi) = _inset_limits(self.k, slot[0] / slot[1])
        ax.set_xlim(x_lo, x_hi)
        ax.set_ylim(y_lo, y_hi)
        ax.set_title("knee of leg 1 (femur frame)", fontsize=8, pad=2)
        self.inset = ax
        knee = self.k["knee"][0]
        fourbar_knee = self.knee == "fourbar"
        top = (self.k["pf_pt"][0, 0] if fourbar_knee else knee) + np.array([0.0, STUB_MM])
        ax.plot(*np.array([top - [0.0, STUB_MM], top]).T, color="0.6", lw=7, solid_capstyle="round")
        (self.in_tibia,) = ax.plot([], [], color="0.8", lw=7, solid_capstyle="round", zorder=1)
        if fourbar_knee:
            styles = _LINK_STYLE.values()
            self.in_links = [ax.plot([], [], color=c, lw=1.3 * lw, zorder=3)[0] for _, c, lw in styles]
            (self.in_joints,) = ax.plot([], [], "o", ms=5, mfc="white", mec="k", ls="none", zorder=4)
            (self.in_attach,) = ax.plot([], [], "s", ms=5, color="0.3", ls="none", zorder=4)
            (self.in_icr,) = ax.plot([], [], "*", color="tab:red", ms=9, zorder=6)
        else:
            ax.plot(*knee, "o", ms=8, mfc="white", mec="k", zorder=4)
        self.in_text = ax.text(0.03, 0.03, "", transform=ax.transAxes, fontsize=7, va="bottom")

    def draw(self, i: int, t_now: float) -> None:
        """Show animation frame ``i`` (time ``t_now`` [s])."""
        r = self.row[i]
        d = self.d
        for a in self.arrows:
            a.remove()
        self.arrows.clear()
        for j in range(2):
            self.femur[j].set_data(*np.array([d["hip"][r], d["knee_f"][r, j]]).T)
            self.tibia[j].set_data(*np.array([d["knee_t"][r, j], d["ankle"][r, j]]).T)
            self.foot[j].set_data(*d["foot"][r, j].T)
            if self.knee == "fourbar":
                for k, ln in enumerate(self.links[j]):
                    ln.set_data(*d["links"][r, j, k].T)
            ft, fn = self.grf[r, j]
            if fn > GRF_DRAW_THRESHOLD:
                scale = min(GRF_ARROW_M_PER_N, GRF_ARROW_MAX_M / math.hypot(ft, fn))
                self.arrows.append(
                    self.ax.arrow(
                        *self.cpos[r, j],
                        scale * ft,
                        scale * fn,
                        width=0.006,
                        head_width=0.03,
                        head_length=0.03,
                        length_includes_head=True,
                        color=GRF_COLOUR,
                        zorder=6,
                    )
                )
        self.hip.set_data([d["hip"][r, 0]], [d["hip"][r, 1]])
        self.ring.set_data([d["knee_f"][r, 0, 0]], [d["knee_f"][r, 0, 1]])
        xc = d["hip"][r, 0]
        self.ax.set_xlim(xc - self.half_width, xc + self.half_width)
        t_sample = self.t[self.idx[i]]
        ended = t_now > self.t[-1] + 1e-9
        end = " (end of the walk)" if ended else ""
        self.time_text.set_text(f"t = {t_sample:.2f} s{end}\nslope frame: ground drawn level")
        k = self.k
        self.in_tibia.set_data(*k["tibia"][r].T)
        if self.knee == "fourbar":
            for n, ln in enumerate(self.in_links):
                ln.set_data(*k["links"][r, n].T)
            self.in_joints.set_data(*k["joints"][r].T)
            self.in_attach.set_data(*k["pf_pt"][r].T)
            self.in_icr.set_data([k["icr"][r, 0]], [k["icr"][r, 1]])
        text = f"theta_k = {math.degrees(self.phi[r]):.1f} deg"
        if self.knee == "fourbar":  # theta_k is the linkage angle phi; the leg bends more (Fig. 4)
            text += f"\nflexion theta_f - theta_t = {math.degrees(self.flexion[r]):.1f} deg"
        self.in_text.set_text(text)


def _frame_times(runs: dict, fps: float, max_frames: int) -> np.ndarray:
    """Animation times [s] from the earliest start to the latest end of ``runs``: 1 / fps apart, or
    evenly spread over at most ``max_frames`` frames when the walk is longer than that."""
    t0 = min(float(np.asarray(traj["t"])[0]) for traj, _ in runs.values())
    t1 = max(float(np.asarray(traj["t"])[-1]) for traj, _ in runs.values())
    n = int(np.floor((t1 - t0) * fps + 1e-9)) + 1
    if n <= max_frames:
        return t0 + np.arange(n) / fps
    return np.linspace(t0, t1, max_frames)


def _gif_palette():
    """The GIF palette: a grey ramp and every drawn colour blended with white (antialiased edges)."""
    from matplotlib.colors import to_rgb

    colours = [*KNEE_COLOURS.values(), GRF_COLOUR, *(c for _, c, _ in _LINK_STYLE.values())]
    rgb = [(g, g, g) for g in np.linspace(0.0, 1.0, GIF_GREYS)]
    for c in dict.fromkeys(colours):
        rgb += [tuple(a + (1.0 - a) * w for a in to_rgb(c)) for w in (0.0, 0.25, 0.5, 0.75, 0.9)]
    return (np.round(np.asarray(rgb) * 255).astype(np.uint8)).reshape(-1).tolist()


def _write_gif(fig: Figure, draw, n_frames: int, path, frame_ms: int, dpi: int) -> Path:
    """Render ``draw(i)`` for every frame and write the frames as a looping GIF with one fixed palette.

    Every frame is mapped onto :func:`_gif_palette` without dithering, which keeps the line drawings'
    flat areas flat (small files) and the thin coloured links their colour.
    """
    from PIL import Image

    fig.set_dpi(dpi)
    canvas = fig.canvas
    palette = Image.new("P", (1, 1))
    palette.putpalette(_gif_palette())

    def render(i):
        draw(i)
        canvas.draw()
        rgb = Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3])
        return rgb.quantize(palette=palette, dither=Image.Dither.NONE)

    frames = [render(i) for i in range(n_frames)]
    path = Path(path)
    frames[0].save(
        path, format="GIF", save_all=True, append_images=frames[1:], duration=frame_ms, loop=0, optimize=False
    )
    return path


def walks_animation(
    runs: dict,
    path,
    fps: int = GIF_FPS,
    panel_size=GIF_FIGSIZE,
    dpi: int = GIF_DPI,
    max_frames: int = GIF_MAX_FRAMES,
) -> Path:
    """Write one animated GIF of several walks side by side (slope frame: the ground drawn level), real time.

    Each walker gets a panel (``panel_size`` at ``dpi``: 640 x 480 px by default) with the camera
    following its hip and, in an inset, the knee of leg 1 in the femur frame: the four-bar's links
    b1..b4, its joints and ICR (as in paper Fig. 3), or the pin joint, with the kneecap angle theta_k.
    The main view draws the ground with ticks every 10 cm, femur and tibia of both legs (leg 1 dark,
    leg 2 light; four-bar: femur hip -> K_f, the links, tibia K_t -> ankle), the feet, the hip mass,
    the ground force (F_t, F_n) of each loaded foot as an arrow at its contact point
    (``GRF_ARROW_M_PER_N``) and a ring on the knee the inset shows. A walk that ends (falls) before
    the others holds its last sample.

    Args:
        runs: ``{knee: (traj, params)}`` (as :func:`fig5_phase`), ``traj`` a mapping of trajectory
            arrays (t, q, grf, contact_pos), cut at the end of the last good sample; panels in the
            mapping's order.
        path: output ``.gif`` path (the caller handles atomic renames; written as GIF whatever its suffix).
        fps: frames per second; panel_size [in], dpi: the size of one panel.
        max_frames: a walk longer than this many frames is shown in this many (a lower frame rate).
    Returns:
        ``path``.
    """
    if not runs:
        raise ValueError("walks_animation needs at least one run")
    times = _frame_times(runs, fps, max_frames)
    frame_ms = round(1000 * (times[1] - times[0])) if len(times) > 1 else round(1000 / fps)
    n = len(runs)
    fig = Figure(figsize=(panel_size[0] * n, panel_size[1]), dpi=dpi, facecolor="white")
    FigureCanvasAgg(fig)
    panels = [
        _WalkPanel(fig, (k / n, 0.0, 1.0 / n, 1.0), traj, p, knee, times)
        for k, (knee, (traj, p)) in enumerate(runs.items())
    ]
    for k in range(1, n):
        fig.add_artist(Line2D([k / n, k / n], [0.03, 0.97], color="0.8", lw=1.0, transform=fig.transFigure))

    def draw(i):
        for panel in panels:
            panel.draw(i, float(times[i]))

    return _write_gif(fig, draw, len(times), path, frame_ms, dpi)


def walk_animation(
    traj, p: WalkerParams, knee: str, path, fps: int = GIF_FPS, figsize=GIF_FIGSIZE, dpi: int = GIF_DPI
) -> Path:
    """Write an animated GIF of one walk: :func:`walks_animation` with a single panel.

    Args:
        traj: mapping of trajectory arrays (t, q, grf, contact_pos).
        p: parameters.
        knee: ``"pin"`` or ``"fourbar"``.
        path: output ``.gif`` path (the caller handles atomic renames).
        fps: frames per second; figsize [in], dpi: the frame size (640 x 480 px by default).
    Returns:
        ``path``.
    """
    return walks_animation({knee: (traj, p)}, path, fps=fps, panel_size=figsize, dpi=dpi)
