"""Sweep results: :class:`SweepResult` and the results folder (meta.json, chunks/, results.npz, log.jsonl).

Part of :mod:`jaxwalk.sweep` (which re-exports every public name; the folder layout and why it is a
folder of per-chunk npz files are described there).
"""

from __future__ import annotations

import dataclasses
import datetime
import io
import json
import math
import os
import zipfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxwalk.io import atomic, git_revision
from jaxwalk.params import WalkerConfig, WalkerParams
from jaxwalk.sweep_spec import OK, STATUS_NAMES, SweepSpec

FORMAT = "jaxwalk-sweep"
FORMAT_VERSION = 1
META_NAME = "meta.json"
RESULTS_NAME = "results.npz"
LOG_NAME = "log.jsonl"
CHUNKS_DIR = "chunks"
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # fixed zip member timestamp: identical runs give identical bytes


class SweepResultsError(Exception):
    """A results folder that does not match the requested sweep, or that cannot be read."""


@dataclasses.dataclass
class SweepResult:
    """Outputs of a sweep.

    Attributes:
        spec: the sweep.
        data: column -> array ``(n, ...)`` over the completed members, in member order: the
            evaluation's outputs, ``index`` (member number) and ``axis.<name>`` (axis values).
        meta: the metadata (as in ``meta.json``; in-memory runs too).
        complete: every member done.
        out: the results folder, or None.
    """

    spec: SweepSpec
    data: dict[str, np.ndarray]
    meta: dict
    complete: bool
    out: Path | None = None

    @property
    def ok(self) -> np.ndarray:
        """Mask of members with status OK."""
        return self.data["status"] == OK

    def grid(self, column: str) -> np.ndarray:
        """A column reshaped to the members' shape (complete results only)."""
        if not self.complete:
            raise ValueError("the sweep is not complete: rerun it to finish the missing chunks")
        v = self.data[column]
        return v.reshape(self.spec.shape + v.shape[1:])

    def status_counts(self) -> dict[str, int]:
        """Number of members per status name."""
        codes, counts = np.unique(self.data["status"], return_counts=True)
        return {STATUS_NAMES.get(int(c), str(c)): int(n) for c, n in zip(codes, counts, strict=True)}


def _assemble(spec: SweepSpec, chunks: list[dict]) -> dict[str, np.ndarray]:
    if not chunks:
        return {}
    data = {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}
    for name, v in spec.axis_values(data["index"]).items():
        data[f"axis.{name}"] = v
    return data


# ---------------------------------------------------------------------------------------------------
# results on disk
# ---------------------------------------------------------------------------------------------------


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Atomically write ``arrays`` as an npz (readable by ``np.load``) with a fixed zip timestamp.

    The same arrays give the same bytes (``np.savez`` stamps each member with the current time).
    """
    with atomic(path) as tmp:
        with open(tmp, "wb") as fh:
            with zipfile.ZipFile(fh, "w", zipfile.ZIP_STORED) as zf:
                for name in sorted(arrays):
                    buf = io.BytesIO()
                    np.lib.format.write_array(buf, np.asarray(arrays[name]), allow_pickle=False)
                    zf.writestr(zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_DATE), buf.getvalue())
            fh.flush()
            os.fsync(fh.fileno())


def read_npz(path: Path) -> dict[str, np.ndarray]:
    """Every array of an npz, CRC-checked; :class:`SweepResultsError` if it cannot be read."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as e:
        raise SweepResultsError(
            f"{path} is corrupt or unreadable ({type(e).__name__}: {e}); delete it to recompute that "
            "chunk, or rerun with overwrite=True (--overwrite) to start the sweep again"
        ) from e


def _write_json(path: Path, obj: dict) -> None:
    with atomic(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=1) + "\n")


def _roundtrip(obj):
    return json.loads(json.dumps(obj))


def _device_text(devices) -> str:
    d = devices[0]
    kind = getattr(d, "device_kind", d.platform)
    return f"{d.platform}: {len(devices)} x {kind} (process {jax.process_index()})"


def _describe_diff(stored, wanted, prefix: str = "") -> list[str]:
    if isinstance(stored, dict) and isinstance(wanted, dict):
        out = []
        for k in sorted(set(stored) | set(wanted)):
            if k not in stored or k not in wanted:
                where = "missing in the results" if k not in stored else "not in the requested sweep"
                out.append(f"{prefix}{k} is {where}")
            elif stored[k] != wanted[k]:
                out.extend(_describe_diff(stored[k], wanted[k], f"{prefix}{k}."))
        return out

    def short(v):
        s = json.dumps(v)
        return s if len(s) <= 60 else s[:57] + "..."

    return [f"{prefix.rstrip('.')}: stored {short(stored)}, requested {short(wanted)}"]


def _identity(spec: SweepSpec, evaluation, chunk_size: int) -> dict:
    return _roundtrip(
        dict(
            format=FORMAT,
            format_version=FORMAT_VERSION,
            spec=spec.to_json(),
            evaluation=evaluation.spec(),
            chunk_size=chunk_size,
            n_members=spec.n_members,
            n_chunks=math.ceil(spec.n_members / chunk_size),
        )
    )


_IDENTITY_KEYS = ("format", "format_version", "spec", "evaluation", "chunk_size", "n_members", "n_chunks")


def read_meta(out: Path) -> dict:
    """The ``meta.json`` of a results folder; :class:`SweepResultsError` if missing or corrupt."""
    path = Path(out) / META_NAME
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError as e:
        raise SweepResultsError(f"{out} has no {META_NAME}: not a jaxwalk sweep results folder") from e
    except (OSError, ValueError) as e:
        raise SweepResultsError(
            f"{path} is corrupt ({e}); rerun with overwrite=True (--overwrite) to start again"
        ) from e
    if not isinstance(meta, dict) or meta.get("format") != FORMAT or not set(_IDENTITY_KEYS) <= set(meta):
        raise SweepResultsError(f"{path} is not a jaxwalk sweep metadata file (format {FORMAT!r})")
    return meta


def _chunk_path(out: Path, k: int) -> Path:
    return Path(out) / CHUNKS_DIR / f"chunk_{k:06d}.npz"


def _prepare_folder(out: Path, identity: dict, overwrite: bool, devices) -> dict:
    """Create, check or (overwrite) reset a results folder; returns its metadata."""
    out = Path(out)
    meta_path = out / META_NAME
    if out.exists() and not out.is_dir():
        raise SweepResultsError(f"{out} exists and is not a folder")
    if out.is_dir() and not meta_path.exists() and any(out.iterdir()):
        raise SweepResultsError(
            f"{out} is not empty and has no {META_NAME}: not a jaxwalk sweep folder (nothing is deleted); "
            "choose another output folder"
        )
    if overwrite and meta_path.exists():
        ours = [meta_path, out / RESULTS_NAME, out / LOG_NAME, *(out / CHUNKS_DIR).glob("chunk_*.npz")]
        for p in ours:
            p.unlink(missing_ok=True)
    if meta_path.exists():
        meta = read_meta(out)
        diffs = _describe_diff({k: meta[k] for k in _IDENTITY_KEYS}, identity)
        if diffs:
            raise SweepResultsError(
                f"{out} holds the results of a different sweep ({'; '.join(diffs[:5])}"
                f"{'; ...' if len(diffs) > 5 else ''}); use another output folder, or overwrite=True "
                "(--overwrite) to delete them and start again"
            )
        return meta
    import jaxwalk

    meta = dict(
        identity,
        jaxwalk_version=jaxwalk.__version__,
        jax_version=jax.__version__,
        git_revision=git_revision(),
        device=_device_text(devices),
        created=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    )
    # metadata first, then the chunk folder: a process of a multi-host run that arrives in between
    # must find a sweep folder, not "a non-empty folder without meta.json"; processes that all find
    # no metadata write equivalent files (atomic renames, the same identity)
    _write_json(meta_path, meta)
    (out / CHUNKS_DIR).mkdir(parents=True, exist_ok=True)
    return meta


def _load_chunk(out: Path, k: int, expected_index: np.ndarray) -> dict[str, np.ndarray]:
    path = _chunk_path(out, k)
    data = read_npz(path)
    n = len(expected_index)
    if "index" not in data or "status" not in data or any(len(v) != n for v in data.values()):
        raise SweepResultsError(f"{path} is corrupt: expected {n} members with an index and a status column")
    if not np.array_equal(data["index"], expected_index):
        raise SweepResultsError(f"{path} holds other members than chunk {k}: delete it or overwrite")
    return data


def load_results(out: str | Path, spec: SweepSpec | None = None) -> SweepResult:
    """Read a results folder (``results.npz`` if complete, else the finished chunks).

    Args:
        out: the folder.
        spec: the sweep, to check against the metadata (default: rebuilt from the metadata).
    """
    out = Path(out)
    meta = read_meta(out)
    if spec is None:
        spec = spec_from_json(meta["spec"])
    elif diffs := _describe_diff(meta["spec"], _roundtrip(spec.to_json())):
        raise SweepResultsError(f"{out} holds a different sweep: {'; '.join(diffs[:5])}")
    if (out / RESULTS_NAME).exists():
        data = read_npz(out / RESULTS_NAME)
        if len(data.get("index", ())) != spec.n_members:
            raise SweepResultsError(f"{out / RESULTS_NAME} is corrupt: expected {spec.n_members} members")
        return SweepResult(spec, data, meta, True, out)
    cs = meta["chunk_size"]
    chunks = []
    for k in range(meta["n_chunks"]):
        if _chunk_path(out, k).exists():
            chunks.append(_load_chunk(out, k, np.arange(k * cs, min(spec.n_members, (k + 1) * cs))))
    return SweepResult(spec, _assemble(spec, chunks), meta, len(chunks) == meta["n_chunks"], out)


def spec_from_json(d: dict) -> SweepSpec:
    """Rebuild a :class:`SweepSpec` from its :meth:`SweepSpec.to_json` form."""
    base = WalkerParams(**{k: jnp.asarray(v, jnp.float64) for k, v in d["base"].items()})
    config = WalkerConfig(**d["config"])
    kw = dict(q0=d["q0"], qd0=d["qd0"], place_state=d["place_state"], derive_fourbar=d["derive_fourbar"])
    if d["mode"] == "grid":
        return SweepSpec.grid(base, config, d["axes"], **kw)
    return SweepSpec.list(base, config, d["axes"], shape=d["shape"], **kw)
