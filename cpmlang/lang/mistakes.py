"""The common syntax mistakes of ``.cpm`` files, as data: each a message and example inputs.

:mod:`~cpmlang.lang.syntax_errors` parses every example once and names an error by the example
that fails the same way (the LALR state, the accepted terminals and the token), the way Lark's
``match_examples`` does (``examples/advanced/error_reporting_lalr.py``). To teach the parser a new
message, add a row here; a test checks that each example is recognised as its own mistake.
"""

from __future__ import annotations

from typing import NamedTuple

_P = "skill s(F, A) {\n"
_C = "align(rim(F), rim(A))"


class Mistake(NamedTuple):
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
MISTAKES: tuple[Mistake, ...] = (
    Mistake(
        "no_skill_keyword",
        "a skill file begins with 'skill NAME(F, A) {'; found {token}",
        "token",
        ("pour(F, A) {}", '"x" skill', "{", "extends pour", "(", "1"),
    ),
    Mistake("no_skill_name", "missing the skill's name after 'skill'", "after", ("skill (F, A) {}", "skill {", "skill")),
    Mistake(
        "no_roles",
        "missing the roles after skill '{prev}': write 'skill {prev}(F, A)', "
        "F the function object (moves), A the anchor object (stays)",
        "after",
        ("skill s {}", "skill s extends t {}", "skill s", "skill s F, A {}", "skill s }"),
    ),
    Mistake("roles_no_comma", "expected ',' between the role names, found {token}", "auto", ("skill s(F A) {}",)),
    Mistake(
        "roles_unclosed", "missing ')' after the roles", "after", ("skill s(F, A {}", "skill s(F, A", "skill s(F, A extends")
    ),
    Mistake(
        "roles_missing_name",
        "missing a role name, found {token}",
        "auto",
        ("skill s(F, ) {}", "skill s(F,, A) {}", "skill s(, A) {}"),
    ),
    Mistake(
        "after_roles",
        "expected '{' (or 'extends PARENT') after the roles, found {token}",
        "auto",
        ("skill s(F, A) extend pour {}", "skill s(F, A) pour {}", "skill s(F, A) (", "skill s(F, A) }"),
    ),
    Mistake("no_body", "missing '{' to open the skill's body", "after", ("skill s(F, A)", "skill s(F, A) extends t")),
    Mistake(
        "extends_no_name",
        "missing the parent skill's name after 'extends'",
        "after",
        ("skill s(F, A) extends {}", "skill s(F, A) extends"),
    ),
    Mistake(
        "extends_two",
        "a skill extends one parent skill; expected '{' after 'extends {prev}', found {token}",
        "auto",
        ("skill s(F, A) extends a b {}", "skill s(F, A) extends a, b {}", "skill s(F, A) extends a(F, A) {}"),
    ),
    Mistake(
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
    Mistake(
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
    Mistake(
        "missing_argument",
        "missing argument: each argument is a part with its role, e.g. rim(F); found {token}",
        "auto",
        (_P + "align(rim(F), )\n}", _P + "align(, rim(A))\n}", _P + "align(rim(F),, rim(A))\n}"),
    ),
    Mistake(
        "part_without_role",
        "each argument is a part with its role in parentheses, e.g. rim(F) (or, for an analytic relation, a whole role, F); found {token}",
        "auto",
        (_P + "align(F A)\n}", _P + "align(rim F)\n}"),
    ),
    Mistake(
        "missing_role",
        "missing the role: write the object's role inside the parentheses, e.g. rim(F)",
        "auto",
        (_P + "align(rim(), rim(A))\n}",),
    ),
    Mistake(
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
    Mistake(
        "relation_without_args",
        "expected '(' after '{prev}': a constraint is written relation(part(F), part(A)); found {token}",
        "auto",
        (_P + "align\n}", _P + "align rim(F), rim(A)\n}", _P + "align\ntilt(body(F), body(A))\n}", _P + "align,\n}"),
    ),
    Mistake(
        "weight_without_number",
        "expected a number after 'weight', e.g. weight 2.0; found {token}",
        "auto",
        (_P + _C + " weight\n}", _P + _C + " weight two\n}", _P + _C + " weight (2)\n}"),
    ),
    Mistake(
        "number_without_weight",
        "missing 'weight' before the number: write '... weight {token_text}'",
        "token",
        (_P + _C + " 2.0\n}", _P + "optional " + _C + " 2.0\n}", _P + "override " + _C + " 2.0\n}"),
    ),
    Mistake(
        "weight_first",
        "a weight is written after its constraint, e.g. align(rim(F), rim(A)) weight 2.0",
        "token",
        (_P + "2.0 " + _C + "\n}",),
    ),
    Mistake(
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
    Mistake(
        "drop_with_weight",
        "'drop' takes only the constraint to remove, without a weight",
        "token",
        (_P + "drop " + _C + " weight 2\n}",),
    ),
    Mistake(
        "after_skill",
        "text after the closing '}': a file holds exactly one skill",
        "token",
        (_P + "}\nskill t(F, A) {}", _P + "} x"),
    ),
    Mistake("unmatched_paren", "unmatched ')'", "token", (_P + ")\n}", _P + _C + ")\n}", _P + _C + " weight 2)\n}")),
    Mistake(
        "stray_token",
        "unexpected {token}; expected a constraint such as align(rim(F), rim(A)), or '}'",
        "auto",
        (_P + ",\n}", _P + "(\n}", _P + "{\n}", _P + _C + ",\n}", _P + _C + " {\n}"),
    ),
)
