"""optimize.front: the trade-off front's weightings, boundary, Pareto summary, table, figure and CLI.

The fast tests use made-up verification rows. The end-to-end front (two weightings, two Adam
iterations each, a two-slope verification) is ``slow``: it compiles the periodic-gait solver, the
objective, the value-and-gradient program and the protocol walks (on the 2-core CPU the same front
as a command took 5.6 min on a cold compilation cache, 4.4 min of it compiling: docs/testing.md),
which the CI budget (6 min for the whole suite) cannot hold.
"""

import json
import math

import numpy as np
import pytest

from optimize import cli_front, front


def _row(b, impact, rho, loss, walked=-0.3):
    return dict(
        b1=b[0],
        b2=b[1],
        b3=b[2],
        b4=b[3],
        theta_bt_deg=60.0,
        impact=impact,
        impact_max=impact * 0.99,
        rho=rho,
        descriptors=dict(grf_raw=500.0, grf_loading=200.0),
        loss_of_stability=loss,
        last_walked=dict(slope_deg=walked),
        walk=dict(steps=100),
    )


def test_weights_scale_both_terms_by_table_i():
    w = front.weights(0.25, force0=4.0, rho0=0.5)  # the rigid-comparable force by default
    assert w == dict(w_impact=0.0, w_rigid=0.75 / 4.0, w_efficiency=0.25 / 0.5)
    w = front.weights(0.25, force0=4.0, rho0=0.5, force="impact")
    assert w == dict(w_impact=0.75 / 4.0, w_rigid=0.0, w_efficiency=0.25 / 0.5)
    # at Table I every weighting's objective (without penalties) is 1
    for a in front.DEFAULT_ALPHAS:
        w = front.weights(a, 4.0, 0.5)
        assert (w["w_impact"] + w["w_rigid"]) * 4.0 + w["w_efficiency"] * 0.5 == pytest.approx(1.0)
    assert (
        front.DEFAULT_ALPHAS[0] == 0.0 and front.DEFAULT_ALPHAS[-1] == 1.0 and len(front.DEFAULT_ALPHAS) == 8
    )


def test_boundary_is_the_shallowest_stable_slope_refined_where_there_is_a_bracket():
    coarse = _row((0.018,) * 4, 4.0, 0.4, dict(slope_deg=-0.28, last_stable_deg=-0.3, how="fold"))
    coarse["continuation"] = [dict(slope_deg=s) for s in (-0.35, -0.3, -0.25, -0.2)]
    b = front.boundary(coarse)
    assert (b["slope_deg"], b["next_deg"], b["how"]) == (-0.3, -0.25, "fold")
    assert b["cot"] == pytest.approx(math.sin(math.radians(0.3)))
    coarse["refined"] = dict(stable_deg=-0.27, unstable_deg=-0.26, how="Neimark-Sacker")
    b = front.boundary(coarse)
    assert (b["slope_deg"], b["next_deg"], b["how"]) == (-0.27, -0.26, "Neimark-Sacker")
    assert front.boundary({})["slope_deg"] is None


def test_refine_boundary_brackets_the_loss_on_the_fine_grid(monkeypatch):
    """On a stand-in continuation whose gait is stable up to -0.27 deg: the bracket (-0.27, -0.26),
    followed from the last stable coarse slope's gait in 0.01 deg steps."""
    from jaxwalk import continuation

    calls = []

    def follow(p, config, slopes, x0, stream=None, until=None):
        calls.append((list(slopes), np.asarray(x0)))
        rho = lambda s: 0.5 if s <= -0.27 + 1e-9 else 1.3  # noqa: E731
        out = []
        for s in slopes:
            out.append(dict(slope_deg=s, converged=True, spectral_radius=rho(s), stability="NS"))
            if until(out[-1]):
                break
        return out

    monkeypatch.setattr(continuation, "follow_gait", follow)
    g = lambda s, r: dict(slope_deg=s, converged=True, spectral_radius=r, x=[s] * 10)  # noqa: E731
    recs = [g(-0.35, 0.3), g(-0.3, 0.5), g(-0.25, 1.6), g(-0.2, 2.0)]
    ref = front.refine_boundary(None, None, recs)
    # the inner slopes of the bracket (-0.3, -0.25), from -0.3's gait; the follow stops at -0.26
    assert calls[0][0] == [-0.29, -0.28, -0.27, -0.26] and calls[0][1][0] == -0.3
    assert (ref["stable_deg"], ref["unstable_deg"], ref["how"]) == (-0.27, -0.26, "NS")
    assert [r[0] for r in ref["rows"]] == [-0.29, -0.28, -0.27, -0.26]
    # stable on every inner slope: the bracket's unstable end is the coarse record itself
    coarse = dict(g(-0.26, 1.6), stability="coarse")
    ref = front.refine_boundary(None, None, [g(-0.3, 0.5), g(-0.28, 0.5), coarse])
    assert calls[-1][0] == [-0.27]
    assert (ref["stable_deg"], ref["unstable_deg"], ref["how"]) == (-0.27, -0.26, "coarse")
    assert front.refine_boundary(None, None, [g(-0.3, 0.5), g(-0.25, 0.6)]) is None  # stable throughout
    assert front.refine_boundary(None, None, [g(-0.3, 1.5)]) is None  # never stable


def _front():
    def pt(alpha, impact, bd, rigid):
        row = _row((0.018, 0.019, 0.0077, 0.018), impact, 0.4, dict(slope_deg=None, last_stable_deg=bd))
        row["refined"] = dict(stable_deg=bd, unstable_deg=bd + 0.01, how="NS")
        row["rigid_n"] = rigid
        row["rigid_check"] = dict(force=rigid / (1.002 if rigid < 100 else 1.0))  # the independent walk
        return front._point(row, 4.0, 100.0) | {"alpha": alpha, "total_s": 10.0}

    return dict(
        settings=dict(slope_deg=-0.4, force="rigid"),
        table_i=pt(None, 4.0, -0.28, 100.0) | {"alpha": None},
        points=[
            pt(0.0, 3.9, -0.29, 120.0),
            pt(0.5, 3.95, -0.27, 105.0),
            pt(1.0, 4.1, -0.25, 80.0),
            dict(alpha=0.7, failure="fell"),
        ],
    )


def test_summary_finds_designs_better_on_both_axes_and_the_pareto_set():
    f = _front()
    s = front.summary(f)
    assert s["beats_table_i_on_both"] == [0.5]  # lower impact and a shallower boundary
    # 0.0: lowest impact; 0.5 and 1.0 trade; Table I is dominated by 0.5
    assert s["pareto"] == [0.0, 0.5, 1.0]
    # on the rigid-comparable force axis: 1.0 has less force and a shallower boundary; 0.0 and 0.5 more
    # force, 0.5 a shallower boundary than Table I but dominated by 1.0, 0.0 by Table I
    assert s["beats_table_i_on_both_rigid"] == [1.0] and s["pareto_rigid"] == [1.0]
    f["points"][1]["boundary_deg"] = -0.30  # now nothing beats Table I on both
    s = front.summary(f)
    assert s["beats_table_i_on_both"] == [] and "table_i" in s["pareto"]
    for p in f["points"][:3] + [f["table_i"]]:  # a point without the force is left out of that axis
        p["rigid"] = p["rigid_rel"] = None
    f["points"][2]["rigid"] = 80.0
    s = front.summary(f)
    assert s["beats_table_i_on_both_rigid"] == [] and s["pareto_rigid"] == [1.0]


def test_table_and_figure(tmp_path):
    f = _front()
    f["summary"] = front.summary(f)
    text = front.front_table(f)
    lines = text.splitlines()
    head = "| design | alpha | b1, b2, b3, b4 [mm] | rigid-comparable force [N] (vs Table I), optimised |"
    assert lines[0].startswith(head)
    assert "| Table I |" in lines[2] and "18.00, 19.00, 7.70, 18.00" in lines[2]
    assert "-2.50 %" in text and "fell" in text and "Beats Table I on both axes: alpha 0.500." in text
    assert "| 80.0 (-20.0 %) |" in lines[5] and "| 100.0 (+0.0 %) |" in lines[2]
    assert "rigid-comparable force as the force axis: beats Table I on both: alpha 1.000" in text
    assert all(line.count("|") == lines[0].count("|") for line in lines[:7])
    assert "`jaxwalk.impact.gait_rigid_force`): within 0.20 % on all 4 verified designs" in text
    # a front that optimised the compliant peak (and one written before the setting) puts it first
    f["settings"]["force"] = "impact"
    head = "| design | alpha | b1, b2, b3, b4 [mm] | impact [W] (vs Table I), optimised"
    assert front.front_table(f).startswith(head)
    front.plot_front(f, tmp_path / "front.png")
    assert (tmp_path / "front.png").stat().st_size < 200_000


@pytest.mark.parametrize(
    "kw,match",
    [
        (dict(alphas=(0.0, 1.5)), "alphas"),
        (dict(alphas=()), "alphas"),
        (dict(slope_deg=0.5), "slope_deg"),
        (dict(iters=0), "iters"),
        (dict(walk_steps=2.5), "walk_steps"),
        (dict(slopes_deg=()), "slopes_deg"),
        (dict(lr=0.0), "lr"),
        (dict(force="peak"), "force"),
    ],
)
def test_bad_settings_are_named(kw, match):
    with pytest.raises(ValueError, match=match):
        front.FrontSettings(**kw)


def test_default_verification_slopes_run_to_a_tenth_of_a_degree():
    assert front.FrontSettings().verification_slopes() == [-0.4, -0.35, -0.3, -0.25, -0.2, -0.15, -0.1]
    assert front.FrontSettings(slopes_deg=(-0.4, -0.3)).verification_slopes() == [-0.4, -0.3]


def test_cli_rejects_bad_flags_before_simulating(tmp_path, capsys):
    out = tmp_path / "f"
    assert cli_front.main(["--alphas", "0", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "alphas" in err and len(err.strip().splitlines()) == 1 and not out.exists()
    assert cli_front.main(["--lr", "0", "--out", str(out)]) == 2
    assert "--lr" in capsys.readouterr().err


@pytest.mark.slow
def test_a_short_front_runs_end_to_end(tmp_path):
    """Two weightings (rigid-comparable force only, spectral radius only), two Adam iterations each,
    verified on two slopes with 3-step protocol walks: every output written, each weighting lowers
    its own objective, and the table and summary are those of the points."""
    from jaxwalk.io import enable_compilation_cache

    enable_compilation_cache()
    s = front.FrontSettings(alphas=(0.0, 1.0), iters=2, slopes_deg=(-0.4, -0.35), walk_steps=3)
    f = front.run_front(s, tmp_path, stream=False)
    assert {p.name for p in tmp_path.iterdir()} >= {"front.json", "front.md", "front.png", "log_0.jsonl"}
    saved = json.loads((tmp_path / "front.json").read_text())
    assert len(saved["points"]) == 2 and saved["summary"] == f["summary"]
    ti = f["table_i"]
    for p in f["points"]:
        assert "failure" not in p, p
        log = [
            json.loads(line)
            for line in (tmp_path / f"log_{f['points'].index(p)}.jsonl").read_text().splitlines()
        ]
        assert [h["ok"] for h in log] == [True, True]
        assert log[1]["objective"] < log[0]["objective"] == pytest.approx(1.0, abs=1e-9)
        assert p["boundary_deg"] is not None and p["walk_steps"] == 3
    force_only, rho_only = f["points"]
    assert force_only["rigid"] < ti["rigid"] and rho_only["rho"] < ti["rho"]
    # the rigid-comparable force of every verified gait (a plastic stiff contact: tens of N at 2 ms),
    # the objective's 5 ms walk from the section within 1 % of the independent walk from mid-swing
    for p in [ti, *f["points"]]:
        assert "failure" not in p["verification"]["rigid_check"], p["verification"]["rigid_check"]
        assert 20.0 < p["rigid"] < 300.0, p["rigid"]
        assert p["rigid"] == pytest.approx(p["rigid_check"], rel=1e-2)
    assert np.isfinite(ti["impact"]) and ti["impact_rel"] == pytest.approx(1.0)


def test_table_without_verification_has_no_boundary_columns_filled():
    """``--no-verify``: Table I and the points carry only the objectives."""
    f = dict(
        settings=dict(slope_deg=-0.4),
        table_i=dict(impact=4.0, rho=0.4),
        points=[dict(alpha=0.0, impact=3.9, rho=0.41, impact_rel=0.975, total_s=5.0)],
        summary=None,
    )
    lines = front.front_table(f).splitlines()
    assert len(lines) == 4 and "| Table I | - | - | 4.0000 | - | 0.4000 | - |" in lines[2]
    assert "3.9000 (-2.50 %)" in lines[3] and lines[3].count("| - |") >= 2


def test_run_front_shares_evaluations_and_verifies_each_design_once(monkeypatch, tmp_path):
    """The front's bookkeeping on stand-ins for the gait solver, the Adam run and the verification:
    all weightings get the one evaluation cache; two weightings that end on the same design and gait
    share one verification, their objectives re-weighed; every point, the counts and the files are
    written."""
    import types

    import jax.numpy as jnp

    from jaxwalk.presets import default_params
    from optimize import loop, objectives, report

    x0 = np.linspace(0.0, 0.9, 10)
    gait = types.SimpleNamespace(x=jnp.asarray(x0), spectral_radius=jnp.asarray(0.4))
    ev0 = types.SimpleNamespace(
        ok=jnp.asarray(True), impact=jnp.asarray(4.0), rigid=jnp.asarray(1.5), gait=gait
    )
    monkeypatch.setattr(objectives, "followed_guess", lambda *a, **k: x0)
    monkeypatch.setattr(objectives, "evaluate", lambda *a, **k: ev0)
    caches, verified = [], []
    # alpha 1 ends 1e-9 from alpha 0.5 (Adam's eps does that): one design; alpha 0.25 2e-6 away: not
    ends = {0.0: [0.3] * 4, 0.25: [-0.25 + 2e-6] * 4, 0.5: [-0.25] * 4, 1.0: [-0.25 + 1e-9] * 4}

    def run(base, config, par, spec, x, *, settings, log_path, stream, cache):
        caches.append(cache)
        alpha = float(spec.w_efficiency) * 0.4
        log_path.write_text("{}\n")
        ev = types.SimpleNamespace(impact=jnp.asarray(4.0 - alpha), rigid=jnp.asarray(1.5 - alpha), gait=gait)
        return loop.Result(np.asarray(ends[round(alpha, 6)]), ev, [{}], "budget", 1.0)

    def verify(z, base, par, config, x, *, spec, n_steps, slopes_deg, stream):
        verified.append(np.asarray(z).tolist())
        loss = dict(last_stable_deg=-0.3, how="NS")
        row = _row((0.018, 0.019, 0.0077, 0.018), 4.0 + float(np.sum(z)), 0.4, loss)
        row["rigid"] = 1.5 + float(np.sum(z))  # [body weights]
        return row | dict(clearance_soft=1e-3, continuation=[], objective=-1.0, x=x0.tolist(), period=0.8)

    rigid_calls = []

    def rigid_force(p, config, x, period):
        rigid_calls.append(x)
        assert period == 0.8
        return dict(force=100.0 - 10.0 * len(rigid_calls))

    monkeypatch.setattr(loop, "run", run)
    monkeypatch.setattr(report, "verify", verify)
    monkeypatch.setattr(front, "refine_boundary", lambda *a: None)
    monkeypatch.setattr(front, "rigid_force", rigid_force)
    alphas = (0.0, 0.25, 0.5, 1.0)
    s = front.FrontSettings(alphas=alphas, iters=2, slopes_deg=(-0.4, -0.35), walk_steps=3)
    f = front.run_front(s, tmp_path, stream=False)
    assert len(caches) == 4 and all(c is caches[0] for c in caches)
    # Table I, alphas 0, 0.25 and 0.5; alpha 1 shares alpha 0.5's
    assert verified == [[0.0] * 4, [0.3] * 4, [-0.25 + 2e-6] * 4, [-0.25] * 4]
    p05, p1 = f["points"][2], f["points"][3]
    assert p1["verification"].get("shared") and not p05["verification"].get("shared")
    assert p1["b_mm"] == p05["b_mm"] and p1["impact"] == p05["impact"]
    # the rigid-comparable force: the verification's, in N, relative to Table I's; its independent
    # check walked once per verified design, from its gait
    w = float(default_params(-0.4).weight())
    assert f["table_i"]["rigid"] == pytest.approx(1.5 * w) and f["table_i"]["rigid_rel"] == pytest.approx(1.0)
    assert p05["rigid"] == pytest.approx(0.5 * w) and p05["rigid_rel"] == pytest.approx(0.5 / 1.5)
    assert len(rigid_calls) == 4 and rigid_calls[0] == x0.tolist()
    assert f["table_i"]["rigid_check"] == 90.0 and p05["rigid_check"] == 60.0
    assert p1["rigid"] == p05["rigid"]
    # alpha 1: the objective of the shared row re-weighed, rho / rho_TI = 1 (Table I's 0.4)
    assert p1["verification"]["objective"] == pytest.approx(1.0)
    assert f["evaluations"] == dict(solved=0, reused=0)
    saved = json.loads((tmp_path / "front.json").read_text())
    assert len(saved["points"]) == 4
    assert (tmp_path / "front.md").exists() and (tmp_path / "front.png").exists()
