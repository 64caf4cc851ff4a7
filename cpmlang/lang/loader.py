"""Files to composition graphs: read, parse, check names, resolve ``extends``, compile.

Where ``extends NAME`` looks for its parent: ``NAME.cpm`` in the directory of the file being
compiled, then in the shipped skills directory (the repository's ``skills/``, or the directory
named by ``$CPMLANG_SKILLS``). The first file found must declare skill ``NAME``.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Iterable, Sequence
from pathlib import Path

from cpmlang.lang.check import check_names
from cpmlang.lang.compiler import compile_skill
from cpmlang.lang.errors import (
    SkillCheckError,
    SkillError,
    SkillFileError,
    SkillNameError,
    close_matches,
    raise_if_any,
)
from cpmlang.lang.graph import CompositionGraph
from cpmlang.lang.parser import parse
from cpmlang.lang.syntax import Identifier, SkillFile
from cpmlang.paths import skills_dir
from cpmlang.registry import Registry

SKILL_SUFFIX = ".cpm"
MAX_SKILL_BYTES = 1 << 20  # 1 MiB: 40 000 constraints of 25 characters; the shipped skills are < 1 KiB


def shipped_skills_dir() -> Path:
    """The shipped skills, where ``extends`` looks last (:func:`cpmlang.paths.skills_dir`)."""
    return skills_dir()


def read_source(path: str | os.PathLike[str]) -> str:
    """The text of a skill file: a regular file of at most :data:`MAX_SKILL_BYTES` (1 MiB).

    The file is opened without blocking and checked to be a regular file before anything is
    read, so a FIFO, ``/dev/zero`` or a terminal is refused instead of hanging or filling memory.

    Raises:
        SkillFileError: no such file, a directory or other non-regular file, larger than the
            limit, unreadable, or not UTF-8.
    """
    shown = os.fspath(path)
    file = Path(path)
    try:
        descriptor = os.open(file, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0))
    except FileNotFoundError:
        raise SkillFileError(shown, "no such file", hint=_nearby_files(file)) from None
    except IsADirectoryError:
        raise SkillFileError(shown, "is a directory, not a skill file") from None
    except PermissionError:
        raise SkillFileError(shown, "cannot read the file: permission denied") from None
    except OSError as error:
        raise SkillFileError(shown, f"cannot read the file: {error.strerror or error}") from None
    try:
        mode = os.fstat(descriptor).st_mode
        if stat.S_ISDIR(mode):
            raise SkillFileError(shown, "is a directory, not a skill file")
        if not stat.S_ISREG(mode):
            raise SkillFileError(shown, "not a regular file (a FIFO, socket or device?), not a skill file")
        with os.fdopen(descriptor, "rb", closefd=False) as handle:
            data = handle.read(MAX_SKILL_BYTES + 1)
    except OSError as error:
        raise SkillFileError(shown, f"cannot read the file: {error.strerror or error}") from None
    finally:
        os.close(descriptor)
    if len(data) > MAX_SKILL_BYTES:
        raise SkillFileError(shown, f"larger than {MAX_SKILL_BYTES} bytes (1 MiB), the limit for a skill file")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        line = data.count(b"\n", 0, error.start) + 1
        column = error.start - (data.rfind(b"\n", 0, error.start) + 1) + 1
        raise SkillFileError(
            shown,
            f"not valid UTF-8: byte 0x{data[error.start]:02x} at line {line}, column {column}",
            hint="save the file as UTF-8",
        ) from None


def load_skill(path: str | os.PathLike[str], registry: Registry | None = None) -> CompositionGraph:
    """Read, check and compile the skill in ``path``, with its parents.

    Args:
        path: a ``.cpm`` file.
        registry: the primitives; default :meth:`Registry.discover`.

    Returns:
        The skill's :class:`~cpmlang.lang.graph.CompositionGraph`.

    Raises:
        SkillError: a :class:`SkillFileError`, :class:`SkillSyntaxError`, or, for name and
            composition errors, the one error or a :class:`SkillErrors` holding all of them.
    """
    return _Loader(registry).load(os.fspath(path), stack=())


def load_skill_source(text: str, path: str | os.PathLike[str] = "<string>", registry: Registry | None = None) -> CompositionGraph:
    """:func:`load_skill` for text already in memory; ``path`` names it and places ``extends``."""
    return _Loader(registry).compile(parse(text, path), stack=())


def check_file(
    path: str | os.PathLike[str], registry: Registry | None = None
) -> tuple[CompositionGraph | None, list[SkillError]]:
    """Check one file: its graph, or ``None`` and every error found."""
    try:
        return load_skill(path, registry), []
    except SkillError as error:
        return None, list(error.errors)


def check_files(paths: Iterable[str | os.PathLike[str]], registry: Registry | None = None) -> list[SkillError]:
    """Check several files; return every error of every file (empty when all are good)."""
    registry = registry if registry is not None else Registry.discover()
    errors: list[SkillError] = []
    for path in paths:
        errors.extend(check_file(path, registry)[1])
    return errors


class _Loader:
    """Compiles files and their parents, keeping the chain of ``extends`` to catch cycles."""

    def __init__(self, registry: Registry | None) -> None:
        self.registry = registry if registry is not None else Registry.discover()

    def load(self, path: str, stack: tuple[Path, ...]) -> CompositionGraph:
        return self.compile(parse(read_source(path), path), stack)

    def compile(self, file: SkillFile, stack: tuple[Path, ...]) -> CompositionGraph:
        names = check_names(file, self.registry)
        errors: list[SkillError] = list(names.errors)
        parent = None
        if file.skill.extends is not None:
            parent, parent_errors = self._parent(file, file.skill.extends, stack)
            errors.extend(parent_errors)
        compiled = compile_skill(file, names, parent)
        errors.extend(compiled.errors)
        raise_if_any(errors)
        assert compiled.graph is not None
        return compiled.graph

    def _parent(
        self, file: SkillFile, name: Identifier, stack: tuple[Path, ...]
    ) -> tuple[CompositionGraph | None, list[SkillError]]:
        """Find, load and compile the parent named by ``extends``; errors instead of raising."""
        here = _identity(file.path)
        chain = stack + ((here,) if here is not None else ())
        directories = _search_dirs(file.path)
        candidates = [d / f"{name.name}{SKILL_SUFFIX}" for d in directories]
        found = next((c for c in candidates if c.is_file()), None)
        if found is None:
            known = sorted({p.stem for d in directories if d.is_dir() for p in d.glob(f"*{SKILL_SUFFIX}")})
            close = close_matches(name.name, known)
            where = " and ".join(_display(d) + "/" for d in directories)
            message = f"unknown skill '{name.name}'"
            message += f"; did you mean '{close[0]}'?" if close else (f"; known skills: {', '.join(known)}" if known else "")
            return None, [
                SkillNameError(
                    message,
                    name.span,
                    notes=(f"looked for {name.name}{SKILL_SUFFIX} in {where}",),
                    source=file.source,
                )
            ]
        identity = _identity(found)
        if identity in chain:
            names = [p.stem for p in chain[chain.index(identity) :]] + [name.name]
            return None, [
                SkillCheckError(
                    "skills extend each other in a cycle: " + " extends ".join(names),
                    name.span,
                    hint="a skill cannot extend itself, directly or through others",
                    source=file.source,
                )
            ]
        shown = _display(found)
        try:
            parent_file = parse(read_source(found), shown)
            if parent_file.skill.name.name != name.name:
                return None, [
                    SkillCheckError(
                        f"{shown} declares skill '{parent_file.skill.name.name}', not '{name.name}'",
                        name.span,
                        hint=f"a skill named NAME lives in NAME{SKILL_SUFFIX}",
                        source=file.source,
                    )
                ]
            return self.compile(parent_file, chain), []
        except SkillError as error:
            note = SkillCheckError(f"parent skill '{name.name}' ({shown}) has errors", name.span, source=file.source)
            return None, [note, *error.errors]


def _search_dirs(path: str) -> list[Path]:
    """Where ``extends`` looks, first match wins: the file's directory, then the shipped skills."""
    dirs = [Path(path).parent, shipped_skills_dir()]
    unique: list[Path] = []
    for d in dirs:
        if all(_same_dir(d, u) is False for u in unique):
            unique.append(d)
    return unique


def _same_dir(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve()
    except OSError:
        return a == b


def _identity(path: str | os.PathLike[str]) -> Path | None:
    """A file's resolved path, to recognise it when reached twice; None for ``<string>``."""
    text = os.fspath(path)
    if text.startswith("<"):
        return None
    try:
        return Path(text).resolve()
    except OSError:
        return Path(text)


def _display(path: str | os.PathLike[str]) -> str:
    """``path`` relative to the working directory when it lies below it, for short messages."""
    p = Path(path)
    if not p.is_absolute():
        return str(p)
    try:
        return str(p.resolve().relative_to(Path.cwd().resolve()))
    except (ValueError, OSError):
        return str(p)


def _nearby_files(path: Path) -> str | None:
    """A hint naming the closest ``.cpm`` file in the same directory, if one is close."""
    directory = path.parent if str(path.parent) else Path(".")
    try:
        names = [p.name for p in directory.glob(f"*{SKILL_SUFFIX}")]
    except OSError:
        return None
    close = close_matches(path.name, names)
    if close:
        return f"did you mean {directory / close[0] if str(path.parent) != '.' else close[0]}?"
    return None


def expand_paths(paths: Sequence[str]) -> list[str]:
    """Command-line paths with each directory replaced by the ``.cpm`` files it holds, sorted.

    Raises:
        SkillFileError: a directory holds no ``.cpm`` file.
    """
    out: list[str] = []
    for path in paths:
        p = Path(path)
        if p.is_dir():
            found = [str(f) for f in sorted(p.glob(f"*{SKILL_SUFFIX}"))]
            if not found:
                raise SkillFileError(path, f"a directory without {SKILL_SUFFIX} files")
            out.extend(found)
        elif path not in out:
            out.append(path)
    return out
