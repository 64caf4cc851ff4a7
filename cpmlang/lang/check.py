"""Name resolution: check a syntax tree's names against the registry and the part catalogue.

Stage 2 of the pipeline. Every problem is collected, none raised, so that a file's name errors
are all reported at once. Part names come from :data:`cpmlang.objects.catalog.PART_NAMES` (the
one source of truth); relation names and signatures from the primitive registry.

Length (~330 lines, over the project's ~300): the checks of a learned primitive's arguments, of
an analytic relation's (:func:`_check_analytic`) and of the modifiers (:func:`_check_modifiers`)
share the role table and the error collector, and are read side by side.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

from cpmlang.lang.errors import SkillCheckError, SkillError, SkillNameError, close_matches, did_you_mean
from cpmlang.lang.graph import MAX_KEYPOSES, UNTIL, WHOLE, constraint_key
from cpmlang.lang.parser import KEYWORDS
from cpmlang.lang.syntax import ConstraintExpr, Override, Require, SkillFile, Span
from cpmlang.registry import ANCHOR, FUNCTION, STATIC, Registry

EXTRA = "extra"  # the kind of a role after the first two: an object that stays, seen only by analytic relations
_ROLE_WORDS = {FUNCTION: "the function object", ANCHOR: "the anchor object", EXTRA: "another object"}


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
    kind: str = "learned"
    object_role: str | None = None
    phase: str | None = None
    options: tuple[tuple[str, float], ...] = ()

    @property
    def key(self) -> tuple[str, ...]:
        """As :attr:`Constraint.key`."""
        return constraint_key(self.relation, self.function_part, self.anchor_part, self.object_role)


@dataclass(frozen=True)
class NameCheck:
    """What :func:`check_names` found.

    Attributes:
        errors: every problem, in source order.
        resolved: for each statement (by index) whose constraint resolved, its meaning;
            statements with errors are absent.
        roles_ok: whether two or more distinct roles were declared (composition needs F and A).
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
    seen: dict[str, Span] = {}
    repeated = False
    for role in roles:
        if role.name in seen:
            repeated = True
            error(SkillCheckError, f"the roles must have different names: '{role.name}' is declared twice", role.span)
        seen.setdefault(role.name, role.span)
    roles_ok = len(roles) >= 2 and not repeated
    if len(roles) < 2:
        span = _cover([r.span for r in roles]) if roles else skill.name.span
        error(
            SkillCheckError,
            f"a skill declares at least two roles, got {len(roles)}: write skill {skill.name.name}(F, A)",
            span,
            hint="the first role is the function object (it moves), the second the anchor object (it stays); "
            "more roles name other objects that stay, for analytic relations such as clear",
        )
    for role in roles:
        if role.name in KEYWORDS:
            error(SkillNameError, f"'{role.name}' is a keyword and cannot name a role", role.span)
    if skill.keyposes is not None:
        count = skill.keyposes.value
        if not (math.isfinite(count) and count.is_integer() and 2 <= count <= MAX_KEYPOSES):
            error(
                SkillCheckError,
                f"keyposes takes a whole number from 2 to {MAX_KEYPOSES}, got {skill.keyposes.text or count}",
                skill.keyposes.span,
                hint="keyposes 3 samples a start, a middle and an end pose",
            )
    role_kind = {roles[0].name: FUNCTION, roles[1].name: ANCHOR} | {r.name: EXTRA for r in roles[2:]} if roles_ok else {}
    role_names = {FUNCTION: roles[0].name, ANCHOR: roles[1].name} if roles_ok else {}

    resolved: dict[int, Resolved] = {}
    for index, statement in enumerate(skill.statements):
        before = len(errors)
        result = _check_constraint(statement.constraint, registry, part_names, role_kind, role_names, error)
        if isinstance(statement, (Require, Override)):
            for extra in statement.extra_weights:
                error(SkillCheckError, "a constraint has one weight", extra.span, hint="delete one of the weights")
            if statement.weight is not None:
                value = statement.weight.value
                if not math.isfinite(value) or value < 0:
                    error(
                        SkillCheckError,
                        f"a weight must be a finite number >= 0, got {value:g}",
                        statement.weight.span,
                        hint="weight 0 keeps the constraint but gives it no effect; to leave it out, drop it or delete the line",
                    )
            spec = registry.get(statement.constraint.relation.name) if statement.constraint.relation.name in registry else None
            if result is not None and spec is not None:
                result = _check_modifiers(statement, spec, result, error)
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
        if arg.whole:
            if spec is not None and not spec.is_analytic and arg.role.name in role_kind:
                ok = False
                error(
                    SkillCheckError,
                    f"{spec.name} relates parts: write a part of {arg.role.name}, such as body({arg.role.name}); "
                    "a whole object is an argument of analytic relations only",
                    arg.span,
                )
        elif arg.part.name not in part_names:
            ok = False
            error(
                SkillNameError,
                f"unknown part '{arg.part.name}'" + did_you_mean(arg.part.name, part_names, what="parts"),
                arg.part.span,
            )
        if role_kind and arg.whole and arg.role.name not in role_kind and arg.role.name in part_names:
            ok = False
            error(
                SkillNameError,
                f"'{arg.role.name}' is a part, not a role: write it with the role of its object, e.g. {arg.role.name}({role_names[FUNCTION]})",
                arg.role.span,
            )
            continue
        if role_kind and arg.role.name not in role_kind:
            ok = False
            each = [f"{name} ({_ROLE_WORDS[kind]})" for name, kind in role_kind.items()]
            declared = ", ".join(each[:-1]) + " and " + each[-1]
            close = close_matches(arg.role.name, role_kind)
            error(
                SkillNameError,
                f"unknown role '{arg.role.name}': this skill declares {declared}"
                + (f"; did you mean '{close[0]}'?" if close else ""),
                arg.role.span,
            )
    if spec is None or not role_kind:
        return None
    if spec.is_analytic:
        return _check_analytic(constraint, spec, ok, role_kind, role_names, error)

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
    for arg, kind in zip(constraint.args, kinds):
        if kind == EXTRA:
            error(
                SkillCheckError,
                f"{spec.name} is a learned primitive of F and A; '{arg.role.name}' is another object, "
                "which only analytic relations (such as clear) may name",
                arg.role.span,
                hint=f"{spec.name}'s signature is {spec.describe_signature(role_names[FUNCTION], role_names[ANCHOR])}",
            )
            return None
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


def _check_analytic(constraint: ConstraintExpr, spec, ok: bool, role_kind, role_names, error) -> Resolved | None:
    """An analytic relation's arguments: a part of F, then (when its signature has two) a part
    of an object that stays: A, or another role (``static``), or A only (``anchor``)."""
    signature = spec.signature
    describe = spec.describe_signature(role_names[FUNCTION], role_names[ANCHOR])
    if len(constraint.args) != len(signature):
        error(
            SkillCheckError,
            f"{spec.name} takes {len(signature)} argument{'s' if len(signature) != 1 else ''}, got {len(constraint.args)}",
            constraint.span,
            hint=f"{spec.name}'s signature is {describe}",
        )
        return None
    if not ok:
        return None
    first = constraint.args[0]
    if role_kind[first.role.name] != FUNCTION:
        error(
            SkillCheckError,
            f"the first argument of {spec.name} must be a part of {role_names[FUNCTION]} (the function object), "
            f"not of {first.role.name}",
            first.role.span,
            hint=f"{spec.name}'s signature is {describe}",
        )
        return None
    if len(signature) == 1:
        return Resolved(spec.name, _part_name(first), "", signature, kind=spec.kind)
    second = constraint.args[1]
    kind = role_kind[second.role.name]
    allowed = (ANCHOR, EXTRA) if signature[1] == STATIC else (ANCHOR,)
    if kind not in allowed:
        error(
            SkillCheckError,
            f"the second argument of {spec.name} must be a part of an object that stays, not of {second.role.name} ({_ROLE_WORDS[kind]})",
            second.role.span,
            hint=f"{spec.name}'s signature is {describe}",
        )
        return None
    object_role = None if kind == ANCHOR else second.role.name
    return Resolved(spec.name, _part_name(first), _part_name(second), signature, kind=spec.kind, object_role=object_role)


def _part_name(arg) -> str:
    """The part an argument names, :data:`~cpmlang.lang.graph.WHOLE` for a whole object."""
    return WHOLE if arg.whole else arg.part.name


def _check_modifiers(statement: Require | Override, spec, result: Resolved, error) -> Resolved | None:
    """``at PHASE`` and the options: only on an analytic relation that declares them, each once;
    the result gains the phase (default the relation's) and every option (defaults filled in)."""
    ok = True
    for extra in statement.extra_phases:
        ok = False
        error(SkillCheckError, "a constraint has one phase ('at ...')", extra.span, hint="delete one of them")
    if not spec.is_analytic:
        written = ([("at", statement.phase)] if statement.phase else []) + [(o.name.name, o.name) for o in statement.options]
        for word, where in written:
            ok = False
            error(
                SkillCheckError,
                f"'{word}' applies to analytic relations only; {spec.name} is a learned primitive, which takes a weight only",
                where.span,
                hint="delete it",
            )
        return result if ok else None
    phase = spec.default_phase
    if statement.phase is not None:
        phase = statement.phase.name
        if phase not in spec.phases:
            ok = False
            error(
                SkillCheckError,
                f"{spec.name} applies at {', '.join(spec.phases)}, not at '{phase}'"
                + (f"; did you mean '{close_matches(phase, spec.phases)[0]}'?" if close_matches(phase, spec.phases) else ""),
                statement.phase.span,
            )
    options = dict(spec.options)
    written: set[str] = set()
    for option in statement.options:
        name = option.name.name
        if name == UNTIL:  # a phase's end, not a relation's number: any relation with a path takes it
            if "path" not in spec.phases:
                ok = False
                error(SkillCheckError, f"'until' limits a path; {spec.name} applies at {', '.join(spec.phases)}", option.span)
            elif phase != "path":
                ok = False
                error(
                    SkillCheckError,
                    f"'until' limits the path, but this constraint applies at {phase}",
                    option.span,
                    hint="delete 'until' or write 'at path'",
                )
            elif name in written:
                ok = False
                error(SkillCheckError, "option 'until' is written twice", option.span, hint="delete one of them")
            elif not math.isfinite(option.value) or not 0 < option.value <= 1:
                ok = False
                error(SkillCheckError, f"'until' must be a fraction of the path in (0, 1], got {option.value:g}", option.span)
            else:
                options[name] = option.value
            written.add(name)
            continue
        if name not in spec.options:
            ok = False
            takes = f"it takes {', '.join(spec.options)}" if spec.options else "it takes no options"
            error(SkillCheckError, f"{spec.name} has no option '{name}': {takes}", option.name.span)
        elif name in written:
            ok = False
            error(SkillCheckError, f"option '{name}' is written twice", option.span, hint="delete one of them")
        elif not math.isfinite(option.value) or option.value < 0:
            ok = False
            error(SkillCheckError, f"'{name}' must be a finite number >= 0 (metres), got {option.value:g}", option.span)
        else:
            options[name] = option.value
        written.add(name)
    if not ok:
        return None
    return replace(result, phase=phase, options=tuple(sorted(options.items())))


def _cover(spans: Sequence[Span]) -> Span:
    """The smallest span from the first span's start to the last one's end."""
    first, last = spans[0], spans[-1]
    return Span(first.file, first.line, first.column, last.end_line, last.end_column)
