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
