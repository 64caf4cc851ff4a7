"""The ``.cpm`` skill language: text -> syntax tree -> checked names -> composition graph.

A skill is a short file of part-to-part constraints (paper, section 3.1)::

    skill pour(F, A) {
        "Pour the contents of F into A."
        align(rim(F), rim(A))
        tilt(body(F), body(A))
        optional facing_up(handle(F), body(A))   # bowls, pans and wine glasses have no handle
    }

The pipeline, one module per stage: :mod:`~cpmlang.lang.parser` (Lark grammar ``cpm.lark``, built
in :mod:`~cpmlang.lang.grammar`, to the frozen syntax tree of :mod:`~cpmlang.lang.syntax`; comments
attached by :mod:`~cpmlang.lang.trivia`; syntax errors named by :mod:`~cpmlang.lang.syntax_errors`
from the example mistakes of :mod:`~cpmlang.lang.mistakes`), :mod:`~cpmlang.lang.check` (names against
the primitive registry and the part catalogue), :mod:`~cpmlang.lang.compiler` (``extends``,
``drop``, ``override``; the :class:`CompositionGraph` of :mod:`~cpmlang.lang.graph`),
:mod:`~cpmlang.lang.formatter` (tree back to canonical text). Files and ``extends`` lookup live in
:mod:`~cpmlang.lang.loader`. Nothing here imports torch.

The public API::

    load_skill(path, registry=None) -> CompositionGraph
    load_skill_source(text, path="<string>", registry=None) -> CompositionGraph
    parse(text, path="<string>") -> SkillFile
    format_skill(ast) -> str
    check_file(path, registry=None) -> (CompositionGraph | None, list[SkillError])
    check_files(paths, registry=None) -> list[SkillError]
    select_constraints(graph, function_parts, anchor_parts) -> (used, dropped)
    selection_records(graph, used, dropped) -> list[dict]   (the trajectory file's "constraints")
"""

from cpmlang.lang.errors import (
    MissingPartError,
    SkillCheckError,
    SkillError,
    SkillErrors,
    SkillFileError,
    SkillNameError,
    SkillSyntaxError,
    SourceError,
)
from cpmlang.lang.formatter import format_skill
from cpmlang.lang.graph import CompositionGraph, Constraint, select_constraints, selection_records
from cpmlang.lang.loader import (
    check_file,
    check_files,
    load_skill,
    load_skill_source,
    read_source,
    shipped_skills_dir,
)
from cpmlang.lang.parser import KEYWORDS, parse
from cpmlang.lang.syntax import SkillFile, Span

__all__ = [
    "KEYWORDS",
    "CompositionGraph",
    "Constraint",
    "MissingPartError",
    "SkillCheckError",
    "SkillError",
    "SkillErrors",
    "SkillFile",
    "SkillFileError",
    "SkillNameError",
    "SkillSyntaxError",
    "SourceError",
    "Span",
    "check_file",
    "check_files",
    "format_skill",
    "load_skill",
    "load_skill_source",
    "parse",
    "read_source",
    "select_constraints",
    "selection_records",
    "shipped_skills_dir",
]
