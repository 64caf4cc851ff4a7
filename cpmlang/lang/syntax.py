"""The syntax tree of a ``.cpm`` file: frozen dataclasses that carry their source spans.

The tree is what the parser produces and the formatter prints; it knows nothing about the
registry. Spans are excluded from equality (``field(compare=False)``), so two trees compare
equal when they say the same thing, wherever it was written: ``parse(format_skill(ast)) == ast``
is the formatter's round-trip property. Comments and blank lines are kept as :class:`Trivia`
(and do take part in equality) so that ``cpmlang fmt --write`` never loses a comment.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Span:
    """A region of a source file. Lines and columns count from 1; ``end_column`` is exclusive."""

    file: str
    line: int
    column: int
    end_line: int
    end_column: int

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.column}"

    @property
    def start(self) -> tuple[int, int]:
        """``(line, column)`` of the first character."""
        return (self.line, self.column)

    @property
    def end(self) -> tuple[int, int]:
        """``(line, column)`` just after the last character."""
        return (self.end_line, self.end_column)


def _span() -> Span:
    # Spans say where, not what: leave them out of ==, keep them in repr for debugging.
    return field(compare=False)  # type: ignore[return-value]


@dataclass(frozen=True)
class Trivia:
    """Comments and layout attached to one item, kept so that formatting is lossless.

    Attributes:
        leading: whole-line comments written above the item (each with its ``#``).
        trailing: the comment at the end of the item's last line, if any.
        blank_before: whether a blank line separates the item from the one before it.
    """

    leading: tuple[str, ...] = ()
    trailing: str | None = None
    blank_before: bool = False


@dataclass(frozen=True)
class Identifier:
    """A name as written in the source: a skill, role, relation or part name."""

    name: str
    span: Span = _span()


@dataclass(frozen=True)
class PartRef:
    """``part(ROLE)``: the part named ``part`` of the object playing ``role``; ``part`` is
    ``None`` for a bare ``ROLE``, the whole object (which only analytic relations take)."""

    part: Identifier | None
    role: Identifier
    span: Span = _span()

    @property
    def whole(self) -> bool:
        return self.part is None


@dataclass(frozen=True)
class ConstraintExpr:
    """``relation(arg, ...)``, as written; the checker enforces the relation's arity."""

    relation: Identifier
    args: tuple[PartRef, ...]
    span: Span = _span()


@dataclass(frozen=True)
class Weight:
    """``weight NUMBER``; ``value`` is the parsed float (the checker requires it finite and >= 0)."""

    value: float
    span: Span = _span()
    text: str = field(default="", compare=False)  # as written, for values a float cannot echo


@dataclass(frozen=True)
class Option:
    """``margin NUMBER``, ``by NUMBER`` or ``until NUMBER`` after an analytic constraint."""

    name: Identifier
    value: float
    span: Span = _span()
    text: str = field(default="", compare=False)


@dataclass(frozen=True)
class Require:
    """A constraint the skill adds: ``[optional] relation(...)`` and its modifiers:
    ``[weight W]``, ``[at PHASE]`` and options (``margin M``, ``by D``, ``until F``), in any order.

    ``weights``, ``phases`` and ``options`` keep everything written (the checker refuses a
    modifier written twice); :attr:`weight` and :attr:`phase` are the first of each.
    """

    constraint: ConstraintExpr
    optional: bool
    weight: Weight | None
    span: Span = _span()
    trivia: Trivia = Trivia()
    phase: Identifier | None = None
    options: tuple[Option, ...] = ()
    extra_weights: tuple[Weight, ...] = ()
    extra_phases: tuple[Identifier, ...] = ()


@dataclass(frozen=True)
class Drop:
    """``drop relation(...)``: remove a constraint inherited through ``extends``."""

    constraint: ConstraintExpr
    span: Span = _span()
    trivia: Trivia = Trivia()


@dataclass(frozen=True)
class Override:
    """``override [optional|required] relation(...) [weight W]``: change an inherited constraint.

    Only what is written changes: ``optional`` is ``True`` or ``False`` when ``optional`` or
    ``required`` is written, ``None`` to keep the inherited setting; ``weight`` ``None`` keeps
    the inherited weight.
    """

    constraint: ConstraintExpr
    optional: bool | None
    weight: Weight | None
    span: Span = _span()
    trivia: Trivia = Trivia()
    phase: Identifier | None = None
    options: tuple[Option, ...] = ()
    extra_weights: tuple[Weight, ...] = ()
    extra_phases: tuple[Identifier, ...] = ()


Statement = Require | Drop | Override


@dataclass(frozen=True)
class Description:
    """The skill's description string (decoded: escapes already resolved)."""

    text: str
    span: Span = _span()
    trivia: Trivia = Trivia()


@dataclass(frozen=True)
class KeyPoses:
    """``keyposes NUMBER``: how many key poses the skill samples (the checker requires an
    integer from 2 to :data:`cpmlang.lang.graph.MAX_KEYPOSES`)."""

    value: float
    span: Span = _span()
    trivia: Trivia = Trivia()
    text: str = field(default="", compare=False)


@dataclass(frozen=True)
class SkillDecl:
    """``skill NAME(F, A) [extends PARENT] { ... }``.

    Attributes:
        name: the skill's name.
        roles: the declared role names, normally two: the function object (moves), then the
            anchor object (stays). The parser accepts any number so the checker can explain.
        extends: the parent skill, if any.
        description: the description string, if any.
        keyposes: ``keyposes N``, if written (else inherited, or 2).
        statements: constraints added, dropped or overridden, in source order.
        header: comments above the ``skill`` line and after its ``{``.
        closing: comments above the closing ``}`` and after it on its line.
        footer: comments after the closing ``}`` line.
        lbrace, rbrace: where the body braces are.
    """

    name: Identifier
    roles: tuple[Identifier, ...]
    extends: Identifier | None
    description: Description | None
    statements: tuple[Statement, ...]
    span: Span = _span()
    lbrace: Span = _span()
    rbrace: Span = _span()
    header: Trivia = Trivia()
    closing: Trivia = Trivia()
    footer: tuple[str, ...] = ()
    keyposes: KeyPoses | None = None

    @property
    def function_role(self) -> Identifier | None:
        """The first declared role: the function object F, which moves."""
        return self.roles[0] if self.roles else None

    @property
    def anchor_role(self) -> Identifier | None:
        """The second declared role: the anchor object A, which stays."""
        return self.roles[1] if len(self.roles) > 1 else None


@dataclass(frozen=True)
class SkillFile:
    """One parsed ``.cpm`` file: its skill, and (outside equality, like spans) its path and text."""

    path: str = field(compare=False)
    skill: SkillDecl = field()
    source: str = field(default="", compare=False, repr=False)
