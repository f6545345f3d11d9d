"""Host-side helpers of the commands and the library: atomic writes, git revision, compilation cache.

Nothing here imports JAX at module level (the cache setup imports it when called).
"""

from __future__ import annotations

import os
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic(path: str | Path) -> Iterator[Path]:
    """A temporary name next to ``path`` (same suffix) that is renamed onto ``path`` on success.

    The parent folder is created. Write to the yielded path; on an exception the temporary file is
    removed and ``path`` is left as it was, so a reader never sees a half-written file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def enable_compilation_cache() -> None:
    """Use JAX's persistent compilation cache (four-bar programs take 1-10 min to compile) unless one is set.

    Off switch: JAXWALK_NO_CACHE=1. Location: JAX_COMPILATION_CACHE_DIR, else ~/.cache/jaxwalk/jax.
    Called when a command runs (walk, gait, sweep, reproduce, optimize), never on import.
    """
    import jax

    if os.environ.get("JAXWALK_NO_CACHE") or jax.config.jax_compilation_cache_dir:
        return
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    jax.config.update("jax_compilation_cache_dir", str(base / "jaxwalk" / "jax"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def git_revision() -> str | None:
    """The commit of the jaxwalk checkout (``git rev-parse HEAD``), or None outside a git checkout."""
    try:
        run = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return run.stdout.strip() or None if run.returncode == 0 else None
