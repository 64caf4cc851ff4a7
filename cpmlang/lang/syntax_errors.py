"""Syntax errors: Lark's ``UnexpectedInput`` turned into a :class:`SkillSyntaxError`.

The message is chosen from the example mistakes of :mod:`~cpmlang.lang.mistakes` where one fails
the same way, and from what the parser expected otherwise. The caret points *after* the last
good token when what is missing belongs at the end of a line.
"""

from __future__ import annotations

import functools
from typing import Any

from lark import Token
from lark.exceptions import UnexpectedCharacters, UnexpectedInput, UnexpectedToken

from cpmlang.errors import did_you_mean
from cpmlang.lang.errors import SkillSyntaxError
from cpmlang.lang.grammar import KEYWORDS, lark_parser, token_span
from cpmlang.lang.mistakes import MISTAKES, Mistake
from cpmlang.lang.syntax import Span

_TERMINALS = {
    "SKILL": "'skill'",
    "EXTENDS": "'extends'",
    "OPTIONAL": "'optional'",
    "REQUIRED": "'required'",
    "DROP": "'drop'",
    "OVERRIDE": "'override'",
    "WEIGHT": "'weight'",
    "AT": "'at'",
    "MARGIN": "'margin'",
    "BY": "'by'",
    "UNTIL": "'until'",
    "KEYPOSES": "'keyposes'",
    "LPAR": "'('",
    "RPAR": "')'",
    "COMMA": "','",
    "LBRACE": "'{'",
    "RBRACE": "'}'",
    "NAME": "a name",
    "NUMBER": "a number",
    "STRING": "a description string",
    "$END": "the end of the file",
    "<END-OF-FILE>": "the end of the file",
}

_STATEMENT_FORMS = (
    "a statement is '[optional] CONSTRAINT [weight W] [at PHASE] [margin M] [by D] [until F]', 'drop CONSTRAINT' or "
    "'override [optional|required] CONSTRAINT [weight W] ...'"
)


@functools.cache
def _mistake_table() -> list[tuple[Any, frozenset[str], str, str, Mistake]]:
    """Parse every example once: (LALR state, accepted terminals, token type, token text, mistake)."""
    table = []
    for mistake in MISTAKES:
        for example in mistake.examples:
            try:
                lark_parser().parse(example)
            except UnexpectedToken as error:
                accepts = frozenset(error.accepts or ())
                table.append((error.state.position, accepts, error.token.type, str(error.token), mistake))
            else:  # pragma: no cover - guarded by a test
                raise AssertionError(f"syntax-error example parses: {example!r}")
    return table


def match_mistake(error: UnexpectedToken) -> Mistake | None:
    """The mistake whose examples fail the way ``error`` does, if any.

    Lark's ``match_examples`` rule (same parser state and accepted set; an exact token wins,
    then the same token type), with two changes: the state is compared by its LALR state
    alone, not also by the stack depth, so that an example in a skill's first statement also
    names the mistake in its tenth; and the examples are parsed once instead of at every
    error, which keeps the fuzz tests fast.
    """
    accepts = frozenset(error.accepts or ())
    same_state = [row for row in _mistake_table() if row[0] == error.state.position and row[1] == accepts]
    for _, _, token_type, token_text, mistake in same_state:
        if token_type == error.token.type and token_text == str(error.token):
            return mistake
    for _, _, token_type, _, mistake in same_state:
        if token_type == error.token.type:
            return mistake
    # A state reached by one kind of mistake only names that mistake whatever the token; where
    # several share the state, a guess could mislead, and the generic message is better.
    kinds = {row[4] for row in same_state}
    if len(kinds) == 1 and error.token.type != "$END":
        return kinds.pop()
    return None


def syntax_error(error: UnexpectedInput, text: str, path: str) -> SkillSyntaxError:
    """Turn Lark's exception into a :class:`SkillSyntaxError` with a helpful message."""
    if isinstance(error, UnexpectedCharacters):
        return _bad_character(error, text, path)
    assert isinstance(error, UnexpectedToken)
    token = error.token
    at_end = token.type == "$END"
    previous, before = _previous_tokens(text, len(text) if at_end else token.start_pos)
    if previous is None and at_end:
        return SkillSyntaxError(
            "no skill in the file: a skill file holds 'skill NAME(F, A) { ... }'",
            Span(path, 1, 1, 1, 1),
            source=text,
        )
    at_token = token_span(path, token) if not at_end else None
    if previous is not None:
        after_previous = Span(path, previous.end_line, previous.end_column, previous.end_line, previous.end_column + 1)
    else:
        after_previous = Span(path, 1, 1, 1, 2)
    prev_text = str(previous) if previous is not None else ""
    hint = None

    mistake = match_mistake(error)
    if "keyposes" in (str(token), prev_text) and not at_end:
        word = token if str(token) == "keyposes" else previous
        message = "'keyposes N' comes first in the skill's body (after its description), and there is at most one"
        span = token_span(path, word)
        hint = 'move it to the top: skill s(F, A) { "..." keyposes 3 ... }'
    elif mistake is not None:
        fields = {"token": _describe(token), "prev": prev_text, "token_text": str(token)}
        message = _fill(mistake.message, fields)
        on_later_line = previous is not None and token.line > previous.end_line
        if at_end or mistake.caret == "after" or (mistake.caret == "auto" and on_later_line):
            span = after_previous
        else:
            span = at_token
        if mistake.name == "constraint_unclosed" and token.type == "NAME" and not on_later_line:
            message = "missing ',' between the arguments"  # align(rim(F) rim(A))
        if mistake.name == "relation_without_args" and previous is not None:
            message, span, hint = _misplaced_word(previous, before, message, span, path)
    elif at_end and "RBRACE" in error.expected:
        lbrace = _first_token(text, "LBRACE")
        where = f" (its body opens at line {lbrace.line})" if lbrace is not None else ""
        message, span = f"missing '}}' at the end of the skill{where}", after_previous
    elif set(error.accepts or error.expected) <= {"$END", "<END-OF-FILE>"}:
        # The skill is complete. The grammar has one such state per shape of skill (with or
        # without a description, extends, ...), too many to cover with examples.
        message, span = "text after the closing '}': a file holds exactly one skill", at_token
    elif token.type == "STRING":
        message, span = "the description string must come first in the skill's body, and there is at most one", at_token
    else:
        expected = sorted(_TERMINALS.get(name, name) for name in error.expected)
        alternatives = ", ".join(expected[:-1]) + (" or " if len(expected) > 1 else "") + expected[-1]
        if at_end:
            message, span = f"the file ends too early; expected {alternatives}", after_previous
        else:
            message, span = f"unexpected {_describe(token)}; expected {alternatives}", at_token
    if token.type == "NAME" and hint is None:
        hint = _keyword_slip(str(token), allowed=error.expected)
    assert span is not None
    return SkillSyntaxError(message, span, hint=hint, source=text)


def _misplaced_word(previous: Token, before: Token | None, message: str, span: Span, path: str) -> tuple[str, Span, str | None]:
    """Explain a word read as a relation name because no constraint may start where it is.

    Where a keyword is not acceptable the contextual lexer reads it as a plain name, so
    ``optional drop c(...)``, ``weight 2 c(...)`` and a second ``skill`` inside a body all
    reach the parser as a relation name missing its ``(``.
    """
    word = str(previous)
    at_word = token_span(path, previous)
    hint = _keyword_slip(word)
    if word == "weight":
        if before is not None and before.type == "NUMBER":
            return "a constraint has one weight", at_word, None
        return "a weight is written after its constraint, e.g. align(rim(F), rim(A)) weight 2.0", at_word, None
    if word == "skill" and previous.start_pos > 0:
        return "a file holds exactly one skill: is a '}' missing before this 'skill'?", at_word, None
    if word in KEYWORDS:
        return f"'{word}' is out of place here: {_STATEMENT_FORMS}", at_word, None
    return message, span, hint


def _fill(template: str, fields: dict[str, str]) -> str:
    # Not str.format: the messages quote braces, and doubling them all would hide the text.
    for key, value in fields.items():
        template = template.replace("{" + key + "}", value)
    return template


def _describe(token: Token) -> str:
    if token.type == "$END":
        return "the end of the file"
    if token.type == "NAME":
        return f"name '{token}'"
    if token.type == "NUMBER":
        return f"number {token}"
    if token.type == "STRING":
        return "a description string"
    return f"'{token}'"


def _previous_tokens(text: str, pos: int) -> tuple[Token | None, Token | None]:
    """The last two tokens before ``pos``, last first (comments and spaces skipped)."""
    previous: Token | None = None
    before: Token | None = None
    try:
        for token in lark_parser().lex(text):
            if token.start_pos >= pos:
                break
            before, previous = previous, token
    except UnexpectedInput:
        pass
    return previous, before


def _first_token(text: str, kind: str) -> Token | None:
    try:
        return next((t for t in lark_parser().lex(text) if t.type == kind), None)
    except UnexpectedInput:
        return None


def _keyword_slip(word: str, allowed: Any = None) -> str | None:
    """``did you mean 'optional'?`` when ``word`` looks like a slip for a keyword, else None."""
    keywords = sorted(KEYWORDS)
    if allowed is not None:
        keywords = [k for k in keywords if k.upper() in allowed]
    if word in keywords or not keywords:
        return None
    hint = did_you_mean(word, keywords, count=1, cutoff=0.75)
    return hint if hint.startswith("did you mean ") else None


def _bad_character(error: UnexpectedCharacters, text: str, path: str) -> SkillSyntaxError:
    char = text[error.pos_in_stream] if error.pos_in_stream < len(text) else ""
    span = Span(path, error.line, error.column, error.line, error.column + 1)
    hint = None
    if char == '"':
        message = "unterminated string: a description string opens and closes with '\"' on one line"
    elif char == "*":
        message = "unexpected character '*'"
        hint = "a weight is written after the constraint: align(rim(F), rim(A)) weight 2.0"
    elif char == ";":
        message = "unexpected character ';'"
        hint = "statements need no separator: write one per line"
    elif char == "/" and text[error.pos_in_stream : error.pos_in_stream + 2] in ("//", "/*"):
        message = "unexpected character '/'"
        hint = "comments start with '#' and run to the end of the line"
    elif char and char.isprintable():
        message = f"unexpected character '{char}'"
    elif char:
        message = f"unexpected character {char!r} (U+{ord(char):04X})"
    else:  # pragma: no cover - the lexer fails on a character
        message = "unexpected character"
    return SkillSyntaxError(message, span, hint=hint, source=text)
