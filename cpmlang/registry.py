"""The primitive registry: which relations exist, what their arguments are, where their weights live.

One primitive, one folder (``primitives/<name>/``):

* ``spec.yaml``: the relation's name, a one-line description, its signature (which object each
  argument is a part of) and the model configuration it trains with;
* once trained: ``model.safetensors`` (the weights), ``config.json`` and ``README.md`` (the
  model card), written by ``cpmlang train primitive NAME``.

A ``spec.yaml``::

    name: align
    description: The rim of the function object lines up with the rim of the anchor object.
    signature: [function, anchor]   # align(<part of F>, <part of A>)
    model:
      config: small                 # a named model configuration ...
      hidden_dim: 64                # ... with inline overrides (or only inline keys)

The relation name in a ``.cpm`` file is the primitive's name. Checking a skill needs the specs
only: nothing here reads weights or imports torch.

An *analytic* relation is registered the same way, with no weights: a hand-written energy of
the key poses that the composed sampler adds as guidance beside the learned primitives
(:mod:`cpmlang.compose.analytic`; the shipped energies are in :mod:`cpmlang.compose.energies`)::

    name: clear
    kind: analytic
    description: No point of F's part comes within the margin of the other part along the path.
    signature: [function, static]   # clear(<part of F>, <part of A or of another role>)
    energy: cpmlang.compose.energies:clear   # module:function
    options: {margin: 0.01}         # the numbers a skill may write after it, with defaults
    phases: [path, start, end]      # where it may apply ("at PHASE"); the first is the default

Its signature names ``function`` (a part of F) and then, optionally, ``static``: a part of any
object that stays, the anchor A or another role of the skill.

Where primitives come from (:meth:`Registry.discover`), a search path where the first folder that
has a name wins, so a user's retrained primitive shadows the shipped one:

1. ``$CPMLANG_PRIMITIVES``: folders of primitive folders, separated by ``os.pathsep`` (``:``);
2. the user's own folder, ``$CPMLANG_HOME/primitives`` (:func:`cpmlang.paths.user_primitives_dir`),
   where ``cpmlang train primitive NAME`` writes by default;
3. installed packages that declare an entry point in the group ``cpmlang.primitives``: the
   entry point's object is a path (``str`` or ``os.PathLike``) to a primitive folder or to a
   folder of primitive folders, or a callable taking no arguments that returns such paths;
4. the shipped ``primitives/``, last.

An explicit ``root`` replaces 1, 2 and 4. Each spec records where it came from
(:attr:`PrimitiveSpec.origin`); :attr:`Registry.shadowed` keeps the ones an earlier folder hid.

Length (~450 lines, over the project's ~300): the registry's three sources (folders, the user's
folder, entry points) and spec.yaml's reader, whose every error names the file, key and line;
splitting the reader from the search path would separate each message from the rule it explains.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import yaml

from cpmlang.errors import CpmError, did_you_mean

SPEC_FILE = "spec.yaml"
WEIGHTS_FILE = "model.safetensors"
CONFIG_FILE = "config.json"
CARD_FILE = "README.md"

ENV_VAR = "CPMLANG_PRIMITIVES"
"""Environment variable: folders of primitive folders (``os.pathsep``-separated) searched first."""

ORIGIN_ENV = f"${ENV_VAR}"
ORIGIN_USER = "user"
ORIGIN_ENTRY_POINT = "entry point"
ORIGIN_SHIPPED = "shipped"
ORIGIN_ROOT = "root"

ENTRY_POINT_GROUP = "cpmlang.primitives"
"""Entry-point group through which installed packages add primitives."""

FUNCTION = "function"
ANCHOR = "anchor"
STATIC = "static"
ROLES = (FUNCTION, ANCHOR)
"""The two roles an argument of a learned primitive can belong to: the function object F
(moves), the anchor A (stays)."""

LEARNED = "learned"
ANALYTIC = "analytic"
KINDS = (LEARNED, ANALYTIC)
PHASES = ("start", "end", "path", "middle")
"""Where an analytic relation can apply: the start key pose, the end key pose, the path
interpolated through the key poses, or the key poses between start and end (a skill of
``keyposes 3`` or more; docs/formats.md, Conventions)."""
OPTION_NAMES = ("margin", "by")
"""The numbers a skill may write after an analytic constraint (``margin 0.02``); keywords of
the skill language."""

_NAME = re.compile(r"[a-z_][a-z0-9_]*\Z")
_ENTRY = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_]\w*\Z")
_SPEC_KEYS = ("name", "description", "signature", "model", "kind", "energy", "options", "phases")
_REQUIRED_KEYS = ("name", "description", "signature")


class RegistryError(CpmError):
    """A primitive that cannot be found or a folder or ``spec.yaml`` that is malformed.

    Printed as ``path[:line:col]: message``, then the hint.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | os.PathLike[str] | None = None,
        line: int | None = None,
        column: int | None = None,
        hint: str | None = None,
    ) -> None:
        where = _display(path) if path is not None else None
        if where is not None and line is not None:
            where += f":{line}:{column or 1}"
        super().__init__(f"{where}: {message}" if where else message)
        self.message = message
        self.path = where
        self.hint = hint

    def render(self) -> str:
        """The message with its location, then the hint on its own line."""
        head = f"{self.path}: {self.message}" if self.path else self.message
        return head + (f"\n  = hint: {self.hint}" if self.hint else "")


class UnknownPrimitiveError(RegistryError, LookupError):
    """:meth:`Registry.get` with a name no primitive has."""


@dataclass(frozen=True)
class PrimitiveSpec:
    """One primitive: a spatial relation between a part of F and a part of A.

    Attributes:
        name: the relation name, as written in ``.cpm`` files (``align``).
        description: one line, what the relation asks of the two parts.
        signature: for each argument, the role of the object it is a part of: ``"function"``
            or ``"anchor"``. Every shipped primitive is ``("function", "anchor")``.
        model_config: the ``model`` mapping of ``spec.yaml``: ``{"config": "small"}`` names a
            configuration of the models layer; other keys override its fields.
        directory: the primitive's folder; weights, config and card are written here.
        origin: where the registry found it: ``$CPMLANG_PRIMITIVES``, ``user``, ``entry point
            <name>``, ``shipped`` or ``root`` (an explicit folder); empty when loaded directly.
    """

    name: str
    description: str
    signature: tuple[str, ...]
    model_config: dict[str, Any] = field(hash=False)
    directory: Path
    origin: str = field(default="", compare=False)
    kind: str = LEARNED
    energy: str | None = None
    options: dict[str, float] = field(default_factory=dict, hash=False)
    phases: tuple[str, ...] = ()

    @property
    def is_analytic(self) -> bool:
        """Whether this is a hand-written energy (no weights) rather than a trained model."""
        return self.kind == ANALYTIC

    @property
    def default_phase(self) -> str | None:
        """Where an analytic relation applies unless a skill writes ``at PHASE``."""
        return self.phases[0] if self.phases else None

    @property
    def is_shipped(self) -> bool:
        """Whether this is one of the primitives cpmlang ships (its folder lies in the shipped ``primitives/``)."""
        from cpmlang.paths import is_within, shipped_primitives_dir

        return is_within(self.directory, shipped_primitives_dir())

    @property
    def spec_path(self) -> Path:
        """``<directory>/spec.yaml``."""
        return self.directory / SPEC_FILE

    @property
    def weights_path(self) -> Path:
        """``<directory>/model.safetensors``, present once the primitive is trained."""
        return self.directory / WEIGHTS_FILE

    @property
    def config_path(self) -> Path:
        """``<directory>/config.json``, the trained model's full configuration."""
        return self.directory / CONFIG_FILE

    @property
    def card_path(self) -> Path:
        """``<directory>/README.md``, the model card."""
        return self.directory / CARD_FILE

    @property
    def is_trained(self) -> bool:
        """Whether the weights file exists (its contents are not checked here); an analytic
        relation needs none and counts as ready."""
        return self.is_analytic or self.weights_path.is_file()

    def argument_role(self, index: int) -> str:
        """The role (``"function"`` or ``"anchor"``) of argument ``index`` (0-based)."""
        return self.signature[index]

    def describe_signature(self, function_role: str = "F", anchor_role: str = "A") -> str:
        """``align(part of F, part of A)``: the signature with the skill's role names."""
        names = {FUNCTION: function_role, ANCHOR: anchor_role, STATIC: f"{anchor_role} or another role"}
        args = ", ".join(f"part of {names[role]}" for role in self.signature)
        return f"{self.name}({args})"

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary (for ``cpmlang primitives --json``)."""
        return {
            "name": self.name,
            "description": self.description,
            "signature": list(self.signature),
            "model": dict(self.model_config),
            "directory": _display(self.directory),
            "origin": self.origin,
            "trained": self.is_trained,
            "kind": self.kind,
        } | ({"energy": self.energy, "options": dict(self.options), "phases": list(self.phases)} if self.is_analytic else {})


class Registry:
    """The primitives by name. Build one with :meth:`discover`, or from specs for tests."""

    def __init__(self, specs: Iterable[PrimitiveSpec] = (), shadowed: Iterable[PrimitiveSpec] = ()) -> None:
        self.shadowed: list[PrimitiveSpec] = list(shadowed)
        """Primitives found later on the search path under a name an earlier folder already had."""
        self._specs: dict[str, PrimitiveSpec] = {}
        for spec in specs:
            other = self._specs.get(spec.name)
            if other is not None:
                raise RegistryError(
                    f"primitive '{spec.name}' is defined twice: in {_display(other.directory)} and in {_display(spec.directory)}",
                    hint="remove or rename one of the two folders",
                )
            self._specs[spec.name] = spec

    @classmethod
    def discover(cls, root: str | os.PathLike[str] | None = None, *, entry_points: bool = True) -> Registry:
        """Find every primitive on the search path (module docstring); the first of a name wins.

        Args:
            root: one folder of primitive folders to use instead of ``$CPMLANG_PRIMITIVES``, the
                user's folder and the shipped one.
            entry_points: also load primitives registered in the ``cpmlang.primitives`` group.

        Raises:
            RegistryError: a root or ``$CPMLANG_PRIMITIVES`` folder that does not exist, a
                malformed ``spec.yaml``, or an entry point that fails to load.
        """
        from cpmlang.paths import shipped_primitives_dir, user_primitives_dir

        groups: list[tuple[str, list[PrimitiveSpec]]] = []
        if root is not None:
            folder = Path(root)
            if not folder.is_dir():
                raise RegistryError("no such folder of primitives", path=folder)
            groups.append((ORIGIN_ROOT, _folder_specs(folder)))
        else:
            for entry in filter(None, os.environ.get(ENV_VAR, "").split(os.pathsep)):
                folder = Path(entry).expanduser()
                if not folder.is_dir():
                    raise RegistryError(f"no such folder of primitives (from ${ENV_VAR})", path=folder)
                groups.append((ORIGIN_ENV, _folder_specs(folder)))
            user = user_primitives_dir()
            if user.is_dir():
                groups.append((ORIGIN_USER, _folder_specs(user)))
        if entry_points:
            groups.extend(_entry_point_specs())
        if root is None:
            groups.append((ORIGIN_SHIPPED, _folder_specs(shipped_primitives_dir())))
        found: dict[str, PrimitiveSpec] = {}
        shadowed: list[PrimitiveSpec] = []
        for origin, specs in groups:
            for spec in specs:
                spec = dataclasses.replace(spec, origin=origin)
                if spec.name in found:
                    if found[spec.name].directory.resolve() != spec.directory.resolve():
                        shadowed.append(spec)
                    continue
                found[spec.name] = spec
        return cls(found.values(), shadowed)

    def get(self, name: str) -> PrimitiveSpec:
        """The primitive called ``name``.

        Raises:
            UnknownPrimitiveError: no such primitive; the message suggests close names.
        """
        try:
            return self._specs[name]
        except KeyError:
            raise UnknownPrimitiveError(f"unknown primitive '{name}'{_suggest(name, self.names())}") from None

    def keyposes_model(self, name: str, keyposes: int) -> Path | None:
        """The folder of primitive ``name``'s model of ``keyposes`` key poses, or None when it
        has none (then its two-pose model serves, on the start and end).

        It is the sub-folder :func:`keyposes_folder` of the first of: the primitive's registry
        folder (the one whose two-pose model wins) and the user's folder
        ``$CPMLANG_HOME/primitives/<name>`` (where ``cpmlang train primitive`` writes one by
        default), that holds a ``model.safetensors``. The folders a winner shadows are not
        searched: their models were trained apart from it.
        """
        from cpmlang.paths import user_primitives_dir

        spec = self.get(name)
        folders = [spec.directory, user_primitives_dir() / name]
        for folder in folders:
            candidate = Path(folder) / keyposes_folder(keyposes)
            if (candidate / "model.safetensors").is_file():
                return candidate
        return None

    def names(self) -> list[str]:
        """The primitive names, sorted."""
        return sorted(self._specs)

    def __contains__(self, name: object) -> bool:
        return name in self._specs

    def __iter__(self) -> Iterator[PrimitiveSpec]:
        return iter(self._specs[name] for name in self.names())

    def __len__(self) -> int:
        return len(self._specs)

    def __repr__(self) -> str:
        return f"Registry({', '.join(self.names())})"


def keyposes_folder(keyposes: int) -> str:
    """The sub-folder of a primitive's folder that holds its model of ``keyposes`` key poses
    (``keyposes-3``); the folder itself holds the two-pose model."""
    return f"keyposes-{int(keyposes)}"


def default_root() -> Path:
    """The shipped ``primitives/`` folder (searched last)."""
    from cpmlang.paths import shipped_primitives_dir

    return shipped_primitives_dir()


def load_spec(directory: str | os.PathLike[str]) -> PrimitiveSpec:
    """Read and validate ``<directory>/spec.yaml``.

    Raises:
        RegistryError: the file is missing, unreadable, not YAML, or a key is missing, unknown
            or has a bad value; the message names the file, the key and, where known, the line.
    """
    directory = Path(directory)
    path = directory / SPEC_FILE
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RegistryError("missing spec.yaml in primitive folder", path=directory) from None
    except (OSError, UnicodeDecodeError) as error:
        raise RegistryError(f"cannot read the file: {_reason(error)}", path=path) from None
    return _parse_spec(directory, text)


@functools.lru_cache(maxsize=256)
def _parse_spec(directory: Path, text: str) -> PrimitiveSpec:
    """The spec of ``directory`` whose ``spec.yaml`` reads ``text``. Cached on both: parsing
    YAML is most of a discovery's cost, and every run discovers (a changed file is reparsed;
    the spec is frozen, so sharing it is safe)."""
    path = directory / SPEC_FILE
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        data = yaml.safe_load(text)
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark
        raise RegistryError(
            f"not valid YAML: {error.problem}",
            path=path,
            line=mark.line + 1 if mark else None,
            column=mark.column + 1 if mark else None,
        ) from None
    except yaml.YAMLError as error:
        raise RegistryError(f"not valid YAML: {error}", path=path) from None
    if not isinstance(data, dict):
        raise RegistryError("expected a mapping with keys " + ", ".join(_SPEC_KEYS), path=path)
    marks = _key_marks(node)

    def fail(key: str, message: str, hint: str | None = None) -> RegistryError:
        line, column = marks.get(key, (None, None))
        return RegistryError(f"key '{key}': {message}", path=path, line=line, column=column, hint=hint)

    for key in data:
        if key not in _SPEC_KEYS:
            line, column = marks.get(str(key), (None, None))
            raise RegistryError(
                f"unknown key '{key}'{_suggest(str(key), _SPEC_KEYS, what='keys')}",
                path=path,
                line=line,
                column=column,
            )
    for key in _REQUIRED_KEYS:
        if key not in data:
            raise RegistryError(f"missing key '{key}'", path=path)

    name = data["name"]
    if not isinstance(name, str) or not _NAME.match(name):
        raise fail("name", f"expected a lower-case identifier such as align, got {name!r}")
    from cpmlang.lang.parser import KEYWORDS  # lazy: the language imports this module

    if name in KEYWORDS:
        raise fail("name", f"'{name}' is a keyword of the skill language", hint="choose another name")
    if name != directory.name:
        raise fail("name", f"'{name}' differs from the folder's name '{directory.name}'", hint="rename one")

    description = data["description"]
    if not isinstance(description, str) or not description.strip():
        raise fail("description", "expected a one-line description")

    kind = data.get("kind", LEARNED)
    if kind not in KINDS:
        raise fail("kind", f"expected one of {', '.join(KINDS)}, got {kind!r}")
    signature = data["signature"]
    if kind == ANALYTIC:
        if not isinstance(signature, list) or signature not in ([FUNCTION], [FUNCTION, STATIC], [FUNCTION, ANCHOR]):
            raise fail(
                "signature",
                f"an analytic relation takes a part of F, then optionally a part of an object that stays: "
                f"[function], [function, static] or [function, anchor]; got {signature!r}",
            )
    elif not isinstance(signature, list) or len(signature) != 2 or sorted(map(str, signature)) != sorted(ROLES):
        raise fail(
            "signature",
            f"expected the roles of the two arguments, [function, anchor] or [anchor, function]; got {signature!r}",
        )
    analytic = _analytic_keys(data, kind, fail)

    model = data.get("model", {})
    if model is None:
        model = {}
    if not isinstance(model, dict) or not all(isinstance(k, str) for k in model):
        raise fail("model", f"expected a mapping such as {{config: small}}, got {model!r}")
    if "config" in model and not isinstance(model["config"], str):
        raise fail("model", f"'config' names a model configuration; got {model['config']!r}")

    return PrimitiveSpec(
        name=name,
        description=" ".join(description.split()),
        signature=tuple(signature),
        model_config=model,
        directory=directory,
        kind=kind,
        **analytic,
    )


def _analytic_keys(data: dict, kind: str, fail) -> dict[str, Any]:
    """``energy``, ``options`` and ``phases`` of an analytic spec, checked; none for a learned one."""
    if kind != ANALYTIC:
        for key in ("energy", "options", "phases"):
            if key in data:
                raise fail(key, f"only an analytic relation has '{key}'", hint="add 'kind: analytic' or remove the key")
        return {}
    energy = data.get("energy")
    if not isinstance(energy, str) or not _ENTRY.match(energy):
        raise fail("energy", f"expected the energy function as module:function, got {energy!r}")
    options = data.get("options") or {}
    if not isinstance(options, dict):
        raise fail("options", f"expected a mapping of option names to default numbers, got {options!r}")
    for option, default in options.items():
        if option not in OPTION_NAMES:
            raise fail("options", f"unknown option '{option}'{_suggest(str(option), OPTION_NAMES, what='options')}")
        if isinstance(default, bool) or not isinstance(default, (int, float)) or default < 0:
            raise fail("options", f"option '{option}': expected a default number >= 0, got {default!r}")
    phases = data.get("phases") or ["start"]
    if not isinstance(phases, list) or not phases or any(p not in PHASES for p in phases) or len(set(phases)) != len(phases):
        raise fail("phases", f"expected a list of distinct phases among {', '.join(PHASES)}, got {phases!r}")
    return {"energy": energy, "options": {k: float(v) for k, v in options.items()}, "phases": tuple(phases)}


def _primitive_folders(root: Path) -> list[Path]:
    """The folders directly under ``root`` that hold a ``spec.yaml``, sorted by name."""
    folders = []
    for child in sorted(root.iterdir()):
        if not child.is_dir() or child.name.startswith((".", "_")):
            continue
        if (child / SPEC_FILE).is_file():
            folders.append(child)
        elif (child / "spec.yml").is_file():
            raise RegistryError("found spec.yml; the registry reads spec.yaml", path=child / "spec.yml", hint="rename it")
    return folders


def _folder_specs(folder: Path) -> list[PrimitiveSpec]:
    """The specs of the primitive folders directly under ``folder`` (none if it does not exist)."""
    return [load_spec(d) for d in _primitive_folders(folder)] if folder.is_dir() else []


def _entry_point_specs() -> list[tuple[str, list[PrimitiveSpec]]]:
    """(origin, specs) of each installed entry point of the ``cpmlang.primitives`` group."""
    groups = []
    for entry in metadata.entry_points(group=ENTRY_POINT_GROUP):
        specs: list[PrimitiveSpec] = []
        label = f"entry point '{entry.name} = {entry.value}' (group {ENTRY_POINT_GROUP})"
        try:
            target = entry.load()
            paths = target() if callable(target) else target
        except Exception as error:  # a third-party package's bug must not become a traceback
            raise RegistryError(f"{label} failed to load: {type(error).__name__}: {error}") from None
        if isinstance(paths, (str, os.PathLike)):
            paths = [paths]
        try:
            paths = [Path(p) for p in paths]
        except TypeError:
            raise RegistryError(f"{label} gave {paths!r}; expected a folder path or an iterable of them") from None
        for path in paths:
            if (path / SPEC_FILE).is_file():
                specs.append(load_spec(path))
            elif path.is_dir():
                specs.extend(load_spec(d) for d in _primitive_folders(path))
            else:
                raise RegistryError(f"{label} names a folder that does not exist", path=path)
        groups.append((f"{ORIGIN_ENTRY_POINT} {entry.name}", specs))
    return groups


def _key_marks(node: Any) -> dict[str, tuple[int, int]]:
    """1-based (line, column) of each top-level key of a composed YAML mapping."""
    marks: dict[str, tuple[int, int]] = {}
    if isinstance(node, yaml.MappingNode):
        for key, _ in node.value:
            if isinstance(key, yaml.ScalarNode):
                marks[str(key.value)] = (key.start_mark.line + 1, key.start_mark.column + 1)
    return marks


def _suggest(word: str, known: Iterable[str], *, what: str = "primitives") -> str:
    names = sorted(known)
    return "; " + did_you_mean(word, names, what=f"known {what}", count=3) if names else f"; there are no {what}"


def _reason(error: BaseException) -> str:
    if isinstance(error, UnicodeDecodeError):
        return f"not valid UTF-8 (byte 0x{error.object[error.start]:02x} at offset {error.start})"
    if isinstance(error, OSError) and error.strerror:
        return error.strerror
    return str(error)


def _display(path: str | os.PathLike[str]) -> str:
    """``path`` relative to the working directory when it lies below it (shorter messages)."""
    path = Path(path)
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve())) if path.is_absolute() else str(path)
    except (ValueError, OSError):
        return str(path)
