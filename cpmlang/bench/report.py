"""Writing benchmark results: a JSON file and a short markdown report, with command and commit."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

from cpmlang.files import atomic_write_text
from cpmlang.paths import REPO_ROOT, results_dir


def git_commit() -> str:
    """The checkout's commit (with ``-dirty`` when it has uncommitted changes)."""
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO_ROOT, capture_output=True, text=True).stdout.strip()
        return commit + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def provenance(command: str | None = None) -> dict:
    """Command, commit, machine and date of a benchmark run."""
    return {
        "command": command or "cpmlang " + " ".join(sys.argv[1:]),
        "commit": git_commit(),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_implementation()} {platform.python_version()}",
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }


def write_result(name: str, data: dict, markdown: str, out_dir: str | Path | None = None, command: str | None = None) -> tuple[Path, Path]:
    """Write ``<out>/<name>.json`` and ``<out>/<name>.md``; both carry the provenance block."""
    out = Path(out_dir) if out_dir else results_dir()
    meta = provenance(command)
    data = {"provenance": meta, **data}
    json_path, md_path = out / f"{name}.json", out / f"{name}.md"
    atomic_write_text(json_path, json.dumps(data, indent=2) + "\n")
    footer = f"\n\nProduced by `{meta['command']}` at commit `{meta['commit']}` on {meta['machine']}, {meta['date']}.\n"
    atomic_write_text(md_path, markdown.rstrip() + footer)
    return json_path, md_path
