"""Which differentiable quantity ranks four-bar designs the way their shallowest stable slope does?

A measurement for the design front's efficiency objective: for a set of designs (Table I and random
designs ``z ~ N(0, sigma^2)`` in the optimiser's coordinates, :mod:`optimize.params`), the periodic gait
of the default four-bar walker (the paper's kneecap law) is followed from -1 deg to -0.2 deg in 0.05 deg
steps (:func:`jaxwalk.continuation.follow_gait`); the shallowest stable slope is the efficiency itself
(COT = sin of it). Candidate proxies are the spectral radius and the largest real multiplier at fixed
slopes (differentiable through the IFT). The script prints, per design, b1..b4, where and how its gait
is lost, and the candidates; then the Spearman rank correlation of each candidate with the shallowest
stable slope over the designs that have a gait at -1 deg.

    python -m optimize.efficiency_proxy                 # 8 designs (~10 min on one core)
    python -m optimize.efficiency_proxy --designs 3     # smoke
    python -m optimize.efficiency_proxy --report out/efficiency_proxy/proxy.json   # table of a saved run
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from jaxwalk import continuation
from jaxwalk.params import WalkerConfig
from jaxwalk.presets import default_params
from optimize.params import make_parametrization

SLOPES = np.round(np.arange(-1.0, -0.2 + 1e-9, 0.05), 3)
PROXY_SLOPES = (-1.0, -0.6, -0.4)


def _ranks(v):
    """Ranks of v (ties averaged)."""
    v = np.asarray(v, float)
    order = np.argsort(v, kind="stable")
    r = np.empty(len(v))
    r[order] = np.arange(len(v), dtype=float)
    for x in np.unique(v):
        m = v == x
        r[m] = r[m].mean()
    return r


def spearman(a, b) -> float:
    """Spearman's rank correlation of a and b (NaN with fewer than 3 pairs or a constant input)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) < 3:
        return float("nan")
    ra, rb = _ranks(a), _ranks(b)
    if np.std(ra) == 0 or np.std(rb) == 0:
        return float("nan")
    return float(np.corrcoef(ra, rb)[0, 1])


def _save(rows: list[dict], path: Path | None):
    if path is not None:
        path.write_text(json.dumps(rows, indent=1, default=float))


def study(n_designs: int, sigma: float, seed: int, stream=None, path: Path | None = None) -> list[dict]:
    """Follow each design's gait and collect the rows; with ``path``, the rows so far are written there
    after every design (an interrupted study keeps what it measured). ``stream``: progress lines
    (default stderr; False for none)."""
    stream = sys.stderr if stream is None else stream

    def say(text):
        if stream is not False:
            print(text, file=stream)

    base = default_params(-1.0)
    cfg = WalkerConfig(knee="fourbar")
    par = make_parametrization(base)
    rng = np.random.default_rng(seed)
    zs = [np.zeros(4)] + [sigma * rng.standard_normal(4) for _ in range(n_designs - 1)]
    rows = []
    for i, z in enumerate(zs):
        p = par.params(z, base)
        links = [float(x) for x in par.links(z)]
        t0 = time.perf_counter()
        try:
            gaits = continuation.follow_gait(p, cfg, SLOPES, stream=False)
        except ValueError as err:  # fell while walking for the first guess
            rows.append(dict(design=i, z=z.tolist(), links=links, error=str(err)))
            say(f"[design {i}] no gait at -1 deg: {err}")
            _save(rows, path)
            continue
        for g in gaits:
            g["stable"] = g["converged"] and g["spectral_radius"] < 1.0
        last = continuation.last_stable(gaits)
        loss = continuation.loss_of_stability(gaits)
        by_slope = {g["slope_deg"]: g for g in gaits}
        row = dict(
            design=i,
            z=z.tolist(),
            links=links,
            shallowest_stable_deg=last["slope_deg"] if last else None,
            how_lost=loss["how"],
            crossing_deg=loss["slope_deg"],
            seconds=time.perf_counter() - t0,
        )
        for s in PROXY_SLOPES:
            g = by_slope.get(s)
            ok = g is not None and g["converged"]
            row[f"rho({s:+.1f})"] = g["spectral_radius"] if ok else float("nan")
            row[f"lam_re({s:+.1f})"] = float(np.max(np.real(g["multipliers"]))) if ok else float("nan")
        rows.append(row)
        _save(rows, path)
        say(
            f"[design {i}] b = {', '.join(f'{1e3 * b:.3f}' for b in links)} mm: shallowest stable "
            f"{row['shallowest_stable_deg']} deg ({loss['how']}), {row['seconds']:.0f} s"
        )
    return rows


def report(rows: list[dict]) -> str:
    ok = [r for r in rows if r.get("shallowest_stable_deg") is not None]
    keys = [k for k in (ok[0] if ok else {}) if k.startswith(("rho(", "lam_re("))]
    lines = [
        "| design | b1..b4 [mm] | shallowest stable [deg] | crossing [deg] | how the gait is lost | "
        + " | ".join(keys)
        + " |",
        "| --- | --- | --- | --- | --- | " + " | ".join("---" for _ in keys) + " |",
    ]
    for r in rows:
        b = ", ".join(f"{1e3 * x:.2f}" for x in r["links"])
        if "error" in r:
            lines.append(
                f"| {r['design']} | {b} | - | no gait at -1 deg | " + " | ".join("-" for _ in keys) + " |"
            )
            continue
        vals = " | ".join(f"{r[k]:.4f}" for k in keys)
        cross = "-" if r["crossing_deg"] is None else f"{r['crossing_deg']:.3f}"
        lines.append(
            f"| {r['design']} | {b} | {r['shallowest_stable_deg']} | {cross} | {r['how_lost']} | {vals} |"
        )
    # efficiency: a shallower (less negative) stable slope is better, so rank by the slope itself; where
    # the spectral radius crosses 1 inside the range, its interpolated crossing (finer than 0.05 deg)
    eff = [r["crossing_deg"] if r["crossing_deg"] is not None else r["shallowest_stable_deg"] for r in ok]
    lines.append("")
    lines.append(
        f"Spearman rank correlation with the stability boundary ({len(ok)} designs; the interpolated "
        "crossing of 1 by the spectral radius, else the shallowest stable slope):"
    )
    for k in keys:
        vals = [r[k] for r in ok]
        good = [i for i, v in enumerate(vals) if math.isfinite(v)]
        c = spearman([eff[i] for i in good], [vals[i] for i in good])
        lines.append(f"- {k}: {c:+.3f} ({len(good)} designs with a gait there)")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--designs", type=int, default=8, help="number of designs, Table I first (8)")
    ap.add_argument("--sigma", type=float, default=0.5, help="spread of the random designs in z (0.5)")
    ap.add_argument("--seed", type=int, default=0, help="random seed (0)")
    ap.add_argument(
        "--out", default="out/efficiency_proxy", help="folder for proxy.json (out/efficiency_proxy)"
    )
    ap.add_argument("--report", metavar="JSON", help="print the table of a saved proxy.json and stop")
    args = ap.parse_args(argv)
    if args.report:
        path = Path(args.report)
        if not path.is_file():
            ap.error(f"--report: no such file {path}")
        print(report(json.loads(path.read_text())))
        return 0
    if args.designs < 1:
        ap.error(f"--designs must be >= 1, got {args.designs}")
    if not args.sigma > 0:
        ap.error(f"--sigma must be positive, got {args.sigma}")
    t0 = time.perf_counter()
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        ap.error(f"--out: cannot create {out}: {err}")
    rows = study(args.designs, args.sigma, args.seed, path=out / "proxy.json")
    print(report(rows))
    print(f"\n{time.perf_counter() - t0:.0f} s; wrote {out / 'proxy.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
