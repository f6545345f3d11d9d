"""The trade-off front between heel-strike force and the stability boundary of the four-bar walker.

Each point of the front is one gradient optimisation (:func:`optimize.loop.run`, Adam) from Table I's
knee of the weighted objective

    J_alpha = (1 - alpha) F / F_TI + alpha rho / rho_TI   (+ the stability and clearance penalties)

at the design slope, the two terms scaled by Table I's values so that ``alpha`` in [0, 1] runs from
"lowest heel-strike force" (0) to "smallest spectral radius" (1). The force F is
``FrontSettings.force``: by default the rigid-comparable heel-strike force (``"rigid"``: the striking
foot's force 2 ms after the strike on a plastic stiff contact, the force a rigid plastic model reports,
:func:`jaxwalk.impact.section_rigid_force`), or the compliant contact's smooth peak (``"impact"``);
the other is reported beside it. Both terms are evaluated on one
periodic gait, at the design slope (default -0.4 deg): there the spectral radius ranks designs by
the slope at which their gait loses stability with Spearman -0.976 (8 designs,
``optimize.efficiency_proxy``, docs/optimize.md); a gait at a second slope would double every
evaluation's cost.

Each optimum (and Table I) is then verified by :func:`optimize.report.verify`: the slope
continuation of its periodic gait towards flat ground, with the slope where it loses stability,
and the paper's protocol (100 steps on each slope from the previous slope's gait). The front's
efficiency axis is that *measured* boundary, not the proxy: the shallowest slope with a stable
periodic gait, refined to 0.01 deg between the continuation's last stable slope and the next
(:func:`refine_boundary`; COT = sin of it). Each verified gait's rigid-comparable force is also
walked independently (:func:`rigid_force`: from mid-swing on the plastic contact through the strike,
:func:`jaxwalk.impact.gait_rigid_force`), a check of the objective's 5 ms walk from the section.
:func:`summary` says which points beat Table I on both axes, with either force.

Work shared between the weightings: one :class:`optimize.objectives.EvaluationCache` holds every
evaluation (all weightings start at Table I, so that one is solved once), and a design reached by
several weightings (within ``SAME_DESIGN_TOL``, with its gait) is verified once.

The weightings run one after the other, not ``vmap``-ed: a batch of Newton solves runs in lockstep
(its slowest member's iteration count), a batched value-and-gradient program would be a second
compile of the largest program, and batching buys a single-core CPU little (docs/performance.md).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np

#: [deg] grid of the refined stability boundary (:func:`refine_boundary`)
REFINE_STEP_DEG = 0.01
#: designs (and their gaits) closer than this in every coordinate are verified once. Adam's first step
#: is ``-lr * g / (|g| + 1e-8)`` per coordinate, so weightings whose gradients share their signs start
#: on the same design, and two weightings may end on one (the verification's results move by far less
#: than they are reported to: its boundaries are on a 0.01 deg grid)
SAME_DESIGN_TOL = 1e-6
#: weightings of the default front: force only, spectral radius only, and six between them where the
#: weighted optimum moves from one end to the other on the compliant impact peak (``force="impact"``).
#: Near Table I its two scaled objectives trade at a rate of about one for one, so J_alpha's minimiser
#: crosses over near alpha = 0.5 (measured, 8 Adam iterations: alpha <= 0.429 ended at -9.4 to -9.7 %
#: impact, alpha >= 0.571 at +6.7 to +7.0 %; 0.46, 0.50, 0.54 at -7.0, -0.2 and +6.6 %); evenly spaced
#: alphas leave the middle empty. On the rigid-comparable force there is no crossover: alphas 0, 0.25,
#: 0.5, 0.75 and 1 all ended within 0.5 % of one design (-25.4 to -24.9 % force, rho 0.3769-0.3773).
DEFAULT_ALPHAS = (0.0, 0.46, 0.48, 0.5, 0.52, 0.54, 0.57, 1.0)
#: the force axes a front can optimise (:class:`FrontSettings`)
FORCES = ("rigid", "impact")


@dataclasses.dataclass(frozen=True)
class FrontSettings:
    """Settings of :func:`run_front` (host side).

    Attributes:
        slope_deg: design slope [deg] (paper sign); both objectives are evaluated there.
        guess_from_deg: slope at which Table I's gait is guessed from rest before it is followed to
            ``slope_deg`` (a walk from rest near the boundary may fall although the gait exists).
        alphas: the weightings (each in [0, 1]; see the module docstring).
        iters: Adam iterations per weighting; lr: its learning rate (design units).
        slopes_deg: slopes of the verification continuation and protocol (default: from the design
            slope to -0.1 deg in 0.05 deg steps); None with ``verify`` False.
        walk_steps: steps of each protocol walk.
        verify: run the verification (without it the front has no boundary axis).
        param_set: the lab parameter set.
        w_clearance: weight of the swing-foot clearance penalty (``ObjectiveSpec``; default 0: the
            verification measures whether a design's gait survives, and the penalty's default floor,
            0.04 mm, was set for the -1 deg gait).
        force: the force axis optimised: ``"rigid"`` (the rigid-comparable force, default) or
            ``"impact"`` (the compliant contact's smooth peak).
    """

    slope_deg: float = -0.4
    guess_from_deg: float | None = -1.0
    alphas: tuple = DEFAULT_ALPHAS
    iters: int = 8
    lr: float = 0.25
    slopes_deg: tuple | None = None
    walk_steps: int = 100
    verify: bool = True
    param_set: str = "A"
    w_clearance: float = 0.0
    force: str = "rigid"

    def __post_init__(self):
        if self.force not in FORCES:
            raise ValueError(f"front force must be one of {', '.join(FORCES)}, got {self.force!r}")
        if not self.alphas or any(not (0.0 <= float(a) <= 1.0) for a in self.alphas):
            raise ValueError(
                f"front alphas must be a non-empty list of weights in [0, 1], got {self.alphas!r}"
            )
        if not (-5.0 <= float(self.slope_deg) < 0.0):
            raise ValueError(f"front slope_deg must be in [-5, 0) deg (downhill), got {self.slope_deg!r}")
        if isinstance(self.iters, bool) or not isinstance(self.iters, int) or self.iters < 1:
            raise ValueError(f"front iters must be an integer >= 1, got {self.iters!r}")
        if isinstance(self.walk_steps, bool) or not isinstance(self.walk_steps, int) or self.walk_steps < 1:
            raise ValueError(f"front walk_steps must be an integer >= 1, got {self.walk_steps!r}")
        if (
            isinstance(self.lr, bool)
            or not isinstance(self.lr, int | float)
            or not (0 < self.lr < float("inf"))
        ):
            raise ValueError(f"front lr must be a positive number, got {self.lr!r}")
        if self.slopes_deg is not None and len(self.slopes_deg) < 1:
            raise ValueError("front slopes_deg must hold at least one slope")

    def verification_slopes(self) -> list[float]:
        if self.slopes_deg is not None:
            return [float(s) for s in self.slopes_deg]
        n = round((-0.1 - self.slope_deg) / 0.05)
        return [round(self.slope_deg + 0.05 * k, 6) for k in range(max(n, 0) + 1)]


def weights(alpha: float, force0: float, rho0: float, force: str = "rigid") -> dict:
    """``w_rigid`` (or ``w_impact``, by ``force``) and ``w_efficiency`` of weighting ``alpha``, scaled by
    Table I's values; the other force's weight 0."""
    w = (1.0 - alpha) / force0
    return dict(
        w_impact=w if force == "impact" else 0.0,
        w_rigid=w if force == "rigid" else 0.0,
        w_efficiency=alpha / rho0,
    )


def _stable(g: dict) -> bool:
    return bool(g["converged"]) and g["spectral_radius"] < 1.0


def refine_boundary(p, config, records: list[dict], step: float = REFINE_STEP_DEG) -> dict | None:
    """The stability boundary on a ``step`` grid: the gait followed from the last stable slope of the
    coarse continuation ``records`` (:func:`jaxwalk.continuation.follow_gait`'s, steep to flat) to the
    first slope after it that is not stable: the bracket's inner slopes, in order, until the
    first one without a stable gait (the bracket's ends are the coarse records' own).

    The spectral radius does not cross 1 smoothly here: on the designs seen it jumps from ~0.55 to
    ~1.25 between two slopes 0.01 deg apart, so an interpolated crossing is no better than the bracket.

    Returns:
        None if the coarse records hold no stable slope followed by one that is not; else
        ``stable_deg`` (the shallowest stable slope on the fine grid), ``unstable_deg`` (the next),
        ``how`` (the stability text there), ``step`` and ``rows`` (slope, converged, spectral radius
        of the inner slopes solved).
    """
    from jaxwalk import continuation

    last = nxt = None
    for r in records:
        if not _stable(r):
            nxt = r
            break
        last = r
    if last is None or nxt is None:
        return None
    n = max(1, round((nxt["slope_deg"] - last["slope_deg"]) / step))
    # the bracket's inner slopes only (its ends are solved already), up to the first not stable one
    slopes = [round(last["slope_deg"] + k * step, 9) for k in range(1, n)]
    gaits = continuation.follow_gait(
        p, config, slopes, np.asarray(last["x"]), stream=False, until=lambda g: not _stable(g)
    )
    stable_deg, unstable = last["slope_deg"], nxt
    for g in gaits:
        if not _stable(g):
            unstable = g
            break
        stable_deg = g["slope_deg"]
    return dict(
        stable_deg=stable_deg,
        unstable_deg=unstable["slope_deg"],
        how=unstable.get("stability", "not stable"),
        step=step,
        rows=[(g["slope_deg"], bool(g["converged"]), float(g["spectral_radius"])) for g in gaits],
    )


def same_design(z, x, z2, x2, tol: float = SAME_DESIGN_TOL) -> bool:
    """Whether designs ``z`` and ``z2`` with gaits ``x`` and ``x2`` are one design for the
    verification: every coordinate within ``tol`` (design units and the section state's units)."""
    return bool(np.max(np.abs(np.asarray(z) - z2)) <= tol and np.max(np.abs(np.asarray(x) - x2)) <= tol)


def boundary(row: dict) -> dict:
    """The measured stability boundary of a verified design: ``slope_deg``, the shallowest stable
    slope (on the refined grid, :func:`refine_boundary`, where the row has ``refined``; else on the
    continuation's, where a design stable over the whole range is censored at its end), ``next_deg``
    (the first slope after it that is not stable: the boundary lies between the two), ``how`` and
    ``cot`` (sin of ``slope_deg``)."""
    loss = row.get("loss_of_stability") or {}
    ref = row.get("refined")
    if ref:
        s, nxt, how = ref["stable_deg"], ref["unstable_deg"], ref["how"]
    else:
        s, how = loss.get("last_stable_deg"), loss.get("how")
        later = [r["slope_deg"] for r in row.get("continuation", []) if s is not None and r["slope_deg"] > s]
        nxt = later[0] if later else None
    return dict(slope_deg=s, next_deg=nxt, how=how, cot=None if s is None else abs(math.sin(math.radians(s))))


def rigid_force(p, config, x, period) -> dict:
    """The rigid-comparable heel-strike force of a design's gait at the design slope
    (:func:`jaxwalk.impact.gait_rigid_force`: a plastic stiff contact, k 1e10 N/m^1.5, c 1000 s/m), at
    ``RIGID_DELAY`` (2 ms) after the strike and at every delay; ``failure`` instead if the plastic walk
    has no heel strike."""
    from jaxwalk.impact import RIGID_DELAY, gait_rigid_force

    try:
        r = gait_rigid_force(p, config, np.asarray(x, np.float64), period)
    except ValueError as err:
        return dict(failure=str(err))
    j = r["delays"].index(RIGID_DELAY)
    return dict(
        force=float(r["force"][j]),
        delay_s=RIGID_DELAY,
        forces=[float(f) for f in r["force"]],
        delays_s=r["delays"],
        v0=r["v0"],
        k_ground=r["k_ground"],
        c_ground=r["c_ground"],
        status=r["status"],
    )


def _point(row: dict, impact0: float, rigid0: float | None = None) -> dict:
    b = boundary(row)
    walked = row.get("last_walked") or {}
    rigid = row.get("rigid_n")
    return dict(
        b_mm=[1e3 * row[k] for k in ("b1", "b2", "b3", "b4")],
        theta_bt_deg=row["theta_bt_deg"],
        impact=row["impact"],
        impact_rel=row["impact"] / impact0,
        impact_max=row["impact_max"],
        rigid=rigid,
        rigid_rel=rigid / rigid0 if rigid is not None and rigid0 else None,
        rigid_check=(row.get("rigid_check") or {}).get("force"),
        grf_raw=(row.get("descriptors") or {}).get("grf_raw"),
        grf_loading=(row.get("descriptors") or {}).get("grf_loading"),
        rho=row["rho"],
        boundary_deg=b["slope_deg"],
        boundary_next_deg=b["next_deg"],
        boundary_cot=b["cot"],
        how=b["how"],
        last_walked_deg=walked.get("slope_deg"),
        walk_steps=(row.get("walk") or {}).get("steps"),
    )


def summary(front: dict) -> dict:
    """Which points beat Table I on both axes (lower impact and a shallower boundary), which are
    Pareto-optimal among all points (Table I included); the same with the rigid-comparable force
    (``rigid``, :func:`rigid_force`) as the force axis, over the points that have it."""
    ti = front["table_i"]
    pts = [p for p in front["points"] if p.get("boundary_deg") is not None]
    allp = pts + ([ti] if ti.get("boundary_deg") is not None else [])

    def front_of(key):
        have = [p for p in allp if p.get(key) is not None]

        def dominates(a, b):  # at least as good on both, better on one; shallower = larger slope
            ge = a[key] <= b[key] and a["boundary_deg"] >= b["boundary_deg"]
            return ge and (a[key] < b[key] or a["boundary_deg"] > b["boundary_deg"])

        better = [
            p["alpha"]
            for p in have
            if p is not ti and ti in have and p[key] < ti[key] and p["boundary_deg"] > ti["boundary_deg"]
        ]
        pareto = [
            "table_i" if p is ti else p["alpha"]
            for p in have
            if not any(dominates(o, p) for o in have if o is not p)
        ]
        return better, pareto

    better, pareto = front_of("impact")
    better_rigid, pareto_rigid = front_of("rigid")
    return dict(
        beats_table_i_on_both=better,
        pareto=pareto,
        beats_table_i_on_both_rigid=better_rigid,
        pareto_rigid=pareto_rigid,
    )


def run_front(settings: FrontSettings, out: Path, stream=None) -> dict:
    """Optimise every weighting, verify every optimum and Table I, write ``front.json`` (after every
    point: an interrupted front keeps what it has), ``front.md`` and ``front.png`` into ``out``.

    Returns:
        dict: settings, ``table_i`` and ``points`` (one per weighting, its ``alpha``, links, impact,
        spectral radius, boundary and protocol; or its ``failure``), ``summary``, times.
    """
    import jax.numpy as jnp

    from jaxwalk.params import WalkerConfig
    from jaxwalk.presets import default_params
    from jaxwalk.validate import validate
    from optimize import report
    from optimize.loop import LoopSettings, run
    from optimize.objectives import (
        DesignFailure,
        EvaluationCache,
        ObjectiveSpec,
        combine,
        evaluate,
        failure_message,
        followed_guess,
        gait_guess,
    )
    from optimize.params import make_parametrization

    stream = sys.stderr if stream is None else stream
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    base = default_params(float(settings.slope_deg), settings.param_set)
    config = WalkerConfig(knee="fourbar")  # the default walker: the paper's kneecap law
    validate(base, config)
    par = make_parametrization(base)
    say = (lambda msg: print(f"[front] {msg}", file=stream, flush=True)) if stream else (lambda msg: None)
    g0 = settings.guess_from_deg
    if g0 is None or float(g0) == float(settings.slope_deg):
        say(f"guess of the Table I gait at {settings.slope_deg} deg ...")
        x0 = gait_guess(base, config)
    else:
        say(f"Table I gait guessed at {g0} deg, followed to {settings.slope_deg} deg ...")
        x0 = followed_guess(base, config, float(g0), stream=stream)
    spec0 = ObjectiveSpec.make(w_clearance=settings.w_clearance)
    ev0 = evaluate(np.zeros(4), x0, base, spec0, par, config, grad=False)
    if not bool(ev0.ok):
        raise DesignFailure(
            f"Table I has no periodic gait at {settings.slope_deg} deg: {failure_message(ev0)}"
        )
    impact0, rho0, rigid0 = float(ev0.impact), float(ev0.gait.spectral_radius), float(ev0.rigid)
    if not math.isfinite(rigid0):
        raise DesignFailure(f"Table I's rigid-comparable force at {settings.slope_deg} deg is not finite")
    force0 = rigid0 if settings.force == "rigid" else impact0
    weight = float(base.weight())
    x0 = np.asarray(ev0.gait.x)
    slopes = settings.verification_slopes() if settings.verify else None
    front = dict(
        settings=dataclasses.asdict(settings) | {"slopes_deg": slopes},
        table_i=dict(impact=impact0, rigid=rigid0 * weight, rho=rho0),
        points=[],
    )

    def save():
        front["elapsed_s"] = time.perf_counter() - t0
        report.write_json(out / "front.json", front)

    cache = EvaluationCache()  # every weighting starts at Table I: their first evaluations coincide
    rows: list = []  # (z, x, row) of the verified designs: weightings that end on one design share it

    def verified(z, x, spec):
        z, x = np.asarray(z, np.float64), np.asarray(x, np.float64)
        same = next((r for zz, xx, r in rows if same_design(z, x, zz, xx)), None)
        if same is not None:
            # the same design and gait: its verification, the objective re-weighed
            row = copy.deepcopy(same)
            keys = ("impact", "rho", "clearance_soft", "rigid")
            impact, rho, clear, rigid = (jnp.asarray(row[k]) for k in keys)
            j = combine(impact, rho, clear, spec, rigid)[0]
            row["objective"], row["shared"] = float(j), True
        else:
            kw = dict(spec=spec, n_steps=settings.walk_steps, slopes_deg=slopes, stream=False)
            row = report.verify(z, base, par, config, x, **kw)
            pz = par.params(jnp.asarray(z, jnp.float64), base)
            row["refined"] = refine_boundary(pz, config, row["continuation"])
            row["rigid_n"] = row["rigid"] * float(pz.weight())
            row["rigid_check"] = rigid_force(pz, config, row["x"], row["period"])
            rows.append((z, x, row))
        return _point(row, impact0, rigid0 * weight) | {"verification": row}

    if settings.verify:
        say("verifying Table I ...")
        front["table_i"] = verified(np.zeros(4), x0, spec0) | {"alpha": None}
        save()
    for k, alpha in enumerate(settings.alphas):
        alpha = float(alpha)
        spec = ObjectiveSpec.make(
            **weights(alpha, force0, rho0, settings.force), w_clearance=settings.w_clearance
        )
        say(f"weighting {k + 1}/{len(settings.alphas)}: alpha {alpha:.3f} ...")
        t1 = time.perf_counter()
        loop = LoopSettings(learning_rate=settings.lr, max_iters=settings.iters, patience=settings.iters)
        try:
            res = run(
                base,
                config,
                par,
                spec,
                x0,
                settings=loop,
                log_path=out / f"log_{k}.jsonl",
                stream=stream,
                cache=cache,
            )
        except DesignFailure as err:
            front["points"].append(dict(alpha=alpha, failure=str(err)))
            save()
            continue
        pt = dict(
            alpha=alpha, z=np.asarray(res.z).tolist(), iterations=len(res.history), stop=res.stop_reason
        )
        ev = res.evaluation
        w_z = float(par.params(jnp.asarray(res.z, jnp.float64), base).weight())
        pt |= dict(
            impact=float(ev.impact),
            rho=float(ev.gait.spectral_radius),
            impact_rel=float(ev.impact) / impact0,
            rigid=float(ev.rigid) * w_z,
            rigid_rel=float(ev.rigid) * w_z / (rigid0 * weight),
        )
        pt["optimisation_s"] = time.perf_counter() - t1
        if settings.verify:
            try:
                pt |= verified(res.z, np.asarray(ev.gait.x), spec)
            except DesignFailure as err:
                pt["failure"] = f"verification: {err}"
        pt["total_s"] = time.perf_counter() - t1
        front["points"].append(pt)
        front["evaluations"] = dict(solved=cache.misses, reused=cache.hits)
        save()
    front["summary"] = summary(front) if settings.verify else None
    save()
    (out / "front.md").write_text(front_table(front) + "\n")
    if settings.verify:
        plot_front(front, out / "front.png")
    say(
        f"done in {time.perf_counter() - t0:.0f} s ({cache.misses} periodic-gait evaluations solved, "
        f"{cache.hits} reused; {len(rows)} designs verified): {out / 'front.md'}"
    )
    return front


def _f(v, fmt):
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def _pct(ratio: float, digits: int) -> str:
    """``ratio - 1`` in signed percent, rounded (no "-0.0" for a ratio a rounding error below 1)."""
    return format(round(100 * (ratio - 1), digits) + 0.0, f"+.{digits}f")


def optimised_force(front: dict) -> str:
    """The force axis a front optimised (fronts written before the setting: the impact)."""
    return front.get("settings", {}).get("force", "impact")


def front_table(front: dict) -> str:
    """Markdown table of the front: one row per point, Table I first; the optimised force first."""
    rigid_first = optimised_force(front) == "rigid"
    cols = ["rigid-comparable force [N] (vs Table I)", "impact [W] (vs Table I)"]
    cols[0 if rigid_first else 1] += ", optimised"
    cols = cols if rigid_first else cols[::-1]
    head = (
        f"| design | alpha | b1, b2, b3, b4 [mm] | {cols[0]} | {cols[1]} | spectral radius "
        "| shallowest stable [deg] | how the gait is lost | shallowest slope walked (protocol) [deg] "
        "| time [s] |"
    )
    lines = [head, "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    rows = [("Table I", front["table_i"])] + [(f"alpha {p['alpha']:.3f}", p) for p in front["points"]]
    for name, p in rows:
        if p.get("failure") and "impact" not in p:
            a = _f(p.get("alpha"), ".3f")
            lines.append(f"| {name} | {a} | - | - | - | - | - | {p['failure']} | - | - |")
            continue
        b = ", ".join(f"{v:.2f}" for v in p["b_mm"]) if "b_mm" in p else "-"
        rel = p.get("impact_rel")
        imp = f"{p['impact']:.4f} ({_pct(rel, 2)} %)" if rel is not None else f"{p['impact']:.4f}"
        rr = p.get("rigid_rel")
        rigid = _f(p.get("rigid"), ".1f") + (f" ({_pct(rr, 1)} %)" if rr is not None else "")
        forces = f"{rigid} | {imp}" if rigid_first else f"{imp} | {rigid}"
        bd = _f(p.get("boundary_deg"), ".2f")
        if p.get("boundary_next_deg") is not None:
            bd += f" (not at {p['boundary_next_deg']:.2f})"
        lines.append(
            f"| {name} | {_f(p.get('alpha'), '.3f')} | {b} | {forces} | {p['rho']:.4f} | {bd} "
            f"| {p.get('how') or p.get('failure') or '-'} | {_f(p.get('last_walked_deg'), '.2f')} "
            f"| {_f(p.get('total_s'), '.0f')} |"
        )
    checked = [p for _, p in rows if p.get("rigid") and p.get("rigid_check")]
    if checked:
        dev = max(abs(p["rigid"] / p["rigid_check"] - 1) for p in checked)
        lines += [
            "",
            "The rigid-comparable force (a 5 ms plastic walk from the touchdown section) against the same "
            "force walked independently from mid-swing (`jaxwalk.impact.gait_rigid_force`): within "
            f"{100 * dev:.2f} % on all {len(checked)} verified designs.",
        ]
    s = front.get("summary")
    if s:

        def names(pts):  # summary entries: an alpha, or "table_i"
            return ", ".join(a if isinstance(a, str) else f"alpha {a:.3f}" for a in pts) or "none"

        lines += ["", f"Beats Table I on both axes: {names(s['beats_table_i_on_both'])}."]
        lines.append(f"Pareto-optimal: {names(s['pareto'])}.")
        if "beats_table_i_on_both_rigid" in s:
            lines.append(
                "With the rigid-comparable force as the force axis: beats Table I on both: "
                f"{names(s['beats_table_i_on_both_rigid'])}; Pareto-optimal: {names(s['pareto_rigid'])}."
            )
    return "\n".join(lines)


def plot_front(front: dict, path) -> None:
    """Rigid-comparable force and compliant impact peak (relative to Table I) against the measured
    stability boundary, Table I marked, the optimised force first (small PNG; the rigid panel only
    where the points have that force)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = [p for p in front["points"] if p.get("boundary_deg") is not None]
    ti = front["table_i"]
    panels = [("impact_rel", "compliant impact peak vs Table I [%]")]
    if any(p.get("rigid_rel") is not None for p in pts):
        rigid = ("rigid_rel", "rigid-comparable force (2 ms) vs Table I [%]")
        panels = [rigid] + panels if optimised_force(front) == "rigid" else panels + [rigid]
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 3.8), dpi=100, squeeze=False)
    cmap = plt.get_cmap("viridis")
    for ax, (key, label) in zip(axes[0], panels, strict=True):
        have = [p for p in pts if p.get(key) is not None]
        for p in have:  # the bracket: stable at the point, not at the end of its bar
            nxt = p.get("boundary_next_deg")
            if nxt is not None:
                y = 100 * (p[key] - 1)
                ax.plot([p["boundary_deg"], nxt], [y, y], "-", color=cmap(p["alpha"]), lw=1, zorder=2)
        if have:
            sc = ax.scatter(
                [p["boundary_deg"] for p in have],
                [100 * (p[key] - 1) for p in have],
                c=[p["alpha"] for p in have],
                cmap=cmap,
                vmin=0,
                vmax=1,
                zorder=3,
                label="optimised design (bar: to the first unstable slope)",
            )
            fig.colorbar(sc, ax=ax, label="alpha (0: force only, 1: spectral radius only)")
        if ti.get("boundary_deg") is not None:
            ax.plot([ti["boundary_deg"]], [0.0], "r*", ms=14, label="Table I", zorder=4)
            ax.axhline(0.0, color="r", lw=0.5)
            ax.axvline(ti["boundary_deg"], color="r", lw=0.5)
        ax.set_xlabel("shallowest stable slope [deg] (shallower to the right)")
        ax.set_ylabel(label)
        ax.set_title(f"four-bar knee designs, optimised at {front['settings']['slope_deg']} deg", fontsize=9)
        ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
