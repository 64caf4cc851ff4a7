"""One file format for every trained network: ``model.safetensors`` + ``config.json`` (+ ``README.md``).

Primitives (:mod:`cpmlang.models.io`), the baselines' networks (:mod:`cpmlang.baselines.training`)
and the part segmenter (:mod:`cpmlang.perception.segmenter`) are all written by
:func:`write_artifact` and read by :func:`read_artifact`. It lives at the package's top level,
beside :mod:`cpmlang.files`, because three layers that may not import one another share it.

* ``model.safetensors``: the tensors (no pickle anywhere on the load path);
* ``config.json``: the class to build, the ``format_version``, the weights' sha256 and the
  kind's own parameters;
* ``README.md``: the model card, when there is one.

Writing: every file is first written in full to a temporary file and flushed, then all are
renamed, ``config.json`` last (:func:`cpmlang.files.atomic_write_files`). A run killed while
writing leaves the previous artifact whole; a kill between two renames leaves new weights beside
the old ``config.json``, which reading detects, because ``config.json`` records the weights'
sha256 and reading requires and checks it.

Reading checks, in this order, naming the file (and the key) in every error: both files exist;
``config.json`` is a JSON object naming the expected class, with a ``format_version`` no newer
than the reader's; the kind's own parsing of it (``parse``); the recorded sha256 against the
weights; the safetensors header; the tensors' shapes in that header against those the kind's
network would have (``expected``, built on the meta device: a config asking for huge sizes fails
without allocating); only then are the tensors loaded.

Where ``config.json`` keeps the class name and the sha256 is the :class:`ArtifactKind`'s: the
primitives and baselines write ``_class_name`` and ``weights.sha256``, the segmenter
``class_name`` and a top-level ``sha256``, as the files already on disk do. A ``config.json``
without ``format_version`` (every file written before it existed) reads as version 1.

Length (~300 lines, over the project's ~300): the one artifact format (write, read, checks of
sha256, header shapes and config values, each with its message) shared by primitives, baselines
and the segmenter.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cpmlang.errors import CpmError
from cpmlang.files import atomic_write_files, read_json_object, safetensors_shapes

__all__ = [
    "ArtifactKind",
    "Artifact",
    "write_artifact",
    "read_artifact",
    "shape_problems",
    "few",
    "type_name",
    "WEIGHTS_NAME",
    "CONFIG_NAME",
    "CARD_NAME",
]

WEIGHTS_NAME = "model.safetensors"
CONFIG_NAME = "config.json"
CARD_NAME = "README.md"
OLDEST_FORMAT = 1  # the version of a config.json that records none
_SHA256 = re.compile(r"^[0-9a-f]{64}$")

# The messages of read_artifact's checks; placeholders: {weights}, {config} and {directory}
# (paths), {name} (the directory's), {key} (where the sha256 is recorded), {value}, {error},
# {advice} (the kind's, itself formatted with the others).
MESSAGES = {
    "missing_weights": "{weights}: missing; {advice}",
    "missing_config": "{config}: missing (it must accompany " + WEIGHTS_NAME + "); {advice}",
    "no_hash": (
        "{config}: records no sha256 of " + WEIGHTS_NAME + " ({key}), so the weights cannot be checked; "
        "it comes from an older cpmlang. {advice}; or, if you trust the file, record its hash yourself "
        "(`sha256sum {weights}`) as {key} in {config}"
    ),
    "bad_hash": "{config}: {key} must be 64 lower-case hex digits, got {value}",
    "hash_differs": (
        "{weights}: its sha256 does not match the one recorded in {config}: the file is corrupted, "
        "or the two files come from different exports; {advice}"
    ),
    "unreadable": "{weights}: cannot be read ({error})",
    "not_safetensors": "{weights}: not a readable safetensors file (truncated or corrupted): {error}",
    "mismatch": "{weights}: does not match " + CONFIG_NAME + ": {error}",
}


@dataclass(frozen=True)
class ArtifactKind:
    """How one kind of artifact records itself in ``config.json``, and its error messages.

    Attributes:
        class_name: the class ``config.json`` must name (None: not checked).
        format_version: the newest ``format_version`` this cpmlang writes and reads.
        class_key: the key of the class name.
        hash_key: the path of the weights' sha256 (``("weights", "sha256")`` or ``("sha256",)``).
        error: the exception raised (a :class:`~cpmlang.errors.CpmError`).
        advice: what to do about a bad artifact, ending most messages (a template, as they are).
        json_advice: appended to the message of a ``config.json`` that is not a JSON object.
        class_required: a ``config.json`` without the class key is refused (else accepted).
        optional_prefix: tensors with this prefix may be in the file beside the network's.
        messages: templates replacing those of :data:`MESSAGES`.
    """

    class_name: str | None
    format_version: int = 1
    class_key: str = "_class_name"
    hash_key: tuple[str, ...] = ("weights", "sha256")
    error: type[Exception] = CpmError
    advice: str = "train it again"
    json_advice: str = ""
    class_required: bool = True
    optional_prefix: str | None = None
    messages: dict[str, str] = field(default_factory=dict)

    def fail(self, message: str, **values: Any) -> Exception:
        """The kind's exception with message ``message`` (a key of :data:`MESSAGES`)."""
        template = self.messages.get(message, MESSAGES[message])
        values = {"key": ".".join(self.hash_key), **values}
        return self.error(template.format(advice=self.advice.format(**values), **values))


@dataclass
class Artifact:
    """What :func:`read_artifact` read: ``config.json``, the kind's parsing of it, the weights'
    header shapes, and the tensors (None when not loaded)."""

    directory: Path
    info: dict[str, Any]
    parsed: Any
    shapes: dict[str, tuple[int, ...]]
    tensors: dict[str, Any] | None


def write_artifact(
    directory: str | Path,
    tensors: dict[str, Any],
    config: dict[str, Any],
    card: str | None,
    kind: ArtifactKind,
    *,
    metadata: dict[str, str] | None = None,
) -> Path:
    """Write ``model.safetensors``, ``README.md`` (if ``card``) and ``config.json`` atomically.

    ``config.json`` is ``{class_key: class_name, **config}`` with ``format_version`` and the
    weights' sha256 set where ``config`` places them (a key given the value None keeps its place
    in the file), else appended.

    Returns:
        The path of the weights file.
    """
    from safetensors.torch import save as safetensors_save

    directory = Path(directory)
    # Cloned: safetensors refuses tensors that share memory (tied or sliced weights).
    blob = safetensors_save({k: v.detach().to("cpu").contiguous().clone() for k, v in tensors.items()}, metadata=metadata)
    record = {kind.class_key: kind.class_name, **config}
    record["format_version"] = kind.format_version
    section = record
    for key in kind.hash_key[:-1]:
        section[key] = section = dict(section.get(key) or {})
    section[kind.hash_key[-1]] = hashlib.sha256(blob).hexdigest()
    weights_path = directory / WEIGHTS_NAME
    files = [(weights_path, blob)]
    if card is not None:
        files.append((directory / CARD_NAME, card.encode("utf-8")))
    files.append((directory / CONFIG_NAME, (json.dumps(record, indent=2) + "\n").encode("utf-8")))
    atomic_write_files(files)
    return weights_path


def read_artifact(
    directory: str | Path,
    kind: ArtifactKind,
    *,
    parse: Callable[[dict, Path], Any] | None = None,
    expected: Callable[[Any], dict[str, tuple[int, ...]]] | None = None,
    more_problems: Callable[[Any, dict], list[str]] | None = None,
    verify: bool = True,
    load: bool = True,
) -> Artifact:
    """Read and check an artifact written by :func:`write_artifact` (see the module's docstring).

    Args:
        directory: the artifact's folder.
        kind: which kind it must be.
        parse: ``parse(info, config_path)``: the kind's checks of ``config.json``'s values
            (raising the kind's error); its result is passed to ``expected``.
        expected: the tensor names and shapes the network described by ``parse``'s result has
            (build it under ``torch.device("meta")``). None: shapes are not compared.
        more_problems: further shape problems of the header (``(parsed, shapes)``).
        verify: require and check the sha256 (``False``: for tests of the other checks).
        load: load the tensors (else ``tensors`` is None).

    Raises:
        The kind's error, naming the file (and key): see the module's docstring.
    """
    directory = Path(directory)
    config_path, weights_path = directory / CONFIG_NAME, directory / WEIGHTS_NAME
    where = {"weights": weights_path, "config": config_path, "directory": directory, "name": directory.name}
    if not weights_path.is_file():
        raise kind.fail("missing_weights", **where)
    if not config_path.is_file():
        raise kind.fail("missing_config", **where)
    info = read_json_object(config_path, kind.error, kind.json_advice)
    _check_class_and_version(info, kind, config_path)
    parsed = parse(info, config_path) if parse else None
    recorded = _recorded_hash(info, kind, config_path, where) if verify else None
    try:
        blob = weights_path.read_bytes()
    except OSError as error:
        raise kind.fail("unreadable", error=error.strerror or error, **where) from None
    if recorded is not None and hashlib.sha256(blob).hexdigest() != recorded:
        raise kind.fail("hash_differs", **where)
    try:
        shapes = safetensors_shapes(blob)
    except ValueError as error:
        raise kind.fail("not_safetensors", error=error, **where) from None
    if expected is not None:
        try:
            wanted = expected(parsed)
        except CpmError as error:
            if isinstance(error, kind.error) and str(config_path) in str(error):
                raise
            raise kind.error(str(error) if str(config_path) in str(error) else f"{config_path}: {error}") from None
        except (KeyError, TypeError, ValueError, RuntimeError) as error:
            raise kind.error(f"{config_path}: the network cannot be built from it ({type(error).__name__}: {error})") from None
        problems = shape_problems(wanted, shapes, kind.optional_prefix)
        problems += more_problems(parsed, shapes) if more_problems else []
        if problems:
            raise kind.fail("mismatch", error="; ".join(problems), **where)
    tensors = None
    if load:
        from safetensors.torch import load as safetensors_load

        try:
            tensors = safetensors_load(blob)
        except Exception as error:  # noqa: BLE001 - SafetensorError (and others) on bad bytes
            raise kind.fail("not_safetensors", error=error, **where) from None
    return Artifact(directory=directory, info=info, parsed=parsed, shapes=shapes, tensors=tensors)


def shape_problems(
    expected: dict[str, tuple[int, ...]], shapes: dict[str, tuple[int, ...]], optional_prefix: str | None = None
) -> list[str]:
    """What differs between the tensors a network has and those a file's header declares."""
    problems = []
    missing = sorted(set(expected) - set(shapes))
    if missing:
        problems.append(f"missing tensors {few(missing)}")
    extra = sorted(k for k in set(shapes) - set(expected) if not (optional_prefix and k.startswith(optional_prefix)))
    if extra:
        problems.append(f"unexpected tensors {few(extra)}")
    wrong = [f"{k} {shapes[k]} (config implies {v})" for k, v in expected.items() if k in shapes and shapes[k] != tuple(v)]
    if wrong:
        problems.append(f"wrong shapes: {few(wrong)}")
    return problems


def few(items: list[str], n: int = 4) -> str:
    """The first ``n`` items, and how many more."""
    shown = ", ".join(items[:n])
    return shown + (f" and {len(items) - n} more" if len(items) > n else "")


def type_name(value: Any) -> str:
    """A value's JSON type name, for messages (``null`` for None)."""
    return "null" if value is None else type(value).__name__


def _check_class_and_version(info: dict, kind: ArtifactKind, config_path: Path) -> None:
    if kind.class_name is not None and (kind.class_required or kind.class_key in info):
        if info.get(kind.class_key) != kind.class_name:
            raise kind.error(f"{config_path}: {kind.class_key} is {info.get(kind.class_key)!r}, expected {kind.class_name!r}")
    version = info.get("format_version", OLDEST_FORMAT)
    if isinstance(version, bool) or not isinstance(version, int):
        raise kind.error(f"{config_path}: format_version must be an integer, got {type_name(version)} {version!r}")
    if version > kind.format_version:
        import cpmlang

        raise kind.error(
            f"{config_path}: format_version {version} is newer than this cpmlang "
            f"({cpmlang.__version__}) reads ({kind.format_version})"
        )


def _recorded_hash(info: dict, kind: ArtifactKind, config_path: Path, where: dict) -> str:
    """The weights' sha256 that ``config.json`` records (required)."""
    section: Any = info
    for key in kind.hash_key[:-1]:
        section = section.get(key)
        if section is None:
            break
        if not isinstance(section, dict):
            raise kind.error(f"{config_path}: {key} must be an object, got {type_name(section)}")
    recorded = section.get(kind.hash_key[-1]) if isinstance(section, dict) else None
    if recorded is None:
        raise kind.fail("no_hash", **where)
    if not isinstance(recorded, str) or not _SHA256.match(recorded):
        shown = "null" if recorded is None else f"{type(recorded).__name__} {recorded!r}"
        raise kind.fail("bad_hash", value=shown if len(shown) <= 80 else shown[:77] + "...", **where)
    return recorded
