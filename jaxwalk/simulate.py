"""``simulate``: fixed-step Radau IIA rollouts of the walker, with forces, energies and flags.

The jitted entry point is :func:`simulate_steps` (static: config, output count, steps per output);
:func:`simulate` is the host-side convenience wrapper that turns a horizon in seconds into those
counts and checks the parameters. Both return a :class:`Trajectory`; failures travel as data in its
``status`` bits, and a failed member's state is frozen at its last good value (never NaN).
"""

from __future__ import annotations

import dataclasses
import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_batching import custom_vmap

from jaxwalk import _linalg, contact
from jaxwalk.fourbar import with_knee_series
from jaxwalk.integrator import RADAU_B, RADAU_C, newton_lu, radau_step
from jaxwalk.kinematics import lowest_points
from jaxwalk.params import WalkerConfig, WalkerParams
from jaxwalk.validate import validate
from jaxwalk.walker import acceleration, energies, stiff_jacobian

# status bits (Trajectory.status); any of FATAL freezes the state
NEWTON_NOT_CONVERGED = 1
NONFINITE = 2
HIP_LOW = 4
KNEE_OUT_OF_RANGE = 8
MAX_STEPS = 16
FATAL = NONFINITE | HIP_LOW | KNEE_OUT_OF_RANGE | MAX_STEPS
STATUS_TEXT = {
    NEWTON_NOT_CONVERGED: "Newton did not converge",
    NONFINITE: "non-finite state (integrator failure)",
    HIP_LOW: "hip fell below 70 % of the leg length",
    KNEE_OUT_OF_RANGE: "knee angle left [-20, 120] deg",
    MAX_STEPS: "adaptive step budget exhausted (integrator failure)",
}
HIP_LOW_FRACTION = 0.7
KNEE_RANGE = (math.radians(-20.0), math.radians(120.0))


def describe_status(code: int) -> str:
    """Human-readable text of a status bit field."""
    code = int(code)
    if code == 0:
        return "ok"
    return "; ".join(t for b, t in STATUS_TEXT.items() if code & b)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class State:
    """Integrator state: time [s], q (6,), qd (6,), dissipated energy so far [J], stage accelerations
    (2, 6) (whose last is the acceleration at ``t``): the fixed-step paths carry it twice as the next
    step's guess, the adaptive one the last step's two stages, from which it extrapolates its guess."""

    t: jax.Array
    q: jax.Array
    qd: jax.Array
    dissipated: jax.Array
    a: jax.Array
    status: jax.Array


def make_state(q, qd, t=0.0) -> State:
    """A :class:`State` at rest in its integrator fields."""
    q = jnp.asarray(q, jnp.float64)
    return State(
        t=jnp.asarray(t, jnp.float64),
        q=q,
        qd=jnp.asarray(qd, jnp.float64),
        dissipated=jnp.zeros(()),
        a=jnp.zeros((2,) + q.shape),
        status=jnp.zeros((), jnp.int32),
    )


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Trajectory:
    """Samples at the output rate. Leading axis: output samples (after any batch axes).

    Attributes:
        t: time [s]; q, qd: (…, 6) state.
        grf: (…, 2, 2) ground force on foot 1 / foot 2 as (F_t, F_n) [N] at the sample.
        grf_max: (…, 2) largest normal force of each foot since the previous sample (all stages) [N].
        knee_torque: (…, 2) kneecap torques [N m].
        contact_pos: (…, 2, 2) lowest points of the feet [m].
        contact_vel: (…, 2, 2) velocity (v_t, v_n) of the feet's material points at those points [m/s].
        kinetic, potential, elastic_knee, elastic_ground: energies [J].
        dissipated: energy dissipated since t = 0 (kneecap + contact damping + friction) [J].
        newton_err: largest Newton error since the previous sample: the relative size of the last
            update (fixed steps), the estimated relative error left after it (adaptive steps; see
            :func:`jaxwalk.integrator.radau_step`). Above ``WalkerConfig.newton_tol``: not converged.
        n_steps: integrator steps attempted since the previous sample (rejected ones included).
        n_rejected: adaptive steps rejected since the previous sample.
        status: status bits (see ``describe_status``), sticky.
        final: the :class:`State` at the end (to continue a simulation).
    """

    t: jax.Array
    q: jax.Array
    qd: jax.Array
    grf: jax.Array
    grf_max: jax.Array
    knee_torque: jax.Array
    contact_pos: jax.Array
    contact_vel: jax.Array
    kinetic: jax.Array
    potential: jax.Array
    elastic_knee: jax.Array
    elastic_ground: jax.Array
    dissipated: jax.Array
    newton_err: jax.Array
    n_steps: jax.Array
    n_rejected: jax.Array
    status: jax.Array
    final: State

    @property
    def total_energy(self):
        """Mechanical + stored elastic + dissipated energy [J] (constant up to integration error)."""
        return self.kinetic + self.potential + self.elastic_knee + self.elastic_ground + self.dissipated


def prepare(p: WalkerParams, config: WalkerConfig) -> WalkerParams:
    """Derived quantities computed once per simulation: the four-bar's Chebyshev series."""
    if config.knee == "fourbar" and getattr(p, "knee_coeffs", None) is None:
        return with_knee_series(p)
    return p


def _status_of(q, qd, err, p: WalkerParams, config: WalkerConfig):
    s = jnp.where(err > config.newton_tol, NEWTON_NOT_CONVERGED, 0)
    finite = jnp.all(jnp.isfinite(q)) & jnp.all(jnp.isfinite(qd))
    s = s | jnp.where(finite, 0, NONFINITE)
    s = s | jnp.where(q[1] < HIP_LOW_FRACTION * (p.L_f + p.L_t), HIP_LOW, 0)
    tk = q[jnp.array([3, 5])]
    out = jnp.any((tk < KNEE_RANGE[0]) | (tk > KNEE_RANGE[1]))
    return (s | jnp.where(out, KNEE_OUT_OF_RANGE, 0)).astype(jnp.int32)


def _predicted_newton(p: WalkerParams, config: WalkerConfig, st: State, h, inverse: bool = False):
    """Newton matrix at the predicted end of the step (explicit Taylor predictor), not its start:
    when a foot strikes or the kneecap engages during the step, the start has no contact stiffness and
    a start-point Jacobian makes the fixed Newton budget diverge. Returns (LU factors, or the inverse
    with ``inverse``: see :func:`~jaxwalk.integrator.newton_lu`; (K_q, K_v))."""
    a = st.a[-1]
    q, v = st.q + h * st.qd + 0.5 * h**2 * a, st.qd + h * a
    kq, kv = jax.lax.stop_gradient(stiff_jacobian(q, v, p, config))
    lu = jax.lax.stop_gradient(newton_lu(lambda *_: (kq, kv), q, v, h, inverse))
    return lu, (kq, kv)


@jax.custom_jvp
def _tangent_like(carry, like):
    """``carry`` unchanged; under forward-mode differentiation, its leaves carry tangents (zeros where
    they had none) whenever anything in ``like`` does, batched like ``like``'s under ``vmap``.

    A loop carry that enters a ``lax.scan`` with no tangent (a constant start: the time, the dissipated
    energy, a running maximum) and gains one in the body makes JAX's JVP of the loop trace its body a
    second time, and nested loops multiply that. Starting the carries differentiated keeps it to one
    pass. ``jax.jacfwd`` is a ``vmap`` of the JVP, and a scan's batching rule has the same fixpoint: a
    zero tangent is an unbatched constant, becomes batched in the body, and the body is batched
    again (the pin step map's 10k-equation differentiated step body four times). So the tangents
    start batched too: each is selected against a value computed from ``like``'s tangents. Derivatives
    are unchanged (the tangents start at zero, whatever the predicate).
    """
    return carry


@_tangent_like.defjvp
def _tangent_like_jvp(primals, tangents):
    # custom_jvp instantiates symbolic zeros: every leaf of the carry's tangent is an array here
    dlike = [
        d.ravel()[0]
        for d in jax.tree.leaves(tangents[1])
        if np.dtype(d.dtype) != jax.dtypes.float0 and d.size and jnp.issubdtype(d.dtype, jnp.inexact)
    ]
    if not dlike:
        return primals[0], tangents[0]
    anchor = sum(dlike)

    def batched(d):
        # select d itself over a value that varies with the tangents (their batch axis): linear in
        # the tangents (so reverse mode transposes it) and exact whatever ``anchor`` holds
        if not jnp.issubdtype(d.dtype, jnp.inexact):
            return d
        other = jnp.broadcast_to(anchor, d.shape).astype(d.dtype)
        return jax.lax.select_n(jnp.zeros(d.shape, bool), d, other)

    return primals[0], jax.tree.map(batched, tangents[0])


def _predicted_lu(p: WalkerParams, config: WalkerConfig, st: State, h):
    """LU factors of :func:`_predicted_newton` alone."""
    return _predicted_newton(p, config, st, h)[0]


def _advance(p: WalkerParams, config: WalkerConfig, st: State, h, lu, iters: int, **newton):
    """One Radau step from ``st`` (its ``a`` the stage guess; ``newton``: radau_step's stopping
    options): (q1, v1, stage guess, dissipated, newton_err, grf_max, a, vs, Newton's iterations: with
    ``estimate`` only, else 0). With ``estimate`` (the adaptive step) the stages' dissipated power and
    normal forces are Newton's last evaluation of them (:func:`_converged_stage_forces`), otherwise
    the forces at the converged stages."""
    # the iteration count and the stages' forces from Newton's last field evaluation only where the
    # adaptive step asks for them (the fixed-step and step-map programs stay as they were)
    count = bool(newton.get("estimate"))
    if count:
        acc = lambda q, v: _with_stage_forces(*acceleration(q, v, p, config))  # noqa: E731
        q1, v1, a, qs, vs, err, its, last = radau_step(
            acc, st.q, st.qd, h, st.a, lu, iters, count=True, has_aux=True, **newton
        )
        p_diss, grf_n = _converged_stage_forces(config, p, qs, vs, last)
    else:
        acc = lambda q, v: acceleration(q, v, p, config)[0]  # noqa: E731
        q1, v1, a, qs, vs, err = radau_step(acc, st.q, st.qd, h, st.a, lu, iters, **newton)
        its = jnp.zeros((), err.dtype)
        p_diss, grf_n = _stages_forces(p, config, qs, vs)
    diss = st.dissipated + h * jnp.sum(RADAU_B * p_diss)
    fmax = jnp.max(grf_n, axis=0)
    return q1, v1, jnp.stack([a[-1], a[-1]]), diss, err, fmax, a, vs, its


def _with_stage_forces(qdd, aux):
    """``(qdd, (dissipated power, the feet's normal forces))`` from :func:`acceleration`'s output."""
    return qdd, (aux["p_diss"], aux["grf"][:, 1])


def _stage_forces(p: WalkerParams, config: WalkerConfig, q, v):
    """(dissipated power [W], the feet's normal forces (2,) [N]) at one state."""
    return _with_stage_forces(*acceleration(q, v, p, config))[1]


def _stages_forces(p: WalkerParams, config: WalkerConfig, qs, vs):
    """:func:`_stage_forces` at both stages (leading axis 2)."""
    return jax.vmap(lambda q, v: _stage_forces(p, config, q, v))(qs, vs)


@partial(jax.custom_jvp, nondiff_argnums=(0,))
def _converged_stage_forces(config: WalkerConfig, p: WalkerParams, qs, vs, last):
    """The stages' (dissipated power, normal forces): ``last``, Newton's last evaluation of them, at the
    iterate before its last update (within Newton's tolerance of the converged stages ``qs``, ``vs``),
    which saves the adaptive step two evaluations of the field's forces. In one process, alternating
    rounds: 64 / 256 pin walkers over 1 s 0.95x / 0.90x the time, 40 four-bar walkers 0.86x, one 10 s
    walk 0.94x (pin) / 0.92x (four-bar); the same steps and states; dissipated energy within 6e-6 J over
    10 s and the normal-force peaks within 4e-6 relative of the converged stages'. Under forward-mode
    differentiation the tangent is that of the forces at the converged stages (``last`` has none: it
    comes out of Newton's loop); central differences of the value differ from it by 2e-5 (pin) / 6e-5
    (four-bar) relative in the dissipated energy after 0.4 s against d / d slope (the value's Newton
    error varies with the parameters; 5e-7 / 2e-6 with the converged stages' forces)."""
    return last


@_converged_stage_forces.defjvp
def _converged_stage_forces_jvp(config, primals, tangents):
    p, qs, vs, last = primals
    tp, tqs, tvs, _ = tangents
    _, t_forces = jax.jvp(lambda *x: _stages_forces(x[0], config, *x[1:]), (p, qs, vs), (tp, tqs, tvs))
    return last, t_forces


def _robust_advance(p: WalkerParams, config: WalkerConfig, st: State, h, lu):
    """:func:`_advance`, with fallbacks when its simplified Newton did not converge.

    The fallback is ``config.substeps`` substeps with full Newton (the Newton matrix rebuilt at every
    iterate, four times the budget). With ``config.retry_same_step`` the same step is first retried by
    full Newton, and substepped only if that fails too: the retry converges to the same Radau step, so
    whether a step needs it changes the result only at the Newton tolerance, and the result stays a
    smooth function of the parameters when a neighbouring parameter value tips a step over
    ``newton_tol`` (substeps change it by their truncation error there: measured on the pin step map,
    steps at heel strike had Newton errors of 2.3e-6 and 3.7e-6 for some slopes 2e-6 rad apart and
    9.8e-7 for others). The substeps are the more accurate at a violent impact, hence the default.
    ``lax.cond``: only paid when taken in a single simulation; under ``vmap`` every branch runs.
    Both fallbacks run one copy of the full-Newton step in the program (a scan over
    ``config.substeps`` slots): the pin periodic-gait Newton program traced in 28 s and compiled in
    34 s with it, against 39 s and 50 s with a copy per fallback (one core, the other busy).
    """
    res = _advance(p, config, st, h, lu, config.newton_iters)[:6]
    if config.substeps == 1:
        return res
    jac = lambda q, v: stiff_jacobian(q, v, p, config)  # noqa: E731

    def full_newton(n_sub):
        # n_sub (traced: 1 or config.substeps) substeps of h / n_sub with full Newton; one copy of the
        # step in the program for both fallbacks (a scan of config.substeps slots, the unused ones skipped
        # by lax.cond, so that the fallback stays reverse-differentiable)
        hs = h / n_sub

        def sub(c, i):
            def go(c):
                s, e, f = c
                q1, v1, a, diss, err, fmax = _advance(p, config, s, hs, jac, 4 * config.newton_iters)[:6]
                s = dataclasses.replace(s, q=q1, qd=v1, a=a, dissipated=diss)
                return s, jnp.maximum(e, err), jnp.maximum(f, fmax)

            return jax.lax.cond(i < n_sub, go, lambda c: c, c), None

        init = _tangent_like((st, jnp.zeros(()), jnp.zeros(2)), (p, st, h))
        (s, e, f), _ = jax.lax.scan(sub, init, jnp.arange(config.substeps))
        return s.q, s.qd, s.a, s.dissipated, e, f

    if not config.retry_same_step:
        return jax.lax.cond(res[4] > config.newton_tol, lambda: full_newton(config.substeps), lambda: res)

    def attempt(r, k):
        # k = 0: the same step by full Newton; k = 1: substeps, only if that failed too
        run = (k == 0) | (r[4] > config.newton_tol)
        n_sub = jnp.where(k == 0, 1, config.substeps)
        return jax.lax.cond(run, lambda: full_newton(n_sub), lambda: r), None

    def fallback():
        return jax.lax.scan(attempt, res, jnp.arange(2))[0]

    return jax.lax.cond(res[4] > config.newton_tol, fallback, lambda: res)


def _commit(p: WalkerParams, config: WalkerConfig, st: State, h, res, accept=True):
    """Apply a step result to the state: sticky status, freeze on a fatal flag (never NaN)."""
    q1, v1, a, diss, err, fmax = res
    alive = (st.status & FATAL) == 0
    status = st.status | _status_of(q1, v1, err, p, config)
    keep = alive & ((status & FATAL) == 0) & accept
    new = State(
        t=jnp.where(accept, st.t + h, st.t),
        q=jnp.where(keep, q1, st.q),
        qd=jnp.where(keep, v1, st.qd),
        dissipated=jnp.where(keep, diss, st.dissipated),
        a=jnp.where(keep, a, st.a),
        status=jnp.where(alive & accept, status, st.status),
    )
    return new, jnp.where(keep, err, 0.0), jnp.where(keep, fmax, 0.0)


def _step_block(p: WalkerParams, config: WalkerConfig, state: State):
    """``config.jac_every`` fixed steps sharing one Newton matrix. Returns (state, newton_err, grf_max)."""
    h = p.dt
    lu = _predicted_lu(p, config, state, h)

    def frozen(st: State):
        return st.q, st.qd, st.a, st.dissipated, jnp.zeros(()), jnp.zeros(2)

    @jax.checkpoint
    def one(st: State, _):
        alive = (st.status & FATAL) == 0
        # a failed member stops computing (in a single simulation; under vmap both branches run)
        res = jax.lax.cond(alive, lambda s: _robust_advance(p, config, s, h, lu), frozen, st)
        new, err, fmax = _commit(p, config, st, h, res)
        return new, (err, fmax)

    state, (errs, fmax) = jax.lax.scan(one, state, None, length=config.jac_every)
    return state, jnp.max(errs), jnp.max(fmax, axis=0)


# --- adaptive step size --------------------------------------------------------------------------
#: weight of the embedded second-order estimate: err = h GAMMA0 (f0 - 1.5 F1 + 0.5 F2), the difference
#: between Radau's quadrature (0, 3/4, 1/4) and the order-2 one (GAMMA0, 3/4 - 1.5 GAMMA0, 1/4 + GAMMA0/2)
#: on the nodes (0, 1/3, 1)
GAMMA0 = 1.0 / 6.0
SAFETY, FAC_MIN, FAC_MAX = 0.9, 0.2, 4.0
#: after a Newton failure the next steps stay at or below CAP_FRACTION of the failed step, a ceiling that
#: rises by CAP_RELAX (4 notches of the step grid below) per accepted step. Newton fails where a step is
#: too long for the contact's nonlinearity (89 % of the rejections of a 10 s pin walk; the exact
#: Jacobian fails as often), and without the ceiling the controller proposed the failed size again
#: right after the quartered step: 595 of 660 failures came singly, every second step in those
#: stretches. Measured, 10 s walks: pin 4393 -> 3960 attempted steps, 743 -> 337 rejected, Newton
#: iterations -12 %; four-bar 4239 -> 3871, 698 -> 324; 20 batched pin walkers over 9 s 78046 ->
#: 71568 member steps. Fractions 0.35 / 0.71 gave 3957 / 4335 pin steps, a rise of 2 / 8 notches 4245 / 4079.
CAP_FRACTION = 0.5
CAP_RELAX = 2.0 ** (4 / 16)
# step sizes are rounded down to the grid dt_max * 2^(-n / H_GRID): a batched and a single call of the same
# member (whose error estimates differ in the last bits) then take the same steps, unless a proposed step
# falls within rounding of a grid point, and a step costs on average 1 - 2^(-1 / (2 H_GRID)) ~ 2 % more
H_GRID = 16
#: output samples per while_loop of :func:`simulate_adaptive` (a scan runs the windows): under ``vmap`` a
#: loop selects its whole carry, the window's output buffers included, once per iteration, so a buffer
#: of the whole horizon made each step cost O(horizon) (16 pin walkers: 1.23e4 steps/s over 10 s, 7.5e3
#: over 20 s); a window of 0.5 s at 10 ms keeps that small while members still keep their own steps
SAMPLES_PER_WINDOW = 50


#: an accepted adaptive step whose Newton converged within this many iterations hands its Newton matrix
#: (the inverse, and K_q, K_v for the error filter) to the next step, which uses it if it has the same size
#: (steps sit on a grid, so a step size repeats, e.g. at ``dt_max`` in swing) instead of a new Jacobian
#: and inverse (13.6 us in a ``fori_loop`` against 23 us for a whole attempted pin step, before). 10 s
#: pin walks: 40 % of the steps keep the matrix, at 2.2 Newton iterations; 20 s walks 0.86-0.90x the
#: time (four-bar 0.88-0.92x). Under ``vmap`` a batch builds no new matrix in the steps where every
#: member keeps its own (:func:`_kept_or_new_newton`): 20 % of a batch of 64 pin walkers' loop
#: iterations over 1 s (37 % of its member steps keep a matrix)
REUSE_ITERS = 2


def adaptive_hist0(n: int = 6, dtype=jnp.float64):
    """The step controller's starting ``hist`` for :func:`_adaptive_step` (``n`` coordinates): no previous
    step, no ceiling, no Newton matrix to reuse (inverse (2n, 2n), K_q, K_v (n, n), its step, valid)."""
    z = lambda *shape: jnp.zeros(shape, dtype)  # noqa: E731
    cache = (z(2 * n, 2 * n), z(n, n), z(n, n), z(), jnp.zeros((), bool))
    return (z(), jnp.ones((), dtype), jnp.asarray(jnp.inf, dtype), cache)


def _grid_step(h, dt_max):
    """``h`` rounded down to the step-size grid ``dt_max 2^(-n / H_GRID)`` (n >= 0 an integer)."""
    n = jnp.ceil(H_GRID * jnp.log2(dt_max / h) - 1e-6)
    return dt_max * jnp.exp2(-jnp.maximum(n, 0.0) / H_GRID)


def _filtered_error(e_q, e_v, h, kq, kv):
    """Hairer-Wanner's stiff filter of the embedded estimate: ``(I - h GAMMA0 J)^-1 e``.

    ``J = [[0, I], [K_q, K_v]]`` is the first-order system's Jacobian with the stiff parts of the
    Newton matrix. The raw estimate of a stiff, decaying mode (the contact and kneecap springs and
    dampers, the regularised friction) grows like h |lambda| although the L-stable step damps that mode;
    the filter divides it by ``1 - h GAMMA0 lambda``, so the step size follows the smooth motion. Non-stiff
    components keep their O(h^3) estimate. Written as one 6 x 6 solve (:func:`jaxwalk._linalg.solve`:
    Gauss-Jordan in array operations, for one walker and under ``vmap``; not differentiated, as the
    estimate only picks step sizes on a grid, whose derivative is zero):
    ``(I - (h g)^2 K_q - h g K_v) f_v = e_v + h g K_q e_q``, ``f_q = e_q + h g f_v``.
    """
    hg = h * GAMMA0
    mat = jnp.eye(e_q.shape[0]) - hg**2 * kq - hg * kv
    f_v = _linalg.solve(mat, e_v + hg * (kq @ e_q))
    return e_q + hg * f_v, f_v


def _hermite_state(t, t0, q0, v0, a0, t1, q1, v1, a1):
    """Cubic Hermite interpolants of q (from q, v) and v (from v, a) at t in [t0, t1] (third order)."""
    h = t1 - t0
    s = jnp.clip((t - t0) / jnp.where(h > 0, h, 1.0), 0.0, 1.0)
    h00, h10 = (1 + 2 * s) * (1 - s) ** 2, s * (1 - s) ** 2
    h01, h11 = s**2 * (3 - 2 * s), s**2 * (s - 1)
    q = h00 * q0 + h10 * h * v0 + h01 * q1 + h11 * h * v1
    v = h00 * v0 + h10 * h * a0 + h01 * v1 + h11 * h * a1
    return q, v


def _extrapolated_guess(s: State, pv: State, h):
    """Stage guess for a step h from ``s``: the last step's collocation polynomial extrapolated.

    The acceleration of Radau IIA's (two-stage) collocation polynomial is the line through its stages
    (``s.a``, at 1/3 and 1 of the step from ``pv``); taken at the new step's nodes. Measured on 10 s walks
    against the stages' constant continuation, at Newton's tolerance 1e-10: pin iterations 19669 ->
    18014 (the quadratic through the step's start too: 17728); with Newton stopping at convergence
    (``radau_step``'s ``estimate``) 9199 (constant) -> 8791. The first step (no previous step) takes
    the constant.
    """
    hp = s.t - pv.t
    ratio = jnp.where(hp > 0, h / jnp.where(hp > 0, hp, 1.0), 0.0)
    slope = 1.5 * (s.a[-1] - s.a[0])  # d a / d(t / hp)
    return s.a[-1][None] + (ratio * jnp.asarray(RADAU_C))[:, None] * slope[None]


def _kept_or_new_newton(p: WalkerParams, config: WalkerConfig, s: State, h, keep, kept):
    """The adaptive step's Newton matrix (inverse, K_q, K_v): ``kept`` where ``keep``, else new
    (:func:`_predicted_newton`). Not differentiated (the inputs are ``stop_gradient``-ed).

    One walker: a ``lax.cond``, so a kept matrix skips the Jacobian and the inverse. Under ``vmap`` a
    ``lax.cond`` on a batched predicate runs both branches for every member; here the batch builds new
    matrices (for all its members, each then selected) only when one of them needs one, and none when
    every member keeps its own (``keep`` is also true for a member whose loop has stopped, which
    :func:`simulate_adaptive`'s batched ``while_loop`` discards anyway).
    """

    def new(p, s, h):
        lu, (kq, kv) = _predicted_newton(p, config, s, h, inverse=True)
        return lu, kq, kv

    @custom_vmap
    def pick(keep, kept, p, s, h):
        return jax.lax.cond(keep, lambda: kept, lambda: new(p, s, h))

    @pick.def_vmap
    def _pick_vmap(axis_size, in_batched, keep, kept, p, s, h):
        axes = jax.tree.map(lambda b: 0 if b else None, in_batched[2:])
        (keep,) = _linalg.broadcast_unbatched(axis_size, in_batched[:1], keep)
        kept = _linalg.broadcast_unbatched(axis_size, in_batched[1], *kept)

        def some_new():
            fresh = jax.vmap(new, in_axes=axes, axis_size=axis_size)(p, s, h)
            sel = lambda k, f: jnp.where(keep.reshape((-1,) + (1,) * (k.ndim - 1)), k, f)  # noqa: E731
            return jax.tree.map(sel, kept, fresh)

        out = jax.lax.cond(jnp.all(keep), lambda: kept, some_new)
        return out, jax.tree.map(lambda _: True, out)

    sg = jax.lax.stop_gradient
    return pick(keep, sg(kept), sg(p), sg(s), sg(h))


def _adaptive_step(p: WalkerParams, config: WalkerConfig, s: State, pv: State, hp, hist, t_stop, active=True):
    """One attempted adaptive Radau step from ``s``; no step ends after ``t_stop`` (the horizon's end).

    Steps do not land on output times: :func:`simulate_adaptive` interpolates the output between ``pv``
    (the state before the last accepted step) and the new state. Local error: the embedded estimate
    above on (q, qd), stiffly filtered (:func:`_filtered_error`), scaled by atol + rtol |y| (RMS norm);
    the step is accepted if <= 1 and Newton converged. Next step: ``h * clip(0.9 err^(-1/3), 0.2, 4)``,
    and after an accepted step no more than Gustafsson's predictive factor
    ``(h / h_prev) (err_prev / err)^(1/3)`` allows (fewer rejections where the error rises steadily, e.g.
    into an impact). A Newton failure quarters the step, and the steps after it stay at or below half
    the failed one, a ceiling that rises by CAP_RELAX per accepted step (see CAP_FRACTION). A step at
    dt_min is accepted whatever its error (flagged if Newton failed). ``hist`` = (previous accepted
    step, its error, the ceiling, the kept Newton matrix: :func:`adaptive_hist0`) for the controller.
    The Newton matrix (and the filter's K_q, K_v) is the last step's when that step kept it
    (:data:`REUSE_ITERS`) and this step has its size, else new at the predicted step end; a kept matrix
    whose Newton fails rejects the step and retries the same size with a new one, without the ceiling.
    ``active``: false for a member of a batched loop that has stopped (its step is discarded), so that
    it never asks the batch for a new Newton matrix (:func:`_kept_or_new_newton`).
    Newton starts from :func:`_extrapolated_guess`
    and stops once converged to ``config.newton_tol`` (``radau_step``'s ``estimate``), not at 1e-10:
    its error then is 1e-6 of the accelerations, far below the local error the step is held to.

    Returns:
        (new state, new pv, next step size, new hist, newton_err, grf_max of the step, accepted).
    """
    h_acc, e_acc, h_cap, (lu_c, kq_c, kv_c, h_c, ok_c) = hist
    hh = jnp.clip(jnp.minimum(hp, t_stop - s.t), 0.0, p.dt_max)
    reuse = ok_c & (hh == h_c)
    keep = reuse | ~jnp.asarray(active, bool)
    lu, kq, kv = _kept_or_new_newton(p, config, s, hh, keep, (lu_c, kq_c, kv_c))
    guess = dataclasses.replace(s, a=_extrapolated_guess(s, pv, hh))
    newton = dict(stop_tol=config.newton_tol, estimate=True)
    q1, v1, _, diss, nerr, fm, a, vs, its = _advance(p, config, guess, hh, lu, config.newton_iters, **newton)
    e_v = hh * GAMMA0 * (s.a[-1] - 1.5 * a[0] + 0.5 * a[1])
    e_q = hh * GAMMA0 * (s.qd - 1.5 * vs[0] + 0.5 * vs[1])
    e_q, e_v = _filtered_error(e_q, e_v, hh, kq, kv)
    y0 = jnp.concatenate([s.q, s.qd])
    y1 = jnp.concatenate([q1, v1])
    scale = p.atol + p.rtol * jnp.maximum(jnp.abs(y0), jnp.abs(y1))
    err = jnp.sqrt(jnp.mean((jnp.concatenate([e_q, e_v]) / scale) ** 2))
    err = jnp.where(jnp.isfinite(err), err, jnp.inf)
    newton_ok = nerr <= config.newton_tol
    # a reused matrix that failed: the same step again with a new one (not a Newton failure)
    stale = reuse & ~newton_ok
    at_min = (hh <= p.dt_min * (1 + 1e-9)) & ~stale
    accept = (newton_ok & (err <= 1.0)) | at_min
    e_safe = jnp.maximum(err, 1e-10)
    fac = jnp.clip(SAFETY * e_safe ** (-1.0 / 3.0), FAC_MIN, FAC_MAX)
    pred = SAFETY * (hh / h_acc) * (e_acc / e_safe) ** (1.0 / 3.0) * e_safe ** (-1.0 / 3.0)
    fac = jnp.where(accept & (h_acc > 0), jnp.clip(jnp.minimum(fac, pred), FAC_MIN, FAC_MAX), fac)
    fac = jnp.where(newton_ok, fac, jnp.where(stale, 1.0, 0.25))
    # a step cut short by the horizon's end says nothing about the next step's size
    clipped = hh < hp * (1 - 1e-9)
    h_new = jnp.maximum(_grid_step(jnp.clip(hh * fac, p.dt_min, p.dt_max), p.dt_max), p.dt_min)
    h_next = jnp.where(accept & clipped, jnp.maximum(h_new, hp), h_new)
    # after a Newton failure: a ceiling below the failed step (on the step grid), relaxed per accepted step
    failed_cap = _grid_step(CAP_FRACTION * hh, p.dt_max)
    h_cap = jnp.where(newton_ok | stale, jnp.where(accept, h_cap * CAP_RELAX, h_cap), failed_cap)
    h_next = jnp.maximum(jnp.minimum(h_next, h_cap), p.dt_min)
    new, e, f = _commit(p, config, s, hh, (q1, v1, a, diss, nerr, fm), accept)
    pv = jax.tree.map(lambda a_, b_: jnp.where(accept, a_, b_), s, pv)
    cache = (lu, kq, kv, hh, accept & newton_ok & (its <= REUSE_ITERS))
    hist = (jnp.where(accept, hh, h_acc), jnp.where(accept, e_safe, e_acc), h_cap, cache)
    return new, pv, h_next, hist, e, f, accept


def _output_state(t_out, prev: State, st: State):
    """(q, qd, dissipated) sampled at ``t_out``: interpolated within the last step, the state itself
    where the run stopped short of ``t_out`` (a failed member's frozen state)."""
    q, v = _hermite_state(t_out, prev.t, prev.q, prev.qd, prev.a[-1], st.t, st.q, st.qd, st.a[-1])
    done = st.t >= t_out - 1e-12
    frac = jnp.clip((t_out - prev.t) / jnp.maximum(st.t - prev.t, 1e-300), 0.0, 1.0)
    diss = prev.dissipated + frac * (st.dissipated - prev.dissipated)
    return jnp.where(done, q, st.q), jnp.where(done, v, st.qd), jnp.where(done, diss, st.dissipated)


def _sample(p: WalkerParams, config: WalkerConfig, st: State, err, fmax, n_steps=0, n_rej=0) -> Trajectory:
    _, aux = acceleration(st.q, st.qd, p, config)
    e = energies(st.q, st.qd, p, config)
    return Trajectory(
        t=st.t,
        q=st.q,
        qd=st.qd,
        grf=aux["grf"],
        grf_max=fmax,
        knee_torque=aux["knee_torque"],
        contact_pos=aux["contact_pos"] if config.contact else lowest_points(st.q, p, config.knee),
        contact_vel=aux["contact_vel"]
        if config.contact
        else contact.contact_state(st.q, st.qd, p, config.knee)[2],
        dissipated=st.dissipated,
        newton_err=err,
        n_steps=jnp.asarray(n_steps, jnp.int32),
        n_rejected=jnp.asarray(n_rej, jnp.int32),
        status=st.status,
        final=None,
        **e,
    )


def _with_stage_guess(p: WalkerParams, config: WalkerConfig, st: State) -> State:
    """Stage guess = the acceleration at the start (the guess carried in a state may be stale or zero)."""
    a0 = acceleration(st.q, st.qd, p, config)[0]
    return dataclasses.replace(st, a=jnp.stack([a0, a0]))


def _prepend(first: Trajectory, traj: Trajectory, final: State) -> Trajectory:
    """The initial sample followed by the scanned ones."""
    fields = {
        f.name: jnp.concatenate([getattr(first, f.name)[None], getattr(traj, f.name)], axis=0)
        for f in dataclasses.fields(Trajectory)
        if f.name != "final"
    }
    return Trajectory(final=final, **fields)


@partial(jax.jit, static_argnames=("config", "n_out", "save_every"))
def simulate_steps(
    params: WalkerParams, state0: State, config: WalkerConfig, n_out: int, save_every: int
) -> Trajectory:
    """Integrate ``n_out * save_every`` fixed steps of ``params.dt`` and sample every ``save_every``.

    Pure and jitted: vmap it over batched ``params`` / ``state0`` for sweeps. The first sample is the
    initial state (so the trajectory has ``n_out + 1`` samples).

    Args:
        params: walker parameters (``params.dt`` is the step; traced, so a dt sweep never recompiles).
        state0: initial :class:`State`.
        config: static configuration; ``save_every`` must be a multiple of ``config.jac_every``.
        n_out: number of output samples after the initial one.
        save_every: integration steps per output sample.
    Returns:
        :class:`Trajectory` with ``n_out + 1`` samples and the final state.
    """
    if save_every % config.jac_every:
        raise ValueError("save_every must be a multiple of config.jac_every")
    n_blocks = save_every // config.jac_every
    params = prepare(params, config)

    def out_step(st: State, _):
        def blk(carry, _):
            s, e, f = carry
            s, e1, f1 = _step_block(params, config, s)
            return (s, jnp.maximum(e, e1), jnp.maximum(f, f1)), None

        init = _tangent_like((st, jnp.zeros(()), jnp.zeros(2)), (params, st))
        (st, err, fmax), _ = jax.lax.scan(blk, init, None, length=n_blocks)
        return st, _sample(params, config, st, err, fmax, save_every)

    state0 = _tangent_like(_with_stage_guess(params, config, state0), (params, state0))
    first = _sample(params, config, state0, jnp.zeros(()), jnp.zeros(2))
    final, traj = jax.lax.scan(out_step, state0, None, length=n_out)
    return _prepend(first, traj, final)


def simulate_state_steps(
    params: WalkerParams, state0: State, config: WalkerConfig, n_steps: int, step_size, stop
) -> State:
    """``n_steps`` Radau steps whose sizes are a smooth function of the state: the states after each.

    The rollout of the step map (:mod:`jaxwalk.step_map`). An error-controlled step sequence (accept,
    reject, a step grid) makes a result piecewise smooth in the initial state and the parameters;
    steps ``h = step_size(state)`` with a smooth ``step_size`` keep it smooth, while following the
    motion (short steps at a strike, long ones in free swing). Pure, not jitted (called inside the
    step map's programs).

    Args:
        params: walker parameters.
        state0: initial :class:`State`.
        config: static configuration (``jac_every`` is ignored: a Newton matrix per step).
        n_steps: static; the number of steps.
        step_size: ``State -> h`` [s], smooth and positive.
        stop: ``(State before, State after) -> bool``: once true, the later steps are skipped (their
            states repeat the last one; a fatal status bit stops them too). In an unbatched call the
            skipped steps cost nothing (``lax.cond``); under ``vmap`` they are computed and discarded.
    Returns:
        :class:`State` whose leaves have a leading axis of ``n_steps + 1`` (the first is ``state0``).
    """
    params = prepare(params, config)

    @jax.checkpoint
    def one(carry, _):
        st, done = carry

        def go(st: State) -> State:
            h = step_size(st)
            res = _robust_advance(params, config, st, h, _predicted_lu(params, config, st, h))
            return _commit(params, config, st, h, res)[0]

        run = ((st.status & FATAL) == 0) & ~done
        new = jax.lax.cond(run, go, lambda s: s, st)
        return (new, done | stop(st, new)), new

    state0 = _tangent_like(_with_stage_guess(params, config, state0), (params, state0))
    _, states = jax.lax.scan(one, (state0, jnp.zeros((), bool)), None, length=n_steps)
    return jax.tree.map(lambda a, b: jnp.concatenate([a[None], b], axis=0), state0, states)


@partial(jax.jit, static_argnames=("config", "n_out"))
def simulate_adaptive(
    params: WalkerParams, state0: State, config: WalkerConfig, n_out: int, out_dt
) -> Trajectory:
    """Adaptive-step Radau IIA rollout sampled every ``out_dt`` seconds (``n_out`` samples after t0).

    Local error control by ``params.rtol`` / ``params.atol`` between ``params.dt_min`` and
    ``params.dt_max``, first step ``params.dt`` (see :func:`_adaptive_step`). Steps follow the
    dynamics, not the output grid: a sample between two steps is the cubic Hermite interpolant of the
    step's ends (third order, as the method; the forces and energies of the samples are evaluated at
    those states after the rollout, all samples at once), and only the horizon's end is landed on
    exactly, so ``final`` is the state at ``t0 + n_out * out_dt``. One ``while_loop`` per window of
    :data:`SAMPLES_PER_WINDOW` samples (a ``scan`` over the windows): under ``vmap`` every member keeps its
    own step sizes and its own place on the output grid, and a window runs until its slowest member is
    done (no synchronisation at the output times within it).
    Pure and jitted; vmappable. Forward-mode derivatives (``jax.jvp``, ``jax.jacfwd``) work; reverse
    mode does not pass a ``while_loop``: use :func:`simulate_steps` for ``jax.grad``.

    Returns:
        :class:`Trajectory` with ``n_out + 1`` samples; a member that failed keeps its last good
        state and its sample times continue on the output grid. ``n_steps`` / ``n_rejected`` count the
        steps attempted from within each output interval (a step belongs to the interval it starts in);
        more than ``config.max_steps_per_output`` of them stops the run (status MAX_STEPS).
    """
    params = prepare(params, config)
    state0 = _with_stage_guess(params, config, state0)
    t0 = state0.t
    t_stop = t0 + n_out * out_dt
    dtype = state0.t.dtype

    def t_out(k):
        return jnp.minimum(t0 + (k + 1) * out_dt, t_stop)

    window = min(n_out, SAMPLES_PER_WINDOW)
    n_windows = -(-n_out // window)

    # a window's output buffers, with one spare row: members with nothing to write write there
    def buffers():
        z = lambda *shape: jnp.zeros((window + 1,) + shape, dtype)  # noqa: E731
        zi = jnp.zeros((window + 1,), jnp.int32)
        return dict(q=z(6), qd=z(6), dissipated=z(), status=zi, err=z(), fmax=z(2), n=zi, nrej=zi)

    def alive(st):
        return (st.status & FATAL) == 0

    def run_window(carry, w):
        # the steps until the window's last sample is written (or the member failed)
        k_hi = jnp.minimum((w + 1) * window, n_out)  # first sample index after this window

        def needs_emit(c):
            st, _, _, _, k, (_, _, n, _), _ = c
            return (k < k_hi) & ((t_out(k) <= st.t + 1e-12) | (~alive(st) & (n > 0)))

        def emit(c):
            # write sample k from the current step (an interval's counters go with its sample, then reset)
            st, prev, h, hist, k, acc, buf = c
            emax, fmax, n, nrej = acc
            want = needs_emit(c)
            row = jnp.where(want, k - w * window, window)
            q, v, diss = _output_state(t_out(k), prev, st)
            vals = dict(q=q, qd=v, dissipated=diss, status=st.status, err=emax, fmax=fmax, n=n, nrej=nrej)
            buf = {key: buf[key].at[row].set(vals[key].astype(buf[key].dtype)) for key in buf}
            acc = jax.tree.map(lambda a_: jnp.where(want, jnp.zeros_like(a_), a_), acc)
            return st, prev, h, hist, k + want.astype(k.dtype), acc, buf

        def cond(c):
            st, k = c[0], c[4]
            return alive(st) & (k < k_hi)

        def body(c):
            st, prev, h, hist, k, (emax, fmax, n, nrej), buf = c
            # ``active``: the loop's own test, for the batched Newton matrix (:func:`_kept_or_new_newton`)
            active = alive(st) & (k < k_hi)
            new, pv, h_next, hist, e, f, accept = _adaptive_step(
                params, config, st, prev, h, hist, t_stop, active
            )
            n = n + 1
            over = (n >= config.max_steps_per_output) & (new.t < t_out(k) - 1e-12)
            flag = jnp.where(over, MAX_STEPS, 0).astype(jnp.int32)
            new = dataclasses.replace(new, status=new.status | flag)
            acc = (jnp.maximum(emax, e), jnp.maximum(fmax, f), n, nrej + (~accept))
            return jax.lax.while_loop(needs_emit, emit, (new, pv, h_next, hist, k, acc, buf))

        # first the samples the last step of the previous window already passed (a step longer than
        # the output interval can cross into this window), then the steps
        start = jax.lax.while_loop(needs_emit, emit, (*carry, buffers()))
        st, prev, h, hist, k, acc, buf = jax.lax.while_loop(cond, body, start)
        # a member that stopped (failed) keeps its state: the rest of its samples, with empty counters
        ks = w * window + jnp.arange(window)
        rest = ks >= k
        q, v, diss = jax.vmap(lambda t: _output_state(t, prev, st))(jax.vmap(t_out)(ks))
        fill = dict(q=q, qd=v, dissipated=diss, status=st.status)  # the counters: zero
        rows = {}
        for key, b in buf.items():
            b = b[:window]
            mask = rest.reshape((-1,) + (1,) * (b.ndim - 1))
            rows[key] = jnp.where(mask, jnp.asarray(fill.get(key, 0), b.dtype), b)
        return (st, prev, h, hist, k, acc), rows

    zero = jnp.zeros((), jnp.int32)
    hist0 = adaptive_hist0(state0.q.shape[0], dtype)
    acc0 = (jnp.zeros((), dtype), jnp.zeros(2, dtype), zero, zero)
    init = (state0, state0, params.dt, hist0, zero, acc0)
    (final, *_), rows = jax.lax.scan(run_window, init, jnp.arange(n_windows))
    samples = {key: b.reshape((n_windows * window,) + b.shape[2:])[:n_out] for key, b in rows.items()}
    ts = jax.vmap(t_out)(jnp.arange(n_out))
    out = State(
        t=ts.astype(dtype),
        q=samples["q"],
        qd=samples["qd"],
        dissipated=samples["dissipated"],
        a=jnp.zeros((n_out, 2, 6), dtype),
        status=samples["status"],
    )
    traj = jax.vmap(lambda s, e, f, n, r: _sample(params, config, s, e, f, n, r))(
        out, samples["err"], samples["fmax"], samples["n"], samples["nrej"]
    )
    first = _sample(params, config, state0, jnp.zeros(()), jnp.zeros(2))
    final = dataclasses.replace(final, t=jnp.asarray(t_stop, dtype))
    return _prepend(first, traj, final)


def step_counts(dt: float, t_final: float, out_dt: float | None, jac_every: int = 1) -> tuple[int, int]:
    """(n_out, save_every) covering ``t_final`` seconds at output interval ~``out_dt`` [s]."""
    if not (t_final > 0 and dt > 0):
        raise ValueError(f"t_final and dt must be positive, got t_final={t_final}, dt={dt}")
    out_dt = dt if out_dt is None else out_dt
    save_every = max(1, round(out_dt / dt))
    save_every = jac_every * max(1, round(save_every / jac_every))
    n_out = max(1, math.ceil(round(t_final / dt, 6) / save_every))
    return n_out, save_every


def simulate(
    params: WalkerParams,
    state0: State,
    config: WalkerConfig | None = None,
    *,
    t_final: float,
    out_dt: float | None = 0.01,
    adaptive: bool = True,
    check: bool = True,
) -> Trajectory:
    """Host-side wrapper: a horizon in seconds, parameters validated.

    Args:
        params: unbatched walker parameters.
        state0: initial state (see :func:`jaxwalk.initial.initial_state`).
        config: static configuration (default ``WalkerConfig()``).
        t_final: horizon [s].
        out_dt: output interval [s] (fixed step: rounded to a multiple of dt).
        adaptive: :func:`simulate_adaptive` (error-controlled steps, 5-15x faster; forward-mode
            differentiable) if True, else fixed steps of ``params.dt`` with :func:`simulate_steps`
            (reverse-mode differentiable).
        check: run :func:`jaxwalk.validate.validate` first.
    Returns:
        :class:`Trajectory`.
    """
    config = WalkerConfig() if config is None else config
    if check:
        validate(params, config)
    if adaptive:
        if not (t_final > 0 and out_dt is not None and out_dt > 0):
            raise ValueError(f"t_final and out_dt must be positive, got {t_final}, {out_dt}")
        n_out = max(1, math.ceil(round(t_final / out_dt, 6)))
        return simulate_adaptive(params, state0, config, n_out, out_dt)
    n_out, save_every = step_counts(float(params.dt), t_final, out_dt, config.jac_every)
    return simulate_steps(params, state0, config, n_out, save_every)


def status_summary(traj: Trajectory) -> str:
    """'ok' or a description of the first failure with its time."""
    st = np.asarray(traj.status)
    if st.ndim != 1:
        raise ValueError("status_summary expects an unbatched trajectory")
    if st[-1] == 0:
        return "ok"
    i = int(np.argmax(st != 0))
    return f"{describe_status(st[-1])} (first flagged at t = {float(traj.t[i]):.3f} s)"
