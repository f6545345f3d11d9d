"""The optimisation loop: optax Adam on the design z, periodic gaits warm-started between iterations.

Each iteration is one :func:`optimize.objectives.evaluate` with ``grad=True`` (the periodic gait,
its objective and the IFT gradient in one jitted call). The next design's Newton starts from the
first-order prediction ``x* + (dx*/dz) dz`` (the IFT tangent that the gradient needed anyway), so a
small Adam step typically costs one or two Newton iterations.

Failures are handled on the host: a design whose gait does not converge (or whose walker falls),
from the prediction and again from the best design's gait, is not accepted; the loop returns to the
best design so far, halves the learning rate, and gives up with
:class:`~optimize.objectives.DesignFailure` (naming the last reason) after ``max_failures``.
Early stopping: the gradient norm falls below ``grad_tol``, or the best objective has not improved
by ``rel_improvement`` for ``patience`` iterations.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import optax

from jaxwalk.params import WalkerConfig, WalkerParams
from optimize.objectives import (
    DesignFailure,
    Evaluation,
    EvaluationCache,
    ObjectiveSpec,
    evaluate,
    failure_message,
)
from optimize.params import NAMES, Parametrization


@dataclasses.dataclass(frozen=True)
class LoopSettings:
    """Host-side settings of :func:`run` (none of them is traced).

    Attributes:
        learning_rate: Adam step in z units (z = 1 moves b4 by ~3.6 mm at the Table I centre).
        max_iters: iterations (gradient evaluations).
        grad_tol: stop once |grad| is below this.
        patience: stop after this many iterations without a relative improvement of
            ``rel_improvement`` of the best objective.
        max_failures: unconverged designs tolerated (each halves the learning rate).
        predict: warm-start Newton from the IFT prediction (else from the previous x*).
        rho_gradient: differentiate the spectral radius too (see ``evaluate(rho_grad=...)``).
    """

    learning_rate: float = 0.25
    max_iters: int = 20
    grad_tol: float = 1e-4
    patience: int = 4
    rel_improvement: float = 1e-4
    max_failures: int = 3
    predict: bool = True
    rho_gradient: bool = True

    def __post_init__(self):
        # bad input found here, before the first (minutes-long) evaluation; max_iters = 0 would leave
        # run() without a best design
        for name, low in (("max_iters", 1), ("patience", 1), ("max_failures", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ValueError(
                    f"LoopSettings.{name} ([loop] {name}) must be an integer >= {low}, got {v!r}"
                )
        for name in ("learning_rate", "grad_tol", "rel_improvement"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (v >= 0 and v < float("inf")):
                raise ValueError(
                    f"LoopSettings.{name} ([loop] {name}) must be a finite number >= 0, got {v!r}"
                )
        if not self.learning_rate > 0:
            raise ValueError(f"LoopSettings.learning_rate must be positive, got {self.learning_rate!r}")


@dataclasses.dataclass
class Result:
    """Outcome of :func:`run`: the best design, its evaluation, the history and why the loop stopped."""

    z: np.ndarray
    evaluation: Evaluation
    history: list[dict]
    stop_reason: str
    runtime_s: float


def record(it: int, z, ev: Evaluation, elapsed: float, lr: float) -> dict:
    """One JSON-serialisable log entry of an evaluated design."""
    links = np.asarray(ev.links)
    return dict(
        iter=it,
        ok=bool(ev.ok),
        objective=float(ev.objective),
        impact=float(ev.impact),
        impact_max=float(ev.impact_max),
        rigid=float(ev.rigid),
        rho=float(ev.rho),
        penalty=float(ev.penalty),
        clearance=float(ev.clearance),
        grad=np.asarray(ev.grad).tolist(),
        grad_norm=float(np.linalg.norm(np.asarray(ev.grad))),
        z=np.asarray(z).tolist(),
        **{k: float(v) for k, v in zip(NAMES, links, strict=True)},
        theta_bt_deg=float(np.degrees(float(ev.theta_bt))),
        residual=float(ev.gait.residual),
        x=np.asarray(ev.gait.x).tolist(),
        period=float(ev.gait.period),
        cot=float(ev.gait.cot),
        learning_rate=lr,
        elapsed_s=elapsed,
    )


def _progress(rec: dict, n: int, stream):
    mm = " ".join(f"{rec[k] * 1e3:.3f}" for k in NAMES)
    bar_len = 20
    done = int(bar_len * (rec["iter"] + 1) / n)
    bar = "#" * done + "." * (bar_len - done)
    print(
        f"[{bar}] {rec['iter'] + 1}/{n} J {rec['objective']:.5f} impact {rec['impact']:.4f} W "
        f"rigid {rec.get('rigid', float('nan')):.4f} W "
        f"rho {rec['rho']:.4f} clearance {rec['clearance'] * 1e3:.4f} mm |g| {rec['grad_norm']:.2e} "
        f"b1..b4 {mm} mm ({rec['elapsed_s']:.0f} s)",
        file=stream,
        flush=True,
    )


def run(
    base: WalkerParams,
    config: WalkerConfig,
    par: Parametrization,
    spec: ObjectiveSpec,
    x0,
    *,
    z0=None,
    settings: LoopSettings | None = None,
    log_path: str | Path | None = None,
    stream=None,
    cache: EvaluationCache | None = None,
) -> Result:
    """Minimise the combined objective over the design z with Adam.

    Args:
        base: the walker (its slope is the design slope); config: ``knee="fourbar"``.
        par: the parametrization; spec: objective weights.
        x0: section-state guess of the first design's gait (e.g. :func:`jaxwalk.periodic.section_guess`).
        z0: the first design (default 0: the base knee).
        settings: :class:`LoopSettings`.
        log_path: JSON-lines log, one entry per evaluated design (overwritten).
        stream: progress output (default stderr; ``False`` for none).
        cache: an :class:`optimize.objectives.EvaluationCache` shared with other runs (e.g. other
            weightings from the same start): an evaluation already in it is reused, not re-solved.
    Returns:
        :class:`Result` with the best converged design.
    Raises:
        DesignFailure: the first design has no periodic gait, or ``max_failures`` designs failed.
    """
    settings = LoopSettings() if settings is None else settings
    stream = sys.stderr if stream is None else stream
    log = open(log_path, "w") if log_path else None  # noqa: SIM115 (closed in finally)
    z = jnp.zeros(4) if z0 is None else jnp.asarray(z0, jnp.float64)
    lr = settings.learning_rate
    opt = optax.inject_hyperparams(optax.adam)(learning_rate=lr)
    state = opt.init(z)
    x_guess = jnp.asarray(x0, jnp.float64)
    best: tuple[float, np.ndarray, Evaluation] | None = None
    history: list[dict] = []
    failures, since_best = 0, 0
    stop = f"iteration budget ({settings.max_iters}) spent"
    start = time.perf_counter()
    if (
        stream
        and not settings.rho_gradient
        and (float(spec.w_efficiency) != 0 or float(spec.w_stability) != 0)
    ):
        print(
            "[optimize] note: rho_gradient is off, so the gradient ignores the spectral-radius terms "
            "(their values still count in the objective)",
            file=stream,
            flush=True,
        )
    try:
        for it in range(settings.max_iters):
            ev = evaluate(
                z, x_guess, base, spec, par, config, grad=True, rho_grad=settings.rho_gradient, cache=cache
            )
            if failure_message(ev) is not None and best is not None and settings.predict:
                # the IFT prediction can overshoot on a large step: retry from the last gait itself
                ev = evaluate(
                    z,
                    best[2].gait.x,
                    base,
                    spec,
                    par,
                    config,
                    grad=True,
                    rho_grad=settings.rho_gradient,
                    cache=cache,
                )
            rec = record(it, z, ev, time.perf_counter() - start, lr)
            history.append(rec)
            if log:
                log.write(json.dumps(rec) + "\n")
                log.flush()
            msg = failure_message(ev)
            if msg is not None:
                if best is None:
                    raise DesignFailure(f"the starting design has no periodic gait: {msg}")
                failures += 1
                if stream:
                    print(
                        f"  design rejected ({msg}); back to the best design, lr {lr:.3g} -> {lr / 2:.3g}",
                        file=stream,
                        flush=True,
                    )
                if failures > settings.max_failures:
                    raise DesignFailure(f"{failures} designs failed; the last: {msg}")
                lr /= 2.0
                z, x_guess = jnp.asarray(best[1]), best[2].gait.x
                state = opt.init(z)
                state.hyperparams["learning_rate"] = jnp.asarray(lr)
                continue
            if stream:
                _progress(rec, settings.max_iters, stream)
            obj = rec["objective"]
            if best is None or obj < best[0] - settings.rel_improvement * abs(best[0]):
                since_best = 0
            else:
                since_best += 1
            if best is None or obj < best[0]:
                best = (obj, np.asarray(z), ev)
            if rec["grad_norm"] < settings.grad_tol:
                stop = f"gradient norm {rec['grad_norm']:.2e} < {settings.grad_tol:g}"
                break
            if since_best >= settings.patience:
                stop = f"no improvement by {settings.rel_improvement:g} for {settings.patience} iterations"
                break
            updates, state = opt.update(ev.grad, state, z)
            z_new = optax.apply_updates(z, updates)
            x_guess = ev.gait.x + (ev.dx_dz.T @ (z_new - z) if settings.predict else 0.0)
            z = z_new
    finally:
        if log:
            log.close()
    obj, zb, evb = best
    return Result(
        z=zb, evaluation=evb, history=history, stop_reason=stop, runtime_s=time.perf_counter() - start
    )
