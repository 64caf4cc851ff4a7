"""Name checks, extends/drop/override, the composition graph and per-scene constraint selection."""

from __future__ import annotations

import json

import pytest

from cpmlang.lang import (
    CompositionGraph,
    Constraint,
    MissingPartError,
    SkillCheckError,
    SkillError,
    SkillErrors,
    SkillNameError,
    check_files,
    load_skill,
    load_skill_source,
    select_constraints,
    selection_records,
)
from cpmlang.objects.catalog import CATEGORIES

from .conftest import SHIPPED, SKILLS


def keys(graph: CompositionGraph) -> list[tuple[str, str, str, float, bool]]:
    return [(c.relation, c.function_part, c.anchor_part, c.weight, c.optional) for c in graph.constraints]


def test_pour(registry, in_repo):
    graph = load_skill("skills/pour.cpm", registry)
    assert graph.skill == "pour"
    assert graph.description == "Pour the contents of F into A."
    assert (graph.function_role, graph.anchor_role, graph.source) == ("F", "A", "skills/pour.cpm")
    assert keys(graph) == [
        ("align", "rim", "rim", 1.0, False),
        ("tilt", "body", "body", 1.0, False),
        ("facing_up", "handle", "body", 1.0, True),
    ]
    assert graph.relations == ("align", "tilt", "facing_up")
    assert str(graph.constraints[0].span) == "skills/pour.cpm:4:5"


def test_safe_place(registry, in_repo):
    graph = load_skill("skills/safe_place.cpm", registry)
    assert keys(graph) == [
        ("contain", "head", "body", 1.0, False),
        ("touch", "tip", "bottom", 1.0, False),
        ("place", "body", "body", 1.0, False),
    ]


def test_derived_skills(registry, in_repo):
    no_handle = load_skill("skills/pour_no_handle.cpm", registry)
    assert no_handle.extends == "pour"
    assert keys(no_handle) == [("align", "rim", "rim", 1.0, False), ("tilt", "body", "body", 1.0, False)]
    careful = load_skill("skills/careful_pour.cpm", registry)
    assert keys(careful) == [
        ("align", "rim", "rim", 2.0, False),
        ("tilt", "body", "body", 1.0, False),
        ("facing_up", "handle", "body", 0.5, True),  # override kept it optional
    ]
    # inherited constraints keep their parent's position; overridden ones point at the override
    assert str(careful.constraints[1].span) == "skills/pour.cpm:5:5"
    assert str(careful.constraints[0].span) == "skills/careful_pour.cpm:4:5"


def test_every_shipped_skill_checks(registry):
    assert check_files(SHIPPED, registry) == []


def test_every_shipped_part_is_a_catalogue_part(registry):
    from cpmlang.lang.graph import WHOLE

    all_parts = {p for c in CATEGORIES.values() for p in c.parts}
    for path in SHIPPED:
        for constraint in load_skill(path, registry).constraints:
            # an analytic relation may take a whole object (WHOLE) instead of a part
            allowed = all_parts | {WHOLE} if constraint.is_analytic else all_parts
            assert {constraint.function_part, constraint.anchor_part} <= allowed


def test_roles_may_have_any_names(registry):
    graph = load_skill_source("skill s(mover, holder) { align(rim(mover), rim(holder)) }", registry=registry)
    assert (graph.function_role, graph.anchor_role) == ("mover", "holder")
    assert graph.constraints[0].expression("mover", "holder") == "align(rim(mover), rim(holder))"


def test_description_is_inherited(registry, tmp_path):
    (tmp_path / "child.cpm").write_text("skill child(F, A) extends pour { drop tilt(body(F), body(A)) }")
    graph = load_skill(tmp_path / "child.cpm", registry)
    assert graph.description == "Pour the contents of F into A."


def test_drop_then_add_again_appends(registry, tmp_path):
    (tmp_path / "c.cpm").write_text("skill c(F, A) extends pour { drop align(rim(F), rim(A))  align(rim(F), rim(A)) weight 4 }")
    graph = load_skill(tmp_path / "c.cpm", registry)
    assert keys(graph)[-1] == ("align", "rim", "rim", 4.0, False)


def test_override_changes_only_what_it_states(registry, tmp_path):
    (tmp_path / "c.cpm").write_text(
        "skill c(F, A) extends careful_pour {\n"
        "  override required facing_up(handle(F), body(A))\n"
        "  override optional align(rim(F), rim(A))\n"
        "}"
    )
    graph = load_skill(tmp_path / "c.cpm", registry)
    assert keys(graph) == [
        ("align", "rim", "rim", 2.0, True),
        ("tilt", "body", "body", 1.0, False),
        ("facing_up", "handle", "body", 0.5, False),
    ]


def test_parent_in_same_directory_wins(registry, tmp_path):
    (tmp_path / "pour.cpm").write_text("skill pour(F, A) { contain(head(F), body(A)) }")
    (tmp_path / "child.cpm").write_text("skill child(F, A) extends pour { touch(tip(F), bottom(A)) }")
    graph = load_skill(tmp_path / "child.cpm", registry)
    assert [c.relation for c in graph.constraints] == ["contain", "touch"]


def test_shipped_skills_dir_can_be_moved(registry, tmp_path, monkeypatch):
    elsewhere = tmp_path / "mine"
    elsewhere.mkdir()
    (elsewhere / "base.cpm").write_text("skill base(F, A) { contain(head(F), body(A)) }")
    monkeypatch.setenv("CPMLANG_SKILLS", str(elsewhere))
    graph = load_skill_source("skill c(F, A) extends base { place(body(F), body(A)) }", tmp_path / "c.cpm", registry)
    assert graph.relations == ("contain", "place")


def test_parent_must_declare_its_file_name(registry, tmp_path):
    (tmp_path / "base.cpm").write_text("skill other(F, A) { contain(head(F), body(A)) }")
    with pytest.raises(SkillCheckError, match="declares skill 'other', not 'base'"):
        load_skill_source("skill c(F, A) extends base { place(body(F), body(A)) }", tmp_path / "c.cpm", registry)


def test_self_extension_is_a_cycle(registry, tmp_path):
    (tmp_path / "me.cpm").write_text("skill me(F, A) extends me { place(body(F), body(A)) }")
    with pytest.raises(SkillCheckError, match="cycle: me extends me"):
        load_skill(tmp_path / "me.cpm", registry)


def test_all_name_errors_at_once(registry):
    text = """skill s(F, A) {
        algn(rim(F), rim(A))
        tilt(bdy(F), body(B))
        touch(tip(F), bottom(A)) weight -1
    }"""
    with pytest.raises(SkillErrors) as caught:
        load_skill_source(text, "s.cpm", registry)
    errors = caught.value.errors
    assert [type(e) for e in errors] == [SkillNameError, SkillNameError, SkillNameError, SkillCheckError]
    assert [(e.span.line, e.span.column) for e in errors] == [(2, 9), (3, 14), (3, 27), (4, 34)]
    assert "did you mean 'align'?" in errors[0].message
    assert "did you mean 'body'?" in errors[1].message
    assert "declares F (the function object) and A (the anchor object)" in errors[2].message


def test_unknown_name_lists_known_names_when_nothing_is_close(registry):
    with pytest.raises(SkillNameError) as caught:
        load_skill_source("skill s(F, A) { zzzzz(rim(F), rim(A)) }", registry=registry)
    assert "known relations: above, align, clear, contain, facing_up, level, place, tilt, touch, upright" in caught.value.message


@pytest.mark.parametrize(
    "body, fragment",
    [
        ("align(rim(A), rim(F))", "arguments of align are swapped"),
        ("align(rim(F), rim(F))", "argument 2 of align must be a part of A"),
        ("align(rim(F))", "align takes 2 arguments"),
        ("align(rim(F), rim(A), body(A))", "align takes 2 arguments"),
        ("align(rim(F), rim(A))\n align(rim(F), rim(A)) weight 2", "duplicate constraint align(rim(F), rim(A))"),
        ("drop align(rim(F), rim(A))", "extends no skill"),
        ("override align(rim(F), rim(A)) weight 2", "extends no skill"),
        ("align(rim(F), rim(A)) weight 1e999", "finite number >= 0"),
    ],
)
def test_check_errors(registry, body, fragment):
    with pytest.raises(SkillError) as caught:
        load_skill_source(f"skill s(F, A) {{\n {body}\n}}", registry=registry)
    assert fragment in caught.value.render()


def test_weight_zero_is_allowed_and_kept(registry):
    graph = load_skill_source("skill s(F, A) {\n align(rim(F), rim(A)) weight 0\n tilt(body(F), body(A))\n}", registry=registry)
    assert [c.weight for c in graph.constraints] == [0.0, 1.0]


def test_roles_must_be_two_or_more_and_distinct(registry):
    with pytest.raises(SkillCheckError, match="at least two roles, got 1"):
        load_skill_source("skill s(F) { align(rim(F), rim(A)) }", registry=registry)
    with pytest.raises(SkillCheckError, match="different names"):
        load_skill_source("skill s(F, F) { align(rim(F), rim(F)) }", registry=registry)


# -- select_constraints ------------------------------------------------------------------------


def test_select_drops_optional_and_says_why(registry, in_repo):
    graph = load_skill("skills/pour.cpm", registry)
    bowl = CATEGORIES["bowl"].parts
    used, dropped = select_constraints(graph, bowl, CATEGORIES["bowl"].parts)
    assert [c.relation for c in used] == ["align", "tilt"]
    assert [(c.relation, reason) for c, reason in dropped] == [("facing_up", "function object has no part 'handle'")]
    used, dropped = graph.select(CATEGORIES["mug"].parts, bowl)
    assert len(used) == 3 and dropped == []


def test_selection_records_match_the_trajectory_format(registry, in_repo):
    graph = load_skill("skills/pour.cpm", registry)
    used, dropped = select_constraints(graph, ["rim", "body"], ["rim", "body"])
    records = selection_records(graph, used, dropped)
    assert records[0] == {"relation": "align", "function_part": "rim", "anchor_part": "rim", "weight": 1.0, "used": True}
    assert records[2] == {
        "relation": "facing_up",
        "function_part": "handle",
        "anchor_part": "body",
        "weight": 1.0,
        "used": False,
        "reason": "function object has no part 'handle'",
    }


def test_select_required_missing_part_is_an_error(registry, in_repo):
    graph = load_skill("skills/safe_place.cpm", registry)
    with pytest.raises(MissingPartError) as caught:
        select_constraints(graph, ["head", "body"], CATEGORIES["cup"].parts)
    text = caught.value.render()
    assert "touch(tip(F), bottom(A))" in text
    assert "function object has no part 'tip'" in text
    assert text.startswith("skills/safe_place.cpm:5:5:")


def test_select_reports_anchor_parts_too(registry, in_repo):
    graph = load_skill("skills/pour.cpm", registry)
    with pytest.raises(MissingPartError, match="anchor object has no part 'body'"):
        select_constraints(graph, ["rim", "body", "handle"], ["rim"])


def test_select_with_nothing_left_is_an_error(registry):
    graph = load_skill_source("skill s(F, A) { optional facing_up(handle(F), body(A)) }", registry=registry)
    with pytest.raises(MissingPartError, match="no constraint of skill 's' applies"):
        select_constraints(graph, ["body"], ["body"])


def test_select_accepts_numpy_strings(registry, in_repo):
    np = pytest.importorskip("numpy")
    graph = load_skill("skills/pour.cpm", registry)
    used, dropped = select_constraints(graph, np.array(["rim", "body"]), np.array(["rim", "body"]))
    assert len(used) == 2 and len(dropped) == 1


# -- output forms -------------------------------------------------------------------------------


def test_to_dict_is_json(registry, in_repo):
    graph = load_skill("skills/careful_pour.cpm", registry)
    data = json.loads(json.dumps(graph.to_dict()))
    assert data["extends"] == "pour"
    assert data["constraints"][0] == {
        "relation": "align",
        "function_part": "rim",
        "anchor_part": "rim",
        "weight": 2.0,
        "optional": False,
        "source": "skills/careful_pour.cpm:4:5",
    }


def test_render_is_readable(registry, in_repo):
    text = load_skill("skills/pour.cpm", registry).render()
    assert text.splitlines()[0].startswith("skill pour(F, A)")
    assert "facing_up(handle(F), body(A))  weight 1  optional  skills/pour.cpm:6:5" in text


def test_constraint_equality_ignores_span(registry):
    a = load_skill_source("skill s(F, A) { align(rim(F), rim(A)) }", "a.cpm", registry)
    b = load_skill_source("skill s(F, A) {\n\n  align(rim(F), rim(A))\n}", "b.cpm", registry)
    assert a.constraints == b.constraints
    assert isinstance(a.constraints[0], Constraint)


def test_skills_directory_holds_the_shipped_skills():
    assert {p.stem for p in SHIPPED} >= {"pour", "safe_place", "pour_no_handle", "careful_pour"}
    assert all(p.parent == SKILLS for p in SHIPPED)
