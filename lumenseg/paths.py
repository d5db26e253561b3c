"""Where the project's configs live, and the commit a run was made from."""

from __future__ import annotations

import subprocess

from deploy.plumbing.config import REPO_ROOT


def repo_commit() -> str:
    """Return the git commit of the source tree (with '-dirty' if modified), or 'unknown'."""
    try:
        sha = subprocess.run(
            ["git", "-C", str(REPO_ROOT), "rev-parse", "--short=12", "HEAD"],
            capture_output=True, text=True, timeout=5, check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(REPO_ROOT), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True, text=True, timeout=5, check=True,
        ).stdout.strip()
        return sha + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"
