"""Name resolution: check a syntax tree's names against the registry and the part catalogue.

Stage 2 of the pipeline. Every problem is collected, none raised, so that a file's name errors
are all reported at once. Part names come from :data:`cpmlang.objects.catalog.PART_NAMES` (the
one source of truth); relation names and signatures from the primitive registry.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from cpmlang.lang.errors import SkillCheckError, SkillError, SkillNameError, close_matches, did_you_mean
from cpmlang.lang.parser import KEYWORDS
from cpmlang.lang.syntax import ConstraintExpr, Override, Require, SkillFile, Span
from cpmlang.registry import ANCHOR, FUNCTION, Registry

_ROLE_WORDS = {FUNCTION: "the function object", ANCHOR: "the anchor object"}


@dataclass(frozen=True)
class Resolved:
    """A constraint expression whose names all resolved.

    Attributes:
        relation: the primitive's name.
        function_part: the part of the function object named by the function argument.
        anchor_part: the part of the anchor object.
        signature: the primitive's argument roles.
    """

    relation: str
    function_part: str
    anchor_part: str
    signature: tuple[str, ...]

    @property
    def key(self) -> tuple[str, str, str]:
        """``(relation, function_part, anchor_part)``, as :attr:`Constraint.key`."""
        return (self.relation, self.function_part, self.anchor_part)


@dataclass(frozen=True)
class NameCheck:
    """What :func:`check_names` found.

    Attributes:
        errors: every problem, in source order.
        resolved: for each statement (by index) whose constraint resolved, its meaning;
            statements with errors are absent.
        roles_ok: whether exactly two distinct roles were declared (composition needs them).
    """

    errors: tuple[SkillError, ...]
    resolved: dict[int, Resolved]
    roles_ok: bool


def check_names(file: SkillFile, registry: Registry, part_names: Sequence[str] | None = None) -> NameCheck:
    """Resolve every name in ``file``: roles, relations, parts, argument roles, weights.

    Args:
        file: the parsed skill.
        registry: the primitives (their specs; no weights are read).
        part_names: the known part names; default :data:`cpmlang.objects.catalog.PART_NAMES`.
    """
    if part_names is None:
        from cpmlang.objects.catalog import PART_NAMES

        part_names = PART_NAMES
    skill = file.skill
    source = file.source
    errors: list[SkillError] = []

    def error(kind: type[SkillError], message: str, span: Span, **extra: object) -> None:
        errors.append(kind(message, span, source=source, **extra))  # type: ignore[call-arg]

    if skill.name.name in KEYWORDS:
        error(SkillNameError, f"'{skill.name.name}' is a keyword and cannot name a skill", skill.name.span)

    roles = skill.roles
    roles_ok = len(roles) == 2 and roles[0].name != roles[1].name
    if len(roles) != 2:
        span = _cover([r.span for r in roles]) if roles else skill.name.span
        error(
            SkillCheckError,
            f"a skill declares two roles, got {len(roles)}: write skill {skill.name.name}(F, A)",
            span,
            hint="the first role is the function object (it moves), the second the anchor object (it stays)",
        )
    elif roles[0].name == roles[1].name:
        error(SkillCheckError, f"the two roles must have different names, both are '{roles[0].name}'", roles[1].span)
    for role in roles:
        if role.name in KEYWORDS:
            error(SkillNameError, f"'{role.name}' is a keyword and cannot name a role", role.span)
    role_kind = {roles[0].name: FUNCTION, roles[1].name: ANCHOR} if roles_ok else {}
    role_names = {FUNCTION: roles[0].name, ANCHOR: roles[1].name} if roles_ok else {}

    resolved: dict[int, Resolved] = {}
    for index, statement in enumerate(skill.statements):
        before = len(errors)
        result = _check_constraint(statement.constraint, registry, part_names, role_kind, role_names, error)
        if isinstance(statement, (Require, Override)) and statement.weight is not None:
            value = statement.weight.value
            if not math.isfinite(value) or value < 0:
                error(
                    SkillCheckError,
                    f"a weight must be a finite number >= 0, got {value:g}",
                    statement.weight.span,
                    hint="weight 0 keeps the constraint but gives it no effect; to leave it out, drop it or delete the line",
                )
        if result is not None and len(errors) == before:
            resolved[index] = result
    errors.sort(key=lambda e: getattr(e, "sort_key", ("", 0, 0)))
    return NameCheck(tuple(errors), resolved, roles_ok)


def _check_constraint(
    constraint: ConstraintExpr,
    registry: Registry,
    part_names: Sequence[str],
    role_kind: dict[str, str],
    role_names: dict[str, str],
    error: Callable[..., None],
) -> Resolved | None:
    """Check one ``relation(part(role), ...)``; return its meaning when every name resolves."""
    relation = constraint.relation
    spec = registry.get(relation.name) if relation.name in registry else None
    ok = True
    if spec is None:
        ok = False
        error(
            SkillNameError,
            f"unknown relation '{relation.name}'" + did_you_mean(relation.name, registry.names(), what="relations"),
            relation.span,
        )
    for arg in constraint.args:
        if arg.part.name not in part_names:
            ok = False
            error(
                SkillNameError,
                f"unknown part '{arg.part.name}'" + did_you_mean(arg.part.name, part_names, what="parts"),
                arg.part.span,
            )
        if role_kind and arg.role.name not in role_kind:
            ok = False
            declared = " and ".join(f"{role_names[k]} ({_ROLE_WORDS[k]})" for k in (FUNCTION, ANCHOR))
            close = close_matches(arg.role.name, role_kind)
            error(
                SkillNameError,
                f"unknown role '{arg.role.name}': this skill declares {declared}"
                + (f"; did you mean '{close[0]}'?" if close else ""),
                arg.role.span,
            )
    if spec is None or not role_kind:
        return None

    signature = spec.signature
    if len(constraint.args) != len(signature):
        expected = ", ".join(f"a part of {role_names[r]}" for r in signature)
        got = len(constraint.args)
        error(
            SkillCheckError,
            f"{spec.name} takes {len(signature)} arguments ({expected}), got {got}",
            constraint.span,
            hint=f"write {spec.name}(" + ", ".join(f"PART({role_names[r]})" for r in signature) + ")",
        )
        return None
    if not ok:
        return None

    kinds = [role_kind[arg.role.name] for arg in constraint.args]
    if kinds == list(reversed(signature)) and signature[0] != signature[1]:
        first, second = constraint.args
        error(
            SkillCheckError,
            f"the arguments of {spec.name} are swapped: its first argument is a part of "
            f"{role_names[signature[0]]} ({_ROLE_WORDS[signature[0]]}), its second a part of "
            f"{role_names[signature[1]]} ({_ROLE_WORDS[signature[1]]})",
            _cover([first.span, second.span]),
            hint=f"write {spec.name}({second.part.name}({second.role.name}), {first.part.name}({first.role.name}))",
        )
        return None
    for position, (arg, expected, actual) in enumerate(zip(constraint.args, signature, kinds)):
        if expected != actual:
            ok = False
            error(
                SkillCheckError,
                f"argument {position + 1} of {spec.name} must be a part of {role_names[expected]} "
                f"({_ROLE_WORDS[expected]}), not of {role_names[actual]}",
                arg.role.span,
                hint=f"{spec.name}'s signature is {spec.describe_signature(role_names[FUNCTION], role_names[ANCHOR])}",
            )
    if not ok:
        return None
    parts = {kind: arg.part.name for kind, arg in zip(kinds, constraint.args)}
    return Resolved(spec.name, parts[FUNCTION], parts[ANCHOR], signature)


def _cover(spans: Sequence[Span]) -> Span:
    """The smallest span from the first span's start to the last one's end."""
    first, last = spans[0], spans[-1]
    return Span(first.file, first.line, first.column, last.end_line, last.end_column)
