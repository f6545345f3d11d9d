"""The numbers behind paper Fig. 4 and the figure builders of jaxwalk.plots."""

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
