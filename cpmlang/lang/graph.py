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
    """

    relation: str
    function_part: str
    anchor_part: str
    weight: float
    optional: bool
    span: Span = field(compare=False)
    signature: tuple[str, ...] = (FUNCTION, ANCHOR)

    @property
    def key(self) -> tuple[str, str, str]:
        """``(relation, function_part, anchor_part)``: what makes two constraints the same."""
        return (self.relation, self.function_part, self.anchor_part)

    def expression(self, function_role: str = "F", anchor_role: str = "A") -> str:
        """The constraint as written in a skill: ``align(rim(F), rim(A))``."""
        parts = {FUNCTION: f"{self.function_part}({function_role})", ANCHOR: f"{self.anchor_part}({anchor_role})"}
        return f"{self.relation}({', '.join(parts[role] for role in self.signature)})"

    def to_dict(self) -> dict[str, Any]:
        """The JSON form, with the field names of the trajectory file (docs/formats.md, Trajectory file)."""
        return {
            "relation": self.relation,
            "function_part": self.function_part,
            "anchor_part": self.anchor_part,
            "weight": self.weight,
            "optional": self.optional,
            "source": str(self.span),
        }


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
    """

    skill: str
    description: str | None
    source: str
    function_role: str
    anchor_role: str
    constraints: tuple[Constraint, ...]
    extends: str | None = None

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
        self, function_parts: Iterable[str], anchor_parts: Iterable[str]
    ) -> tuple[list[Constraint], list[tuple[Constraint, str]]]:
        """See :func:`select_constraints`."""
        return select_constraints(self, function_parts, anchor_parts)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready form (``cpmlang check --json``; the golden files of the tests)."""
        return {
            "skill": self.skill,
            "description": self.description,
            "source": self.source,
            "extends": self.extends,
            "function_role": self.function_role,
            "anchor_role": self.anchor_role,
            "constraints": [c.to_dict() for c in self.constraints],
        }

    def render(self) -> str:
        """A readable summary, as ``cpmlang check`` prints it."""
        head = f"skill {self.skill}({self.function_role}, {self.anchor_role})"
        if self.extends:
            head += f" extends {self.extends}"
        lines = [f"{head}    [{self.source}]"]
        if self.description:
            lines.append(f"  {self.description}")
        lines.append(f"  {self.function_role}: function object (moves)    {self.anchor_role}: anchor object (stays)")
        count = len(self.constraints)
        lines.append(f"  {count} constraint{'s' if count != 1 else ''}, composed by a weighted sum of noise predictions:")
        exprs = [c.expression(self.function_role, self.anchor_role) for c in self.constraints]
        weights = [f"weight {c.weight:g}" for c in self.constraints]
        width = max(map(len, exprs), default=0)
        wwidth = max(map(len, weights), default=0)
        for constraint, expr, weight in zip(self.constraints, exprs, weights):
            kind = "optional" if constraint.optional else "required"
            lines.append(f"    {expr:<{width}}  {weight:<{wwidth}}  {kind}  {constraint.span}")
        return "\n".join(lines)


def select_constraints(
    graph: CompositionGraph, function_parts: Iterable[str], anchor_parts: Iterable[str]
) -> tuple[list[Constraint], list[tuple[Constraint, str]]]:
    """Split a skill's constraints into those a scene supports and those it drops.

    Args:
        graph: the compiled skill.
        function_parts: the part names present on the scene's function object F.
        anchor_parts: the part names present on the anchor object A.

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
    for constraint in graph.constraints:
        missing = []
        if constraint.function_part not in have_f:
            missing.append(f"function object has no part '{constraint.function_part}'")
        if constraint.anchor_part not in have_a:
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
        }
        if constraint.key in reasons:
            record["reason"] = reasons[constraint.key]
        records.append(record)
    return records


def _names(parts: set[str]) -> str:
    return ", ".join(sorted(parts)) if parts else "(none)"
