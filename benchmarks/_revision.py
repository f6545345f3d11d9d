"""Run a benchmark script on another git revision: a temporary ``git worktree``, the script in a child
process importing that checkout (``--src``), its JSON output parsed. Shared by the ``--against`` options."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def run_at_revision(rev: str, script: str, argv: list[str]) -> dict:
    """``python script --json --src <worktree of rev> *argv`` with a cold compilation cache; its JSON."""
    git = ["git", "-C", str(REPO), "worktree"]
    with tempfile.TemporaryDirectory(prefix=f"jw-{Path(script).stem}-") as tmp:
        wt = Path(tmp) / "tree"
        subprocess.run([*git, "add", "-q", "--detach", str(wt), rev], check=True)
        try:
            cmd = [sys.executable, script, "--json", "--src", str(wt), *argv]
            env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
            done = subprocess.run(cmd, check=True, stdout=subprocess.PIPE, text=True, env=env)
        finally:
            subprocess.run([*git, "remove", "--force", str(wt)], check=False)
    return json.loads(done.stdout)
