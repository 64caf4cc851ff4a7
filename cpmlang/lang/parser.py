"""Text to syntax tree: the Lark LALR parse and a transformer to :mod:`cpmlang.lang.syntax`.

Stage 1 of the pipeline (parse -> check names -> compile -> format). The grammar is
``cpm.lark`` (:mod:`~cpmlang.lang.grammar`); the comments the lexer collects are attached to the
tree by :mod:`~cpmlang.lang.trivia`, and Lark's errors become :class:`SkillSyntaxError` messages
in :mod:`~cpmlang.lang.syntax_errors`.
"""

from __future__ import annotations

import math
import os
from typing import Any

from lark import Token, Transformer, v_args
from lark.exceptions import UnexpectedInput, VisitError

from cpmlang.lang import grammar
from cpmlang.lang.errors import SkillSyntaxError
from cpmlang.lang.grammar import KEYWORDS, lark_parser, token_span
from cpmlang.lang.syntax import (
    ConstraintExpr,
    Description,
    Drop,
    Identifier,
    KeyPoses,
    Option,
    Override,
    PartRef,
    Require,
    SkillDecl,
    SkillFile,
    Span,
    Weight,
)
from cpmlang.lang.syntax_errors import syntax_error
from cpmlang.lang.trivia import attach_comments

__all__ = ["KEYWORDS", "encode_string", "parse"]


def parse(text: str, path: str | os.PathLike[str] = "<string>") -> SkillFile:
    """Parse the text of one ``.cpm`` file into its syntax tree (no name checks).

    Args:
        text: the file's contents.
        path: the name used in spans and messages.

    Returns:
        The :class:`~cpmlang.lang.syntax.SkillFile`, comments attached.

    Raises:
        SkillSyntaxError: the text is not a well-formed skill.
    """
    path = os.fspath(path)
    if text.startswith("\ufeff"):  # a byte-order mark is not part of the program
        text = text[1:]
    with grammar.lock:
        grammar.comments.clear()
        try:
            tree = lark_parser().parse(text)
        except UnexpectedInput as error:
            raise syntax_error(error, text, path) from None
        finally:
            comments = list(grammar.comments)
            grammar.comments.clear()
    try:
        skill = _ToAst(path, text).transform(tree)
    except VisitError as error:
        if isinstance(error.orig_exc, SkillSyntaxError):
            raise error.orig_exc from None
        raise
    skill = attach_comments(skill, comments, text)
    return SkillFile(path=path, skill=skill, source=text)


# --------------------------------------------------------------------------------------------
# Tree to syntax tree


@v_args(meta=True)
class _ToAst(Transformer):
    """One method per grammar rule, building :mod:`cpmlang.lang.syntax` nodes."""

    def __init__(self, path: str, text: str) -> None:
        super().__init__()
        self.path = path
        self.text = text

    def _span(self, meta: Any) -> Span:
        return Span(self.path, meta.line, meta.column, meta.end_line, meta.end_column)

    def _ident(self, token: Token) -> Identifier:
        return Identifier(str(token), token_span(self.path, token))

    def start(self, meta: Any, children: list) -> SkillDecl:
        return children[0]

    def skill(self, meta: Any, children: list) -> SkillDecl:
        name_token, roles = children[1], children[2]
        rest = children[3:]
        extends = rest.pop(0) if isinstance(rest[0], Identifier) else None
        lbrace = rest.pop(0)
        rbrace = rest.pop()
        description = rest.pop(0) if rest and isinstance(rest[0], Description) else None
        keyposes = rest.pop(0) if rest and isinstance(rest[0], KeyPoses) else None
        return SkillDecl(
            name=self._ident(name_token),
            roles=roles,
            extends=extends,
            description=description,
            statements=tuple(rest),
            span=self._span(meta),
            lbrace=token_span(self.path, lbrace),
            rbrace=token_span(self.path, rbrace),
            keyposes=keyposes,
        )

    def roles(self, meta: Any, children: list) -> tuple[Identifier, ...]:
        return tuple(self._ident(t) for t in children if isinstance(t, Token) and t.type == "NAME")

    def extends(self, meta: Any, children: list) -> Identifier:
        return self._ident(children[1])

    def description(self, meta: Any, children: list) -> Description:
        token = children[0]
        return Description(_decode_string(token, self.path, self.text), self._span(meta))

    def keyposes(self, meta: Any, children: list) -> KeyPoses:
        token = children[1]
        return KeyPoses(_number(token), self._span(meta), text=str(token))

    def require(self, meta: Any, children: list) -> Require:
        optional, constraint, modifiers = _modifiers(children)
        return Require(constraint, optional, span=self._span(meta), **modifiers)

    def override(self, meta: Any, children: list) -> Override:
        optional, constraint, modifiers = _modifiers(children[1:])
        required = any(isinstance(c, Token) and c.type == "REQUIRED" for c in children)
        setting = True if optional else (False if required else None)
        return Override(constraint, setting, span=self._span(meta), **modifiers)

    def drop(self, meta: Any, children: list) -> Drop:
        return Drop(children[1], self._span(meta))

    def constraint(self, meta: Any, children: list) -> ConstraintExpr:
        args = tuple(c for c in children if isinstance(c, PartRef))
        return ConstraintExpr(self._ident(children[0]), args, self._span(meta))

    def part(self, meta: Any, children: list) -> PartRef:
        if len(children) == 1:  # a bare role: the whole object
            return PartRef(None, self._ident(children[0]), self._span(meta))
        return PartRef(self._ident(children[0]), self._ident(children[2]), self._span(meta))

    def weight(self, meta: Any, children: list) -> Weight:
        token = children[1]
        return Weight(_number(token), self._span(meta), str(token))

    def phase(self, meta: Any, children: list) -> _Phase:
        return _Phase(self._ident(children[1]))

    def option(self, meta: Any, children: list) -> Option:
        keyword, token = children
        return Option(self._ident(keyword), _number(token), self._span(meta), str(token))


class _Phase:
    """``at PHASE`` on its way into a statement (the statement keeps the identifier)."""

    def __init__(self, name: Identifier):
        self.name = name


def _number(token: Token) -> float:
    try:
        return float(token)
    except (ValueError, OverflowError):  # pragma: no cover - the NUMBER regex rules it out
        return math.nan


def _modifiers(children: list) -> tuple[bool, ConstraintExpr, dict[str, Any]]:
    """Whether ``optional`` is written, the constraint, and its modifiers as the keyword
    arguments of :class:`Require` / :class:`Override` (the first of each kind, and the rest)."""
    optional = any(isinstance(c, Token) and c.type == "OPTIONAL" for c in children)
    constraint = next(c for c in children if isinstance(c, ConstraintExpr))
    weights = [c for c in children if isinstance(c, Weight)]
    phases = [c.name for c in children if isinstance(c, _Phase)]
    return (
        optional,
        constraint,
        {
            "weight": weights[0] if weights else None,
            "extra_weights": tuple(weights[1:]),
            "phase": phases[0] if phases else None,
            "extra_phases": tuple(phases[1:]),
            "options": tuple(c for c in children if isinstance(c, Option)),
        },
    )


_ESCAPES = {'"': '"', "\\": "\\", "n": "\n", "t": "\t"}


def _decode_string(token: Token, path: str, text: str) -> str:
    """Resolve the escapes of a STRING token: only ``\\"``, ``\\\\``, ``\\n`` and ``\\t``."""
    body = str(token)[1:-1]
    out: list[str] = []
    i = 0
    while i < len(body):
        char = body[i]
        if char == "\\":
            code = body[i + 1]  # the lexer guarantees a character after a backslash
            if code not in _ESCAPES:
                column = token.column + 1 + i
                span = Span(path, token.line, column, token.line, column + 2)
                raise SkillSyntaxError(
                    f"unknown escape '\\{code}' in the description string",
                    span,
                    hint='the escapes are \\" \\\\ \\n and \\t',
                    source=text,
                )
            out.append(_ESCAPES[code])
            i += 2
        else:
            out.append(char)
            i += 1
    return "".join(out)


def encode_string(text: str) -> str:
    """The STRING literal that decodes to ``text`` (the formatter's inverse of decoding)."""
    escaped = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\t", "\\t")
    return f'"{escaped}"'
