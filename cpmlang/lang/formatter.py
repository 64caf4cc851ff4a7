"""Syntax tree to text: the canonical layout of a ``.cpm`` file (``cpmlang fmt``).

Stage 4 of the pipeline, the inverse of :func:`~cpmlang.lang.parser.parse`: for every file,
``parse(format_skill(parse(text))) == parse(text)`` (the tree, comments included, survives) and
``format_skill`` applied twice changes nothing. The layout: one statement per line, indented by
four spaces, the description first, ``, `` between arguments, two spaces before a trailing
comment, blank lines between statements kept (one at most).
"""

from __future__ import annotations

import math

from cpmlang.lang.parser import encode_string
from cpmlang.lang.syntax import (
    ConstraintExpr,
    Drop,
    Option,
    Override,
    Require,
    SkillDecl,
    SkillFile,
    Statement,
    Trivia,
    Weight,
)

INDENT = "    "


def format_skill(ast: SkillFile | SkillDecl) -> str:
    """The canonical text of a parsed skill, ending with a newline."""
    skill = ast.skill if isinstance(ast, SkillFile) else ast
    lines: list[str] = list(skill.header.leading)
    head = f"skill {skill.name.name}({', '.join(r.name for r in skill.roles)})"
    if skill.extends is not None:
        head += f" extends {skill.extends.name}"
    lines.append(_with_trailing(head + " {", skill.header))

    if skill.description is not None:
        _emit(lines, encode_string(skill.description.text), skill.description.trivia)
    if skill.keyposes is not None:
        value = skill.keyposes.value
        count = str(int(value)) if math.isfinite(value) and value.is_integer() else format_weight(skill.keyposes)
        _emit(lines, f"keyposes {count}", skill.keyposes.trivia)
    for statement in skill.statements:
        _emit(lines, format_statement(statement), statement.trivia)

    lines.extend(INDENT + comment for comment in skill.closing.leading)
    lines.append(_with_trailing("}", skill.closing))
    lines.extend(skill.footer)
    return "\n".join(lines) + "\n"


def format_statement(statement: Statement) -> str:
    """One statement on one line, without indentation or comments."""
    if isinstance(statement, Drop):
        return f"drop {format_constraint(statement.constraint)}"
    text = format_constraint(statement.constraint)
    if statement.optional is True:
        text = f"optional {text}"
    elif statement.optional is False and isinstance(statement, Override):
        text = f"required {text}"
    if isinstance(statement, Override):
        text = f"override {text}"
    assert isinstance(statement, (Require, Override))
    for phase in (statement.phase, *statement.extra_phases):
        if phase is not None:
            text += f" at {phase.name}"
    for option in statement.options:
        text += f" {option.name.name} {format_weight(option)}"
    for weight in (statement.weight, *statement.extra_weights):
        if weight is not None:
            text += f" weight {format_weight(weight)}"
    return text


def format_constraint(constraint: ConstraintExpr) -> str:
    """``relation(part(role), part(role))``."""
    args = ", ".join(a.role.name if a.whole else f"{a.part.name}({a.role.name})" for a in constraint.args)
    return f"{constraint.relation.name}({args})"


def format_weight(weight: Weight | Option) -> str:
    """The shortest text that reads back as the same float (``2.0``, ``0.5``, ``1e-05``)."""
    if math.isfinite(weight.value):
        return repr(weight.value)
    # inf (from 1e999) has no repr the grammar reads; echo what was written.
    return weight.text or repr(weight.value)


def _emit(lines: list[str], text: str, trivia: Trivia) -> None:
    if trivia.blank_before:
        lines.append("")
    lines.extend(INDENT + comment for comment in trivia.leading)
    lines.append(_with_trailing(INDENT + text, trivia))


def _with_trailing(text: str, trivia: Trivia) -> str:
    return f"{text}  {trivia.trailing}" if trivia.trailing else text
