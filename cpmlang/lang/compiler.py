"""Compile a checked syntax tree into a :class:`~cpmlang.lang.graph.CompositionGraph`.

Stage 3 of the pipeline. A derived skill starts from its parent's constraints; its statements
then apply in source order: a plain constraint is added, ``drop`` removes an inherited one,
``override`` changes what it states of an inherited one (its weight, its optionality). Problems are collected, not
raised, like the name checks before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cpmlang.lang.check import NameCheck, Resolved
from cpmlang.lang.errors import SkillCheckError, SkillError, close_matches
from cpmlang.lang.graph import DEFAULT_KEYPOSES, MIDDLE, CompositionGraph, Constraint
from cpmlang.lang.syntax import Drop, Override, Require, SkillFile, Span

DEFAULT_WEIGHT = 1.0


@dataclass(frozen=True)
class Compiled:
    """What :func:`compile_skill` produced: the graph when there were no errors."""

    graph: CompositionGraph | None
    errors: tuple[SkillError, ...]


def compile_skill(file: SkillFile, names: NameCheck, parent: CompositionGraph | None) -> Compiled:
    """Build the composition graph of ``file``.

    Args:
        file: the parsed skill.
        names: its name check (statements with name errors are skipped here, so that one
            mistake is reported once).
        parent: the compiled parent skill when the file ``extends`` one and it compiled.
    """
    skill = file.skill
    source = file.source
    errors: list[SkillError] = []
    if not names.roles_ok:
        return Compiled(None, ())
    function_role, anchor_role = skill.roles[0].name, skill.roles[1].name
    extends = skill.extends.name if skill.extends else None

    def expr(resolved: Resolved) -> str:
        probe = Constraint(
            resolved.relation, resolved.function_part, resolved.anchor_part, DEFAULT_WEIGHT, False,
            Span("", 0, 0, 0, 0), resolved.signature, object_role=resolved.object_role,
        )  # fmt: skip
        return probe.expression(function_role, anchor_role)

    def fail(message: str, span: Span, *, hint: str | None = None, notes: tuple[str, ...] = ()) -> None:
        errors.append(SkillCheckError(message, span, hint=hint, notes=notes, source=source))

    constraints: dict[tuple[str, ...], Constraint] = {}
    inherited: dict[tuple[str, ...], Constraint] = {}
    if parent is not None:
        for constraint in parent.constraints:
            constraints[constraint.key] = constraint
            inherited[constraint.key] = constraint
    written: dict[tuple[str, ...], Span] = {}  # added or overridden here, first place
    dropped: dict[tuple[str, ...], Span] = {}
    missing_parent = skill.extends is not None and parent is None  # its errors are reported

    for index, statement in enumerate(skill.statements):
        resolved = names.resolved.get(index)
        if resolved is None:
            continue
        key = resolved.key
        text = expr(resolved)
        span = statement.span
        if isinstance(statement, Require):
            if key in written:
                fail(
                    f"duplicate constraint {text}",
                    span,
                    notes=(f"first written at {written[key]}",),
                    hint="delete one of them",
                )
            elif key in constraints and key in inherited:
                fail(
                    f"{text} is already inherited from skill '{extends}'",
                    span,
                    notes=(f"written at {inherited[key].span}",),
                    hint=f"write 'override {text} weight W' to change its weight, or drop it",
                )
            else:
                written[key] = span
                constraints[key] = _constraint(resolved, statement, span)
            continue

        verb = "drop" if isinstance(statement, Drop) else "override"
        if skill.extends is None:
            fail(
                f"'{verb}' changes an inherited constraint, but skill '{skill.name.name}' extends no skill",
                span,
                hint=f"add 'extends PARENT' after the roles: skill {skill.name.name}({function_role}, {anchor_role}) extends PARENT",
            )
            continue
        if missing_parent:
            continue
        if key in dropped:
            fail(f"{text} is already dropped", span, notes=(f"dropped at {dropped[key]}",))
            continue
        if isinstance(statement, Override) and key in written:
            fail(f"duplicate constraint {text}", span, notes=(f"first written at {written[key]}",))
            continue
        if key not in inherited or key not in constraints:
            known = [c.expression(function_role, anchor_role) for c in inherited.values()]
            close = close_matches(text, known)
            hint = f"did you mean {close[0]}?" if close else None
            notes = (f"skill '{extends}' has: " + ", ".join(known),) if known else ()
            advice = "" if isinstance(statement, Drop) else "; to add it, remove 'override'"
            fail(f"skill '{extends}' has no constraint {text} to {verb}{advice}", span, hint=hint, notes=notes)
            continue
        if isinstance(statement, Drop):
            dropped[key] = span
            del constraints[key]
        elif statement.optional is None and statement.weight is None and statement.phase is None and not statement.options:
            fail(
                f"this override of {text} changes nothing",
                span,
                hint="state a new weight ('weight W'), 'optional' or 'required'",
            )
        else:
            written[key] = span
            constraints[key] = _constraint(resolved, statement, span, inherited=constraints[key])

    if errors or len(names.resolved) != len(skill.statements) or missing_parent:
        # Reporting "no constraints" after constraints failed to resolve would only add noise.
        return Compiled(None, tuple(errors))
    if not constraints:
        if skill.extends is not None:
            message = f"skill '{skill.name.name}' drops every constraint of '{extends}': a skill needs at least one"
        else:
            message = f"skill '{skill.name.name}' has no constraints: a skill needs at least one"
        fail(message, skill.name.span, hint="add a constraint such as align(rim(F), rim(A))")
        return Compiled(None, tuple(errors))

    keyposes = parent.keyposes if parent else DEFAULT_KEYPOSES
    if skill.keyposes is not None and math.isfinite(skill.keyposes.value):  # the checker reports a bad number
        keyposes = int(skill.keyposes.value)
    for constraint in constraints.values():
        if constraint.phase == MIDDLE and keyposes < 3:
            fail(
                f"{constraint.expression(function_role, anchor_role)} applies at the middle key poses, "
                f"but skill '{skill.name.name}' samples {keyposes} (start and end)",
                constraint.span,
                hint="write 'keyposes 3' after the description, or another phase (start, end, path)",
            )
    if errors:
        return Compiled(None, tuple(errors))
    description = skill.description.text if skill.description else (parent.description if parent else None)
    graph = CompositionGraph(
        skill=skill.name.name,
        description=description,
        source=file.path,
        function_role=function_role,
        anchor_role=anchor_role,
        constraints=tuple(constraints.values()),
        extends=extends,
        extra_roles=tuple(role.name for role in skill.roles[2:]),
        keyposes=keyposes,
    )
    return Compiled(graph, ())


def _constraint(resolved: Resolved, statement: Require | Override, span: Span, inherited: Constraint | None = None) -> Constraint:
    """The constraint a statement writes; for an override, unstated settings are inherited."""
    if statement.weight is not None:
        weight = statement.weight.value
    else:
        weight = inherited.weight if inherited is not None else DEFAULT_WEIGHT
    if statement.optional is not None:
        optional = statement.optional
    else:
        optional = inherited.optional if inherited is not None else False
    phase, options = resolved.phase, resolved.options
    if inherited is not None and statement.phase is None:
        phase = inherited.phase
    if inherited is not None and not statement.options:
        options = inherited.options
    return Constraint(
        relation=resolved.relation,
        function_part=resolved.function_part,
        anchor_part=resolved.anchor_part,
        weight=weight,
        optional=optional,
        span=span,
        signature=resolved.signature,
        kind=resolved.kind,
        object_role=resolved.object_role,
        phase=phase,
        options=options,
    )
