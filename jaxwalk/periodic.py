"""Periodic gaits of the walker: fixed points of the touchdown step map, with stability and energy.

:func:`periodic_gait` is the traceable, differentiable core (Newton on :func:`jaxwalk.step_map.step_map`
by :func:`jaxwalk.limit_cycle.find_fixed_point`; gradients with respect to any parameter leaf by the
implicit function theorem). :func:`solve` is its jitted, cached host-side front end, and
:func:`section_guess` finds a starting guess by walking from :func:`jaxwalk.initial.initial_state`.

Cost on the 2-core CPU (``benchmarks/periodic_compile.py``, the default walkers at -1 deg): a solve
from the guess 1.5 s (pin) / 2.3 s (four-bar) once compiled; tracing, lowering and compiling the solver
45 s / 71 s (the persistent compilation cache keeps XLA's part, 33 s / 54 s of it, across runs; the
trace, 11 s / 15 s, is paid in every process).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxwalk import step_map as sm
from jaxwalk.initial import initial_state
from jaxwalk.limit_cycle import find_fixed_point
from jaxwalk.params import WalkerConfig, WalkerParams
from jaxwalk.simulate import describe_status, make_state, simulate
from jaxwalk.validate import validate

TOL = 1e-11  # Newton stops once max |P(x) - x| is below this
ITERS = 12  # Newton budget
SETTLE_S = 3.0  # [s] walked from the initial state before the section guess is taken
REFINE_STEPS = 4  # step-map iterations on the walked guess before Newton (see gait_guess)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PeriodicGait:
    """A periodic gait on the touchdown section (:mod:`jaxwalk.step_map`).

    Attributes:
        x: reduced section state (10,) at touchdown (legs relabelled: leg 1 touches down).
        residual: ``max |P(z) - z|`` at Newton's last evaluated iterate ``z`` (<= ``tol`` when
            converged); ``x`` is that iterate after its Newton update, so it is nearer the fixed point.
            period, dissipated, advance, cot, multipliers and jacobian are those of ``z``, within
            ``tol`` of ``x`` (:func:`jaxwalk.limit_cycle.find_fixed_point`).
        converged: ``residual <= tol`` of the solve.
        multipliers: Floquet multipliers (complex, (10,)), by decreasing magnitude.
        period: step period [s].
        dissipated: energy dissipated per step [J].
        advance: hip displacement along the slope per step (the step length) [m].
        cot: cost of transport ``dissipated / (weight * advance)`` [-] (= sin|slope| on a periodic
            gait: the energy identity).
        jacobian: the step map's Jacobian (10, 10) at ``z``.
    """

    x: jax.Array
    residual: jax.Array
    converged: jax.Array
    multipliers: jax.Array
    period: jax.Array
    dissipated: jax.Array
    advance: jax.Array
    cot: jax.Array
    jacobian: jax.Array

    @property
    def spectral_radius(self):
        """Largest multiplier magnitude (< 1: asymptotically stable)."""
        return jnp.max(jnp.abs(self.multipliers), axis=-1)

    @property
    def speed(self):
        """Mean forward velocity along the slope [m/s]."""
        return self.advance / self.period

    def stability(self) -> str:
        """How the largest multiplier sits (host side): 'stable' or how it left the unit circle."""
        lam = complex(np.asarray(self.multipliers)[0])
        if abs(lam) < 1.0:
            return "stable"
        if abs(lam.imag) > 1e-9:
            return "unstable: a complex pair outside the unit circle (Neimark-Sacker)"
        return (
            "unstable: a multiplier beyond -1 (period doubling)"
            if lam.real < 0
            else ("unstable: a multiplier beyond +1 (fold / saddle)")
        )


def periodic_gait(
    x0,
    p: WalkerParams,
    config: WalkerConfig,
    *,
    iters: int = ITERS,
    tol: float = TOL,
    differentiable_multipliers: bool = False,
):
    """The periodic gait nearest ``x0`` (traceable; differentiable in ``p`` by the IFT).

    Args:
        x0: initial guess of the section state (10,), e.g. :func:`section_guess`.
        p: parameters; config: static configuration.
        iters: Newton budget; tol: residual tolerance.
        differentiable_multipliers: static; by default the multipliers come free from Newton's last
            Jacobian but carry no derivatives; True recomputes the Jacobian at the root so that they
            do (second derivatives of the step map: a much larger compilation).
    Returns:
        :class:`PeriodicGait` (check ``converged``; nothing raises inside traced code). Its x,
        period, dissipated, advance and cot are differentiable in ``p``.
    """

    def step(z, pp):
        rec = sm.step_record(z, pp, config)
        return rec["x_next"], rec

    fp = find_fixed_point(
        step, x0, p, iters=iters, tol=tol, has_aux=True, differentiable_multipliers=differentiable_multipliers
    )
    rec = fp.aux
    cot = rec["dissipated"] / (p.weight() * rec["advance"])
    return PeriodicGait(
        x=fp.x,
        residual=fp.residual,
        converged=fp.converged & rec["found"],
        multipliers=fp.multipliers,
        period=rec["period"],
        dissipated=rec["dissipated"],
        advance=rec["advance"],
        cot=cot,
        jacobian=fp.jacobian,
    )


@functools.cache
def _jitted(config: WalkerConfig, iters: int, tol: float):
    return jax.jit(lambda x0, p: periodic_gait(x0, p, config, iters=iters, tol=tol))


def jitted_solver(config: WalkerConfig, iters: int = ITERS, tol: float = TOL):
    """The compiled ``(x0, p) -> periodic_gait(x0, p, config)`` that :func:`solve` runs (cached per
    config, iters and tol; no validation, no guess: for callers that share its compilation)."""
    return _jitted(config, iters, float(tol))


@functools.cache
def jitted_step_record(config: WalkerConfig):
    """``jax.jit`` of :func:`jaxwalk.step_map.step_record` for ``config`` (cached per config)."""
    return jax.jit(lambda x, p: sm.step_record(x, p, config))


def solve(
    p: WalkerParams,
    config: WalkerConfig,
    x0=None,
    *,
    iters: int = ITERS,
    tol: float = TOL,
    refine: int = REFINE_STEPS,
) -> PeriodicGait:
    """Host-side: validate, guess (if ``x0`` is None: :func:`gait_guess`) and solve; compiled once per config.

    Args:
        refine: step-map iterations applied to the walked guess before Newton (only when ``x0`` is
            None; see :func:`gait_guess`).

    Raises:
        ValueError: invalid parameters (see :func:`jaxwalk.validate.validate`), or the walker fell
            while walking or iterating for the guess.
    """
    validate(p, config)
    x0 = gait_guess(p, config, refine) if x0 is None else jnp.asarray(x0, jnp.float64)
    return jitted_solver(config, iters, tol)(x0, p)


def gait_guess(p: WalkerParams, config: WalkerConfig, refine: int = REFINE_STEPS) -> np.ndarray:
    """:func:`section_guess`, then ``refine`` applications of the step map.

    A stable gait attracts the map's iterates, each step shrinking the distance by about the spectral
    radius (0.41 pin, 0.56 four-bar at -1 deg): Newton from the walked guess alone diverged for the
    four-bar walker (0.05 away), and converges after the iterations.

    Raises:
        ValueError: the walker fell while walking or while iterating the map.
    """
    x = section_guess(p, config)
    if refine:
        x = iterate(x, p, config, refine)[-1]
        if not np.all(np.isfinite(x)):
            raise ValueError(
                f"no periodic gait guess: the walker fell while iterating the step map ({refine} steps)"
            )
    return x


def section_guess(p: WalkerParams, config: WalkerConfig, settle_s: float = SETTLE_S):
    """Section state at the last touchdown after walking ``settle_s`` seconds from the initial state.

    The touchdown is located on the adaptive trajectory's output grid (2 ms), which puts the guess
    within a few 1e-3 of the periodic gait for the default walkers (the gait is stable, so the walk
    has settled towards it).

    Raises:
        ValueError: the walker fell or never touched down after ``t > 1 s``.
    """
    tr = simulate(p, initial_state(p, config.knee), config, t_final=settle_s, out_dt=0.002)
    st = np.asarray(tr.status)
    y, t = np.asarray(tr.contact_pos[:, :, 1]) - float(sm.section_height(p)), np.asarray(tr.t)
    if st[-1] != 0 and (st[-1] & ~1):
        why = describe_status(int(st[-1]))
        raise ValueError(f"no periodic gait guess: the walker fell while settling ({why})")
    knee = np.asarray(tr.q)[:, [3, 5]]
    # contact switched on (see jaxwalk.step_map)
    armed = knee < float(p.scuff_angle) if config.scuff_gate else np.ones_like(knee, bool)
    hits = [
        (i, f)
        for f in (0, 1)
        for i in range(len(t) - 1)
        if y[i, f] > 0 >= y[i + 1, f] and t[i] > 1.0 and armed[i + 1, f]
    ]
    if not hits:
        raise ValueError(f"no periodic gait guess: no touchdown between 1 s and {settle_s} s")
    i, f = max(hits)
    return sm.section_state(tr, i, f)


def iterate(x, p: WalkerParams, config: WalkerConfig, n_steps: int) -> np.ndarray:
    """``n_steps`` applications of the step map from ``x`` (host loop over a jitted map): (n + 1, 10).

    A step that finds no touchdown (a fall) gives NaN rows from there on.
    """
    f = jitted_step_record(config)
    out = [np.asarray(x)]
    for _ in range(n_steps):
        x = f(x, p)["x_next"]
        out.append(np.asarray(x))
    return np.stack(out)


#: names of the reduced section state's components (leg 1 is the one touching down)
X_NAMES = (
    "theta_1f",
    "theta_1k",
    "theta_2f",
    "theta_2k",
    "xd_h",
    "yd_h",
    "theta_1f_dot",
    "theta_1k_dot",
    "theta_2f_dot",
    "theta_2k_dot",
)


def gait_trajectory(gait: PeriodicGait, p: WalkerParams, config: WalkerConfig, n_steps: int = 2, out_dt=1e-3):
    """Simulate ``n_steps`` periods (plus 5 %) of the periodic gait from its touchdown state (adaptive)."""
    q, qd = sm.full_state(jnp.asarray(gait.x), p, config.knee)
    t_final = float(gait.period) * (n_steps + 0.05)
    return simulate(p, make_state(q, qd), config, t_final=t_final, out_dt=out_dt, check=False)


def gait_descriptors(gait: PeriodicGait, p: WalkerParams, config: WalkerConfig, n_steps: int = 2) -> dict:
    """Mean of :func:`jaxwalk.gait.step_descriptors` over ``n_steps`` steps simulated from the gait.

    The first heel strike follows the section at t = 0 within a millisecond (the swing foot is 0.2 mm
    above the ground there; the strike is detected when the normal force passes the events
    threshold), so every simulated period is a complete step.
    """
    from jaxwalk.gait import DESCRIPTORS, step_descriptors

    traj = gait_trajectory(gait, p, config, n_steps)
    d = step_descriptors(jax.tree.map(np.asarray, traj), float(p.weight()))
    return {k: float(np.mean(d[k])) if len(d[k]) else float("nan") for k in DESCRIPTORS}
