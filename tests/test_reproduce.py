"""``jaxwalk reproduce --quick`` writes every figure and a REPORT.md row for every claim."""

import json

import numpy as np

from jaxwalk import cli, impact, reproduce


def test_reproduce_quick_writes_all_figures_and_every_claim(tmp_path, capsys):
    out = tmp_path / "rep"
    assert cli.main(["reproduce", "--quick", "--out", str(out)]) == 0
    for name in reproduce.FIG_NAMES:
        assert (out / name).stat().st_size > 5_000, name
    text = (out / "REPORT.md").read_text()
    rows = json.loads((out / "report.json").read_text())["rows"]
    assert [r["claim"] for r in rows] == list(reproduce.CLAIMS)
    for r in rows:
        assert f"| {r['claim']} |" in text
        assert r["agreement"] in ("yes", "partly", "no", "not computed")
        assert r["paper"] and r["jaxwalk"] and r["why"]
        assert "nan" not in r["jaxwalk"].lower(), r
    # the quick run cannot decide the stability claims, and says so
    assert {r["agreement"] for r in rows if r["claim"].startswith("last stable")} == {"not computed"}


def test_floquet_text_says_where_and_how_stability_is_lost():
    from jaxwalk.reproduce import floquet_text

    crossing = dict(slope_deg=-0.45, last_stable_deg=-0.5, how="unstable: a multiplier beyond -1", cot=0.0079)
    assert floquet_text(crossing) == "|lambda|max crosses 1 at -0.450 deg (unstable: a multiplier beyond -1)"
    lost = dict(
        slope_deg=None, last_stable_deg=-0.6, how="the periodic gait was lost at -0.400 deg", cot=None
    )
    assert (
        floquet_text(lost)
        == "last stable periodic gait at -0.60 deg (the periodic gait was lost at -0.400 deg)"
    )
    never = dict(slope_deg=None, last_stable_deg=None, how="no converged gait", cot=None)
    assert floquet_text(never) == "no stable periodic gait (no converged gait)"


def test_variant_columns_fill_the_walk_claims_and_say_what_was_not_computed(tmp_path, monkeypatch):
    """The full run's extra columns (here the quick run with one variant: the stiff contact, which
    reuses the compiled walks): a cell for every claim, a value for the walk claims."""
    quick = reproduce.settings(True)
    quick.variants = True
    quick.rigid_limit = True
    monkeypatch.setattr(reproduce, "settings", lambda q: quick)
    # the stiff-limit study (40 s of dense walks, tests/test_impact.py) replaced by its measured numbers:
    # this test checks how the report carries them
    ks, delays = [1e9, 1e10], [1e-3, 2e-3, 3e-3, 5e-3, 10e-3]
    pin = np.array([[109.8, 52.9, 52.5, 52.6, 52.8], [97.4, 52.7, 52.5, 52.5, 52.6]])
    fb = np.array([[225.3, 91.0, 61.0, 53.1, 52.9], [215.7, 88.5, 60.3, 53.0, 52.8]])
    canned = dict(
        ks=ks,
        delays=delays,
        c_ground=1000.0,
        change={k: np.abs(f[1] - f[0]) / f[1] for k, f in (("pin", pin), ("fourbar", fb))},
        ratio=fb[1] / pin[1],
        default_c=10.0,
        default_restitution=0.25,
        **{
            k: dict(
                force=f,
                peak=np.array([12000.0, 17000.0]),
                v0=np.array([0.39, 0.39]),
                restitution=np.array([0.0026] * 2),
                status=["ok"] * 2,
            )
            for k, f in (("pin", pin), ("fourbar", fb))
        },
    )
    monkeypatch.setattr(impact, "rigid_limit", lambda p, c, stream=None: canned)
    full = reproduce.variants
    monkeypatch.setattr(reproduce, "variants", lambda p, c: dict(list(full(p, c).items())[:1]))
    out = tmp_path / "rep"
    assert cli.main(["reproduce", "--quick", "--out", str(out)]) == 0
    rows = json.loads((out / "report.json").read_text())["rows"]
    (name,) = rows[0]["variants"]
    assert name.startswith("stiff contact")
    for r in rows:
        cell = r["variants"][name]
        if r["claim"] in reproduce.WALK_CLAIMS:
            assert cell.endswith(("(yes)", "(partly)", "(no)")) and "nan" not in cell.lower(), r
        else:
            assert cell == "not computed (walks at -1 deg only)", r
    header = next(line for line in (out / "REPORT.md").read_text().splitlines() if line.startswith("| claim"))
    assert f"| jaxwalk, {name} |" in header
    grf = next(r for r in rows if r["claim"] == "GRF peak -64 %")
    assert "JK 52.7 N, 4B 88.5 N (+68 %)" in grf["jaxwalk"] and grf["agreement"] == "no", grf
    assert "plastic stiff limit" not in grf["variants"][name]  # the variants are walks only
    text = (out / "REPORT.md").read_text()
    assert "## Heel-strike force in the plastic stiff limit" in text
    assert "| 4B / JK (stiffest) | | 1.00 | 2.21 | 1.68 | 1.15 | 1.01 | 1.00 | |" in text
