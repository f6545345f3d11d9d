"""The efficiency-proxy study's bookkeeping (the study itself runs continuations: minutes per design)."""

import json

import numpy as np
import pytest

from optimize import efficiency_proxy as ep


def test_spearman_is_one_for_monotone_and_minus_one_for_reversed_orders():
    a = np.array([0.1, 0.5, 0.2, 0.9, 0.3])
    assert ep.spearman(a, np.exp(a)) == pytest.approx(1.0)
    assert ep.spearman(a, -(a**3)) == pytest.approx(-1.0)
    # ties share their mean rank; a constant input has no rank correlation
    assert ep._ranks([3.0, 1.0, 3.0]).tolist() == [1.5, 0.0, 1.5]
    assert np.isnan(ep.spearman([1.0, 1.0, 1.0], [1.0, 2.0, 3.0]))
    assert np.isnan(ep.spearman([1.0, 2.0], [1.0, 2.0]))


def _row(i, last, cross, rho):
    return {
        "design": i,
        "z": [0.0] * 4,
        "links": [0.018, 0.019, 0.008, 0.018],
        "shallowest_stable_deg": last,
        "how_lost": "unstable",
        "crossing_deg": cross,
        "rho(-0.6)": rho,
    }


def test_report_ranks_by_the_crossing_and_lists_designs_without_a_gait(tmp_path, capsys):
    rows = [_row(0, -0.3, -0.28, 0.2), _row(1, -0.4, None, 0.4), _row(2, -0.35, -0.33, 0.3)]
    rows.append({"design": 3, "z": [1.0] * 4, "links": [0.02] * 4, "error": "fell"})
    text = ep.report(rows)
    assert "no gait at -1 deg" in text and "| -0.280 |" in text
    # a smaller spectral radius at -0.6 deg goes with a shallower boundary here: correlation -1
    assert "- rho(-0.6): -1.000 (3 designs with a gait there)" in text
    path = tmp_path / "proxy.json"
    path.write_text(json.dumps(rows))
    assert ep.main(["--report", str(path)]) == 0
    assert "Spearman" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        ep.main(["--report", str(tmp_path / "missing.json")])


def test_study_writes_its_rows_after_every_design(tmp_path, monkeypatch):
    """With continuation.follow_gait replaced by a stand-in (the real one takes ~100 s per design):
    the rows are saved after each design, a design whose walk falls is a row with its error."""
    calls = []

    def follow(p, cfg, slopes, stream=None):
        calls.append(float(p.b4))
        if len(calls) == 2:
            raise ValueError("fell at step 3")
        saved = json.loads((tmp_path / "proxy.json").read_text()) if len(calls) > 1 else []
        assert len(saved) == len(calls) - 1  # what came before is already on disk
        return [
            dict(
                slope_deg=float(s),
                converged=True,
                spectral_radius=1.5 + s,
                multipliers=np.array([1.5 + s]),
                stability="stable" if s < -0.5 else "unstable: a multiplier beyond +1 (fold / saddle)",
            )
            for s in slopes
        ]

    monkeypatch.setattr(ep.continuation, "follow_gait", follow)
    rows = ep.study(3, 0.5, 0, stream=False, path=tmp_path / "proxy.json")
    assert [("error" in r) for r in rows] == [False, True, False]
    assert json.loads((tmp_path / "proxy.json").read_text())[1]["error"] == "fell at step 3"
    assert rows[0]["shallowest_stable_deg"] == pytest.approx(-0.55)
    assert rows[0]["crossing_deg"] == pytest.approx(-0.5)


def test_an_output_folder_that_is_a_file_is_a_clear_error(tmp_path, capsys):
    (tmp_path / "taken").write_text("")
    with pytest.raises(SystemExit):
        ep.main(["--designs", "1", "--out", str(tmp_path / "taken")])
    assert "--out: cannot create" in capsys.readouterr().err
