"""Skills with more roles and analytic relations: parse, check, compile, format, select."""

from __future__ import annotations

import pytest

from cpmlang.lang import MissingPartError, SkillCheckError, SkillNameError, load_skill_source, select_constraints
from cpmlang.lang.formatter import format_skill
from cpmlang.lang.parser import parse

POUR_PAST = """skill pour_past(F, A, B) {
    align(rim(F), rim(A))
    tilt(body(F), body(A))
    clear(body(F), body(B)) margin 0.02 weight 2
    above(bottom(F), rim(A)) at start by 0.03
    upright(body(F))
}
"""


def test_three_roles_parse_check_and_compile(registry):
    graph = load_skill_source(POUR_PAST, "p.cpm", registry)
    assert graph.extra_roles == ("B",)
    clear, above, upright = graph.constraints[2:]
    assert (clear.kind, clear.object_role, clear.phase, clear.options, clear.weight) == (
        "analytic",
        "B",
        "path",
        (("margin", 0.02),),
        2.0,
    )
    assert (above.object_role, above.phase, above.options) == (None, "start", (("by", 0.03),))
    assert (upright.anchor_part, upright.phase, upright.signature) == ("", "start", ("function",))
    assert [c.expression("F", "A") for c in graph.constraints[2:]] == [
        "clear(body(F), body(B))",
        "above(bottom(F), rim(A))",
        "upright(body(F))",
    ]
    assert graph.to_dict()["extra_roles"] == ["B"]
    assert graph.constraints[0].to_dict().keys() == {"relation", "function_part", "anchor_part", "weight", "optional", "source"}
    assert clear.to_dict()["options"] == {"margin": 0.02}


def test_modifiers_format_and_parse_back():
    tree = parse(POUR_PAST)
    text = format_skill(tree)
    assert "clear(body(F), body(B)) margin 0.02 weight 2.0" in text
    assert "above(bottom(F), rim(A)) at start by 0.03" in text
    assert parse(text) == tree and format_skill(parse(text)) == text


@pytest.mark.parametrize(
    "body,message",
    [
        (
            "clear(body(F), body(C))",
            "unknown role 'C': this skill declares F (the function object), A (the anchor object) and B (another object)",
        ),
        ("clear(body(B), body(A))", "the first argument of clear must be a part of F"),
        ("clear(body(F), body(F))", "must be a part of an object that stays"),
        ("upright(body(F), body(A))", "upright takes 1 argument, got 2"),
        ("clear(body(F), body(B)) margin -0.1", "'margin' must be a finite number >= 0"),
        ("clear(body(F), body(B)) margin 0.1 margin 0.2", "option 'margin' is written twice"),
        ("clear(body(F), body(B)) at start at end", "a constraint has one phase"),
        ("tilt(body(F), body(A)) at start", "'at' applies to analytic relations only"),
        ("level(F) until 1.5", "'until' must be a fraction of the path in (0, 1], got 1.5"),
        ("level(F) until 0", "'until' must be a fraction of the path in (0, 1], got 0"),
        ("level(F) at start until 0.5", "'until' limits the path, but this constraint applies at start"),
        ("level(F) until 0.5 until 0.3", "option 'until' is written twice"),
        ("tilt(body(F), body(A)) until 0.5", "'until' applies to analytic relations only"),
    ],
)
def test_analytic_errors(registry, body, message):
    with pytest.raises((SkillCheckError, SkillNameError)) as caught:
        load_skill_source("skill s(F, A, B) {\n    align(rim(F), rim(A))\n    " + body + "\n}\n", "s.cpm", registry)
    assert message in str(caught.value), str(caught.value)


def test_selection_binds_extra_roles_by_name(registry):
    graph = load_skill_source(POUR_PAST, "p.cpm", registry)
    used, dropped = select_constraints(graph, ["rim", "body", "bottom"], ["rim", "body"], {"B": ["body"]})
    assert [c.relation for c in used] == ["align", "tilt", "clear", "above", "upright"] and not dropped
    with pytest.raises(MissingPartError, match="the scene has no object for role 'B'"):
        select_constraints(graph, ["rim", "body", "bottom"], ["rim", "body"])
    optional = load_skill_source(POUR_PAST.replace("    clear", "    optional clear"), "p.cpm", registry)
    used, dropped = select_constraints(optional, ["rim", "body", "bottom"], ["rim", "body"], {"B": ["rim"]})
    assert [(c.relation, reason) for c, reason in dropped] == [("clear", "object B has no part 'body'")]


def test_whole_objects_are_arguments_of_analytic_relations(registry):
    from cpmlang.lang.graph import WHOLE

    graph = load_skill_source(
        "skill s(F, A, B) {\n    align(rim(F), rim(A))\n    clear(F, B)\n    upright(F)\n}\n", "s.cpm", registry
    )
    clear, upright = graph.constraints[1:]
    assert (clear.function_part, clear.anchor_part, clear.object_role) == (WHOLE, WHOLE, "B")
    assert clear.expression() == "clear(F, B)" and upright.expression() == "upright(F)"
    used, _ = select_constraints(graph, ["rim"], ["rim"], {"B": ["body"]})
    assert len(used) == 3
    assert (
        format_skill(parse("skill s(F, A, B) {\n    clear(F, B) margin 0.02\n}\n")).splitlines()[1]
        == "    clear(F, B) margin 0.02"
    )
    with pytest.raises(SkillCheckError, match="align relates parts: write a part of F"):
        load_skill_source("skill s(F, A) {\n    align(F, rim(A))\n}\n", "s.cpm", registry)


def test_until_ends_a_path_phase(registry):
    from cpmlang.compose.analytic import PATH_FRACTIONS, phase_fractions

    graph = load_skill_source("skill s(F, A) {\n    align(rim(F), rim(A))\n    level(F) until 0.5\n}\n", "s.cpm", registry)
    level = graph.constraints[1]
    assert (level.relation, level.phase, level.options) == ("level", "path", (("until", 0.5),))
    assert level.to_dict()["options"] == {"until": 0.5}
    text = format_skill(parse("skill s(F, A) {\n    level(F) until 0.5\n}\n"))
    assert text.splitlines()[1] == "    level(F) until 0.5"
    fractions = phase_fractions("path", 0.5)
    assert len(fractions) == PATH_FRACTIONS and float(fractions[0]) == 0.0 and float(fractions[-1]) == 0.5
