"""``cpmlang check``, ``cpmlang fmt`` and ``cpmlang primitives``: the language's commands.

None of them imports torch or pybullet: checking a skill needs the primitives' specs only.
"""

from __future__ import annotations

import argparse
import difflib
import json
import sys
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``check``, ``fmt`` and ``primitives`` to the ``cpmlang`` command."""
    check = subparsers.add_parser(
        "check",
        help="parse and check skills; print their composition graphs",
        description="Parse each .cpm file, check its names against the primitive registry and the "
        "part catalogue, and print its composition graph. Every error of every file is reported "
        "as path:line:col; the exit status is 1 if any file has one. A directory stands for the "
        ".cpm files in it.",
    )
    check.add_argument("files", nargs="+", metavar="FILE", help="skill files (.cpm) or directories of them")
    check.add_argument("--json", action="store_true", help="print the graphs as JSON (one list) instead of text")
    check.set_defaults(func=run_check)

    fmt = subparsers.add_parser(
        "fmt",
        help="print skills in the canonical layout (or check or rewrite them)",
        description="Format .cpm files: one statement per line, four-space indent, comments kept. "
        "Without options the formatted text goes to stdout.",
    )
    fmt.add_argument("files", nargs="+", metavar="FILE", help="skill files (.cpm) or directories of them")
    mode = fmt.add_mutually_exclusive_group()
    mode.add_argument("--check", action="store_true", help="write nothing; exit 1 if a file is not formatted")
    mode.add_argument("--write", action="store_true", help="rewrite the files in place")
    fmt.add_argument("--diff", action="store_true", help="with --check, also print what would change")
    fmt.set_defaults(func=run_fmt)

    primitives = subparsers.add_parser(
        "primitives",
        help="list the primitives (relations), trained or not",
        description="List the registered primitives: signature, trained or not, where it comes from, description. "
        "The registry searches $CPMLANG_PRIMITIVES (folders separated by ':'), then your own folder "
        "($CPMLANG_HOME/primitives, where `cpmlang train primitive` writes), then installed packages' "
        "'cpmlang.primitives' entry points, then the shipped primitives; the first of a name wins, and "
        "the ones it hides are listed at the end.",
    )
    primitives.add_argument("--root", metavar="DIR", help="a folder of primitive folders to use instead")
    primitives.add_argument("--json", action="store_true", help="print JSON")
    primitives.set_defaults(func=run_primitives)


def run_check(args: argparse.Namespace) -> int:
    """``cpmlang check``: graphs to stdout, all errors to stderr, 1 if there were any."""
    from cpmlang.lang import check_file
    from cpmlang.lang.loader import expand_paths
    from cpmlang.registry import Registry

    registry = Registry.discover()
    graphs = []
    errors = []
    for path in expand_paths(args.files):
        graph, file_errors = check_file(path, registry)
        if graph is not None:
            graphs.append(graph)
        errors.extend(file_errors)
    if args.json:
        print(json.dumps([g.to_dict() for g in graphs], indent=2))
    elif graphs:
        print("\n\n".join(g.render() for g in graphs))
    if errors:
        _print_errors(errors)
        return 1
    return 0


def run_fmt(args: argparse.Namespace) -> int:
    """``cpmlang fmt``: print, ``--check`` or ``--write`` the canonical text."""
    from cpmlang.lang import format_skill, parse, read_source
    from cpmlang.lang.errors import SkillError
    from cpmlang.lang.loader import expand_paths

    errors: list[SkillError] = []
    changed: list[str] = []
    for path in expand_paths(args.files):
        try:
            text = read_source(path)
            formatted = format_skill(parse(text, path))
        except SkillError as error:
            errors.extend(error.errors)
            continue
        if formatted == text:
            if not (args.check or args.write):
                sys.stdout.write(formatted)
            continue
        changed.append(path)
        if args.write:
            _rewrite(Path(path), formatted)
            print(f"reformatted {path}", file=sys.stderr)
        elif args.check:
            print(f"would reformat {path}", file=sys.stderr)
            if args.diff:
                sys.stdout.writelines(
                    difflib.unified_diff(
                        text.splitlines(keepends=True), formatted.splitlines(keepends=True), path, f"{path} (formatted)"
                    )
                )
        else:
            sys.stdout.write(formatted)
    if errors:
        _print_errors(errors)
        return 1
    return 1 if args.check and changed else 0


def _rewrite(path: Path, text: str) -> None:
    """Replace a skill file's text atomically (a killed run leaves the old file whole), keeping
    its permissions; a symbolic link stays a link and its target is rewritten."""
    import os
    import stat

    from cpmlang.errors import CpmError
    from cpmlang.files import atomic_write_text

    target = path.resolve()
    if not os.access(target, os.W_OK):  # a read-only file stays read-only, as with a plain write
        raise CpmError(f"{path}: cannot be rewritten (Permission denied)")
    try:
        atomic_write_text(target, text, permissions=stat.S_IMODE(os.stat(target).st_mode))
    except OSError as error:
        raise CpmError(f"{path}: cannot be rewritten ({error.strerror or error})") from None


def run_primitives(args: argparse.Namespace) -> int:
    """``cpmlang primitives``: one line per primitive."""
    from cpmlang.lang.graph import MAX_KEYPOSES
    from cpmlang.registry import Registry

    registry = Registry.discover(args.root)
    specs = list(registry)
    if args.json:
        print(json.dumps([spec.to_dict() for spec in specs], indent=2))
        return 0
    if not specs:
        print("no primitives found", file=sys.stderr)
        return 1
    width = max(len(spec.describe_signature()) for spec in specs)
    origin_width = max(len(spec.origin) for spec in specs)
    for spec in specs:
        state = "analytic" if spec.is_analytic else "trained" if spec.is_trained else "not trained"
        print(f"{spec.describe_signature():<{width}}  {state:<11}  {spec.origin:<{origin_width}}  {spec.description}")
    for spec in specs:  # the models of more key poses beside the two-pose ones
        if spec.is_analytic:
            continue
        for count in range(3, MAX_KEYPOSES + 1):
            folder = registry.keyposes_model(spec.name, count)
            if folder is not None:
                print(f"{spec.name}: also a model of {count} key poses ({folder})")
    for spec in registry.shadowed:
        winner = registry.get(spec.name)
        print(f"hidden: {spec.name} ({spec.origin}, {spec.directory}) by {winner.origin} ({winner.directory})")
    return 0


def _print_errors(errors: list) -> None:
    from cpmlang.lang.errors import SkillErrors

    errors = list(SkillErrors(errors).errors)  # the same error reached twice prints once
    for error in errors:
        print(error.render(), file=sys.stderr, end="\n\n")
    count = len(errors)
    print(f"{count} error{'s' if count != 1 else ''}", file=sys.stderr)
