"""The composition graph: what a compiled skill asks the composed sampler to satisfy.

The graph is the language's output and the sampler's input. Each :class:`Constraint` names one
primitive and the two parts it relates; the sampler sums the weighted noise predictions of the
constraints that apply to the scene (paper, section 3.3). Which apply is decided per scene by
:func:`select_constraints`: an optional constraint whose part is missing is dropped (and the
reason recorded in the trajectory file), a required one is an error.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from typing import Any

from cpmlang.errors import CpmError
from cpmlang.lang.errors import MissingPartError, SkillError, raise_if_any
from cpmlang.lang.syntax import Span

FUNCTION = "function"
ANCHOR = "anchor"
WHOLE = "*"
MAX_KEYPOSES = 8  # the most key poses a skill may sample (``keyposes N``)
DEFAULT_KEYPOSES = 2  # start and end, the paper's
MIDDLE = "middle"  # the phase of the key poses between start and end
UNTIL = "until"  # the option that ends a path phase early, ``level(F) until 0.5``: a fraction of the path
"""The part name of a whole-object argument (``clear(F, B)``): every point of the object."""


def constraint_key(relation: str, function_part: str, anchor_part: str, object_role: str | None) -> tuple[str, ...]:
    """What makes two constraints the same: ``(relation, function_part, anchor_part)``, and the
    other object's role when it is not A."""
    base = (relation, function_part, anchor_part)
    return base + (object_role,) if object_role is not None else base


@dataclass(frozen=True)
class Constraint:
    """One part-to-part correspondence <relation, part of F, part of A> (paper, section 3.1).

    Attributes:
        relation: the primitive's name, e.g. ``"align"``.
        function_part: the part of the function object F, e.g. ``"rim"``.
        anchor_part: the part of the anchor object A.
        weight: the factor on this primitive's noise prediction in the composition.
        optional: dropped (not an error) when a scene's object lacks one of the parts.
        span: where the constraint was written (for a derived skill, possibly in its parent's
            file, or at the ``override`` that last set it). Not part of equality.
        signature: the relation's argument roles, to print the arguments in written order.
        kind: ``"learned"`` (a trained primitive) or ``"analytic"`` (a hand-written energy,
            :mod:`cpmlang.compose.analytic`, added as guidance).
        object_role: for an analytic relation whose second argument is a part of a role beyond
            the anchor (``clear(body(F), body(B))``), that role's name; ``None`` for A.
        phase: where an analytic relation applies (``start``, ``end`` or ``path``).
        options: an analytic relation's numbers, ``(("margin", 0.02),)``, defaults filled in.
    """

    relation: str
    function_part: str
    anchor_part: str
    weight: float
    optional: bool
    span: Span = field(compare=False)
    signature: tuple[str, ...] = (FUNCTION, ANCHOR)
    kind: str = "learned"
    object_role: str | None = None
    phase: str | None = None
    options: tuple[tuple[str, float], ...] = ()

    @property
    def is_analytic(self) -> bool:
        return self.kind == "analytic"

    @property
    def key(self) -> tuple[str, ...]:
        """:func:`constraint_key`: what makes two constraints the same."""
        return constraint_key(self.relation, self.function_part, self.anchor_part, self.object_role)

    def expression(self, function_role: str = "F", anchor_role: str = "A") -> str:
        """The constraint as written in a skill: ``align(rim(F), rim(A))``."""
        other = self.object_role or anchor_role

        def argument(part: str, role: str) -> str:
            return role if part == WHOLE else f"{part}({role})"

        parts = {FUNCTION: argument(self.function_part, function_role), ANCHOR: argument(self.anchor_part, other)}
        parts["static"] = parts[ANCHOR]
        return f"{self.relation}({', '.join(parts[role] for role in self.signature)})"

    def to_dict(self) -> dict[str, Any]:
        """The JSON form, with the field names of the trajectory file (docs/formats.md, Trajectory file)."""
        record = {
            "relation": self.relation,
            "function_part": self.function_part,
            "anchor_part": self.anchor_part,
            "weight": self.weight,
            "optional": self.optional,
            "source": str(self.span),
        }
        return record | self.analytic_fields()

    def analytic_fields(self) -> dict[str, Any]:
        """What an analytic constraint adds to its JSON records: ``kind``, ``object_role`` (when
        not A), ``phase`` and ``options``; nothing for a learned one (records stay as they were)."""
        if not self.is_analytic:
            return {}
        fields: dict[str, Any] = {"kind": self.kind}
        if self.object_role is not None:
            fields["object_role"] = self.object_role
        return fields | {"phase": self.phase, "options": dict(self.options)}


@dataclass(frozen=True)
class CompositionGraph:
    """A compiled skill: the constraints to compose, with their weights.

    Attributes:
        skill: the skill's name.
        description: its description (inherited from the parent when it has none).
        source: the path of the skill's file.
        function_role: the name the file gives the function object F (``"F"``).
        anchor_role: the name the file gives the anchor object A (``"A"``).
        constraints: in order: inherited ones first (as the parent orders them), then added.
        extends: the parent skill's name, if the skill extends one.
        extra_roles: the roles declared after F and A: other objects that stay, which only
            analytic relations name (a scene supplies them by these names).
        keyposes: how many key poses the skill samples (``keyposes N``; 2, start and end, by
            default; a derived skill inherits its parent's).
    """

    skill: str
    description: str | None
    source: str
    function_role: str
    anchor_role: str
    constraints: tuple[Constraint, ...]
    extends: str | None = None
    extra_roles: tuple[str, ...] = ()
    keyposes: int = DEFAULT_KEYPOSES

    @property
    def relations(self) -> tuple[str, ...]:
        """The distinct relation names used, in first-use order (the primitives to load)."""
        return tuple(dict.fromkeys(c.relation for c in self.constraints))

    def reweighted(self, weights: dict[str, float]) -> CompositionGraph:
        """The same skill with the constraints of the named relations weighted anew
        (``{"facing_up": 0.5}``); relations not named keep their weights."""
        unknown = sorted(set(weights) - set(self.relations))
        if unknown:
            raise CpmError(
                f"skill '{self.skill}' has no constraint with relation {', '.join(map(repr, unknown))} (it uses {', '.join(self.relations)})"
            )
        for relation, weight in weights.items():
            if not (math.isfinite(weight) and weight >= 0):
                raise CpmError(f"weight of {relation!r} must be finite and >= 0, got {weight!r}")
        constraints = tuple(replace(c, weight=float(weights.get(c.relation, c.weight))) for c in self.constraints)
        return replace(self, constraints=constraints)

    def select(
        self, function_parts: Iterable[str], anchor_parts: Iterable[str], extra_parts: dict[str, Iterable[str]] | None = None
    ) -> tuple[list[Constraint], list[tuple[Constraint, str]]]:
        """See :func:`select_constraints`."""
        return select_constraints(self, function_parts, anchor_parts, extra_parts)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready form (``cpmlang check --json``; the golden files of the tests)."""
        return (
            {
                "skill": self.skill,
                "description": self.description,
                "source": self.source,
                "extends": self.extends,
                "function_role": self.function_role,
                "anchor_role": self.anchor_role,
                "constraints": [c.to_dict() for c in self.constraints],
            }
            | ({"extra_roles": list(self.extra_roles)} if self.extra_roles else {})
            | ({"keyposes": self.keyposes} if self.keyposes != DEFAULT_KEYPOSES else {})
        )

    def render(self) -> str:
        """A readable summary, as ``cpmlang check`` prints it."""
        head = f"skill {self.skill}({', '.join((self.function_role, self.anchor_role, *self.extra_roles))})"
        if self.extends:
            head += f" extends {self.extends}"
        lines = [f"{head}    [{self.source}]"]
        if self.description:
            lines.append(f"  {self.description}")
        if self.keyposes != DEFAULT_KEYPOSES:
            lines.append(f"  {self.keyposes} key poses: start, {self.keyposes - 2} middle, end")
        roles = f"  {self.function_role}: function object (moves)    {self.anchor_role}: anchor object (stays)"
        for role in self.extra_roles:
            roles += f"    {role}: another object (stays)"
        lines.append(roles)
        count = len(self.constraints)
        lines.append(
            f"  {count} constraint{'s' if count != 1 else ''}, composed by a weighted sum of noise predictions"
            + (" (analytic ones as guidance):" if any(c.is_analytic for c in self.constraints) else ":")
        )
        exprs = [c.expression(self.function_role, self.anchor_role) for c in self.constraints]
        for k, c in enumerate(self.constraints):
            if c.is_analytic:
                exprs[k] += f" at {c.phase}" + "".join(f" {name} {value:g}" for name, value in c.options)
        weights = [f"weight {c.weight:g}" for c in self.constraints]
        width = max(map(len, exprs), default=0)
        wwidth = max(map(len, weights), default=0)
        for constraint, expr, weight in zip(self.constraints, exprs, weights):
            kind = "optional" if constraint.optional else "required"
            lines.append(f"    {expr:<{width}}  {weight:<{wwidth}}  {kind}  {constraint.span}")
        return "\n".join(lines)


def select_constraints(
    graph: CompositionGraph,
    function_parts: Iterable[str],
    anchor_parts: Iterable[str],
    extra_parts: dict[str, Iterable[str]] | None = None,
) -> tuple[list[Constraint], list[tuple[Constraint, str]]]:
    """Split a skill's constraints into those a scene supports and those it drops.

    Args:
        graph: the compiled skill.
        function_parts: the part names present on the scene's function object F.
        anchor_parts: the part names present on the anchor object A.
        extra_parts: for each of the scene's other objects, by role name, its part names; a
            constraint on a role the scene lacks is treated as one whose part is missing.

    Returns:
        ``(used, dropped)``: ``used`` in the graph's order; ``dropped`` the optional
        constraints whose part is missing, each with a reason such as
        ``"function object has no part 'handle'"`` (the trajectory file's ``reason``).

    Raises:
        MissingPartError: a required constraint names a missing part (all such constraints are
            reported, each with its source position), or no constraint is left to compose.
    """
    have_f = {str(p) for p in function_parts}
    have_a = {str(p) for p in anchor_parts}
    used: list[Constraint] = []
    dropped: list[tuple[Constraint, str]] = []
    errors: list[SkillError] = []
    extras = {role: {str(p) for p in parts} for role, parts in (extra_parts or {}).items()}
    for constraint in graph.constraints:
        missing = []
        if constraint.function_part not in have_f | {WHOLE}:
            missing.append(f"function object has no part '{constraint.function_part}'")
        if constraint.object_role is not None:
            if constraint.object_role not in extras:
                missing.append(f"the scene has no object for role '{constraint.object_role}'")
            elif constraint.anchor_part not in extras[constraint.object_role] | {WHOLE}:
                missing.append(f"object {constraint.object_role} has no part '{constraint.anchor_part}'")
        elif constraint.anchor_part and constraint.anchor_part not in have_a | {WHOLE}:
            missing.append(f"anchor object has no part '{constraint.anchor_part}'")
        if not missing:
            used.append(constraint)
        elif constraint.optional:
            dropped.append((constraint, "; ".join(missing)))
        else:
            expr = constraint.expression(graph.function_role, graph.anchor_role)
            errors.append(
                MissingPartError(
                    f"required constraint {expr} of skill '{graph.skill}' cannot be used: " + "; ".join(missing),
                    constraint.span,
                    notes=[
                        f"the function object has parts: {_names(have_f)}",
                        f"the anchor object has parts: {_names(have_a)}",
                    ],
                    hint="mark the constraint 'optional' if the skill should work without it",
                )
            )
    raise_if_any(errors)
    if not used:
        raise MissingPartError(
            f"no constraint of skill '{graph.skill}' applies to this scene: all are optional and dropped",
            graph.constraints[0].span if graph.constraints else Span(graph.source, 1, 1, 1, 1),
            notes=[reason for _, reason in dropped],
        )
    return used, dropped


def selection_records(
    graph: CompositionGraph, used: Iterable[Constraint], dropped: Iterable[tuple[Constraint, str]]
) -> list[dict[str, Any]]:
    """The ``constraints`` list of a trajectory file (docs/formats.md, Trajectory file), in the graph's order.

    Each entry: ``relation``, ``function_part``, ``anchor_part``, ``weight``, ``used`` and, for a
    dropped constraint, the ``reason``.
    """
    used_keys = {c.key for c in used}
    reasons = {c.key: reason for c, reason in dropped}
    records = []
    for constraint in graph.constraints:
        if constraint.key not in used_keys and constraint.key not in reasons:
            continue
        record: dict[str, Any] = {
            "relation": constraint.relation,
            "function_part": constraint.function_part,
            "anchor_part": constraint.anchor_part,
            "weight": constraint.weight,
            "used": constraint.key in used_keys,
        } | constraint.analytic_fields()
        if constraint.key in reasons:
            record["reason"] = reasons[constraint.key]
        records.append(record)
    return records


def _names(parts: set[str]) -> str:
    return ", ".join(sorted(parts)) if parts else "(none)"
