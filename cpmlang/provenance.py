"""Where a result or a trained artifact comes from: the command, the commit and the machine.

One helper for every layer that records it (benchmark reports, primitive and segmenter model
cards), at the package's top level beside :mod:`cpmlang.files` because no layer owns it: the
benchmark, the models and perception all use it, and none of them may import another's.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["git_commit", "machine", "provenance"]


def git_commit(start: str | Path | None = None, *, mark_dirty: bool = False) -> str | None:
    """The commit checked out in the repository around ``start`` (default: the working
    directory, then the package), read from ``.git`` directly (no git process); None outside a
    checkout.

    ``mark_dirty``: append ``-dirty`` when tracked files outside ``results/`` have uncommitted
    changes (this one check runs ``git status``; a missing git leaves the commit unmarked).
    ``results/`` is left out because a benchmark run in a checkout rewrites its own committed
    report and videos there before it records where it came from: every such run read as
    dirty.
    """
    candidates = [Path(start) if start else Path.cwd(), Path(__file__).resolve().parent]
    for base in candidates:
        for directory in [base.resolve(), *base.resolve().parents]:
            git = directory / ".git"
            if git.is_file():  # a worktree: "gitdir: <path>"
                text = git.read_text().strip()
                if text.startswith("gitdir:"):
                    git = (directory / text.split(":", 1)[1].strip()).resolve()
            if git.is_dir():
                commit = _read_head(git)
                if commit and mark_dirty and _is_dirty(directory):
                    commit += "-dirty"
                return commit
    return None


def _read_head(git: Path) -> str | None:
    try:
        head = (git / "HEAD").read_text().strip()
        if not head.startswith("ref:"):
            return head
        ref = head.split(":", 1)[1].strip()
        common = git
        if (git / "commondir").is_file():
            common = (git / (git / "commondir").read_text().strip()).resolve()
        for root in (git, common):
            if (root / ref).is_file():
                return (root / ref).read_text().strip()
            packed = root / "packed-refs"
            if packed.is_file():
                for line in packed.read_text().splitlines():
                    if line.endswith(" " + ref):
                        return line.split()[0]
    except OSError:
        return None
    return None


def _is_dirty(directory: Path) -> bool:
    try:
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", ".", ":(exclude)results"],
            cwd=directory,
            capture_output=True,
            text=True,
        )
    except OSError:
        return False
    return bool(status.stdout.strip())


def machine() -> str:
    """The machine, in words: architecture, cores and Python."""
    return f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_implementation()} {platform.python_version()}"


def provenance(command: str | None = None) -> dict:
    """Command, commit (``-dirty`` when changed), machine and date of a run."""
    from cpmlang.paths import REPO_ROOT

    return {
        "command": command or "cpmlang " + " ".join(sys.argv[1:]),
        "commit": git_commit(REPO_ROOT, mark_dirty=True) or "unknown",
        "machine": machine(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }
