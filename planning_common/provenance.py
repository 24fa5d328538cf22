"""Where a result came from: the checkout's commit, and paths that name no machine."""

from __future__ import annotations

import subprocess
from pathlib import Path

#: The checkout this code runs from.
REPOSITORY = Path(__file__).resolve().parents[1]


def git_state() -> dict:
    """``{"commit": sha, "dirty": bool}`` of the checkout (dirty: tracked files differ from the commit);
    ``{"commit": "unknown", "dirty": None}`` outside a git checkout or without git."""
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True,
                                cwd=REPOSITORY).stdout.strip()
        changed = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                                 text=True, check=True, cwd=REPOSITORY).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return {"commit": "unknown", "dirty": None}
    return {"commit": commit, "dirty": bool(changed)}


def shown_path(path: str | Path) -> str:
    """``path`` relative to the checkout where it lies inside it (so that reports from two machines
    compare, and name no home folder), else as given."""
    resolved = Path(path).resolve()
    return str(resolved.relative_to(REPOSITORY)) if resolved.is_relative_to(REPOSITORY) else str(path)
