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

from jaxwalk import contact
from jaxwalk.integrator import RADAU_B, newton_lu, radau_step
from jaxwalk.kinematics import lowest_points
from jaxwalk.params import WalkerConfig, WalkerParams
from jaxwalk.validate import validate
from jaxwalk.walker import acceleration, energies, stiff_jacobian

# status bits (Trajectory.status); any of FATAL freezes the state
NEWTON_NOT_CONVERGED = 1
NONFINITE = 2
HIP_LOW = 4
KNEE_OUT_OF_RANGE = 8
FATAL = NONFINITE | HIP_LOW | KNEE_OUT_OF_RANGE
STATUS_TEXT = {
    NEWTON_NOT_CONVERGED: "Newton did not converge",
    NONFINITE: "non-finite state (integrator failure)",
    HIP_LOW: "hip fell below 70 % of the leg length",
    KNEE_OUT_OF_RANGE: "knee angle left [-20, 120] deg",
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
    """Integrator state: time [s], q (6,), qd (6,), dissipated energy so far [J], stage guess (2, 6)."""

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
        kinetic, potential, elastic_knee, elastic_ground: energies [J].
        dissipated: energy dissipated since t = 0 (kneecap + contact damping + friction) [J].
        newton_err: largest relative Newton update since the previous sample.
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
    kinetic: jax.Array
    potential: jax.Array
    elastic_knee: jax.Array
    elastic_ground: jax.Array
    dissipated: jax.Array
    newton_err: jax.Array
    status: jax.Array
    final: State

    @property
    def total_energy(self):
        """Mechanical + stored elastic + dissipated energy [J] (constant up to integration error)."""
        return self.kinetic + self.potential + self.elastic_knee + self.elastic_ground + self.dissipated


def _status_of(q, qd, err, p: WalkerParams, config: WalkerConfig):
    s = jnp.where(err > config.newton_tol, NEWTON_NOT_CONVERGED, 0)
    finite = jnp.all(jnp.isfinite(q)) & jnp.all(jnp.isfinite(qd))
    s = s | jnp.where(finite, 0, NONFINITE)
    s = s | jnp.where(q[1] < HIP_LOW_FRACTION * (p.L_f + p.L_t), HIP_LOW, 0)
    tk = q[jnp.array([3, 5])]
    out = jnp.any((tk < KNEE_RANGE[0]) | (tk > KNEE_RANGE[1]))
    return (s | jnp.where(out, KNEE_OUT_OF_RANGE, 0)).astype(jnp.int32)


def _step_block(p: WalkerParams, config: WalkerConfig, state: State):
    """``config.jac_every`` steps sharing one Newton matrix. Returns (state, newton_err, grf_max).

    The Newton matrix is evaluated at the predicted end of the first step (explicit Taylor
    predictor), not at its start: when a foot strikes or the kneecap engages during the step, the
    start has no contact stiffness and a start-point Jacobian makes the fixed Newton budget diverge.
    A step whose Newton update is still above ``config.newton_tol`` is redone as
    ``config.substeps`` substeps with the Newton matrix rebuilt at every iterate and four times the
    Newton budget (``lax.cond``: only paid when taken
    in a single simulation; under ``vmap`` both branches run, see README "Performance").
    """
    h = p.dt
    acc = lambda q, v: acceleration(q, v, p, config)[0]  # noqa: E731
    jac = lambda q, v: stiff_jacobian(q, v, p, config)  # noqa: E731

    def predicted_lu(st: State, hh):
        a = st.a[-1]
        return jax.lax.stop_gradient(newton_lu(jac, st.q + hh * st.qd + 0.5 * hh**2 * a, st.qd + hh * a, hh))

    def forces(q, v):
        return contact.generalized_forces(q, v, p, config)[1]

    def advance(st: State, hh, lu, iters=config.newton_iters):
        q1, v1, a, qs, vs, err = radau_step(acc, st.q, st.qd, hh, st.a, lu, iters)
        aux = jax.vmap(forces)(qs, vs)
        diss = st.dissipated + hh * jnp.sum(RADAU_B * aux["p_diss"])
        fmax = jnp.max(aux["grf"][:, :, 1], axis=0)
        return q1, v1, jnp.stack([a[-1], a[-1]]), diss, err, fmax

    def substepped(st: State):
        hs = h / config.substeps

        def sub(c, _):
            s, e, f = c
            q1, v1, a, diss, err, fmax = advance(s, hs, jac, 4 * config.newton_iters)
            s = dataclasses.replace(s, q=q1, qd=v1, a=a, dissipated=diss)
            return (s, jnp.maximum(e, err), jnp.maximum(f, fmax)), None

        (s, e, f), _ = jax.lax.scan(sub, (st, jnp.zeros(()), jnp.zeros(2)), None, length=config.substeps)
        return s.q, s.qd, s.a, s.dissipated, e, f

    lu = predicted_lu(state, h)

    def live_step(st: State):
        res = advance(st, h, lu)
        if config.substeps > 1:
            res = jax.lax.cond(res[4] > config.newton_tol, lambda: substepped(st), lambda: res)
        return res

    def frozen(st: State):
        return st.q, st.qd, st.a, st.dissipated, jnp.zeros(()), jnp.zeros(2)

    @jax.checkpoint
    def one(st: State, _):
        alive = (st.status & FATAL) == 0
        # a failed member stops computing (in a single simulation; under vmap both branches run)
        q1, v1, a, diss, err, fmax = jax.lax.cond(alive, live_step, frozen, st)
        status = st.status | _status_of(q1, v1, err, p, config)
        keep = alive & ((status & FATAL) == 0)
        new = State(
            t=st.t + h,
            q=jnp.where(keep, q1, st.q),
            qd=jnp.where(keep, v1, st.qd),
            dissipated=jnp.where(keep, diss, st.dissipated),
            a=jnp.where(keep, a, st.a),
            status=jnp.where(alive, status, st.status),
        )
        return new, (jnp.where(keep, err, 0.0), jnp.where(keep, fmax, 0.0))

    state, (errs, fmax) = jax.lax.scan(one, state, None, length=config.jac_every)
    return state, jnp.max(errs), jnp.max(fmax, axis=0)


def _sample(p: WalkerParams, config: WalkerConfig, st: State, err, fmax) -> Trajectory:
    _, aux = acceleration(st.q, st.qd, p, config)
    e = energies(st.q, st.qd, p, config)
    return Trajectory(
        t=st.t,
        q=st.q,
        qd=st.qd,
        grf=aux["grf"],
        grf_max=fmax,
        knee_torque=aux["knee_torque"],
        contact_pos=lowest_points(st.q, p, config.knee),
        dissipated=st.dissipated,
        newton_err=err,
        status=st.status,
        final=None,
        **e,
    )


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

    def out_step(st: State, _):
        def blk(carry, _):
            s, e, f = carry
            s, e1, f1 = _step_block(params, config, s)
            return (s, jnp.maximum(e, e1), jnp.maximum(f, f1)), None

        (st, err, fmax), _ = jax.lax.scan(blk, (st, jnp.zeros(()), jnp.zeros(2)), None, length=n_blocks)
        return st, _sample(params, config, st, err, fmax)

    # stage guess: the acceleration at the start (the guess carried in state0 may be stale or zero)
    a0 = acceleration(state0.q, state0.qd, params, config)[0]
    state0 = dataclasses.replace(state0, a=jnp.stack([a0, a0]))
    first = _sample(params, config, state0, jnp.zeros(()), jnp.zeros(2))
    final, traj = jax.lax.scan(out_step, state0, None, length=n_out)
    cat = lambda a, b: jnp.concatenate([a[None], b], axis=0)  # noqa: E731
    fields = {
        f.name: cat(getattr(first, f.name), getattr(traj, f.name))
        for f in dataclasses.fields(Trajectory)
        if f.name != "final"
    }
    return Trajectory(final=final, **fields)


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
    check: bool = True,
) -> Trajectory:
    """Host-side wrapper of :func:`simulate_steps`: a horizon in seconds, parameters validated.

    Args:
        params: unbatched walker parameters.
        state0: initial state (see :func:`jaxwalk.initial.initial_state`).
        config: static configuration (default ``WalkerConfig()``).
        t_final: horizon [s].
        out_dt: output interval [s] (rounded to a multiple of dt).
        check: run :func:`jaxwalk.validate.validate` first.
    Returns:
        :class:`Trajectory`.
    """
    config = WalkerConfig() if config is None else config
    if check:
        validate(params, config)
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
