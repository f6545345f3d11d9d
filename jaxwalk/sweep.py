"""Parameter sweeps: many walkers at once, in host-side chunks, with results that survive (DESIGN sec. 6).

Three pieces and their results, each in a module of its own (this module re-exports their public names, so
``from jaxwalk import sweep; sweep.run_sweep(...)`` is the way to use them):

* :mod:`jaxwalk.sweep_spec`: :class:`SweepSpec` names the *members*: a grid (cartesian product)
  or a list over any :class:`~jaxwalk.params.WalkerParams` leaf and over the initial state, around
  fixed ``base`` parameters and a static :class:`~jaxwalk.params.WalkerConfig`. Axis names are
  checked (an unknown name is an error that suggests the nearest field).
* :mod:`jaxwalk.sweep_run`: an *evaluation* turns a batch of members into per-member arrays. It is
  any callable ``evaluation(params, state0, config, devices) -> dict[str, np.ndarray]`` (see
  :class:`Evaluation`) with a ``spec()`` describing itself for the results' metadata. :class:`Walk`
  (simulate a horizon, count the steps walked, steady-state gait descriptors) is the built-in one; a
  periodic-gait evaluation plugs in the same way. :func:`run_sweep` runs the members in chunks of
  ``chunk_size`` (one compilation: the last chunk is padded by repeating its last member, padding
  dropped afterwards), each chunk ``jax.vmap``-ped and sharded across ``jax.local_devices()``, prints
  a progress line (members/s, integration steps/s, ETA) to stderr and writes each chunk as it
  completes.
* :mod:`jaxwalk.sweep_store`: :class:`SweepResult` and the results folder (below);
  :mod:`jaxwalk.sweep_report`: the summary table.

Per-member status (column ``status``, text in ``status_text``): :data:`OK`, :data:`FELL` ("fell at
step k (reason, t = ...)"), :data:`INTEGRATOR_FAILURE`, :data:`INVALID` ("not assemblable: ..." for a
four-bar that :func:`jaxwalk.validate.validate` rejects, "invalid parameters: ..." otherwise; such a
member is never simulated: a valid member of its chunk stands in and its outputs are masked),
:data:`INCOMPLETE` (did not fall but its descriptors are undefined, e.g. no complete step in the
horizon), :data:`NOT_CONVERGED` (for periodic-gait evaluations). A failed member never poisons the
others: the simulator freezes it (never NaN) and every per-member quantity is computed per member.

Results on disk are a folder::

    meta.json            what was swept (the spec, the evaluation, the chunk size) and provenance
                         (jaxwalk version, git revision, device, creation time)
    chunks/chunk_000003.npz   one file per completed chunk: the evaluation's outputs + member index
    results.npz          all members in order, with the axis values (written when every chunk is done)
    log.jsonl            one line per computed chunk (wall time, device, git revision, process)

Why a folder of per-chunk npz files rather than one growing file: every chunk is written once, by an
atomic rename, so a crash loses at most the chunk in flight and never damages finished ones (an npz or
HDF5 file appended in place can be left half-written); resuming is "compute the chunks whose files are
missing"; processes of a multi-host run (``examples/multihost.py``) write disjoint chunk files into
one shared folder with no coordination; and npz needs nothing beyond numpy. The files are written with
a fixed zip timestamp, so a resumed sweep's ``results.npz`` is byte-identical to an uninterrupted run's.

Resuming: rerunning the same sweep into the same folder computes only the missing chunks. A folder
whose ``meta.json`` describes a different sweep, or a corrupt ``meta.json`` or chunk file, raises
:class:`SweepResultsError` with the reason; ``overwrite=True`` is the explicit way to start again (it
deletes only the files listed above).
"""

from jaxwalk.sweep_report import (  # noqa: F401
    SUMMARY_COLUMNS,
    summary_table,
)
from jaxwalk.sweep_run import (  # noqa: F401
    _WALK_FIELDS,
    FALL_BITS,
    SECONDS_PER_STEP,
    Evaluation,
    Walk,
    batch_sharding,
    batched_adaptive,
    count_steps,
    run_chunk,
    run_sweep,
    summarize_walk,
    walked_steps,
)
from jaxwalk.sweep_spec import (  # noqa: F401
    FELL,
    INCOMPLETE,
    INTEGRATOR_FAILURE,
    INVALID,
    N_Q,
    NOT_CONVERGED,
    OK,
    STATUS_NAMES,
    AxisTarget,
    SweepSpec,
    axis_target,
    check_member,
    fixed_params,
    place_states,
)
from jaxwalk.sweep_store import (  # noqa: F401
    CHUNKS_DIR,
    FORMAT,
    FORMAT_VERSION,
    LOG_NAME,
    META_NAME,
    RESULTS_NAME,
    SweepResult,
    SweepResultsError,
    load_results,
    read_meta,
    read_npz,
    spec_from_json,
    write_npz,
)

__all__ = [
    "AxisTarget",
    "CHUNKS_DIR",
    "Evaluation",
    "FALL_BITS",
    "FELL",
    "FORMAT",
    "FORMAT_VERSION",
    "INCOMPLETE",
    "INTEGRATOR_FAILURE",
    "INVALID",
    "LOG_NAME",
    "META_NAME",
    "NOT_CONVERGED",
    "N_Q",
    "OK",
    "RESULTS_NAME",
    "SECONDS_PER_STEP",
    "STATUS_NAMES",
    "SUMMARY_COLUMNS",
    "SweepResult",
    "SweepResultsError",
    "SweepSpec",
    "Walk",
    "axis_target",
    "batch_sharding",
    "batched_adaptive",
    "check_member",
    "count_steps",
    "fixed_params",
    "load_results",
    "place_states",
    "read_meta",
    "read_npz",
    "run_chunk",
    "run_sweep",
    "spec_from_json",
    "summarize_walk",
    "summary_table",
    "walked_steps",
    "write_npz",
]
