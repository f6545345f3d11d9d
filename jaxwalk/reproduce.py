"""``jaxwalk reproduce``: the paper's Figs. 3-8 and a REPORT.md of every claim, side by side.

What runs (``--quick`` in brackets; the quick run is for CI and checks that every figure and every
report row is produced, at reduced resolution):

1. Figs. 3-4 (the four-bar and d theta_k / d theta_t): autodiff, closed form, the paper's procedure.
2. Walks of both walkers at -1 deg from the initial state, 10 s [4 s] (13 [5] steps), output every
   5 ms: Figs. 5-6, and the Fig. 7 descriptors averaged over the last 4 [2] complete steps.
3. Periodic gaits of both walkers at -1 deg (Newton on the step map), Floquet multipliers and the energy
   identity [skipped: the two solvers trace and compile for ~2 min].
4. Fig. 8: slope continuation of the periodic gaits in 0.05 deg steps from -1 to -0.2 deg (full run:
   17 slopes; on the 0.2 deg grid of earlier runs the four-bar gait looked lost by -0.2 deg while it
   is followed, stable, to -0.30 deg) and the paper's protocol, steps walked out of 100 [10] on each
   slope, all slopes of a knee in one compiled call, each slope started from the previous slope's
   periodic gait (full) [3 slopes from the -1 deg initial state].

Every row of REPORT.md is built from a measured value; a value that was not computed (``--quick``) says
so instead of a number. The command (``jaxwalk reproduce``: flags, checks) is :mod:`jaxwalk.cli_reproduce`;
``p`` / ``config`` of the functions below change the walker (default: set A at -1 deg, WalkerConfig's).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from jaxwalk.impact import RIGID_DELAY

KNEES = ("pin", "fourbar")
LABEL = {"pin": "JK", "fourbar": "4B"}
FIG_NAMES = (
    "fig3_fourbar.png",
    "fig4_dthetak_dthetat.png",
    "fig5_phase.png",
    "fig6_knee.png",
    "fig7_descriptors.png",
    "fig8_slopes.png",
)
#: the claims REPORT.md has a row for (the tests check that each one is there)
CLAIMS = (
    "Fig. 4 singularity",
    "Fig. 5 gait shape",
    "Fig. 6 knee timing",
    "Fig. 7a forward velocity",
    "Fig. 7b step length",
    "Fig. 7c damped energy per step",
    "Fig. 7d swing foot clearance",
    "Fig. 7e GRF peak",
    "Fig. 7f elastic energy",
    "GRF peak -64 %",
    "elastic energy > 2x",
    "last stable slope JK -0.52 deg",
    "last stable slope 4B -0.39 deg",
    "COT gain 22 %",
)


def settings(quick: bool) -> SimpleNamespace:
    """Resolution of a full or quick run."""
    if quick:
        return SimpleNamespace(
            walk_s=4.0,
            steady_last=2,
            periodic=False,
            variants=False,
            rigid_limit=False,
            slopes=np.array([-1.0, -0.6, -0.3]),
            walk_n=10,
        )
    return SimpleNamespace(
        walk_s=10.0,
        steady_last=4,
        periodic=True,
        variants=True,
        rigid_limit=True,  # jaxwalk.impact.rigid_limit: ~50 s
        slopes=np.round(np.arange(-1.0, -0.199, 0.05), 3),  # the continuation's step: 0.05 deg
        walk_n=100,
    )


# ---------------------------------------------------------------------------------------------
# computations
# ---------------------------------------------------------------------------------------------


def knee_numbers(p) -> dict:
    """Fig. 4 at full extension: autodiff, closed form, the paper's procedure (1 deg and 0.01 deg)."""
    from jaxwalk import plots

    out = dict(
        autodiff=float(plots.rate_autodiff(0.0, p)), closed_form=float(plots.rate_closed_form_at_extension(p))
    )
    for step in (1.0, 0.01):
        phi, rate = plots.rate_paper_procedure(plots.paper_grid(step, (-2.0, 2.0)), p)
        out[f"paper_procedure_{step:g}deg"] = float(rate[np.argmin(np.abs(phi))])
    return out


def _walker(knee: str, p=None, config=None):
    """(params, config) of ``knee``: the default walker at -1 deg, or ``p`` and ``config`` with that knee."""
    import dataclasses

    from jaxwalk import presets
    from jaxwalk.params import WalkerConfig

    p = presets.default_params(-1.0) if p is None else p
    return p, WalkerConfig(knee=knee) if config is None else dataclasses.replace(config, knee=knee)


#: contact stiffness of the report's "stiff contact" column [N/m^1.5]: 10x the default. At 1e9 the walks
#: run, but the heel-strike rebound (benchmarks/README.md, Heel-strike force) splits steps: the pin walk's
#: per-step damped energies read 0.03 / 0.35 / 0.66 J in turn (their sum is right), so the descriptors
#: of single steps are not defined there
STIFF_K = 1e8
#: claims whose jaxwalk value comes from the -1 deg walks alone (the variant columns fill only these)
WALK_CLAIMS = CLAIMS[1:11]


def variants(p, config) -> dict:
    """The report's extra columns: name -> (params, config) of the same walker with one modelling choice
    changed: the contact 100x stiffer, and the other kneecap law (with its scuffing gate setting)."""
    import dataclasses

    other = (
        dict(kneecap_pull=False, scuff_gate=True)
        if config.kneecap_pull
        else dict(kneecap_pull=True, scuff_gate=False)
    )
    law = "push-only kneecap" if config.kneecap_pull else "paper's kneecap law"
    return {
        f"stiff contact (k_ground {STIFF_K:.0e})": (p.replace(k_ground=STIFF_K), config),
        law: (p, dataclasses.replace(config, **other)),
    }


def walk_descriptors(knee: str, t_final: float, last: int, stream, p=None, config=None) -> dict:
    """Walk ``t_final`` seconds at -1 deg from the initial state; descriptors, events, the trajectory."""
    from jaxwalk import events, initial
    from jaxwalk.gait import steady_state, step_descriptors
    from jaxwalk.runner import simulate_chunked

    p, cfg = _walker(knee, p, config)
    traj = simulate_chunked(p, initial.initial_state(p, knee), cfg, t_final, knee, stream)
    ns = SimpleNamespace(**traj)
    d = step_descriptors(ns, float(p.weight()))
    recs = events.step_events(ns)
    swing_to_knee = [r["knee_strike"] - r["start"] for r in recs[-last:] if np.isfinite(r["knee_strike"])]
    return dict(
        p=p,
        traj=traj,
        strikes=events.heel_strikes(ns),
        per_step=d,
        steady=steady_state(d, last),
        n_steps=events.count_steps(ns),
        knee_strike_after=float(np.mean(swing_to_knee)) if swing_to_knee else float("nan"),
        fell=bool(int(traj["status"][-1]) & ~1),
    )


def periodic_numbers(knee: str, stream, p=None, config=None) -> dict:
    """Periodic gait of the default walker at -1 deg (:func:`jaxwalk.summaries.gait_summary`)."""
    from jaxwalk import periodic
    from jaxwalk.summaries import gait_summary

    p, cfg = _walker(knee, p, config)
    print(f"[{knee}] periodic gait at -1 deg ...", file=stream, flush=True)
    g = periodic.solve(p, cfg)
    s = gait_summary(g, p, cfg, with_descriptors=True)
    s["gait"] = g
    return s


def slope_study(knee: str, slopes, n_steps: int, gait0, stream, p=None, config=None) -> dict:
    """Fig. 8 for one knee: followed periodic gaits (if ``gait0``) and steps walked per slope.

    Each slope's walk starts from the previous slope's periodic gait (:func:`jaxwalk.continuation.
    protocol_starts`); without ``gait0``, or when the first slope's gait was not found, from the
    walker's initial state.
    """
    import jax

    from jaxwalk import continuation, initial

    p, cfg = _walker(knee, p, config)
    out = dict(slopes=np.asarray(slopes, float))
    if gait0 is not None:
        gaits = continuation.follow_gait(p, cfg, slopes, x0=gait0.x, stream=stream)
        out["gaits"] = gaits
        out["loss"] = continuation.loss_of_stability(gaits)
    if gait0 is not None and gaits[0]["converged"]:
        q0, qd0 = continuation.section_states_to_q(continuation.protocol_starts(gaits), p, cfg, slopes)
    else:  # no gait to start from: every slope from the walker's initial state
        s0 = initial.initial_state(p, knee)
        q0 = np.repeat(np.asarray(s0.q)[None], len(slopes), axis=0)
        qd0 = np.repeat(np.asarray(s0.qd)[None], len(slopes), axis=0)
    start = time.perf_counter()
    print(
        f"[{knee}] walking {n_steps} steps on {len(slopes)} slopes (one compiled call, "
        f"{min(len(slopes), jax.local_device_count())} device(s)) ...",
        file=stream,
        flush=True,
    )
    out["walks"] = continuation.walk_slopes(p, cfg, slopes, q0, qd0, n_steps)
    out["walk_s"] = time.perf_counter() - start
    out["last_stable_walk"] = continuation.last_stable(out["walks"])
    return out


# ---------------------------------------------------------------------------------------------
# figures 7 and 8
# ---------------------------------------------------------------------------------------------

FIG7_PANELS = (  # (descriptor, title, unit, scale)
    ("speed", "(a) forward velocity", "m/s", 1.0),
    ("length", "(b) step length", "m", 1.0),
    ("damped", "(c) damped energy per step", "J", 1.0),
    ("clearance", "(d) swing foot clearance", "mm", 1e3),
    ("grf", "(e) GRF peaks: raw / loading", "N", 1.0),
    ("elastic", "(f) mean kneecap elastic energy", "mJ", 1e3),
)


def fig7(walks: dict):
    """Paper Fig. 7: bar charts of the steady-state descriptors, JK vs 4B (mean +- std over steps)."""
    from jaxwalk import plots

    fig = plots.new_figure((9.0, 5.0))
    axes = fig.subplots(2, 3)
    for ax, (name, title, unit, scale) in zip(axes.ravel(), FIG7_PANELS, strict=True):
        if name == "grf":
            for j, key in enumerate(("grf_raw", "grf_loading")):
                for i, knee in enumerate(KNEES):
                    m, s = walks[knee]["steady"][key]
                    ax.bar(3 * j + i, m, yerr=s, color=plots.KNEE_COLOURS[knee], alpha=1.0 - 0.4 * j)
            ax.set_xticks([0.5, 3.5], ["raw", "loading"])
        else:
            for i, knee in enumerate(KNEES):
                m, s = walks[knee]["steady"][name]
                ax.bar(i, m * scale, yerr=s * scale, color=plots.KNEE_COLOURS[knee])
            ax.set_xticks([0, 1], [LABEL[k] for k in KNEES])
        ax.set_title(title, fontsize=9)
        ax.set_ylabel(unit)
    return fig


def fig8(studies: dict):
    """Paper Fig. 8: steps walked vs slope (and, when followed, the spectral radius), with COT."""
    from jaxwalk import plots

    has_gaits = all("gaits" in s for s in studies.values())
    fig = plots.new_figure((6.5, 5.5 if has_gaits else 3.2))
    axes = fig.subplots(2 if has_gaits else 1, 1, squeeze=False)[:, 0]
    for knee, s in studies.items():
        sl = [w["slope_deg"] for w in s["walks"]]
        axes[0].plot(
            sl, [w["steps"] for w in s["walks"]], "o-", color=plots.KNEE_COLOURS[knee], label=LABEL[knee]
        )
        if has_gaits:
            g = [(r["slope_deg"], r["spectral_radius"]) for r in s["gaits"] if r["converged"]]
            if g:
                axes[1].plot(*zip(*g, strict=True), "o-", color=plots.KNEE_COLOURS[knee], label=LABEL[knee])
    axes[0].set_ylabel("steps walked")
    axes[0].legend()
    if has_gaits:
        axes[1].axhline(1.0, color="k", lw=0.8, ls="--")
        axes[1].set_ylabel("largest |Floquet multiplier|")
    ax = axes[-1]
    ax.set_xlabel("slope [deg]")
    top = axes[0].secondary_xaxis(
        "top",
        functions=(
            lambda a: np.sin(np.deg2rad(np.abs(a))),
            lambda c: -np.rad2deg(np.arcsin(np.clip(c, 0, 1))),
        ),
    )
    top.set_xlabel("COT = sin|slope|")
    return fig


# ---------------------------------------------------------------------------------------------
# the report
# ---------------------------------------------------------------------------------------------


def _fmt(v, spec=".3g"):
    return "not computed" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def _ratio(walks, key):
    a, b = walks["pin"]["steady"][key][0], walks["fourbar"]["steady"][key][0]
    return b / a if a else float("nan")


def floquet_text(loss: dict) -> str:
    """Report text of :func:`jaxwalk.continuation.loss_of_stability`'s result."""
    if loss["slope_deg"] is not None:
        return f"|lambda|max crosses 1 at {loss['slope_deg']:+.3f} deg ({loss['how']})"
    last = loss["last_stable_deg"]
    where = f"last stable periodic gait at {last:+.2f} deg" if last is not None else "no stable periodic gait"
    return f"{where} ({loss['how']})"


def _grid_step(slopes) -> float | None:
    s = np.asarray(slopes, float)
    return float(np.max(np.abs(np.diff(s)))) if s.size > 1 else None


def report_rows(r: dict) -> list[dict]:
    """One row per claim in :data:`CLAIMS`: paper, jaxwalk, agreement, why; with ``r["variants"]`` (name ->
    walks of a variant walker) also ``variants``: name -> that walker's value and agreement (the claims of
    :data:`WALK_CLAIMS`; the others say they were not computed)."""
    rows = _rows(r)
    for name, walks in r.get("variants", {}).items():
        vrows = _rows(dict(r, walks=walks, periodic={}, quick=True, rigid_limit=None))
        for row, v in zip(rows, vrows, strict=True):
            cell = (
                f"{v['jaxwalk']} ({v['agreement']})"
                if row["claim"] in WALK_CLAIMS
                else "not computed (walks at -1 deg only)"
            )
            row.setdefault("variants", {})[name] = cell
    return rows


def _grf_agreement(ratio: float) -> str:
    """The -64 % claim's rule: 4B / JK within 0.15 of the paper's 0.36 agrees, any reduction partly."""
    return "yes" if abs(ratio - 0.36) < 0.15 else "partly" if ratio < 1 else "no"


def _rows(r: dict) -> list[dict]:
    kn, w, quick = r["knee"], r["walks"], r["quick"]
    per = r.get("periodic", {})
    rows = []

    def row(claim, paper, ours, agree, why):
        rows.append(dict(claim=claim, paper=paper, jaxwalk=ours, agreement=agree, why=why))

    row(
        "Fig. 4 singularity",
        "|d theta_k / d theta_t| = 0 at theta_k = 0 (locally zero knee stiffness at heel strike)",
        f"mechanism: {kn['autodiff']:.4f} (autodiff) = {kn['closed_form']:.4f} ((b4 - b3)/b4); the paper's "
        f"finite differences of eq. (7): {kn['paper_procedure_1deg']:.4f} (1 deg grid), "
        f"{kn['paper_procedure_0.01deg']:.2e} (0.01 deg grid)",
        "no",
        "the zero is an artefact of eq. (7): its atan2 has a branch cut exactly at phi = 0 for b3 < b4, "
        "and a central difference across it gives ~h/pi; the mechanism's rate there is finite, non-zero.",
    )
    walked = {k: w[k]["n_steps"] for k in KNEES}
    if per:
        ours = "; ".join(
            f"{LABEL[k]}: periodic gait residual {per[k]['residual']:.1e}, spectral radius "
            f"{per[k]['spectral_radius']:.3f} ({per[k]['stability']})"
            for k in KNEES
        )
        ok = all(per[k]["converged"] and per[k]["spectral_radius"] < 1 for k in KNEES)
    else:
        ours = "; ".join(f"{LABEL[k]}: walked {walked[k]} steps from the initial state" for k in KNEES)
        ok = all(not w[k]["fell"] for k in KNEES)
    row(
        "Fig. 5 gait shape",
        "closed phase portraits of theta_f and theta_t: a stable periodic gait for both knees at -1 deg",
        ours + " (fig5_phase.png)",
        "yes" if ok else "no",
        "compared by shape only (the paper gives no numbers); stability is checked exactly by the Floquet "
        "multipliers in the full run." + (" Quick run: walks only." if quick else ""),
    )
    ds = {k: w[k]["steady"]["double_stance"][0] for k in KNEES}
    per_s = {k: w[k]["steady"]["period"][0] for k in KNEES}
    ks = {k: w[k]["knee_strike_after"] for k in KNEES}
    timing_ok = all(abs(per_s[k] - 0.75) < 0.1 and abs(ks[k] - 0.5) < 0.1 for k in KNEES)
    row(
        "Fig. 6 knee timing",
        "swing 0.75 s, knee strike ~0.5 s into the swing, no double stance",
        "; ".join(
            f"{LABEL[k]}: step {per_s[k]:.3f} s, knee strike {ks[k]:.3f} s after heel strike, double stance "
            f"{100 * ds[k]:.2f} %"
            for k in KNEES
        ),
        "yes" if timing_ok else "partly",
        "set A (scaled to 6 kg, 0.6 m) was chosen by this timing (PARAMETERS.md); double stance is the "
        "compliant contact's impact overlap only.",
    )
    fig7_claims = (
        ("Fig. 7a forward velocity", "speed", "almost identical for JK and 4B", "m/s", 1.0),
        ("Fig. 7b step length", "length", "almost identical for JK and 4B", "m", 1.0),
        ("Fig. 7c damped energy per step", "damped", "almost identical for JK and 4B", "J", 1.0),
        ("Fig. 7d swing foot clearance", "clearance", "smaller for 4B", "mm", 1e3),
        ("Fig. 7e GRF peak", "grf_loading", "4B 64 % below JK", "N", 1.0),
        ("Fig. 7f elastic energy", "elastic", "4B more than twice JK", "mJ", 1e3),
    )
    for claim, key, paper, unit, sc in fig7_claims:
        a, b = w["pin"]["steady"][key][0] * sc, w["fourbar"]["steady"][key][0] * sc
        rat = b / a if a else float("nan")
        if key in ("speed", "length", "damped"):
            agree = "yes" if abs(rat - 1) < 0.05 else "partly" if abs(rat - 1) < 0.15 else "no"
            why = "both legs have the same mass distribution at full extension (tested): the pendulum "
            why += "dynamics match."
            why = why if agree == "yes" else why + " The knee transmission changes the swing."
        elif key == "clearance":
            agree = "yes" if 0 < b < a else "partly" if b < a else "no"
            why = "the four-bar's moving ICR changes the swing leg's effective length."
            if b <= 0:
                why += (
                    " The 4B swing foot passes below ground level: its contact is switched off while its "
                    "knee is flexed (the scuffing rule of rigid passive walkers, docs/model.md), which the "
                    "rigid model's foot would not need."
                )
        elif key == "grf_loading":
            raw = _ratio(w, "grf_raw")
            agree = _grf_agreement(rat)
            why = (
                f"raw impact peak ratio {raw:.2f}; compliant contact spreads the heel-strike impulse over "
                "~1 ms, so neither peak is the rigid model's post-impact multiplier (see the GRF row)."
            )
        else:
            agree = "yes" if rat > 2 else "partly" if rat > 1 else "no"
            why = "the 4B kneecap acts on phi, which moves (b4 - b3)/b4 = 0.57 times as fast as theta_t at "
            why += "full extension: the same k, c make a softer effective stop."
        row(claim, paper, f"JK {a:.4g} {unit}, 4B {b:.4g} {unit} (4B/JK = {rat:.2f})", agree, why)
    raw, load = _ratio(w, "grf_raw"), _ratio(w, "grf_loading")
    ours = f"raw (impact) peak {100 * (raw - 1):+.0f} %, loading peak {100 * (load - 1):+.0f} %"
    agree = _grf_agreement(load)
    why = (
        "jaxwalk's contact is compliant (Hunt-Crossley, k = 1e7 N/m^1.5): the raw peak grows with stiffness "
        "and the loading peak (after the impact compression) is sampled coarsely and does not converge "
        "with stiffness: with the default damping (c_ground 10 s/m) its stiff limit is an impact with "
        "restitution 0.25, not the rigid model's plastic one (docs/model.md, Heel-strike force)."
    )
    rl = r.get("rigid_limit")
    if rl:
        d = list(rl["delays"])
        j = d.index(RIGID_DELAY)
        rat = float(rl["ratio"][j])
        ours += (
            f"; plastic stiff limit (c_ground {rl['c_ground']:g} s/m, k_ground {rl['ks'][-1]:.0e}), force "
            f"{1e3 * RIGID_DELAY:g} ms after the strike: JK {rl['pin']['force'][-1][j]:.1f} N, 4B "
            f"{rl['fourbar']['force'][-1][j]:.1f} N ({100 * (rat - 1):+.0f} %)"
        )
        agree = _grf_agreement(rat)
        e0 = rl["default_restitution"]
        why = (
            f"rigid-comparable force: a plastic stiff contact's, {1e3 * RIGID_DELAY:g} ms after the strike, "
            "the earliest delay at which it settles as the contact stiffens (section below); the four-bar's "
            "stance knee is then still hyperextending into its kneecap, the pin's is done within 1 ms. "
            f"The default contact (c_ground {rl['default_c']:g} s/m) meets the heel with restitution "
            f"{e0:.2f}, so its peaks (raw, loading) move with stiffness and are no rigid model's; a real "
            "foot's pad, compliant over millimetres, is nearer the default contact's raw peaks than this "
            "limit."
        )
    row(
        "GRF peak -64 %",
        "4B peak GRF 64 % below JK (rigid contact: the normal multiplier right after heel strike)",
        ours,
        agree,
        why,
    )
    el = _ratio(w, "elastic")
    row(
        "elastic energy > 2x",
        "4B stores more than twice JK's mean kneecap elastic energy",
        f"4B/JK = {el:.2f}",
        "yes" if el > 2 else "partly" if el > 1 else "no",
        "same kneecap k, c on both knees; the four-bar's transmission makes the 4B stop softer.",
    )
    st = r["slopes"]
    for k, paper_deg in (("pin", -0.52), ("fourbar", -0.39)):
        s = st[k]
        lw = s["last_stable_walk"]
        ours = f"paper protocol ({s['n_steps']} steps): " + (
            f"{lw['slope_deg']:+.2f} deg" if lw else "none stable"
        )
        ours += f" on slopes {s['slopes'][0]:+.2f}..{s['slopes'][-1]:+.2f} deg"
        val = lw["slope_deg"] if lw else None
        if "loss" in s:
            ours += "; Floquet: " + floquet_text(s["loss"])
            if s["loss"]["slope_deg"] is not None:
                val = s["loss"]["slope_deg"]
        if quick or val is None:
            agree = "not computed" if quick else "no"
        else:
            agree = "yes" if abs(val - paper_deg) < 0.05 else "partly" if abs(val - paper_deg) < 0.2 else "no"
        row(
            f"last stable slope {LABEL[k]} {paper_deg} deg",
            f"{paper_deg} deg (COT {math.sin(math.radians(-paper_deg)):.4f})",
            ours,
            agree,
            "quick run: few steps and slopes, not a stability test. "
            if quick
            else f"slopes {_fmt(_grid_step(s['slopes']), '.2f')} deg apart bracket the boundary only that "
            "closely. The default parameter set is the lab's set A (the paper does not say which it used) "
            "and the contact is compliant; both move the stability boundary.",
        )

    def shallowest(k):
        s = st[k]
        if "loss" in s and s["loss"]["slope_deg"] is not None:
            return s["loss"]["slope_deg"]
        lw = s["last_stable_walk"]
        return lw["slope_deg"] if lw else None

    a, b = shallowest("pin"), shallowest("fourbar")
    if a is None or b is None or quick:
        gain, agree = None, "not computed"
    else:
        ca, cb = math.sin(math.radians(-a)), math.sin(math.radians(-b))
        gain = 100 * (ca - cb) / ca
        agree = "yes" if abs(gain - 22) < 5 else "partly" if gain > 0 else "no"
    row(
        "COT gain 22 %",
        "minimum COT 0.009 (JK) -> < 0.007 (4B): 22 %",
        "not computed (quick run)" if gain is None else f"{gain:+.0f} %",
        agree,
        "follows from the two last stable slopes above (COT = sin|slope| on a periodic gait; jaxwalk checks "
        "that identity on its periodic gaits).",
    )
    return rows


def kneecap_text(config) -> str:
    """The kneecap law and scuffing gate of ``config`` in words (the report's walker line)."""
    law = "the paper's kneecap law" if config.kneecap_pull else "push-only kneecap"
    return law + (" with the swing-foot scuffing gate" if config.scuff_gate else "")


def write_report(path: Path, r: dict, rows: list[dict]) -> None:
    """REPORT.md: the claim table, then the numbers behind it."""
    lines = [
        "# jaxwalk reproduction of the four-bar knees paper",
        "",
        f"Run: `jaxwalk reproduce{' --quick' if r['quick'] else ''}`, {r['date']}, {r['wall_s']:.0f} s on "
        f"{r['device']}; jaxwalk {r['version']} ({r['git_revision'] or 'no git revision'}).",
        "Default walker: the lab's set A scaled to 6 kg and 0.6 m, Table I knee, compliant Hunt-Crossley "
        f"contact, {r.get('kneecap_law', 'WalkerConfig default kneecap')} (docs/model.md). Agreement: yes / "
        "partly / no / not computed.",
        "",
    ]
    names = list(r.get("variants", {}))
    if names:
        lines += [
            "Extra columns: the same walks at -1 deg with one modelling choice changed (value, then its "
            "agreement by the same rule); the slope claims need the continuation and were computed for the "
            "default walker only.",
            "",
        ]
    lines += [
        "| claim | paper | jaxwalk | "
        + "".join(f"jaxwalk, {n} | " for n in names)
        + "agreement | why they differ |",
        "|---|---|---|" + "---|" * len(names) + "---|---|",
    ]
    for x in rows:
        extra = "".join(f"{x['variants'][n]} | " for n in names)
        lines.append(
            f"| {x['claim']} | {x['paper']} | {x['jaxwalk']} | {extra}{x['agreement']} | {x['why']} |"
        )
    lines += ["", "## Descriptors (steady state of the -1 deg walks: mean +- std over the last steps)", ""]
    lines += ["| descriptor | JK | 4B |", "|---|---|---|"]
    from jaxwalk.gait import DESCRIPTORS

    for name in DESCRIPTORS:
        a, b = (r["walks"][k]["steady"][name] for k in KNEES)
        lines.append(f"| {name} | {a[0]:.5g} +- {a[1]:.2g} | {b[0]:.5g} +- {b[1]:.2g} |")
    if r.get("periodic"):
        lines += ["", "## Periodic gaits at -1 deg", "", "| | JK | 4B |", "|---|---|---|"]
        for key in (
            "residual",
            "spectral_radius",
            "stability",
            "period",
            "step_length",
            "speed",
            "cot",
            "sin_slope",
        ):
            vals = [r["periodic"][k][key] for k in KNEES]
            lines.append(
                f"| {key} | "
                + " | ".join(_fmt(v, ".6g") if not isinstance(v, str) else v for v in vals)
                + " |"
            )
    rl = r.get("rigid_limit")
    if rl:
        d = rl["delays"]
        lines += [
            "",
            "## Heel-strike force in the plastic stiff limit (jaxwalk.impact.rigid_limit)",
            "",
            "The rigid model's heel strike is plastic. The Hunt-Crossley contact tends, as it stiffens, to "
            "an impact with the restitution its damping gives the heel "
            f"(v0 ~ {rl['pin']['v0'][-1]:.2f} m/s): "
            f"{rl['default_restitution']:.2f} at the walker's c_ground {rl['default_c']:g} s/m, "
            f"{rl['pin']['restitution'][-1]:.3f} at {rl['c_ground']:g} s/m, used here. The striking foot's "
            "normal force at fixed delays after the strike (3.2 s walks from the initial state, the last "
            "strike, samples 0.02 ms apart):",
            "",
            "| knee | k_ground [N/m^1.5] | raw peak [N] | "
            + " | ".join(f"F +{1e3 * x:g} ms [N]" for x in d)
            + " | status |",
            "|---|---|---|" + "---|" * len(d) + "---|",
        ]
        for k in KNEES:
            for i, kg in enumerate(rl["ks"]):
                lines.append(
                    f"| {LABEL[k]} | {kg:.0e} | {rl[k]['peak'][i]:.0f} | "
                    + " | ".join(f"{x:.1f}" for x in rl[k]["force"][i])
                    + f" | {rl[k]['status'][i]} |"
                )
        for k in KNEES:
            lines.append(
                f"| {LABEL[k]} change over the last decade | | | "
                + " | ".join(f"{100 * x:.1f} %" for x in rl["change"][k])
                + " | |"
            )
        raw = rl["fourbar"]["peak"][-1] / rl["pin"]["peak"][-1]
        lines.append(
            f"| 4B / JK (stiffest) | | {raw:.2f} | " + " | ".join(f"{x:.2f}" for x in rl["ratio"]) + " | |"
        )
        if "wall_s" in rl:
            lines += ["", f"The study took {rl['wall_s']:.0f} s."]
    lines += ["", "## Fig. 8 (steps walked per slope)", ""]
    for k in KNEES:
        s = r["slopes"][k]
        lines.append(
            f"- {LABEL[k]} ({s['walk_s']:.0f} s batched): "
            + ", ".join(f"{x['slope_deg']:+.2f}: {x['steps']}" for x in s["walks"])
        )
        if "gaits" in s:
            lines.append(
                "  spectral radius: "
                + ", ".join(
                    f"{g['slope_deg']:+.2f}: {g['spectral_radius']:.3f}" for g in s["gaits"] if g["converged"]
                )
            )
    lines += ["", "Figures: " + ", ".join(FIG_NAMES), ""]
    path.write_text("\n".join(lines))
