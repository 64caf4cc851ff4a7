"""Grammar, syntax tree and formatter: what parses, into what, and back to the same text."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cpmlang.lang import SkillSyntaxError, format_skill, parse
from cpmlang.lang.syntax import Drop, Override, Require, Trivia

from .conftest import SHIPPED

POUR = """\
# Pouring (paper, section 3.1)
skill pour(F, A) {
    "Pour the contents of F into A."
    align(rim(F), rim(A))
    tilt(body(F), body(A)) weight 2.5
    optional facing_up(handle(F), body(A))   # no handle on a bowl
}
"""


def test_parse_builds_the_tree():
    skill = parse(POUR, "pour.cpm").skill
    assert skill.name.name == "pour"
    assert [r.name for r in skill.roles] == ["F", "A"]
    assert skill.function_role.name == "F" and skill.anchor_role.name == "A"
    assert skill.extends is None
    assert skill.description.text == "Pour the contents of F into A."
    align, tilt, facing = skill.statements
    assert isinstance(align, Require) and not align.optional and align.weight is None
    assert align.constraint.relation.name == "align"
    assert [(a.part.name, a.role.name) for a in align.constraint.args] == [("rim", "F"), ("rim", "A")]
    assert tilt.weight.value == 2.5
    assert facing.optional


def test_spans_point_at_the_source():
    skill = parse(POUR, "pour.cpm").skill
    tilt = skill.statements[1]
    assert (tilt.span.file, tilt.span.line, tilt.span.column) == ("pour.cpm", 5, 5)
    relation = tilt.constraint.relation.span
    assert (relation.line, relation.column, relation.end_column) == (5, 5, 9)
    weight = tilt.weight.span
    assert POUR.split("\n")[weight.line - 1][weight.column - 1 : weight.end_column - 1] == "weight 2.5"
    assert str(tilt.span) == "pour.cpm:5:5"


def test_equality_ignores_spans():
    moved = "\n\n" + POUR.replace("    ", "        ")
    assert parse(moved, "elsewhere.cpm") == parse(POUR, "pour.cpm")


def test_comments_are_attached():
    skill = parse(POUR, "pour.cpm").skill
    assert skill.header.leading == ("# Pouring (paper, section 3.1)",)
    assert skill.statements[2].trivia.trailing == "# no handle on a bowl"


def test_extends_drop_override():
    text = """skill s(G, B) extends pour {
        drop facing_up(handle(G), body(B))
        override align(rim(G), rim(B)) weight 3
        override optional tilt(body(G), body(B))
        override required tilt(body(G), body(B))
    }"""
    skill = parse(text).skill
    assert skill.extends.name == "pour"
    drop, reweight, make_optional, make_required = skill.statements
    assert isinstance(drop, Drop)
    assert isinstance(reweight, Override) and reweight.optional is None and reweight.weight.value == 3.0
    assert make_optional.optional is True and make_optional.weight is None
    assert make_required.optional is False


@pytest.mark.parametrize(
    "text, value",
    [
        ('"a \\"quoted\\" word"', 'a "quoted" word'),
        ('"back\\\\slash"', "back\\slash"),
        ('"two\\nlines\\tand a tab"', "two\nlines\tand a tab"),
        ('"# not a comment"', "# not a comment"),
        ('"naïve café"', "naïve café"),
    ],
)
def test_description_escapes(text, value):
    skill = parse(f"skill s(F, A) {{ {text} align(rim(F), rim(A)) }}").skill
    assert skill.description.text == value


def test_bom_and_crlf_are_accepted():
    text = "\ufeff" + POUR.replace("\n", "\r\n")
    assert parse(text) == parse(POUR)


def test_keywords_are_not_names():
    with pytest.raises(SkillSyntaxError):
        parse("skill s(F, A) { optional optional align(rim(F), rim(A)) }")
    # ... but a name may start with one
    skill = parse("skill skillful(F, A) { optionally(rim(F), rim(A)) }").skill
    assert skill.name.name == "skillful" and skill.statements[0].constraint.relation.name == "optionally"


def test_one_skill_per_file():
    with pytest.raises(SkillSyntaxError, match="exactly one skill"):
        parse("skill a(F, A) { align(rim(F), rim(A)) }\nskill b(F, A) { align(rim(F), rim(A)) }")


def test_parser_accepts_any_arity_for_the_checker():
    skill = parse("skill s(F, A) { align() touch(tip(F), bottom(A), rim(A)) }").skill
    assert [len(s.constraint.args) for s in skill.statements] == [0, 3]


# -- formatter -------------------------------------------------------------------------------


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_shipped_skills_round_trip(path):
    text = path.read_text(encoding="utf-8")
    ast = parse(text, str(path))
    formatted = format_skill(ast)
    assert parse(formatted, str(path)) == ast
    assert format_skill(parse(formatted, str(path))) == formatted
    assert formatted == text, f"{path.name} is not in canonical layout: run cpmlang fmt --write"


MESSY = """\
# header comment

  skill   pour ( F ,A )extends base{   # after brace
  "desc"
  # leading of align
  align( rim( F ),rim(A) )weight 2   # trailing


      # two blank lines above, one kept
  optional tilt(body(F),
     # inside a statement: moves above it
     body(A))
  drop facing_up(handle(F), body(A))
  override align(rim(F), rim(A))
  # before the closing brace
}   # after the closing brace
# footer
"""

MESSY_FORMATTED = """\
# header comment
skill pour(F, A) extends base {  # after brace
    "desc"
    # leading of align
    align(rim(F), rim(A)) weight 2.0  # trailing

    # two blank lines above, one kept
    # inside a statement: moves above it
    optional tilt(body(F), body(A))
    drop facing_up(handle(F), body(A))
    override align(rim(F), rim(A))
    # before the closing brace
}  # after the closing brace
# footer
"""


def test_formatter_layout_and_comments():
    formatted = format_skill(parse(MESSY))
    assert formatted == MESSY_FORMATTED
    assert parse(formatted) == parse(MESSY)
    assert format_skill(parse(formatted)) == formatted


def test_formatter_escapes_descriptions():
    text = 'skill s(F, A) {\n    "say \\"hi\\"\\n"\n    align(rim(F), rim(A))\n}\n'
    assert format_skill(parse(text)) == text


def test_trivia_is_part_of_equality():
    plain = parse("skill s(F, A) { align(rim(F), rim(A)) }")
    commented = parse("skill s(F, A) { align(rim(F), rim(A)) # c\n}")
    assert plain != commented
    assert commented.skill.statements[0].trivia == Trivia(trailing="# c")


# -- property: any tree the grammar can express survives format -> parse ----------------------

names = st.sampled_from(["align", "tilt", "rim", "body", "F", "A", "x_1", "Zeta", "skillful", "drops"])
comments = st.lists(st.text(alphabet="abc #()\"'", max_size=8).map(lambda s: "#" + s.rstrip()), max_size=2)
weights = st.one_of(st.none(), st.floats(min_value=1e-6, max_value=1e6), st.integers(0, 99).map(float))


@st.composite
def statements(draw) -> str:
    relation, part1, role1, part2, role2 = (draw(names) for _ in range(5))
    constraint = f"{relation}({part1}({role1}), {part2}({role2}))"
    kind = draw(st.sampled_from(["require", "optional", "drop", "override", "override optional"]))
    weight = draw(weights)
    suffix = f" weight {weight!r}" if weight is not None and kind != "drop" else ""
    prefix = {"require": "", "drop": "drop ", "override": "override ", "optional": "optional "}.get(kind, kind + " ")
    lead = "".join(f"{c}\n" for c in draw(comments))
    trail = draw(st.one_of(st.none(), st.just("# t")))
    blank = "\n" if draw(st.booleans()) else ""
    return f"{blank}{lead}{prefix}{constraint}{suffix}" + (f"  {trail}" if trail else "") + "\n"


@st.composite
def skill_texts(draw) -> str:
    name = draw(names)
    extends = draw(st.one_of(st.none(), names))
    head = f"skill {name}(F, A)" + (f" extends {extends}" if extends else "") + " {\n"
    desc = draw(st.one_of(st.none(), st.text(alphabet='ab "\\\n\t', max_size=10)))
    body = ""
    if desc is not None:
        body += '"' + desc.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"\n'
    body += "".join(draw(st.lists(statements(), max_size=5)))
    return head + body + "}\n"


@settings(max_examples=150, deadline=None)
@given(skill_texts())
def test_property_round_trip(text):
    ast = parse(text)
    formatted = format_skill(ast)
    assert parse(formatted) == ast
    assert format_skill(parse(formatted)) == formatted


# -- syntax-error examples ---------------------------------------------------------------------


def test_every_mistake_example_is_recognised_as_itself():
    """The example table of lang.mistakes is consistent: each example names its own mistake."""
    from lark.exceptions import UnexpectedToken

    from cpmlang.lang.grammar import lark_parser
    from cpmlang.lang.mistakes import MISTAKES
    from cpmlang.lang.syntax_errors import match_mistake

    for mistake in MISTAKES:
        for example in mistake.examples:
            with pytest.raises(UnexpectedToken) as caught:
                lark_parser().parse(example)
            assert match_mistake(caught.value) is mistake, (mistake.name, example)


@pytest.mark.parametrize(
    "text, message, line, column",
    [
        ("skill s(F, A) {\n    align(rim(F), rim(A)\n    tilt(body(F), body(A))\n}", "missing ')' to close", 2, 25),
        ("skill s(F, A) {\n    align(rim(F) rim(A))\n}", "missing ',' between the arguments", 2, 17),
        ("skill s(F, A) {\n    align(rim(F), )\n}", "missing argument", 2, 19),
        ("skill s(F, A) {\n    align(rim(F), rim(A)))\n}", "unmatched ')'", 2, 26),
        ("skill s(F, A) {\n    weight 2 align(rim(F), rim(A))\n}", "after its constraint", 2, 5),
        ("skill s(F, A) {\n    optional drop align(rim(F), rim(A))\n}", "'drop' is out of place", 2, 14),
        ("skill s(F, A) {\n    drop align(rim(F), rim(A)) weight 2\n}", "without a weight", 2, 32),
        ("skill s(F, A) {\n    align(rim(F), rim(A))\n", "missing '}'", 2, 26),
        ("skill s(F, A) {\n    align(rim(F), rim(A))\n    skill t(F, A) {\n}", "is a '}' missing", 3, 5),
        ("skill s(F, A) {\n    align(rim(F), rim(A)) ; \n}", "unexpected character ';'", 2, 27),
        ("", "no skill in the file", 1, 1),
    ],
)
def test_syntax_error_messages_and_positions(text, message, line, column):
    with pytest.raises(SkillSyntaxError) as caught:
        parse(text, "t.cpm")
    error = caught.value
    assert message in error.message
    assert (error.span.line, error.span.column) == (line, column)
    rendered = error.render()
    assert rendered.startswith(f"t.cpm:{line}:{column}: ")
    assert "^" in rendered or text == ""


def test_keyword_typo_gets_a_hint():
    with pytest.raises(SkillSyntaxError) as caught:
        parse("skill s(F, A) extend pour { align(rim(F), rim(A)) }")
    assert caught.value.hint == "did you mean 'extends'?"
