"""The numbers behind paper Fig. 4, the figure builders of jaxwalk.plots and the walk animation."""

import math

import numpy as np
import pytest

from jaxwalk import fourbar, plots, presets

RATE_TOL = 1e-12  # [-] autodiff vs closed form: the same quantity, float64 rounding only
# [-] the paper procedure's central difference of step h = 1 deg has truncation error O(h^2) ~ 3e-4
# times a derivative of order 1; observed <= 6e-5 away from phi = 0
PAPER_FD_TOL = 2e-4
SPURIOUS_MAX = 0.01  # [-] across the cut the difference is ~ h / pi = 0.0056 (for h = 1 deg), not ~0.57


@pytest.fixture(scope="module")
def p():
    return presets.from_lab_factors("A")


def test_rate_at_extension_is_the_closed_form(p):
    assert abs(float(plots.rate_autodiff(0.0, p)) - (float(p.b4) - float(p.b3)) / float(p.b4)) < RATE_TOL
    assert float(plots.rate_closed_form_at_extension(p)) == pytest.approx(0.5719, abs=5e-5)


def test_paper_procedure_matches_autodiff_except_across_the_cut(p):
    phi, fd = plots.rate_paper_procedure(plots.paper_grid(), p)
    auto = np.asarray(plots.rate_autodiff(phi, p))
    straddles = (phi - math.radians(1.0) < 0.0) & (phi + math.radians(1.0) >= 0.0)  # neighbours on both sides
    assert np.rad2deg(phi[straddles]).round(9).tolist() == [-1.0, 0.0]  # phi = 0 sits on the + branch
    np.testing.assert_allclose(fd[~straddles], auto[~straddles], atol=PAPER_FD_TOL)
    assert np.all(fd[straddles] < SPURIOUS_MAX)
    assert np.all(auto[straddles] > 0.5)  # the mechanism has no zero there


def test_spurious_value_is_the_branch_cut_in_the_difference_quotient(p):
    """Across the cut theta_t(h) - theta_t(-h) = 2 pi - 2 h / r0 (r0 the true rate), so the paper's
    quotient is 2 h / (2 pi - 2 h / r0): it tends to 0 with the grid step instead of to r0."""
    r0 = float(plots.rate_closed_form_at_extension(p))
    for step_deg in (1.0, 0.1, 0.01):
        h = math.radians(step_deg)
        row = plots.rate_table(p, (0.0,), step_deg)[0]
        assert row["paper_fd"] == pytest.approx(2 * h / (2 * math.pi - 2 * h / r0), rel=1e-4)  # O(h^3)
        assert abs(row["autodiff"] - r0) < RATE_TOL


def test_rate_table_rejects_angles_off_the_grid(p):
    with pytest.raises(ValueError, match="grid"):
        plots.rate_table(p, (0.5,))


def test_theta_t_paper_is_eq9_up_to_a_turn(p):
    phi = np.deg2rad([-10.0, 0.0, 10.0, 90.0])
    diff = np.asarray(plots.theta_t_paper(phi, p) - fourbar.theta_t_rel(phi, p))
    np.testing.assert_allclose(diff / (2 * math.pi), np.round(diff / (2 * math.pi)), atol=1e-12)


def test_plot_fourbar_labels_links_and_marks_the_icr(p):
    fig = plots.new_figure((3, 3))
    ax = plots.plot_fourbar(p, fig.add_subplot(), 45.0)
    texts = {t.get_text() for t in ax.texts}
    assert {"b1", "b2", "b3", "b4", "femur", "tibia"} <= texts
    labels = [line.get_label() for line in ax.lines]
    assert "ICR" in labels and "ICR path C" in labels
    path = next(line for line in ax.lines if line.get_label() == "ICR path C").get_xydata()
    np.testing.assert_allclose(path[0], np.asarray(fourbar.icr(0.0, p)) * plots.MM, atol=1e-12)


def test_figures_are_saved_small(p, tmp_path):
    for fig, name in ((plots.fig3_fourbar(p), "a.png"), (plots.fig4_dthetak_dthetat(p), "b.png")):
        path = plots.save(fig, tmp_path / "sub" / name)
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert 5_000 < path.stat().st_size < 300_000


# ---------------------------------------------------------------------------------------------
# The walk animation (tiny synthetic trajectories: a pose sliding forward, no simulation)
# ---------------------------------------------------------------------------------------------

MIN_GIF_WIDTH = 640  # [px] a panel a person can read (issue 17)
MAX_GIF_BYTES = 2_000_000
LINK_TOL = 1e-12  # [m] the inset's links are the linkage's own points: float64 rounding only


def _synthetic_traj(t_end: float, n: int = 7) -> dict:
    """A walker pose (leg 2 flexed 0.3 rad) translated forward at 0.4 m/s, leg 1 loaded."""
    t = np.linspace(0.0, t_end, n)
    q = np.tile([0.0, 0.6, 0.15, 0.0, -0.15, 0.3], (n, 1))
    q[:, 0] = 0.4 * t
    q[:, 5] = np.linspace(0.05, 0.4, n)  # the swing knee flexes (the inset shows leg 1: extended)
    grf = np.zeros((n, 2, 2))
    grf[:, 0] = [2.0, 60.0]  # (F_t, F_n) of foot 1 [N]
    contact_pos = np.stack([np.stack([q[:, 0] + 0.1, np.zeros(n)], -1), np.full((n, 2), np.nan)], axis=1)
    return dict(t=t, q=q, qd=np.zeros_like(q), grf=grf, contact_pos=contact_pos)


def _gif_frames(path):
    from PIL import Image

    im = Image.open(path)
    frames = []
    for k in range(im.n_frames):
        im.seek(k)
        frames.append(np.asarray(im.convert("RGB")))
    return im.size, im.info.get("duration"), frames


def _has_colour(frame, colour: str, min_pixels: int = 20) -> bool:
    from matplotlib.colors import to_rgb

    rgb = np.round(np.asarray(to_rgb(colour)) * 255)
    return int(np.sum(np.all(np.abs(frame.astype(float) - rgb) <= 2, axis=-1))) >= min_pixels


def test_knee_inset_drawing_is_the_linkage_in_the_femur_frame(p):
    phi = np.deg2rad([-5.0, 0.0, 20.0, 60.0])
    k = {key: np.asarray(v) for key, v in plots.knee_inset_drawing(phi, p, "fourbar").items()}
    pts = {key: np.asarray(v) for key, v in fourbar.points(phi, p).items()}
    for n, ((a, b), _, _) in enumerate(plots._LINK_STYLE.values()):
        np.testing.assert_allclose(k["links"][:, n, 0], pts[a], atol=LINK_TOL)
        np.testing.assert_allclose(k["links"][:, n, 1], pts[b], atol=LINK_TOL)
    lengths = np.linalg.norm(k["links"][..., 1, :] - k["links"][..., 0, :], axis=-1)
    np.testing.assert_allclose(lengths, np.tile([float(p.b1), float(p.b2), float(p.b3), float(p.b4)], (4, 1)))
    np.testing.assert_allclose(k["tibia"][:, 0], pts["Pt"], atol=LINK_TOL)
    np.testing.assert_allclose(k["flexion"], -np.asarray(fourbar.theta_t_rel(phi, p)), atol=1e-14)
    # the pin knee: the tibia turns by theta_k about the JK knee point (the ICR at phi = 0)
    pin = {key: np.asarray(v) for key, v in plots.knee_inset_drawing(phi, p, "pin").items()}
    np.testing.assert_allclose(pin["tibia"][:, 0], np.tile(np.asarray(fourbar.icr(0.0, p)), (4, 1)))
    stub = pin["tibia"][:, 1] - pin["tibia"][:, 0]
    np.testing.assert_allclose(np.arctan2(-stub[:, 0], -stub[:, 1]), phi, atol=1e-12)
    np.testing.assert_allclose(pin["flexion"], phi)
    assert "links" not in pin


def test_frame_times_are_real_time_until_the_frame_cap():
    runs = {
        "pin": (dict(t=np.linspace(0.0, 1.0, 11)), None),
        "fourbar": (dict(t=np.linspace(0.0, 0.5, 6)), None),
    }
    np.testing.assert_allclose(plots._frame_times(runs, 20, 100), np.arange(21) / 20)  # to the longer walk
    np.testing.assert_allclose(plots._frame_times(runs, 20, 5), np.linspace(0.0, 1.0, 5))


def test_walks_animation_puts_both_walkers_side_by_side(p, tmp_path):
    runs = {"pin": (_synthetic_traj(0.3), p), "fourbar": (_synthetic_traj(0.2), p)}  # the 4B walk ends first
    path = plots.walks_animation(runs, tmp_path / ".walk.123.tmp.gif", fps=10)
    data = path.read_bytes()
    assert data.startswith(b"GIF89a") and len(data) < MAX_GIF_BYTES
    (width, height), duration, frames = _gif_frames(path)
    panel = [round(s * plots.GIF_DPI) for s in plots.GIF_FIGSIZE]
    assert (width, height) == (2 * panel[0], panel[1]) and panel[0] >= MIN_GIF_WIDTH
    assert len(frames) == 4 and duration == 100  # 0.3 s at 10 frames/s, real time
    left, right = frames[-1][:, : panel[0]], frames[-1][:, panel[0] :]
    links = [c for _, c, _ in plots._LINK_STYLE.values()]
    assert all(_has_colour(right, c) for c in links), "the four-bar's links are drawn (inset)"
    only_links = set(links) - set(plots.KNEE_COLOURS.values()) - {plots.GRF_COLOUR}  # b1 and b4
    assert only_links and not any(_has_colour(left, c) for c in only_links), "the pin panel has no linkage"
    assert _has_colour(left, plots.KNEE_COLOURS["pin"]) and _has_colour(right, plots.KNEE_COLOURS["fourbar"])
    assert not np.array_equal(frames[0], frames[-1])  # the camera follows the walker


def test_walk_animation_keeps_its_signature_and_writes_one_panel(p, tmp_path):
    path = plots.walk_animation(
        _synthetic_traj(0.1, n=3), p, "fourbar", tmp_path / "walk_fourbar.tmp", fps=10
    )
    (width, height), duration, frames = _gif_frames(path)
    assert path.read_bytes().startswith(b"GIF89a")  # GIF whatever the file name says
    assert width >= MIN_GIF_WIDTH and (width, height) == tuple(
        round(s * plots.GIF_DPI) for s in plots.GIF_FIGSIZE
    )
    assert len(frames) == 2 and duration == 100
