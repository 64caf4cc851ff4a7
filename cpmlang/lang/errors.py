"""Errors of the ``.cpm`` language, printed as ``path:line:col: message``, the line, a caret.

Every error a skill file can cause is a :class:`SkillError` (a :class:`~cpmlang.errors.CpmError`),
so the command line prints it without a traceback. A file with several problems raises one
:class:`SkillErrors` holding all of them, because fixing one name at a time is tedious.
"""

from __future__ import annotations

import difflib
import functools
import os
import stat
from collections.abc import Iterable, Sequence
from pathlib import Path

from cpmlang.errors import CpmError
from cpmlang.errors import did_you_mean as _project_did_you_mean
from cpmlang.lang.syntax import Span


class SkillError(CpmError):
    """Base class of every error about a skill file."""

    @property
    def errors(self) -> tuple[SkillError, ...]:
        """The individual errors this one stands for (itself, unless it is a group)."""
        return (self,)


class SkillFileError(SkillError):
    """The file itself is the problem: missing, unreadable, not UTF-8. Printed as ``path: message``."""

    def __init__(self, path: str, message: str, *, hint: str | None = None) -> None:
        super().__init__(f"{path}: {message}")
        self.path = path
        self.message = message
        self.hint = hint

    def render(self) -> str:
        """``path: message`` and the hint, if any."""
        text = f"{self.path}: {self.message}"
        return text + (f"\n  = hint: {self.hint}" if self.hint else "")


class SourceError(SkillError):
    """An error at a place in a source file, rendered with the line and a caret under it.

    Args:
        message: what is wrong, one line, without the location.
        span: where; the caret spans it when it fits on one line.
        hint: how to fix it (printed as ``= hint: ...``).
        notes: further locations or facts (printed as ``= note: ...``).
        source: the file's text; when omitted the line is read from ``span.file`` if possible.
    """

    def __init__(
        self,
        message: str,
        span: Span,
        *,
        hint: str | None = None,
        notes: Sequence[str] = (),
        source: str | None = None,
    ) -> None:
        super().__init__(f"{span}: {message}")
        self.message = message
        self.span = span
        self.hint = hint
        self.notes = tuple(notes)
        self._source = source

    @property
    def sort_key(self) -> tuple[str, int, int]:
        """Order of errors within a report: by file, then position."""
        return (self.span.file, self.span.line, self.span.column)

    def render(self) -> str:
        """``path:line:col: message``, then the numbered source line and a caret."""
        span = self.span
        out = [f"{span}: {self.message}"]
        line = _source_line(self._source, span.file, span.line)
        if line is not None:
            number = str(span.line)
            gutter = " " * len(number)
            # Tabs would misplace the caret; expand them the same way in both lines.
            prefix = line[: max(span.column - 1, 0)].expandtabs(4)
            shown = line.expandtabs(4)
            if span.end_line == span.line and span.end_column > span.column:
                width = len(line[span.column - 1 : span.end_column - 1].expandtabs(4))
            else:
                width = 1
            caret = " " * len(prefix) + "^" * max(width, 1)
            out.append(f" {number} | {shown}")
            out.append(f" {gutter} | {caret}")
        for note in self.notes:
            out.append(f"  = note: {note}")
        if self.hint:
            out.append(f"  = hint: {self.hint}")
        return "\n".join(out)


class SkillSyntaxError(SourceError):
    """The text is not a well-formed skill (an unclosed parenthesis, a stray token, ...)."""


class SkillNameError(SourceError):
    """A name that does not resolve: an unknown relation, part, role or parent skill."""


class SkillCheckError(SourceError):
    """Well-formed names used wrongly: arity, argument roles, duplicates, cycles, weights."""


class MissingPartError(SourceError):
    """At run time, a required constraint names a part the scene's object lacks."""


class SkillErrors(SkillError):
    """Several errors at once (all name errors of a file, or of several files)."""

    def __init__(self, errors: Iterable[SkillError]) -> None:
        flat = _flatten(errors)
        self._errors = tuple(flat)
        count = len(self._errors)
        super().__init__(f"{count} error{'s' if count != 1 else ''}:\n" + "\n".join(map(str, flat)))

    @property
    def errors(self) -> tuple[SkillError, ...]:
        """The individual errors, in report order."""
        return self._errors

    def render(self) -> str:
        """Every error rendered, a blank line between them, then a count."""
        count = len(self._errors)
        body = "\n\n".join(error.render() for error in self._errors)
        return f"{body}\n\n{count} error{'s' if count != 1 else ''}"


def raise_if_any(errors: Sequence[SkillError]) -> None:
    """Raise the one error, or a :class:`SkillErrors` for several; do nothing for none."""
    flat = _flatten(errors)
    if len(flat) == 1:
        raise flat[0]
    if flat:
        raise SkillErrors(flat)


def _flatten(errors: Iterable[SkillError]) -> list[SkillError]:
    """Expand groups and drop exact repeats (a parent's error reached from two children)."""
    seen: set[tuple[str, str]] = set()
    flat: list[SkillError] = []
    for group in errors:
        for error in group.errors:
            key = (type(error).__name__, error.render())
            if key not in seen:
                seen.add(key)
                flat.append(error)
    return flat


def did_you_mean(word: str, known: Iterable[str], *, what: str) -> str:
    """A suffix for an unknown name: ``"; did you mean 'align'?"`` or the list of known names.

    :func:`cpmlang.errors.did_you_mean` (up to three close names), with case slips added.

    Args:
        word: the unknown name.
        known: the names that would have been accepted.
        what: the plural noun for the list, e.g. ``"relations"``.
    """
    return _did_you_mean(word, tuple(sorted(set(known))), what)


@functools.lru_cache(maxsize=1024)
def _did_you_mean(word: str, names: tuple[str, ...], what: str) -> str:
    """:func:`did_you_mean`, cached: a file repeating one unknown name 20 000 times asks once."""
    if not names:
        return f"; there are no {what}"
    hint = _project_did_you_mean(word, names, what=f"known {what}", count=3)
    if not hint.startswith("did you mean "):
        slips = _case_slips(word, names)
        if slips:
            hint = "did you mean " + " or ".join(f"'{name}'" for name in slips) + "?"
    return "; " + hint


def close_matches(word: str, known: Iterable[str]) -> list[str]:
    """Up to three known names close to ``word`` (difflib), case slips included."""
    return list(_close_matches(word, tuple(sorted(set(known)))))


@functools.lru_cache(maxsize=1024)
def _close_matches(word: str, names: tuple[str, ...]) -> tuple[str, ...]:
    """:func:`close_matches`, cached: a file repeating one unknown name 20 000 times asks once."""
    close = difflib.get_close_matches(word, names, n=3, cutoff=0.6)
    return tuple(close) if close else _case_slips(word, names)


def _case_slips(word: str, names: tuple[str, ...]) -> tuple[str, ...]:
    """Names equal to ``word`` but for case ("Rim", "a" for "A"): not close by difflib's ratio."""
    return tuple(name for name in names if name.lower() == word.lower())


def _source_line(source: str | None, file: str, line: int) -> str | None:
    """Line ``line`` (1-based) of ``source``, or of the file at ``file`` if it can be read.

    The text is split into lines once and the lines are cached (:func:`_lines`), so rendering
    many errors of one file takes time linear in their number, not in errors x file size.
    """
    if source is None:
        source = _file_text(file)
        if source is None:
            return None
    lines = _lines(source)
    if not 1 <= line <= len(lines):
        return None
    return lines[line - 1].rstrip("\r\n")


@functools.lru_cache(maxsize=8)
def _lines(source: str) -> tuple[str, ...]:
    """``source`` split into lines, cached (a str caches its hash: a repeated look-up is O(1))."""
    # Split on "\n" only, as the lexer counts lines; splitlines() also splits on \f, \x1c, ...
    return tuple(source.split("\n"))


def _file_text(file: str) -> str | None:
    """The text of the skill file ``file``, cached while its size and mtime stay the same; None
    when it is not a readable regular file of at most the loader's size limit."""
    from cpmlang.lang.loader import MAX_SKILL_BYTES

    try:
        status = os.stat(file)
    except (OSError, ValueError):
        return None
    if not stat.S_ISREG(status.st_mode) or status.st_size > MAX_SKILL_BYTES:
        return None
    return _read_text(file, status.st_mtime_ns, status.st_size)


@functools.lru_cache(maxsize=8)
def _read_text(file: str, mtime_ns: int, size: int) -> str | None:
    try:
        return Path(file).read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError, ValueError):
        return None
