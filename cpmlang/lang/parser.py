"""Text to syntax tree: the Lark LALR parser, a transformer, comments, and syntax-error messages.

Stage 1 of the pipeline (parse -> check names -> compile -> format). The grammar is
``cpm.lark``, shipped as package data. Syntax errors are named from example mistakes, the way
Lark's ``match_examples`` does it (``examples/advanced/error_reporting_lalr.py``), and point
*after* the last good token when what is missing belongs at the end of a line.
"""

from __future__ import annotations

import difflib
import functools
import math
import os
import threading
from dataclasses import replace
from typing import Any, NamedTuple

from lark import Lark, Token, Transformer, v_args
from lark.exceptions import UnexpectedCharacters, UnexpectedInput, UnexpectedToken, VisitError

from cpmlang.lang.errors import SkillSyntaxError
from cpmlang.lang.syntax import (
    ConstraintExpr,
    Description,
    Drop,
    Identifier,
    Override,
    PartRef,
    Require,
    SkillDecl,
    SkillFile,
    Span,
    Statement,
    Trivia,
    Weight,
)

KEYWORDS: frozenset[str] = frozenset(
    {"skill", "extends", "optional", "required", "drop", "override", "weight"}
)
"""Words the grammar reserves; no relation, part or skill may be named so."""

# Lark's lexer callbacks are fixed when the parser is built, so comments are collected into one
# shared list; the lock keeps two threads' comments apart.
_comments: list[Token] = []
_lock = threading.Lock()


@functools.cache
def _lark() -> Lark:
    return Lark.open_from_package(
        "cpmlang.lang",
        "cpm.lark",
        parser="lalr",
        propagate_positions=True,
        maybe_placeholders=True,
        lexer_callbacks={"COMMENT": _comments.append},
    )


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
    with _lock:
        _comments.clear()
        try:
            tree = _lark().parse(text)
        except UnexpectedInput as error:
            raise _syntax_error(error, text, path) from None
        finally:
            comments = list(_comments)
            _comments.clear()
    try:
        skill = _ToAst(path, text).transform(tree)
    except VisitError as error:
        if isinstance(error.orig_exc, SkillSyntaxError):
            raise error.orig_exc from None
        raise
    skill = _attach_comments(skill, comments, text)
    return SkillFile(path=path, skill=skill, source=text)


# --------------------------------------------------------------------------------------------
# Tree to syntax tree


def _token_span(path: str, token: Token) -> Span:
    return Span(path, token.line, token.column, token.end_line, token.end_column)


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
        return Identifier(str(token), _token_span(self.path, token))

    def start(self, meta: Any, children: list) -> SkillDecl:
        return children[0]

    def skill(self, meta: Any, children: list) -> SkillDecl:
        name_token, roles = children[1], children[2]
        rest = children[3:]
        extends = rest.pop(0) if isinstance(rest[0], Identifier) else None
        lbrace = rest.pop(0)
        rbrace = rest.pop()
        description = rest.pop(0) if rest and isinstance(rest[0], Description) else None
        return SkillDecl(
            name=self._ident(name_token),
            roles=roles,
            extends=extends,
            description=description,
            statements=tuple(rest),
            span=self._span(meta),
            lbrace=_token_span(self.path, lbrace),
            rbrace=_token_span(self.path, rbrace),
        )

    def roles(self, meta: Any, children: list) -> tuple[Identifier, ...]:
        return tuple(self._ident(t) for t in children if isinstance(t, Token) and t.type == "NAME")

    def extends(self, meta: Any, children: list) -> Identifier:
        return self._ident(children[1])

    def description(self, meta: Any, children: list) -> Description:
        token = children[0]
        return Description(_decode_string(token, self.path, self.text), self._span(meta))

    def require(self, meta: Any, children: list) -> Require:
        optional, constraint, weight = _modifiers(children)
        return Require(constraint, optional, weight, self._span(meta))

    def override(self, meta: Any, children: list) -> Override:
        optional, constraint, weight = _modifiers(children[1:])
        required = any(isinstance(c, Token) and c.type == "REQUIRED" for c in children)
        setting = True if optional else (False if required else None)
        return Override(constraint, setting, weight, self._span(meta))

    def drop(self, meta: Any, children: list) -> Drop:
        return Drop(children[1], self._span(meta))

    def constraint(self, meta: Any, children: list) -> ConstraintExpr:
        args = tuple(c for c in children if isinstance(c, PartRef))
        return ConstraintExpr(self._ident(children[0]), args, self._span(meta))

    def part(self, meta: Any, children: list) -> PartRef:
        return PartRef(self._ident(children[0]), self._ident(children[2]), self._span(meta))

    def weight(self, meta: Any, children: list) -> Weight:
        token = children[1]
        try:
            value = float(token)
        except (ValueError, OverflowError):  # pragma: no cover - the NUMBER regex rules it out
            value = math.nan
        return Weight(value, self._span(meta), str(token))


def _modifiers(children: list) -> tuple[bool, ConstraintExpr, Weight | None]:
    optional = any(isinstance(c, Token) and c.type == "OPTIONAL" for c in children)
    constraint = next(c for c in children if isinstance(c, ConstraintExpr))
    weight = next((c for c in children if isinstance(c, Weight)), None)
    return optional, constraint, weight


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


# --------------------------------------------------------------------------------------------
# Comments


def _attach_comments(skill: SkillDecl, comments: list[Token], text: str) -> SkillDecl:
    """Give every comment to an item so that the formatter can print it back in place.

    Items are the header (``skill`` .. ``{``), the description, each statement and the closing
    ``}``. A comment *inside* a multi-line item moves above it (the formatter prints items on
    one line); one after an item on the item's last line trails it; any other comment goes
    above the next item, or, after the ``}``, into the footer.
    """
    Item = tuple[Any, tuple[int, int], tuple[int, int]]  # node, start, end
    header_start = skill.span.start
    items: list[Item] = [("header", header_start, skill.lbrace.end)]
    if skill.description is not None:
        items.append((skill.description, skill.description.span.start, skill.description.span.end))
    for statement in skill.statements:
        items.append((statement, statement.span.start, statement.span.end))
    items.append(("closing", skill.rbrace.start, skill.rbrace.end))

    leading: dict[int, list[tuple[int, str]]] = {i: [] for i in range(len(items))}
    trailing: dict[int, str] = {}
    footer: list[str] = []
    for comment in comments:
        where = (comment.line, comment.column)
        body = str(comment).rstrip()
        inside = [i for i, (_, start, end) in enumerate(items) if start <= where < end]
        before_on_line = [i for i, (_, _, end) in enumerate(items) if end[0] == where[0] and end <= where]
        after = [i for i, (_, start, _) in enumerate(items) if start > where]
        if inside:
            leading[inside[0]].append((comment.line, body))
        elif before_on_line:
            trailing[before_on_line[-1]] = body
        elif after:
            leading[after[0]].append((comment.line, body))
        else:
            footer.append(body)

    lines = text.split("\n")

    def blank_before(index: int) -> bool:
        # Kept between body items only: the formatter never opens or closes a body with a blank.
        if index <= 1 or index == len(items) - 1:
            return False
        first_line = min([items[index][1][0]] + [line for line, _ in leading[index]])
        previous_end = items[index - 1][2][0]
        return first_line - 1 > previous_end and lines[first_line - 2].strip() == ""

    def trivia(index: int) -> Trivia:
        texts = tuple(body for _, body in leading[index])
        return Trivia(texts, trailing.get(index), blank_before(index))

    description = skill.description
    offset = 1
    if description is not None:
        description = replace(description, trivia=trivia(1))
        offset = 2
    statements: list[Statement] = [
        replace(statement, trivia=trivia(offset + k)) for k, statement in enumerate(skill.statements)
    ]
    return replace(
        skill,
        description=description,
        statements=tuple(statements),
        header=trivia(0),
        closing=trivia(len(items) - 1),
        footer=tuple(footer),
    )


# --------------------------------------------------------------------------------------------
# Syntax errors

_TERMINALS = {
    "SKILL": "'skill'",
    "EXTENDS": "'extends'",
    "OPTIONAL": "'optional'",
    "REQUIRED": "'required'",
    "DROP": "'drop'",
    "OVERRIDE": "'override'",
    "WEIGHT": "'weight'",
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

_P = "skill s(F, A) {\n"
_C = "align(rim(F), rim(A))"


class _Mistake(NamedTuple):
    """A common syntax mistake, recognised from example inputs that make the same one.

    ``message`` may use ``{token}`` (the unexpected token, described), ``{token_text}`` and
    ``{prev}`` (the text of the token before it). ``caret`` says where the caret goes: at the
    unexpected token (``"token"``), just after the previous token (``"after"``: something is
    missing there), or after the previous token only when the unexpected one is on a later
    line (``"auto"``: what is missing belongs at the end of that line).
    """

    name: str
    message: str
    caret: str
    examples: tuple[str, ...]


# Order matters where two mistakes leave the parser in the same state with the same token
# type: the first wins.
_MISTAKES: tuple[_Mistake, ...] = (
    _Mistake(
        "no_skill_keyword",
        "a skill file begins with 'skill NAME(F, A) {'; found {token}",
        "token",
        ("pour(F, A) {}", '"x" skill', "{", "extends pour", "(", "1"),
    ),
    _Mistake("no_skill_name", "missing the skill's name after 'skill'", "after", ("skill (F, A) {}", "skill {", "skill")),
    _Mistake(
        "no_roles",
        "missing the roles after skill '{prev}': write 'skill {prev}(F, A)', "
        "F the function object (moves), A the anchor object (stays)",
        "after",
        ("skill s {}", "skill s extends t {}", "skill s", "skill s F, A {}", "skill s }"),
    ),
    _Mistake("roles_no_comma", "expected ',' between the role names, found {token}", "auto", ("skill s(F A) {}",)),
    _Mistake("roles_unclosed", "missing ')' after the roles", "after", ("skill s(F, A {}", "skill s(F, A", "skill s(F, A extends")),
    _Mistake(
        "roles_missing_name",
        "missing a role name, found {token}",
        "auto",
        ("skill s(F, ) {}", "skill s(F,, A) {}", "skill s(, A) {}"),
    ),
    _Mistake(
        "after_roles",
        "expected '{' (or 'extends PARENT') after the roles, found {token}",
        "auto",
        ("skill s(F, A) extend pour {}", "skill s(F, A) pour {}", "skill s(F, A) (", "skill s(F, A) }"),
    ),
    _Mistake("no_body", "missing '{' to open the skill's body", "after", ("skill s(F, A)", "skill s(F, A) extends t")),
    _Mistake(
        "extends_no_name",
        "missing the parent skill's name after 'extends'",
        "after",
        ("skill s(F, A) extends {}", "skill s(F, A) extends"),
    ),
    _Mistake(
        "extends_two",
        "a skill extends one parent skill; expected '{' after 'extends {prev}', found {token}",
        "auto",
        ("skill s(F, A) extends a b {}", "skill s(F, A) extends a, b {}", "skill s(F, A) extends a(F, A) {}"),
    ),
    _Mistake(
        "description_late",
        "the description string must come first in the skill's body, and there is at most one",
        "token",
        (
            _P + _C + '\n"x"\n}',
            _P + '"x"\n"y"\n}',
            _P + _C + ' weight 2\n"x"\n}',
            _P + "optional " + _C + '\n"x"\n}',
            _P + "drop " + _C + '\n"x"\n}',
            _P + "override " + _C + '\n"x"\n}',
        ),
    ),
    _Mistake(
        "constraint_unclosed",
        "missing ')' to close the constraint",
        "after",
        (
            _P + "align(rim(F), rim(A)\n}",
            _P + "align(rim(F), rim(A)\ntilt(body(F), body(A))\n}",
            _P + "align(rim(F)\n}",
            _P + "align(rim(F), rim(A)",
        ),
    ),
    _Mistake(
        "missing_argument",
        "missing argument: each argument is a part with its role, e.g. rim(F); found {token}",
        "auto",
        (_P + "align(rim(F), )\n}", _P + "align(, rim(A))\n}", _P + "align(rim(F),, rim(A))\n}"),
    ),
    _Mistake(
        "part_without_role",
        "each argument is a part with its role in parentheses, e.g. rim(F); found {token}",
        "auto",
        (_P + "align(rim, rim(A))\n}", _P + "align(rim(F), rim)\n}", _P + "align(F A)\n}"),
    ),
    _Mistake(
        "missing_role",
        "missing the role: write the object's role inside the parentheses, e.g. rim(F)",
        "auto",
        (_P + "align(rim(), rim(A))\n}",),
    ),
    _Mistake(
        "part_unclosed",
        "missing ')' after the role '{prev}'",
        "after",
        (
            _P + "align(rim(F, rim(A))\n}",
            _P + "align(rim(F rim(A))\n}",
            _P + "align(rim(F(x)), rim(A))\n}",
            _P + "align(rim(F",
        ),
    ),
    _Mistake(
        "relation_without_args",
        "expected '(' after '{prev}': a constraint is written relation(part(F), part(A)); found {token}",
        "auto",
        (_P + "align\n}", _P + "align rim(F), rim(A)\n}", _P + "align\ntilt(body(F), body(A))\n}", _P + "align,\n}"),
    ),
    _Mistake(
        "weight_without_number",
        "expected a number after 'weight', e.g. weight 2.0; found {token}",
        "auto",
        (_P + _C + " weight\n}", _P + _C + " weight two\n}", _P + _C + " weight (2)\n}"),
    ),
    _Mistake(
        "number_without_weight",
        "missing 'weight' before the number: write '... weight {token_text}'",
        "token",
        (_P + _C + " 2.0\n}", _P + "optional " + _C + " 2.0\n}", _P + "override " + _C + " 2.0\n}"),
    ),
    _Mistake(
        "weight_first",
        "a weight is written after its constraint, e.g. align(rim(F), rim(A)) weight 2.0",
        "token",
        (_P + "2.0 " + _C + "\n}",),
    ),
    _Mistake(
        "modifier_alone",
        "'{prev}' must be followed by a constraint, e.g. {prev} align(rim(F), rim(A)); found {token}",
        "auto",
        (
            _P + "optional\n}",
            _P + "override\n}",
            _P + "drop\n}",
            _P + "override optional\n}",
            _P + "override required\n}",
        ),
    ),
    _Mistake(
        "drop_with_weight",
        "'drop' takes only the constraint to remove, without a weight",
        "token",
        (_P + "drop " + _C + " weight 2\n}",),
    ),
    _Mistake(
        "after_skill",
        "text after the closing '}': a file holds exactly one skill",
        "token",
        (_P + "}\nskill t(F, A) {}", _P + "} x"),
    ),
    _Mistake("unmatched_paren", "unmatched ')'", "token", (_P + ")\n}", _P + _C + ")\n}", _P + _C + " weight 2)\n}")),
    _Mistake(
        "stray_token",
        "unexpected {token}; expected a constraint such as align(rim(F), rim(A)), or '}'",
        "auto",
        (_P + ",\n}", _P + "(\n}", _P + "{\n}", _P + _C + ",\n}", _P + _C + " {\n}"),
    ),
)

_STATEMENT_FORMS = (
    "a statement is '[optional] CONSTRAINT [weight W]', 'drop CONSTRAINT' "
    "or 'override [optional|required] CONSTRAINT [weight W]'"
)


@functools.cache
def _mistake_table() -> list[tuple[Any, frozenset[str], str, str, _Mistake]]:
    """Parse every example once: (LALR state, accepted terminals, token type, token text, mistake)."""
    table = []
    for mistake in _MISTAKES:
        for example in mistake.examples:
            try:
                _lark().parse(example)
            except UnexpectedToken as error:
                accepts = frozenset(error.accepts or ())
                table.append((error.state.position, accepts, error.token.type, str(error.token), mistake))
            else:  # pragma: no cover - guarded by a test
                raise AssertionError(f"syntax-error example parses: {example!r}")
    return table


def _match_mistake(error: UnexpectedToken) -> _Mistake | None:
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


def _syntax_error(error: UnexpectedInput, text: str, path: str) -> SkillSyntaxError:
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
    at_token = _token_span(path, token) if not at_end else None
    if previous is not None:
        after_previous = Span(path, previous.end_line, previous.end_column, previous.end_line, previous.end_column + 1)
    else:
        after_previous = Span(path, 1, 1, 1, 2)
    prev_text = str(previous) if previous is not None else ""
    hint = None

    mistake = _match_mistake(error)
    if mistake is not None:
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
        close = _keyword_slip(str(token), allowed=error.expected)
        if close:
            hint = f"did you mean '{close}'?"
    assert span is not None
    return SkillSyntaxError(message, span, hint=hint, source=text)


def _misplaced_word(
    previous: Token, before: Token | None, message: str, span: Span, path: str
) -> tuple[str, Span, str | None]:
    """Explain a word read as a relation name because no constraint may start where it is.

    Where a keyword is not acceptable the contextual lexer reads it as a plain name, so
    ``optional drop c(...)``, ``weight 2 c(...)`` and a second ``skill`` inside a body all
    reach the parser as a relation name missing its ``(``.
    """
    word = str(previous)
    at_word = _token_span(path, previous)
    close = _keyword_slip(word)
    hint = f"did you mean '{close}'?" if close else None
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
        for token in _lark().lex(text):
            if token.start_pos >= pos:
                break
            before, previous = previous, token
    except UnexpectedInput:
        pass
    return previous, before


def _first_token(text: str, kind: str) -> Token | None:
    try:
        return next((t for t in _lark().lex(text) if t.type == kind), None)
    except UnexpectedInput:
        return None


def _keyword_slip(word: str, allowed: Any = None) -> str | None:
    """The keyword ``word`` was probably meant to be (``optinal`` -> ``optional``), if any."""
    keywords = sorted(KEYWORDS)
    if allowed is not None:
        keywords = [k for k in keywords if k.upper() in allowed]
    if word in keywords:
        return None
    close = difflib.get_close_matches(word, keywords, n=1, cutoff=0.75)
    return close[0] if close else None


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
