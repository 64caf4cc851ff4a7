"""Writing benchmark results: a JSON file and a short markdown report, with command and commit."""

from __future__ import annotations

import json
from pathlib import Path

from cpmlang.files import atomic_write_text
from cpmlang.paths import results_dir
from cpmlang.provenance import provenance

__all__ = ["protocol_bullets", "provenance", "write_result"]  # provenance: re-exported for the benchmark modules


def write_result(
    name: str, data: dict, markdown: str, out_dir: str | Path | None = None, command: str | None = None
) -> tuple[Path, Path]:
    """Write ``<out>/<name>.json`` and ``<out>/<name>.md``; both carry the provenance block."""
    out = Path(out_dir) if out_dir else results_dir()
    meta = provenance(command)
    data = {"provenance": meta, **data}
    json_path, md_path = out / f"{name}.json", out / f"{name}.md"
    atomic_write_text(json_path, json.dumps(data, indent=2) + "\n")
    footer = f"\n\nProduced by `{meta['command']}` at commit `{meta['commit']}` on {meta['machine']}, {meta['date']}.\n"
    atomic_write_text(md_path, markdown.rstrip() + footer)
    return json_path, md_path


def protocol_bullets(docstring: str, start: str, end: str | None = None) -> list[str]:
    """The ``* `` bullets of ``docstring`` between the line ``start`` and ``end`` (or its end) as
    markdown list items, one line each, with reST's double backquotes and roles made markdown."""
    text = docstring.split(start, 1)[1]
    if end is not None:
        text = text.split(end, 1)[0]
    for role in (":data:", ":func:", ":meth:", ":class:", ":mod:"):
        text = text.replace(role, "")
    items = text.replace("``", "`").strip().split("\n* ")
    return ["- " + " ".join(item.removeprefix("* ").split()) for item in items]


def protocol_header(title: str, module, end: str) -> list[str]:
    """A report's first lines: ``# title`` and the protocol bullets of ``module``'s docstring
    (from its "Protocol (fixed before the run):" line to the line starting ``end``)."""
    path = module.__name__.replace(".", "/") + ".py"
    lines = [f"# {title}", "", f"Protocol (fixed before the run; `{path}`):", ""]
    return lines + protocol_bullets(module.__doc__, "Protocol (fixed before the run):", end)
