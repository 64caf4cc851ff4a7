"""The Lark LALR parser of ``cpm.lark``, built once, and the words the grammar reserves.

Shared by :mod:`~cpmlang.lang.parser` (the parse), :mod:`~cpmlang.lang.trivia` (the comments
the lexer collects) and :mod:`~cpmlang.lang.syntax_errors` (which re-lexes and re-parses to name
a mistake). The grammar is ``cpm.lark``, shipped as package data.
"""

from __future__ import annotations

import functools
import threading

from lark import Lark, Token

from cpmlang.lang.syntax import Span

KEYWORDS: frozenset[str] = frozenset(
    {"skill", "extends", "optional", "required", "drop", "override", "weight", "at", "margin", "by", "until", "keyposes"}
)
"""Words the grammar reserves; no relation, part or skill may be named so."""

# Lark's lexer callbacks are fixed when the parser is built, so comments are collected into one
# shared list; the lock keeps two threads' comments apart.
comments: list[Token] = []
lock = threading.Lock()


@functools.cache
def lark_parser() -> Lark:
    """The LALR parser (positions propagated, comments collected into :data:`comments`)."""
    return Lark.open_from_package(
        "cpmlang.lang",
        "cpm.lark",
        parser="lalr",
        propagate_positions=True,
        maybe_placeholders=True,
        lexer_callbacks={"COMMENT": comments.append},
    )


def token_span(path: str, token: Token) -> Span:
    """The span of one token."""
    return Span(path, token.line, token.column, token.end_line, token.end_column)
