"""jaxwalk: a differentiable JAX simulator of passive dynamic biped walkers with pin or four-bar knees.

The objects a user needs are attributes of the package, loaded on first use (``import jaxwalk`` stays
cheap: it imports no simulator module until one of these names is touched)::

    import jaxwalk as jw

    p = jw.default_params(slope_deg=-1.0)                 # set A on a -1 deg slope (paper sign)
    config = jw.WalkerConfig(knee="fourbar")              # or "pin"; kneecap_pull: the kneecap law
    traj = jw.simulate(p, jw.initial_state(p, "fourbar"), config, t_final=5.0)
    print(jw.status_summary(traj))                        # "ok", or the first failure and its time
    d = jw.step_descriptors(traj, float(p.weight()))      # per-step speed, length, GRF, clearance...
    gait = jw.solve_gait(p, config)                       # the periodic gait: x, multipliers, period

Walkers (:mod:`jaxwalk.params`, :mod:`jaxwalk.presets`, :mod:`jaxwalk.initial`):
    WalkerParams, WalkerConfig, default_params, from_lab_factors, initial_state, validate_params
Simulation (:mod:`jaxwalk.simulate`):
    simulate, simulate_adaptive, Trajectory, State, status_summary, describe_status, simulate_chunked
Events and gait descriptors (:mod:`jaxwalk.events`, :mod:`jaxwalk.gait`):
    heel_strikes, toe_offs, knee_strikes, step_events, count_steps, step_descriptors, steady_state,
    DESCRIPTORS
Periodic gaits (:mod:`jaxwalk.periodic`, :mod:`jaxwalk.continuation`):
    solve_gait, periodic_gait, PeriodicGait, gait_guess, periodic_gait_descriptors, follow_gait,
    loss_of_stability, walk_slopes
Sweeps (:mod:`jaxwalk.sweep`):
    SweepSpec, Walk, run_sweep, load_results, SweepResult, summary_table

``docs/api.md`` lists every name with one line each; ``__all__`` holds them. The modules themselves
are imported as usual (``from jaxwalk import sweep``, ``from jaxwalk.simulate import FATAL``).

One name is both a module and a function: ``jaxwalk.simulate`` is the *function*
:func:`jaxwalk.simulate.simulate` (the package keeps it so even after the module ``jaxwalk.simulate``
is imported); import from the module with ``from jaxwalk.simulate import ...``.
"""

import importlib as _importlib
import os as _os
import sys as _sys
import types as _types

from jaxwalk import _xla

# before JAX starts its backend: XLA:CPU's fusion emitters made the four-bar programs crash its JIT
# linker (SIGSEGV, a stack overflow; see jaxwalk/_xla.py). JAXWALK_KEEP_XLA_FLAGS=1 skips it.
_xla.configure()

import jax  # noqa: E402

# float64 is required for all physics (house rule); set JAXWALK_NO_X64=1 to leave JAX's default alone.
if not _os.environ.get("JAXWALK_NO_X64"):
    jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"

#: public name -> (module, attribute): resolved on first access by :func:`__getattr__`
_API = {
    # walkers
    "WalkerParams": ("jaxwalk.params", "WalkerParams"),
    "WalkerConfig": ("jaxwalk.params", "WalkerConfig"),
    "default_params": ("jaxwalk.presets", "default_params"),
    "from_lab_factors": ("jaxwalk.presets", "from_lab_factors"),
    "initial_state": ("jaxwalk.initial", "initial_state"),
    "validate_params": ("jaxwalk.validate", "validate"),
    # simulation
    "simulate": ("jaxwalk.simulate", "simulate"),
    "simulate_adaptive": ("jaxwalk.simulate", "simulate_adaptive"),
    "Trajectory": ("jaxwalk.simulate", "Trajectory"),
    "State": ("jaxwalk.simulate", "State"),
    "status_summary": ("jaxwalk.simulate", "status_summary"),
    "describe_status": ("jaxwalk.simulate", "describe_status"),
    "simulate_chunked": ("jaxwalk.runner", "simulate_chunked"),
    # events and gait descriptors
    "heel_strikes": ("jaxwalk.events", "heel_strikes"),
    "toe_offs": ("jaxwalk.events", "toe_offs"),
    "knee_strikes": ("jaxwalk.events", "knee_strikes"),
    "step_events": ("jaxwalk.events", "step_events"),
    "count_steps": ("jaxwalk.events", "count_steps"),
    "step_descriptors": ("jaxwalk.gait", "step_descriptors"),
    "steady_state": ("jaxwalk.gait", "steady_state"),
    "DESCRIPTORS": ("jaxwalk.gait", "DESCRIPTORS"),
    # periodic gaits
    "solve_gait": ("jaxwalk.periodic", "solve"),
    "periodic_gait": ("jaxwalk.periodic", "periodic_gait"),
    "PeriodicGait": ("jaxwalk.periodic", "PeriodicGait"),
    "gait_guess": ("jaxwalk.periodic", "gait_guess"),
    "periodic_gait_descriptors": ("jaxwalk.periodic", "gait_descriptors"),
    "follow_gait": ("jaxwalk.continuation", "follow_gait"),
    "loss_of_stability": ("jaxwalk.continuation", "loss_of_stability"),
    "walk_slopes": ("jaxwalk.continuation", "walk_slopes"),
    # sweeps
    "SweepSpec": ("jaxwalk.sweep", "SweepSpec"),
    "Walk": ("jaxwalk.sweep", "Walk"),
    "run_sweep": ("jaxwalk.sweep", "run_sweep"),
    "load_results": ("jaxwalk.sweep", "load_results"),
    "SweepResult": ("jaxwalk.sweep", "SweepResult"),
    "summary_table": ("jaxwalk.sweep", "summary_table"),
}

__all__ = ["__version__", *_API]


def __getattr__(name: str):
    """Import the module behind a public name on first access (PEP 562) and keep the attribute."""
    try:
        module, attr = _API[name]
    except KeyError:
        raise AttributeError(f"module 'jaxwalk' has no attribute {name!r}") from None
    value = getattr(_importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_API))


class _Package(_types.ModuleType):
    """The package's module type: the import system may not replace an API function by a submodule.

    Importing the submodule ``jaxwalk.simulate`` sets the package attribute ``simulate`` to that
    module; this keeps the function :func:`jaxwalk.simulate.simulate` there instead (the module
    stays in ``sys.modules``, so ``from jaxwalk.simulate import X`` works as usual).
    """

    def __setattr__(self, name, value):
        if name in _API and isinstance(value, _types.ModuleType):
            return
        super().__setattr__(name, value)


_sys.modules[__name__].__class__ = _Package
