"""``jaxwalk reproduce --quick`` writes every figure and a REPORT.md row for every claim."""

import json

from jaxwalk import cli, reproduce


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
    monkeypatch.setattr(reproduce, "settings", lambda q: quick)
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
