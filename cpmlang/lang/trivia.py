"""Comments as trivia: each comment the lexer saw is given to an item of the syntax tree, so that
the formatter (:mod:`~cpmlang.lang.formatter`) can print it back in place.
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import replace
from typing import Any

from lark import Token

from cpmlang.lang.syntax import SkillDecl, Statement, Trivia


def attach_comments(skill: SkillDecl, comments: list[Token], text: str) -> SkillDecl:
    """Give every comment to an item so that the formatter can print it back in place.

    Items are the header (``skill`` .. ``{``), the description, ``keyposes``, each statement and the closing
    ``}``. A comment *inside* a multi-line item moves above it (the formatter prints items on
    one line); one after an item on the item's last line trails it; any other comment goes
    above the next item, or, after the ``}``, into the footer.

    The items follow one another without overlapping, so their starts and their ends are both
    in order and each comment finds its item by bisection: time O((items + comments) log items).
    """
    Item = tuple[Any, tuple[int, int], tuple[int, int]]  # node, start, end
    header_start = skill.span.start
    items: list[Item] = [("header", header_start, skill.lbrace.end)]
    if skill.description is not None:
        items.append((skill.description, skill.description.span.start, skill.description.span.end))
    if skill.keyposes is not None:
        items.append((skill.keyposes, skill.keyposes.span.start, skill.keyposes.span.end))
    for statement in skill.statements:
        items.append((statement, statement.span.start, statement.span.end))
    items.append(("closing", skill.rbrace.start, skill.rbrace.end))
    starts = [start for _, start, _ in items]
    ends = [end for _, _, end in items]

    leading: dict[int, list[tuple[int, str]]] = {i: [] for i in range(len(items))}
    trailing: dict[int, str] = {}
    footer: list[str] = []
    for comment in comments:
        where = (comment.line, comment.column)
        body = str(comment).rstrip()
        begun = bisect_right(starts, where)  # items[:begun] start at or before the comment
        ended = bisect_right(ends, where)  # items[:ended] end at or before it
        if begun and where < ends[begun - 1]:  # inside the last item begun
            leading[begun - 1].append((comment.line, body))
        elif ended and ends[ended - 1][0] == where[0]:  # after the last item ended, on its line
            trailing[ended - 1] = body
        elif begun < len(items):  # before the next item
            leading[begun].append((comment.line, body))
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
    keyposes = skill.keyposes
    if keyposes is not None:
        keyposes = replace(keyposes, trivia=trivia(offset))
        offset += 1
    statements: list[Statement] = [replace(statement, trivia=trivia(offset + k)) for k, statement in enumerate(skill.statements)]
    return replace(
        skill,
        description=description,
        keyposes=keyposes,
        statements=tuple(statements),
        header=trivia(0),
        closing=trivia(len(items) - 1),
        footer=tuple(footer),
    )
