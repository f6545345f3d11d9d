"""Sweep members: the axes (any WalkerParams leaf or state entry), :class:`SweepSpec`, member checks.

Part of :mod:`jaxwalk.sweep` (which re-exports every public name): the spec says *which* walkers a
sweep runs; :mod:`jaxwalk.sweep_run` runs them, :mod:`jaxwalk.sweep_store` keeps the results.
Also :func:`fixed_params`, the ``NAME=VALUE`` changes of the command line's ``--param`` / ``--fixed``.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import re
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np

from jaxwalk import fourbar
from jaxwalk.initial import RIGID_GAIT_GUESS
from jaxwalk.kinematics import lowest_points
from jaxwalk.params import WalkerConfig, WalkerParams
from jaxwalk.simulate import make_state
from jaxwalk.validate import validate

# --- per-member status -----------------------------------------------------------------------------
OK = 0
FELL = 1
INTEGRATOR_FAILURE = 2
INVALID = 3
INCOMPLETE = 4
NOT_CONVERGED = 5
STATUS_NAMES = {
    OK: "ok",
    FELL: "fell",
    INTEGRATOR_FAILURE: "integrator failure",
    INVALID: "invalid",
    INCOMPLETE: "incomplete",
    NOT_CONVERGED: "not converged",
}

_FOURBAR_GEOMETRY = ("b1", "b2", "b3", "b4", "theta_bf")


# ---------------------------------------------------------------------------------------------------
# axes
# ---------------------------------------------------------------------------------------------------

_PARAM_FIELDS = {f.name: f for f in dataclasses.fields(WalkerParams)}
_INDEXED = re.compile(r"^(\w+)\[(\d+)\]$")
_DEG_NAMES = [f"{n}_deg" for n, f in _PARAM_FIELDS.items() if "[rad]" in f.metadata["doc"]]
N_Q = 6


@dataclasses.dataclass(frozen=True)
class AxisTarget:
    """What an axis name sets: a parameter leaf (or one entry of a vector leaf), or a state entry.

    Attributes:
        kind: ``"param"``, ``"q"`` or ``"qd"``.
        field: the WalkerParams field (``kind == "param"``).
        index: entry of a vector leaf / of q or qd, or None for the whole leaf.
        to_si: factor from the axis's unit to the leaf's (``pi / 180`` for ``*_deg`` names, else 1).
    """

    kind: str
    field: str
    index: int | None
    to_si: float


def axis_target(name: str, what: str = "sweep axis", state: bool = True) -> AxisTarget:
    """Parse a sweep axis name (``what`` names it in the error messages; ``state=False``: no q, qd).

    Accepted: a WalkerParams field (``"slope"``, ``"b3"``, ``"foot_heel"`` with vector values); one
    entry of a vector field (``"foot_coeffs[2]"``); a field whose unit is [rad] given in degrees
    (``"slope_deg"``, ``"theta_bf_deg"``); an initial-state entry ``"q[i]"`` / ``"qd[i]"`` or the whole
    vector ``"q"`` / ``"qd"`` (the unplaced state guess, see :class:`SweepSpec`).

    Raises:
        ValueError: for an unknown name, naming the closest valid ones.
    """
    m = _INDEXED.match(name)
    base, index = (m.group(1), int(m.group(2))) if m else (name, None)
    if state and base in ("q", "qd"):
        if index is not None and not 0 <= index < N_Q:
            raise ValueError(f"{what} {name!r}: state index must be in 0..{N_Q - 1}")
        return AxisTarget(base, "", index, 1.0)
    to_si = 1.0
    if base not in _PARAM_FIELDS and base.endswith("_deg") and base[:-4] in _PARAM_FIELDS:
        base, to_si = base[:-4], math.pi / 180.0
        if "[rad]" not in _PARAM_FIELDS[base].metadata["doc"]:
            raise ValueError(f"{what} {name!r}: {base} is not an angle in rad, so it has no _deg form")
    if base not in _PARAM_FIELDS:
        valid = [*_PARAM_FIELDS, *_DEG_NAMES, *(("q[i]", "qd[i]") if state else ())]
        close = difflib.get_close_matches(base, valid, n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise ValueError(
            f"unknown {what} {name!r}: not a WalkerParams field (jaxwalk params lists them)"
            f"{', a <angle field>_deg, q[i] or qd[i]' if state else ' or an <angle field>_deg'}{hint}"
        )
    return AxisTarget("param", base, index, to_si)


def _leaf_shape(base: WalkerParams, t: AxisTarget) -> tuple[int, ...]:
    if t.kind != "param":
        return () if t.index is not None else (N_Q,)
    shape = np.shape(getattr(base, t.field))
    if t.index is None:
        return shape
    if len(shape) != 1 or t.index >= shape[0]:
        raise ValueError(f"sweep axis {t.field}[{t.index}]: {t.field} has shape {shape}")
    return ()


def fixed_params(base: WalkerParams, fixed: dict, what: str = "parameter") -> WalkerParams:
    """``base`` with whole fields changed, each given by an axis name and a value in that name's unit.

    The names of :func:`axis_target` (``"k_knee"``, ``"slope_deg"`` in degrees, ...), but only whole
    WalkerParams fields (no ``q[i]``, no single entry of a vector field). This is what the command
    line's ``--param NAME=VALUE`` (one value) and the sweep's ``--fixed NAME=VALUE`` set.

    Args:
        base: the parameters to change.
        fixed: name -> value (a number, or a list for a vector field such as ``foot_heel``).
        what: how the error messages call a name.
    Raises:
        ValueError: an unknown name (suggesting the nearest), a name that is not a whole field, a value
            of the wrong shape.
    """
    changes = {}
    for name, value in fixed.items():
        t = axis_target(name, what, state=False)
        if t.kind != "param" or t.index is not None:
            raise ValueError(f"{what} {name!r}: only whole WalkerParams fields can be fixed")
        v = np.asarray(value, dtype=float) * t.to_si
        want = np.shape(getattr(base, t.field))
        if v.shape != want:
            n = "one value" if want == () else f"{math.prod(want)} values"
            raise ValueError(f"{what} {name!r}: {t.field} takes {n}, got {v.size}")
        changes[t.field] = v
    return base.replace(**changes)


@dataclasses.dataclass(frozen=True, eq=False)
class SweepSpec:
    """The members of a sweep: fixed ``base`` parameters, swept axes, the static config.

    Build with :meth:`grid` or :meth:`list`. Each member's initial state is the state guess ``q0``,
    ``qd0`` (default: the near-gait guess right after heel strike, ``initial.RIGID_GAIT_GUESS``) with
    its ``q[i]`` / ``qd[i]`` axes applied, then (``place_state``) shifted like
    :func:`jaxwalk.initial.initial_state`: ``x_h`` so the stance foot's contact point is at x = 0,
    ``y_h`` so the stance foot rests at its static penetration (so ``q[0]``, ``q[1]`` cannot be swept
    then).

    Four-bar consistency (``derive_fourbar``, default True): when b1..b4 or theta_bf are swept,
    each member's ``theta_bt`` is re-derived with :func:`jaxwalk.fourbar.derive_theta_bt` (tibia
    parallel to the femur at phi = 0, as the presets do) and the attachment points ``l_1t``, ``l_3f``
    keep their fraction of ``b1``, ``b3`` (Table I: one half), unless those fields are swept too. The
    JK-equivalent leg lengths need no change: the knee map places the phi = 0 ICR at the JK knee for
    any b1..b4 (``fourbar.leg_lengths_4b`` reports the implied 4B lengths).

    Attributes:
        base: fixed parameters (unbatched).
        config: static configuration (``config.knee`` picks the state guess).
        axes: axis name -> values, shape ``(n,) + entry shape``, in the axis's unit (degrees for
            ``*_deg``).
        mode: ``"grid"`` (cartesian product, last axis fastest) or ``"list"`` (the i-th member takes
            the i-th value of every axis).
        shape: the members' shape (grid: the axes' lengths; list: ``(n,)`` or a given reshape).
        q0, qd0: the state guess (6,) each.
        place_state, derive_fourbar: see above.
    """

    base: WalkerParams
    config: WalkerConfig
    axes: dict[str, np.ndarray]
    mode: str
    shape: tuple[int, ...]
    q0: np.ndarray
    qd0: np.ndarray
    place_state: bool = True
    derive_fourbar: bool = True

    @classmethod
    def grid(cls, base: WalkerParams, config: WalkerConfig, axes: dict, **kw) -> SweepSpec:
        """Cartesian product of ``axes`` (name -> 1-D values; last axis varies fastest)."""
        axes = _check_axes(base, axes)
        return cls._make(base, config, axes, "grid", tuple(len(v) for v in axes.values()), **kw)

    @classmethod
    def list(cls, base: WalkerParams, config: WalkerConfig, axes: dict, shape=None, **kw) -> SweepSpec:
        """Members given column-wise: every axis has one value per member (equal lengths).

        Args:
            shape: optional shape of the members (product = number of members), e.g. a 2-D design map.
        """
        axes = _check_axes(base, axes)
        lengths = {len(v) for v in axes.values()}
        if len(lengths) > 1:
            raise ValueError(f"list sweep: every axis needs the same number of values, got {lengths}")
        n = lengths.pop() if lengths else 1
        shape = (n,) if shape is None else tuple(int(s) for s in shape)
        if math.prod(shape) != n:
            raise ValueError(f"list sweep: shape {shape} does not hold {n} members")
        return cls._make(base, config, axes, "list", shape, **kw)

    @classmethod
    def _make(cls, base, config, axes, mode, shape, q0=None, qd0=None, place_state=True, derive_fourbar=True):
        gq, gqd = RIGID_GAIT_GUESS[config.knee]
        q0 = np.array(gq if q0 is None else q0, dtype=np.float64)
        qd0 = np.array(gqd if qd0 is None else qd0, dtype=np.float64)
        if q0.shape != (N_Q,) or qd0.shape != (N_Q,):
            raise ValueError(f"q0 and qd0 must have shape ({N_Q},)")
        if place_state:
            for name in axes:
                t = axis_target(name)
                if t.kind == "q" and t.index in (0, 1):
                    raise ValueError(
                        f"sweep axis {name!r}: x_h and y_h are placed from the feet (place_state=True); "
                        "pass place_state=False to set them"
                    )
        if len(shape) == 0 or math.prod(shape) == 0:
            raise ValueError("a sweep needs at least one member")
        return cls(base, config, axes, mode, shape, q0, qd0, place_state, derive_fourbar)

    @property
    def n_members(self) -> int:
        """Number of members."""
        return math.prod(self.shape)

    def axis_values(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        """Each axis's value (axis unit) for the members ``idx``: name -> (len(idx), ...)."""
        idx = np.asarray(idx, dtype=np.int64)
        if self.mode == "grid":
            sub = np.unravel_index(idx, self.shape)
            return {name: v[s] for (name, v), s in zip(self.axes.items(), sub, strict=True)}
        return {name: v[idx] for name, v in self.axes.items()}

    def inputs(self, idx: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
        """Host-side batched inputs of the members ``idx``.

        Returns:
            (leaves, q, qd): ``leaves`` maps every WalkerParams field to a float64 array
            ``(len(idx), ...)``; ``q``, ``qd`` are the (unplaced) state guesses ``(len(idx), 6)``.
        """
        n = len(idx)
        leaves = {k: _tile(getattr(self.base, k), n) for k in _PARAM_FIELDS}
        q = np.repeat(self.q0[None], n, 0)
        qd = np.repeat(self.qd0[None], n, 0)
        swept = set()
        for name, v in self.axis_values(idx).items():
            t = axis_target(name)
            v = v * t.to_si
            arr = leaves[t.field] if t.kind == "param" else (q if t.kind == "q" else qd)
            if t.index is None:
                arr[...] = v
            else:
                arr[:, t.index] = v
            swept.add(t.field)
        if self.derive_fourbar and swept & set(_FOURBAR_GEOMETRY):
            for link, attach in (("b1", "l_1t"), ("b3", "l_3f")):
                if link in swept and attach not in swept:
                    ratio = float(getattr(self.base, attach)) / float(getattr(self.base, link))
                    leaves[attach] = leaves[link] * ratio
            if "theta_bt" not in swept:
                leaves["theta_bt"] = np.asarray(fourbar.derive_theta_bt(SimpleNamespace(**leaves)))
        return leaves, q, qd

    def member(self, i: int) -> tuple[WalkerParams, np.ndarray, np.ndarray]:
        """Member ``i``'s parameters (unbatched, numpy leaves) and (unplaced) state guess q, qd."""
        leaves, q, qd = self.inputs(np.array([i]))
        return WalkerParams(**{k: v[0] for k, v in leaves.items()}), q[0], qd[0]

    def to_json(self) -> dict:
        """JSON-ready description (the part of the metadata a resumed sweep must match)."""
        return dict(
            mode=self.mode,
            shape=list(self.shape),
            axes={name: v.tolist() for name, v in self.axes.items()},
            base=self.base.to_dict(),
            config=dataclasses.asdict(self.config),
            q0=self.q0.tolist(),
            qd0=self.qd0.tolist(),
            place_state=self.place_state,
            derive_fourbar=self.derive_fourbar,
        )


def _tile(leaf, n: int) -> np.ndarray:
    return np.repeat(np.asarray(leaf, np.float64)[None], n, axis=0)


def _check_axes(base: WalkerParams, axes: dict) -> dict[str, np.ndarray]:
    out, taken = {}, []
    for name, values in axes.items():
        t = axis_target(name)
        for other, u in taken:
            if (u.kind, u.field) == (t.kind, t.field) and (None in (u.index, t.index) or u.index == t.index):
                raise ValueError(f"sweep axes {other!r} and {name!r} set the same entry")
        taken.append((name, t))
        v = np.array(values, dtype=np.float64)
        want = _leaf_shape(base, t)
        if v.ndim == len(want):  # a single value: one member along this axis
            v = v[None]
        if v.shape[1:] != want or len(v) == 0:
            raise ValueError(f"sweep axis {name!r}: values must have shape (n,) + {want}, got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"sweep axis {name!r}: values must be finite")
        out[name] = v
    return out


def check_member(leaves: dict[str, np.ndarray], i: int, config: WalkerConfig) -> str | None:
    """None if member ``i`` of batched host ``leaves`` is valid, else its status text.

    "not assemblable: ..." when the four-bar check rejects it, "invalid parameters: ..." for any
    other :func:`jaxwalk.validate.validate` error.
    """
    try:
        validate(WalkerParams(**{k: v[i] for k, v in leaves.items()}), config)
    except ValueError as e:
        msg = str(e)
        return f"not assemblable: {msg}" if msg.startswith("four-bar") else f"invalid parameters: {msg}"
    return None


@functools.partial(jax.jit, static_argnames=("knee", "place"))
def place_states(params: WalkerParams, q, qd, knee: str, place: bool = True):
    """Batched :func:`jaxwalk.initial.initial_state` (traceable): states right after heel strike.

    Args:
        params: batched parameters (leading axis B).
        q, qd: (B, 6) state guesses.
        knee: ``"pin"`` or ``"fourbar"``.
        place: shift x_h, y_h so leg 1's foot has its contact point at x = 0 and rests at its static
            penetration ``(W cos|slope| / k_g)^(2/3)`` [m] (as ``initial_state``); else use q as is.
    Returns:
        batched :class:`~jaxwalk.simulate.State` at t = 0.
    """

    def one(p, q, qd):
        if place:
            q = q.at[0].add(-lowest_points(q, p, knee)[0, 0])
            weight = (p.M + 2 * (p.m_f + p.m_t)) * p.g * jnp.cos(p.slope)
            pen = (weight / p.k_ground) ** (2.0 / 3.0)
            q = q.at[1].add(-(lowest_points(q, p, knee)[0, 1] + pen))
        return make_state(q, qd)

    return jax.vmap(one)(params, q, qd)
