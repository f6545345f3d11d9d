"""Design objectives on the periodic gait, and their gradients by the implicit function theorem.

Every objective is a function of the design ``z`` (:mod:`optimize.params`) through the periodic gait
x*(p(z)) of :func:`jaxwalk.periodic.periodic_gait` (a fixed point of the touchdown step map P):

- **impact** (a): the smooth peak of the striking foot's normal force over the first
  ``IMPACT_STEPS * dt`` (50 ms at dt = 1e-4) after the touchdown section, in body weights:
  ``impact = T log(sum_k exp(F_n(t_k) / T)) / W`` over the step map's own integration states t_k in
  that window (:func:`jaxwalk.step_map.step_record` with ``strike_samples``: steps of dt through the
  heel strike, 2 ms and longer only after its 30 ms window), ``T = temperature * W``
  (default 0.05 W ~ 3 N) and ``W`` the walker's weight. *Why the step map's states*: the force then
  comes out of the same pass as the map's Jacobian and its parameter tangents (:func:`_map_tangents`);
  a separate 50 ms rollout from x* put one more differentiated integrator in the program. Its fixed
  dt steps and the map's agree through the spike (the map's steps differ from dt by < 1e-10 of it in
  the first 5 ms). *Why this window*: the section is the instant
  the swing foot reaches the ground, so the heel-strike spike (~10 W for Table I, 5 ms long) and the
  rebound that follows (~1.5 W, ~35 ms later) both lie in it, and the spike is the largest force of
  the whole step (mid-stance carries ~1 W); the rest of the step adds 9x the simulation cost for
  forces that never compete for the maximum. *Why this temperature*: with T = 0.05 W about five
  samples (0.1 ms apart) of the spike lie within T of its top, so the sum does not depend on where the
  sample grid falls on the spike (the sampled maximum alone moves by ~0.1 N as the design shifts the
  touchdown against the grid), while the log-sum-exp exceeds the sampled maximum by only ~2 T. The
  spike's height is a property of the compliant contact (it grows without bound as k_ground -> inf),
  so designs are compared at fixed contact parameters.
- **rigid-comparable force** (a'): the striking foot's normal force ``RIGID_DELAY`` (2 ms) after the
  heel strike on a plastic stiff contact (k 1e10 N/m^1.5, c 1000 s/m), in body weights: the force a
  rigid, perfectly plastic model (the paper's) reports after the impact, which the compliant spike of
  (a) is not (it grows without bound with the stiffness, and over the stored front the two rank the
  designs in opposite orders). :func:`jaxwalk.impact.section_rigid_force` walks it from x* itself in
  fixed steps phase-locked to the strike (smooth in the design); weighted by ``w_rigid`` (the trade-off
  front's force axis), reported always.
- **efficiency** (b): COT = sin|slope| on every passive periodic gait, so a design is more efficient
  if it walks stably on a shallower slope. The proxy (the issue's fallback) is the spectral radius
  rho = max |lambda_i| of the step map's Jacobian J at the design slope: a smaller rho keeps the gait
  stable further towards flat ground. (Locating the slope where rho = 1 and differentiating it
  implicitly would need a continuation in slope inside every evaluation: several periodic gaits per
  iteration instead of one.)
- **combined** (c): ``w_impact * impact + w_rigid * rigid + w_efficiency * rho
  + w_stability * relu(rho - rho_max)^2 + w_clearance * relu(clearance_min - clearance)^2``
  (clearance in mm); the first penalty keeps the optimiser away from the stability boundary, the second
  keeps the swing foot off the ground: the swing-foot clearance is the smooth minimum height of the
  swing foot while it passes the stance foot (:func:`jaxwalk.step_map.swing_clearance`, on the step
  from x*). *Why*: without it the first full run traded clearance for impact (41 um -> 3 um, with
  iterates at -26 um: the foot passing below ground with its contact gated off) and its optimum lost
  the periodic gait at a steeper slope than Table I; the spectral radius did not see it coming.
  Geometric feasibility needs no penalty: :mod:`optimize.params` maps every z into assembling linkages.

**Gradients** (:func:`evaluate` with ``grad=True``): forward-mode passes only, never a reverse pass
through a rollout. Every Newton iteration is one pass of the step with 14 tangents
(:func:`_newton_with_tangents`, :func:`_map_tangents`: the 10 unit directions of x and the 4 design
directions of p), so the converged iteration gives J = dP/dx at x*, ``P_p = dP/dp dp/dz`` and the
impact's and clearance's derivatives; ``dx*/dz = (I - J)^-1 P_p`` (the IFT); the impact's and
clearance's tangents along (dx*, dp) are then linear combinations. The rigid-comparable force's
tangents are one more forward pass with 4 tangents (dx*_j, dp_j) through its 5 ms plastic walk, a
program of its own (:func:`_rigid_program`). The spectral radius' tangent is
``d|lambda| = Re(conj(lambda) w^H dJ v) / |lambda|`` (v, w^H: right / left eigenvectors with w^H v = 1),
where ``dJ v`` along a design direction is a second directional derivative of P. It is taken as a
central difference of the first-order product ``J v`` (2 tangents, Re v and Im v) at the 8 points
``(x* +- h dx*_i, p(z +- h e_i))``, so the program needs first derivatives of the map only: the
exact route (a jvp of the jvp, 8 second-order tangent pairs) ran out of memory while compiling
(> 14 GB on the 23 GB machine), and autodiff of the multipliers would differentiate all 10 columns
of J. ``h = ObjectiveSpec.rho_step`` (1e-4): the gradient checks are in docs/optimize.md (Gradients), the
steps compared in tests/test_optimize.py.

The plain objectives (:func:`impact_objective`, :func:`efficiency_objective`,
:func:`combined_objective`) are pure, traceable functions of (z, x0, base) for readers and for
``jax.jvp`` (the impact one needs first derivatives of the map only); the optimiser uses
:func:`evaluate`, which computes the value and the gradient above in one jitted call.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxwalk import continuation, periodic
from jaxwalk import step_map as sm
from jaxwalk.impact import section_rigid_force
from jaxwalk.limit_cycle import floquet_multipliers, newton
from jaxwalk.params import WalkerConfig, WalkerParams
from jaxwalk.periodic import PeriodicGait, periodic_gait
from optimize.params import N_DESIGN, Parametrization

IMPACT_STEPS = 500  # the impact window after the touchdown section, in steps of p.dt (50 ms at dt = 1e-4)
# [z units] central-difference step of J v in rho's gradient. Measured on Table I at -1 deg (the
# push-only walker of tests/test_optimize.py): the gradient at 1e-4 and at 3e-5 differ by 4.6e-3 of
# |grad rho|, as central differences of re-solved gaits at those steps do (the radius is curved on
# this scale: the step map's discretisation); at equal steps the two agree to 6e-7
RHO_STEP = 1e-4


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ObjectiveSpec:
    """Weights and smoothing of the combined objective (array leaves: changing them never recompiles).

    Attributes:
        w_impact: weight of the impact term (smooth peak normal force [body weights]).
        w_rigid: weight of the rigid-comparable force [body weights] (0: reported, not optimised).
        w_efficiency: weight of the spectral radius at the design slope.
        w_stability: weight of the penalty ``relu(rho - rho_max)^2``.
        rho_max: spectral radius above which the penalty acts [-].
        temperature: log-sum-exp temperature as a fraction of the weight [-].
        rho_step: central-difference step [z units] of ``J v`` in the spectral radius' gradient
            (:func:`_rho_tangents`).
        w_clearance: weight of the penalty ``relu(clearance_min - clearance)^2``, clearance in mm
            [1 / mm^2]; 0 switches it off.
        clearance_min: swing-foot clearance below which that penalty acts [m] (default 0.04 mm:
            Table I's at -1 deg is 0.041 mm sampled).
    """

    w_impact: jax.Array = 1.0
    w_rigid: jax.Array = 0.0
    w_efficiency: jax.Array = 1.0
    w_stability: jax.Array = 100.0
    rho_max: jax.Array = 0.9
    temperature: jax.Array = 0.05
    rho_step: jax.Array = RHO_STEP
    w_clearance: jax.Array = 1000.0
    clearance_min: jax.Array = 4e-5

    @classmethod
    def make(cls, **kw) -> ObjectiveSpec:
        """An ObjectiveSpec with float64 leaves (defaults for the fields not given)."""
        vals = {f.name: f.default for f in dataclasses.fields(cls)} | kw
        return cls(**{k: jnp.asarray(v, jnp.float64) for k, v in vals.items()})


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Evaluation:
    """One design evaluated on its periodic gait (all arrays; the host checks ``ok``).

    Attributes:
        objective: combined objective [-]; impact: smooth peak (log-sum-exp) [body weights];
        impact_max: largest sampled normal force in the window [body weights]; rigid: the
        rigid-comparable force [body weights] (:func:`jaxwalk.impact.section_rigid_force`, NaN if its
        plastic walk has no strike); rho: spectral radius [-];
        penalty: the penalty terms (stability + clearance) [-]; clearance: the swing foot's smooth
        minimum height mid-swing [m] (:func:`jaxwalk.step_map.swing_clearance`).
        gait: the :class:`jaxwalk.periodic.PeriodicGait` (its ``x`` warm-starts the next evaluation).
        links: b1..b4 [m] (4,); theta_bt [rad].
        ok: the gait converged and every value is finite.
        grad: d objective / dz (4,) (NaN when not requested); grad_impact, grad_rigid, grad_rho,
        grad_clearance: the parts (4,) (grad_clearance in m per unit z).
        dx_dz: d x* / dz (4, 10) (NaN when not requested): predicts the next design's gait.
    """

    objective: jax.Array
    impact: jax.Array
    impact_max: jax.Array
    rigid: jax.Array
    rho: jax.Array
    penalty: jax.Array
    clearance: jax.Array
    gait: PeriodicGait
    links: jax.Array
    theta_bt: jax.Array
    ok: jax.Array
    grad: jax.Array
    grad_impact: jax.Array
    grad_rigid: jax.Array
    grad_rho: jax.Array
    grad_clearance: jax.Array
    dx_dz: jax.Array


def soft_peak(force, temperature):
    """``temperature * log(sum exp(force / temperature))``: a smooth maximum [units of force]."""
    return temperature * jax.nn.logsumexp(force / temperature)


def impact_of_record(rec: dict, p: WalkerParams, spec: ObjectiveSpec):
    """(smooth peak, sampled maximum) [body weights] of a step record's strike forces in the window
    ``t <= IMPACT_STEPS * p.dt`` (the record of ``step_record(..., strike_samples=IMPACT_STEPS)``)."""
    w = p.weight()
    inside = rec["strike_t"] <= IMPACT_STEPS * p.dt * (1.0 + 1e-9)
    f = jnp.where(inside, rec["strike_force"] / w, -jnp.inf)
    return soft_peak(f, spec.temperature), jnp.max(f)


def impact_of_gait(x, p: WalkerParams, config: WalkerConfig, spec: ObjectiveSpec):
    """(smooth peak, sampled maximum) of the striking foot's normal force [body weights] from x*."""
    return impact_of_record(sm.step_record(x, p, config, strike_samples=IMPACT_STEPS), p, spec)


def combine(impact, rho, clearance, spec: ObjectiveSpec, rigid=0.0):
    """(objective, penalty) of the combined objective (c); clearance in m. An unweighted rigid
    force (``w_rigid`` 0) is left out, NaN or not."""
    deficit_mm = jax.nn.relu(spec.clearance_min - clearance) * 1e3
    penalty = spec.w_stability * jax.nn.relu(rho - spec.rho_max) ** 2 + spec.w_clearance * deficit_mm**2
    rigid_term = jnp.where(spec.w_rigid == 0, 0.0, spec.w_rigid * rigid)
    return spec.w_impact * impact + rigid_term + spec.w_efficiency * rho + penalty, penalty


# --- the plain objectives (pure functions of the design) ---------------------------------------


def impact_objective(z, x0, base: WalkerParams, par: Parametrization, config: WalkerConfig, spec=None):
    """Objective (a): smooth peak normal force [body weights] on the periodic gait of design ``z``.

    Differentiable by ``jax.jvp`` (first derivatives of the step map only).
    """
    spec = ObjectiveSpec.make() if spec is None else spec
    p = par.params(z, base)
    gait = periodic_gait(x0, p, config)
    return impact_of_gait(gait.x, p, config, spec)[0]


def rigid_objective(z, x0, base: WalkerParams, par: Parametrization, config: WalkerConfig):
    """Objective (a'): the rigid-comparable heel-strike force [body weights] on the periodic gait of
    design ``z`` (:func:`jaxwalk.impact.section_rigid_force`). Differentiable by ``jax.jvp``."""
    p = par.params(z, base)
    gait = periodic_gait(x0, p, config)
    return section_rigid_force(gait.x, p, config)["force"] / p.weight()


def efficiency_objective(z, x0, base: WalkerParams, par: Parametrization, config: WalkerConfig):
    """Objective (b): spectral radius of the periodic gait of design ``z`` at ``base.slope``.

    ``jax.jvp`` of it differentiates the multipliers (``differentiable_multipliers``: second
    derivatives of the map, all 10 columns); :func:`evaluate` computes the same derivative from 16
    first-order tangents instead (central differences of J v at 8 points).
    """
    return periodic_gait(x0, par.params(z, base), config, differentiable_multipliers=True).spectral_radius


def combined_objective(z, x0, base: WalkerParams, par: Parametrization, config: WalkerConfig, spec=None):
    """Objective (c): :func:`combine` of (a), (b) and the swing-foot clearance on one periodic gait."""
    spec = ObjectiveSpec.make() if spec is None else spec
    p = par.params(z, base)
    gait = periodic_gait(x0, p, config, differentiable_multipliers=True)
    rec = sm.step_record(gait.x, p, config, strike_samples=IMPACT_STEPS)  # one step for both terms
    imp = impact_of_record(rec, p, spec)[0]
    return combine(imp, gait.spectral_radius, rec["clearance"], spec)[0]


# --- value and gradient in one pass ------------------------------------------------------------


def _tangents(z, base, par):
    """Parameter tangents dp/dz_i as a WalkerParams pytree with a leading axis of 4."""
    basis = jnp.eye(N_DESIGN)
    return jax.vmap(lambda e: jax.jvp(lambda zz: par.params(zz, base), (z,), (e,))[1])(basis)


def spectral_radius_tangents(map_fn, x, z, jac, dx, h):
    """Directional derivatives of the spectral radius of a fixed point's Jacobian (first-order only).

    For a map ``x_next = map_fn(x, z)`` with fixed point ``x`` at ``z``, Jacobian ``jac = dP/dx`` there
    and IFT tangents ``dx[i] = dx*/dz_i``: ``d rho / dz_i = Re(conj(lam) w^H dJ_i v) / |lam|`` with
    (lam, v, w^H) the dominant eigenvalue and its right / left eigenvectors (``w^H v = 1``), and
    ``dJ_i v`` the central difference of the first-order product ``J v`` (a jvp of ``map_fn`` along
    Re v and Im v) at ``(x +- h dx_i, z +- h e_i)``, one point after another. Truncation error
    O(h^2), round-off ~eps(J v) / h. A simple dominant eigenvalue (or one complex-conjugate pair) is
    assumed.

    Returns:
        (len(z),) array.
    """
    lam, vecs = jnp.linalg.eig(jac)
    k = jnp.argmax(jnp.abs(lam))
    v = vecs[:, k]
    w = jnp.linalg.inv(vecs)[k]  # left eigenvector row with w v = 1
    lam_k = lam[k]
    u = jnp.stack([v.real, v.imag])

    def jv(zz, xx):  # J(xx, zz) applied to Re v and Im v: (2, n)
        return jax.vmap(lambda ui: jax.jvp(lambda y: map_fn(y, zz), (xx,), (ui,))[1])(u)

    n_z = z.shape[0]
    eye = jnp.eye(n_z, dtype=x.dtype)
    zs = jnp.concatenate([z + h * eye, z - h * eye])
    xs = jnp.concatenate([x + h * dx, x - h * dx])
    # lax.map, not vmap: the points differ in their primal, and a vmapped integrator runs both
    # branches of every lax.cond (its Newton retries and substeps) at every step
    jvs = jax.lax.map(lambda a: jv(*a), (zs, xs))  # (2 n_z, 2, n)
    d_jv = (jvs[:n_z] - jvs[n_z:]) / (2.0 * h)  # (n_z, 2, n)
    d_lam = (d_jv[:, 0] + 1j * d_jv[:, 1]) @ w
    return jnp.real(jnp.conj(lam_k) * d_lam) / jnp.abs(lam_k)


def _rho_tangents(gait: PeriodicGait, z, base, par: Parametrization, dx, config, h):
    """d rho along each design direction (4,) on the walker (:func:`spectral_radius_tangents`).

    First derivatives of the step map only: the exact second-order program (a jvp of the jvp) ran
    out of memory while compiling (> 14 GB). ``gait.jacobian`` is the Jacobian at x* itself
    (:func:`_newton_with_tangents`: at Newton's converged iterate, within ``periodic.TOL`` of it), so
    rho is the spectral radius at the returned gait.
    """

    def map_fn(y, zz):
        return sm.step_map(y, par.params(zz, base), config)[0]

    return spectral_radius_tangents(map_fn, gait.x, z, gait.jacobian, dx, h)


def _map_tangents(x, p: WalkerParams, dps, config: WalkerConfig, spec: ObjectiveSpec):
    """The step record at the fixed point and its tangents along every x direction and ``dps``.

    One forward pass with ``n + N_DESIGN`` tangents, ``(e_i, 0)`` then ``(0, dp_j)``, of
    :func:`jaxwalk.step_map.step_record`: the Jacobian J = dP/dx (its columns), ``P_p`` = dP/dp dp_j,
    and the derivatives of the clearance and of the impact (:func:`impact_of_record`): one
    differentiated integrator where separate passes (J at the root, ``P_p``, the clearance's jvp, a
    50 ms rollout's jvp for the impact) put four in the program. Returns ``(record, J (n, n),
    P_p (N_DESIGN, n), d/dx (n, 2), d/dp_j (N_DESIGN, 2))``, the last two for (clearance, impact);
    the record has ``impact`` and ``impact_max``.
    """
    n = x.shape[0]

    def rec(xx, pp):
        r = sm.step_record(xx, pp, config, strike_samples=IMPACT_STEPS)
        r["impact"], r["impact_max"] = impact_of_record(r, pp, spec)
        return (r["x_next"], jnp.stack([r["clearance"], r["impact"]])), r

    def tangents(a, b):
        _, dout, r = jax.jvp(rec, (x, p), (a, b), has_aux=True)
        return r, dout

    dxs = jnp.concatenate([jnp.eye(n, dtype=x.dtype), jnp.zeros((N_DESIGN, n), x.dtype)])
    dpx = jax.tree.map(lambda d: jnp.concatenate([jnp.zeros((n,) + d.shape[1:], d.dtype), d]), dps)
    r, (d_next, d_clear) = jax.vmap(tangents, out_axes=(None, 0))(dxs, dpx)
    return r, d_next[:n].T, d_next[n:], d_clear[:n], d_clear[n:]


def _newton_with_tangents(x0, p: WalkerParams, dps, config: WalkerConfig, spec: ObjectiveSpec):
    """The periodic gait by Newton on the step map, each iteration one :func:`_map_tangents` pass.

    Newton needs J at every iterate; the gradient needs J, ``P_p`` and the impact's and clearance's
    derivatives at the fixed point. With 4 more tangents per iteration (14 instead of 10) the
    iteration that finds the residual below ``periodic.TOL`` has them all, at that iterate (within
    ``TOL`` of the fixed point, like :func:`jaxwalk.limit_cycle.find_fixed_point`'s multipliers),
    where a separate pass at the root put two more copies of the step in the program (the 14-tangent
    pass and the map's value at the root: 51 s and 12 s of its 141 s cold compile, measured apart;
    2-core CPU). The update is still taken on that iteration (the returned ``x`` is polished to the
    map's rounding, as in ``find_fixed_point``); its ``residual`` is the converged iterate's
    (<= ``TOL``). Returns ``(PeriodicGait, record, (J, P_p, d/dx, d/dp))``, the record and tangents
    of the converged iteration (NaN where Newton failed): the record keeps x_next, period,
    dissipated, advance, found, clearance, impact and impact_max.
    """
    n = x0.shape[0]
    keys = ("x_next", "period", "dissipated", "advance", "found", "clearance", "impact", "impact_max")

    def linearize(x):
        rec, jac, p_p, d_dx, d_dp = _map_tangents(x, p, dps, config, spec)
        kept = {k: rec[k] for k in keys}
        return jac - jnp.eye(n, dtype=x.dtype), rec["x_next"] - x, (kept, (jac, p_p, d_dx, d_dp))

    # the extras' start, written out (``jax.eval_shape`` of the pass would trace it once more)
    nan = functools.partial(jnp.full, fill_value=jnp.nan, dtype=x0.dtype)
    rec0 = {k: nan(()) for k in keys} | {"x_next": nan((n,)), "found": jnp.asarray(False)}
    tan0 = (nan((n, n)), nan((N_DESIGN, n)), nan((n, 2)), nan((N_DESIGN, 2)))
    x, (rec, tangents), residual = newton(linearize, x0, (rec0, tan0), iters=periodic.ITERS, tol=periodic.TOL)
    x, rec, tangents, residual = jax.lax.stop_gradient((x, rec, tangents, residual))
    jac = tangents[0]
    gait = PeriodicGait(
        x=x,
        residual=residual,
        converged=(residual <= periodic.TOL) & rec["found"],
        multipliers=floquet_multipliers(jac),
        period=rec["period"],
        dissipated=rec["dissipated"],
        advance=rec["advance"],
        cot=rec["dissipated"] / (p.weight() * rec["advance"]),
        jacobian=jac,
    )
    return gait, rec, tangents


def _evaluate(
    z, x0, base, spec, par: Parametrization, config: WalkerConfig, grad: bool, rho_grad: bool = True
):
    """The evaluation of design ``z``; with ``grad`` False, ``x0`` is the design's solved
    :class:`PeriodicGait` (:func:`evaluate` solves it with the gait solver's own compiled program)."""
    p = par.params(z, base)
    if grad:
        # Newton whose every iteration is the 14-tangent pass (:func:`_newton_with_tangents`): J,
        # P_p and the impact's and clearance's derivatives come from the converged iteration. Nothing
        # differentiates through this call (the tangents are built by hand): a first-order program.
        dps = _tangents(z, base, par)
        gait, rec, (jac, p_p, d_dx, d_dp) = _newton_with_tangents(x0, p, dps, config, spec)
        x = gait.x
        rho = gait.spectral_radius
        dx = jnp.linalg.solve(jnp.eye(x.shape[0]) - jac, p_p.T).T  # (4, 10), the IFT
        # (clearance, impact) along (dx*_j, dp_j): linear in the tangents
        d_ci = d_dp + dx @ d_dx  # (4, 2)
        clear, imp, imp_max = rec["clearance"], rec["impact"], rec["impact_max"]
        d_clear, d_imp = d_ci[:, 0], d_ci[:, 1]
        d_rho = (
            _rho_tangents(gait, z, base, par, dx, config, spec.rho_step) if rho_grad else jnp.zeros(N_DESIGN)
        )
    else:
        # the multipliers are Newton's, from the Jacobian at its converged iterate (within the solve's
        # tolerance, 1e-11, of the returned fixed point, which the final update polishes)
        gait = x0
        x = jax.lax.stop_gradient(gait.x)
        rho = gait.spectral_radius
        rec = sm.step_record(x, p, config, strike_samples=IMPACT_STEPS)
        (imp, imp_max), clear = impact_of_record(rec, p, spec), rec["clearance"]
        d_imp = d_rho = d_clear = jnp.full(N_DESIGN, jnp.nan)
        dx = jnp.full((N_DESIGN, x.shape[0]), jnp.nan)
    nan = jnp.asarray(jnp.nan)
    ev = Evaluation(
        objective=nan,
        impact=imp,
        impact_max=imp_max,
        rigid=nan,
        rho=rho,
        penalty=nan,
        clearance=clear,
        gait=gait,
        links=par.links(z),
        theta_bt=p.theta_bt,
        ok=jnp.asarray(False),
        grad=jnp.full(N_DESIGN, jnp.nan),
        grad_impact=d_imp,
        grad_rigid=jnp.full(N_DESIGN, jnp.nan),
        grad_rho=d_rho,
        grad_clearance=d_clear,
        dx_dz=dx,
    )
    return _weigh(ev, spec)


def _weigh(ev: Evaluation, spec: ObjectiveSpec) -> Evaluation:
    """``ev`` with the combined objective, its penalty, its gradient and ``ok`` under the weights of
    ``spec``, from the parts (impact, rho, clearance and their gradients), which do not depend on
    them."""
    obj, penalty = combine(ev.impact, ev.rho, ev.clearance, spec, ev.rigid)
    # the combined objective is a scalar function of (impact, rho, clearance, rigid): chain rule by a
    # jvp (an unweighted rigid force's tangent is dropped, NaN or not)
    d_rigid = jnp.where(spec.w_rigid == 0, 0.0, ev.grad_rigid)
    d_obj = jax.vmap(
        lambda a, b, c, d: jax.jvp(
            lambda i, r, cl, rg: combine(i, r, cl, spec, rg)[0],
            (ev.impact, ev.rho, ev.clearance, ev.rigid),
            (a, b, c, d),
        )[1]
    )(ev.grad_impact, ev.grad_rho, ev.grad_clearance, d_rigid)
    ok = ev.gait.converged & jnp.isfinite(obj) & jnp.isfinite(ev.rho) & jnp.isfinite(ev.clearance)
    return dataclasses.replace(ev, objective=obj, penalty=penalty, grad=d_obj, ok=ok)


_weigh_jit = jax.jit(_weigh)


class EvaluationCache:
    """Evaluations kept by their inputs, reused exactly: the same design, gait guess, walker, grad
    flags and the two settings that change the parts (``temperature``, ``rho_step``) give the same
    periodic gait, impact, spectral radius, clearance and gradients, bit for bit, under any weights;
    a hit only re-weighs them (:func:`combine`, microseconds instead of a periodic-gait solve).

    Several weightings optimised from one start share their first evaluation (the trade-off front,
    :mod:`optimize.front`: every weighting starts at Table I). Their later iterates are not shared:
    Adam's step ``-lr g / (|g| + 1e-8)`` leaves weightings whose gradients have the same signs ~1e-8
    apart, and the keys are exact. ``hits`` and ``misses`` count the lookups.
    """

    def __init__(self):
        self._store: dict = {}
        self.hits = 0
        self.misses = 0

    @staticmethod
    def key(z, x0, base, spec, par, config, grad, rho_grad) -> tuple:
        leaves = [np.asarray(v, np.float64).tobytes() for v in jax.tree_util.tree_leaves(base)]
        return (
            np.asarray(z, np.float64).tobytes(),
            np.asarray(x0, np.float64).tobytes(),
            tuple(leaves),
            float(spec.temperature),
            float(spec.rho_step),
            par,
            config,
            bool(grad),
            bool(rho_grad),
        )

    def get(self, key):
        """The stored evaluation of ``key`` (counted as a hit), or None."""
        ev = self._store.get(key)
        self.hits += ev is not None
        return ev

    def put(self, key, ev) -> None:
        """Store a freshly solved evaluation (counted as a miss)."""
        self.misses += 1
        self._store[key] = ev

    def __len__(self):
        return len(self._store)


def _rigid_tangents(z, x, dx, base, par: Parametrization, config: WalkerConfig):
    """The rigid-comparable force [body weights] at the section state ``x`` of design ``z`` and its
    derivatives along ``(dx[j], e_j)`` (4,): one forward pass with 4 tangents."""

    def force(xx, zz):
        p = par.params(zz, base)
        return section_rigid_force(xx, p, config)["force"] / p.weight()

    value, tangents = jax.vmap(lambda a, b: jax.jvp(force, (x, z), (a, b)), out_axes=(None, 0))(
        dx, jnp.eye(N_DESIGN, dtype=x.dtype)
    )
    return value, tangents


@functools.cache
def _rigid_program(par: Parametrization, config: WalkerConfig):
    """The jitted :func:`_rigid_tangents` (one program for values and gradients: the value-only one
    would be a second compile, 14 s against this one's 60 s, to save 0.13 s per call)."""
    return jax.jit(functools.partial(_rigid_tangents, par=par, config=config))


def _with_rigid(ev: Evaluation, z, base, par: Parametrization, config: WalkerConfig, grad: bool):
    """``ev`` with the rigid-comparable force (and its gradient when ``grad``) filled in, re-weighed."""
    x = ev.gait.x
    dx = ev.dx_dz if grad else jnp.zeros((N_DESIGN, x.shape[0]), x.dtype)
    value, d = _rigid_program(par, config)(z, x, dx, base)
    ev = dataclasses.replace(ev, rigid=value, grad_rigid=d if grad else jnp.full(N_DESIGN, jnp.nan))
    return ev


@functools.cache
def _jitted_params(par: Parametrization):
    return jax.jit(par.params)


@functools.cache
def _jitted(par: Parametrization, config: WalkerConfig, grad: bool, rho_grad: bool):
    return jax.jit(lambda z, x0, base, spec: _evaluate(z, x0, base, spec, par, config, grad, rho_grad))


def evaluate(
    z,
    x0,
    base: WalkerParams,
    spec: ObjectiveSpec,
    par: Parametrization,
    config: WalkerConfig,
    *,
    grad: bool,
    rho_grad: bool = True,
    cache: EvaluationCache | None = None,
) -> Evaluation:
    """Evaluate design ``z`` on the periodic gait nearest ``x0`` (jitted, cached per par/config/grad).

    Two programs: the gait with the impact, spectral radius and clearance (and their gradients), then
    the rigid-comparable force at that gait (:func:`_rigid_program`, with its gradient along dx*/dz).

    Args:
        z: design (4,); x0: section-state guess (10,) (the previous design's ``gait.x``);
        base: the walker (its slope is the design slope); spec: weights; par: the parametrization;
        config: static configuration (``knee="fourbar"``).
        grad: also compute d objective / dz by the IFT (one forward pass, 4 tangents).
        rho_grad: include the spectral radius' gradient (16 first-order tangents: central
            differences of J v, see :func:`_rho_tangents`); False treats rho as constant in the
            gradient (impact-only gradient; the objective's value still includes rho and the penalty).
        cache: an :class:`EvaluationCache` to look the inputs up in (and store the result in); a hit
            is re-weighed under ``spec``, not re-solved.
    Returns:
        :class:`Evaluation` (nothing raises: check ``ok``; :func:`check` turns it into a message).
    """
    rho_grad = rho_grad and grad
    key = None if cache is None else cache.key(z, x0, base, spec, par, config, grad, rho_grad)
    hit = None if cache is None else cache.get(key)
    if hit is not None:
        return _weigh_jit(hit, spec)
    z, x0 = jnp.asarray(z, jnp.float64), jnp.asarray(x0, jnp.float64)
    if grad:
        ev = _jitted(par, config, True, rho_grad)(z, x0, base, spec)
    else:
        # the gait from the solver the continuation and the guesses compile anyway (one program
        # fewer: a separate Newton and Jacobian pass here took 2.2 of 7.0 min of a short front's
        # compiles), then the step record and the objectives at it
        gait = periodic.jitted_solver(config)(x0, _jitted_params(par)(z, base))
        ev = _jitted(par, config, False, False)(z, gait, base, spec)
    ev = _weigh_jit(_with_rigid(ev, z, base, par, config, grad), spec)
    if cache is not None:
        cache.put(key, ev)
    return ev


class DesignFailure(RuntimeError):
    """A design whose periodic gait could not be found or evaluated."""


#: step-map iterations that refine :func:`jaxwalk.periodic.section_guess` before Newton. Measured on
#: Table I at -1 deg: the guess is 0.05 off the gait (in the knee and hip velocities at touchdown),
#: where undamped Newton ended on a fall (a step map that still sampled every 10th step); the stable
#: gait contracts the iterates to ~1e-3 after 7 steps, and Newton converges from the 8th (residual
#: 1e-13).
REFINE_STEPS = 8


def gait_guess(p: WalkerParams, config: WalkerConfig, n_steps: int = REFINE_STEPS) -> np.ndarray:
    """Section state near the periodic gait of ``p`` (:func:`jaxwalk.periodic.gait_guess`).

    Raises:
        DesignFailure: the walker fell while walking for the guess or while iterating the map.
    """
    try:
        return periodic.gait_guess(p, config, n_steps)
    except ValueError as err:
        raise DesignFailure(str(err)) from None


#: largest slope increment [deg] of :func:`followed_guess` (Table I's gait follows 0.2 deg steps)
FOLLOW_STEP_DEG = 0.2


def follow_slopes(from_deg: float, to_deg: float, max_step: float = FOLLOW_STEP_DEG) -> list[float]:
    """Equally spaced slopes from ``from_deg`` to ``to_deg`` (both included), at most ``max_step`` apart."""
    n = math.ceil(abs(to_deg - from_deg) / max_step - 1e-9)
    if n <= 0:
        return [float(to_deg)]
    return [float(s) for s in np.linspace(from_deg, to_deg, n + 1)]


def followed_guess(p: WalkerParams, config: WalkerConfig, from_deg: float, stream=False) -> np.ndarray:
    """The periodic gait of ``p`` (section state) followed from the walked guess at ``from_deg``.

    Near the slope where a gait ends, a walk from the default initial state may fall although the
    periodic gait exists (Table I at -0.6 deg: it walks from the -0.8 deg gait). This guesses the gait
    at ``from_deg`` (:func:`gait_guess`), then follows it to ``p.slope`` in increments of at most
    ``FOLLOW_STEP_DEG`` (:func:`jaxwalk.continuation.follow_gait`).

    Raises:
        DesignFailure: no guess at ``from_deg``, or the gait was lost on the way.
    """
    target = math.degrees(float(p.slope))
    slopes = follow_slopes(from_deg, target)
    x0 = gait_guess(p.replace(slope=math.radians(from_deg)), config)
    gaits = continuation.follow_gait(p, config, slopes, x0, stream=stream)
    lost = [g["slope_deg"] for g in gaits if not g["converged"]]
    if lost:
        raise DesignFailure(
            f"the periodic gait followed from {from_deg:+.3f} deg was lost at {lost[0]:+.3f} deg "
            f"(target {target:+.3f} deg)"
        )
    return np.asarray(gaits[-1]["x"])


def failure_message(ev: Evaluation) -> str | None:
    """None if ``ev.ok``, else why (host side)."""
    if bool(ev.ok):
        return None
    g = ev.gait
    if not bool(jnp.all(jnp.isfinite(g.x))) or not bool(jnp.isfinite(g.residual)):
        return "the walker fell (no touchdown within the step map's horizon): no periodic gait"
    if not bool(g.converged):
        return f"Newton did not converge to a periodic gait (residual {float(g.residual):.2e} > 1e-11)"
    finite = {k: np.isfinite(float(getattr(ev, k))) for k in ("impact", "rho", "clearance")}
    if all(finite.values()) and not np.isfinite(float(ev.rigid)):
        return (
            "the rigid-comparable force is not finite: its plastic walk from the gait's touchdown "
            "section found no heel strike within 3 ms, or fell (jaxwalk.impact.section_rigid_force)"
        )
    return (
        f"non-finite objective (impact {float(ev.impact)}, rigid-comparable force {float(ev.rigid)}, "
        f"spectral radius {float(ev.rho)}, clearance {float(ev.clearance)})"
    )
