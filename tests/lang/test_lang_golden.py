"""Golden files: the compiled graphs of the shipped skills and one message per kind of error.

The expected outputs live in ``tests/lang/golden/``. After an intended change of output,
regenerate them and review the diff:

    CPMLANG_REGEN_GOLDEN=1 pytest tests/lang/test_lang_golden.py

A missing golden file is a failure (not silently created), so a new case must be regenerated
on purpose.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from cpmlang.errors import CpmError
from cpmlang.lang import load_skill, select_constraints

from .conftest import GOLDEN, REPO, SHIPPED

REGEN = os.environ.get("CPMLANG_REGEN_GOLDEN") == "1"


def compare(path: Path, actual: str) -> None:
    if REGEN:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(actual, encoding="utf-8")
        return
    assert path.exists(), f"no golden file {path}; run CPMLANG_REGEN_GOLDEN=1 pytest {__file__}"
    expected = path.read_text(encoding="utf-8")
    assert actual == expected, f"{path.name} differs; if intended: CPMLANG_REGEN_GOLDEN=1 pytest {__file__}"


@pytest.mark.parametrize("skill", SHIPPED, ids=lambda p: p.stem)
def test_shipped_graphs(skill, registry, in_repo):
    graph = load_skill(f"skills/{skill.name}", registry)
    compare(GOLDEN / "graphs" / f"{skill.stem}.json", json.dumps(graph.to_dict(), indent=2) + "\n")
    compare(GOLDEN / "graphs" / f"{skill.stem}.txt", graph.render() + "\n")


def skill(body: str, head: str = "skill s(F, A)") -> str:
    return f"{head} {{\n" + "".join(f"    {line}\n" for line in body.strip("\n").split("\n")) + "}\n"


OK = "align(rim(F), rim(A))"

# name -> (files to create, the file to load). Each is one kind of bad input.
CASES: dict[str, tuple[dict[str, str | bytes], str]] = {
    # syntax
    "syntax_unclosed_paren": ({"s.cpm": skill("align(rim(F), rim(A)\ntilt(body(F), body(A))")}, "s.cpm"),
    "syntax_missing_comma": ({"s.cpm": skill("align(rim(F) rim(A))")}, "s.cpm"),
    "syntax_missing_argument": ({"s.cpm": skill("align(rim(F), )")}, "s.cpm"),
    "syntax_part_without_role": ({"s.cpm": skill("align(F A)")}, "s.cpm"),
    "part_as_role": ({"s.cpm": skill("align(rim, rim(A))")}, "s.cpm"),
    "syntax_stray_token": ({"s.cpm": skill(OK + ")")}, "s.cpm"),
    "syntax_bad_character": ({"s.cpm": skill(OK + " * 2")}, "s.cpm"),
    "syntax_weight_without_number": ({"s.cpm": skill(OK + " weight")}, "s.cpm"),
    "syntax_keyword_typo": ({"s.cpm": skill("optinal " + OK)}, "s.cpm"),
    "syntax_unterminated_string": ({"s.cpm": skill('"Pour F into A.\n' + OK)}, "s.cpm"),
    "syntax_bad_escape": ({"s.cpm": skill('"Pour \\q"\n' + OK)}, "s.cpm"),
    "syntax_description_late": ({"s.cpm": skill(OK + '\n"Pour F into A."')}, "s.cpm"),
    "syntax_missing_roles": ({"s.cpm": "skill s {\n    " + OK + "\n}\n"}, "s.cpm"),
    "syntax_missing_brace": ({"s.cpm": "skill s(F, A) {\n    " + OK + "\n"}, "s.cpm"),
    "syntax_two_skills": ({"s.cpm": skill(OK) + skill(OK, "skill t(F, A)")}, "s.cpm"),
    "syntax_empty_file": ({"s.cpm": "# nothing here\n"}, "s.cpm"),
    # names
    "unknown_relation": ({"s.cpm": skill("algn(rim(F), rim(A))")}, "s.cpm"),
    "unknown_relation_far": ({"s.cpm": skill("pour_into(rim(F), rim(A))")}, "s.cpm"),
    "unknown_part": ({"s.cpm": skill("align(spout(F), rim(A))")}, "s.cpm"),
    "unknown_part_close": ({"s.cpm": skill("align(rims(F), rim(A))")}, "s.cpm"),
    "undeclared_role": ({"s.cpm": skill("align(rim(F), rim(B))")}, "s.cpm"),
    "all_name_errors": ({"s.cpm": skill("algn(rim(F), rim(A))\ntilt(bdy(F), body(B))\ntuch(tip(F), botom(A))")}, "s.cpm"),
    # checks
    "swapped_arguments": ({"s.cpm": skill("align(rim(A), rim(F))")}, "s.cpm"),
    "wrong_role_slot": ({"s.cpm": skill("align(rim(F), rim(F))")}, "s.cpm"),
    "wrong_arity": ({"s.cpm": skill("touch(tip(F))")}, "s.cpm"),
    "bad_weight": ({"s.cpm": skill(OK + " weight -2")}, "s.cpm"),
    "duplicate_constraint": ({"s.cpm": skill(OK + "\n" + OK + " weight 2")}, "s.cpm"),
    "roles_count": ({"s.cpm": skill(OK, "skill s(F)")}, "s.cpm"),
    "learned_with_extra_role": ({"s.cpm": skill("align(rim(F), rim(B))", "skill s(F, A, B)")}, "s.cpm"),
    "analytic_unknown_option": ({"s.cpm": skill(OK + "\nclear(body(F), body(B)) by 0.02", "skill s(F, A, B)")}, "s.cpm"),
    "option_on_learned": ({"s.cpm": skill(OK + " margin 0.02")}, "s.cpm"),
    "analytic_bad_phase": ({"s.cpm": skill(OK + "\nupright(body(F)) at midway")}, "s.cpm"),
    "weight_twice": ({"s.cpm": skill(OK + " weight 2 weight 3")}, "s.cpm"),
    "middle_in_two_poses": ({"s.cpm": skill(OK + "\nupright(body(F)) at middle")}, "s.cpm"),
    "keyposes_not_whole": ({"s.cpm": skill("keyposes 2.5\n" + OK)}, "s.cpm"),
    "keyposes_too_few": ({"s.cpm": skill("keyposes 1\n" + OK)}, "s.cpm"),
    "keyposes_late": ({"s.cpm": skill(OK + "\nkeyposes 3")}, "s.cpm"),
    "empty_skill": ({"s.cpm": skill('"Does nothing."')}, "s.cpm"),
    # extends
    "unknown_parent": ({"s.cpm": skill("drop " + OK, "skill s(F, A) extends pourr")}, "s.cpm"),
    "parent_cycle": (
        {"a.cpm": skill(OK, "skill a(F, A) extends b"), "b.cpm": skill("tilt(body(F), body(A))", "skill b(F, A) extends a")},
        "a.cpm",
    ),
    "parent_with_errors": (
        {
            "base.cpm": skill("algn(rim(F), rim(A))", "skill base(F, A)"),
            "s.cpm": skill("tilt(body(F), body(A))", "skill s(F, A) extends base"),
        },
        "s.cpm",
    ),
    "parent_name_mismatch": (
        {"base.cpm": skill(OK, "skill other(F, A)"), "s.cpm": skill("tilt(body(F), body(A))", "skill s(F, A) extends base")},
        "s.cpm",
    ),
    "inherited_duplicate": ({"s.cpm": skill(OK, "skill s(F, A) extends pour")}, "s.cpm"),
    "drop_without_extends": ({"s.cpm": skill(OK + "\ndrop tilt(body(F), body(A))")}, "s.cpm"),
    "drop_missing": ({"s.cpm": skill("drop facing_up(rim(F), body(A))", "skill s(F, A) extends pour")}, "s.cpm"),
    "override_missing": ({"s.cpm": skill("override touch(tip(F), bottom(A)) weight 2", "skill s(F, A) extends pour")}, "s.cpm"),
    "override_nothing": ({"s.cpm": skill("override " + OK, "skill s(F, A) extends pour")}, "s.cpm"),
    "all_dropped": (
        {
            "s.cpm": skill(
                "drop contain(head(F), body(A))\ndrop touch(tip(F), bottom(A))\ndrop place(body(F), body(A))",
                "skill s(F, A) extends safe_place",
            )
        },
        "s.cpm",
    ),
    # files
    "not_found": ({"pour.cpm": skill(OK, "skill pour(F, A)")}, "poor.cpm"),
    "not_utf8": ({"s.cpm": b'skill s(F, A) {\n    "caf\xe9"\n    align(rim(F), rim(A))\n}\n'}, "s.cpm"),
    "directory": ({"d.cpm/x": ""}, "d.cpm"),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_error_messages(name, registry, tmp_path, monkeypatch):
    files, target = CASES[name]
    for relative, content in files.items():
        path = tmp_path / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content, encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(CpmError) as caught:
        load_skill(target, registry)
    rendered = caught.value.render().replace(str(REPO), "<repo>")
    assert "Traceback" not in rendered
    compare(GOLDEN / "errors" / f"{name}.txt", rendered + "\n")


def test_missing_required_part_message(registry, in_repo):
    graph = load_skill("skills/safe_place.cpm", registry)
    with pytest.raises(CpmError) as caught:
        select_constraints(graph, ["head", "body"], ["rim", "body"])
    compare(GOLDEN / "errors" / "missing_required_part.txt", caught.value.render() + "\n")


def test_every_golden_file_has_a_case():
    """Stale golden files (of removed cases) would go unnoticed otherwise."""
    if REGEN:
        pytest.skip("regenerating")
    expected = {f"{n}.txt" for n in CASES} | {"missing_required_part.txt"}
    assert {p.name for p in (GOLDEN / "errors").glob("*.txt")} == expected
    graphs = {f"{p.stem}{ext}" for p in SHIPPED for ext in (".json", ".txt")}
    assert {p.name for p in (GOLDEN / "graphs").iterdir()} == graphs
