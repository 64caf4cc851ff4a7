"""Atomic file writes, and a file's sha256: the one implementation every layer uses.

A reader never sees a half-written file and a killed run leaves the previous file intact: data
goes to a temporary file in the same folder, which is then renamed onto the target.

Temporary files are named ``.NAME.XXXXXXXX.tmp`` (``XXXXXXXX`` random) and held under an
exclusive ``flock`` by their writer for as long as it runs. A run killed mid-write leaves its
temporary file behind; the next write into that folder removes every such file that is older
than :data:`STALE_SECONDS` *and* not locked (a live writer, however slow, always holds its lock,
and the kernel drops the lock of a process that died).
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import json
import os
import re
import tempfile
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

import numpy as np

__all__ = [
    "atomic_writer",
    "atomic_write_text",
    "atomic_write_bytes",
    "atomic_write_files",
    "atomic_save_npz",
    "file_sha256",
    "remove_stale_temporaries",
    "safetensors_shapes",
    "STALE_SECONDS",
]

STALE_SECONDS = 3600.0
# mkstemp's names: prefix ".NAME.", 8 characters of [a-z0-9_], suffix ".tmp".
_TEMPORARY = re.compile(r"^\..+\.[a-z0-9_]{8}\.tmp$")


@contextmanager
def atomic_writer(
    path: str | Path, mode: str = "wb", *, permissions: int | None = None, encoding: str | None = None
) -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success rename it onto ``path``.

    The file gets the permissions of any new file (``0o666`` less the umask), not mkstemp's
    0600, unless ``permissions`` says otherwise (``cpmlang fmt --write`` keeps a file's own).
    Text modes write UTF-8 unless ``encoding`` is given. Stale temporary files of killed runs
    in the same folder are removed first (:func:`remove_stale_temporaries`).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path.parent)
    handle, temporary = _locked_temporary(path)
    try:
        os.fchmod(handle, (0o666 & ~_current_umask()) if permissions is None else permissions)
        text = "b" not in mode
        with os.fdopen(handle, mode, encoding=(encoding or "utf-8") if text else None) as file:
            yield file
            file.flush()
            os.fsync(file.fileno())  # the data is on disk before the rename makes it visible
            os.replace(temporary, path)  # still under the lock: the temporary is never unlocked
    finally:
        if os.path.exists(temporary):
            os.unlink(temporary)


def atomic_write_text(path: str | Path, text: str, *, permissions: int | None = None) -> None:
    """Write a text file (UTF-8) atomically."""
    with atomic_writer(path, "w", permissions=permissions) as file:
        file.write(text)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write a binary file atomically."""
    with atomic_writer(path, "wb") as file:
        file.write(data)


def atomic_write_files(files: Iterable[tuple[str | Path, bytes]]) -> None:
    """Write several files of one folder so that the old set stays whole until the new one is.

    Every file is first written to its temporary file and flushed to disk; only then are they
    renamed onto their targets, in the order given, one right after the other. A run killed
    while writing (the slow part) leaves the previous files untouched; only a kill between two
    renames (microseconds) leaves a mixed set, which is why an export names its last file the
    one that records the others' sha256 (``config.json``), so that a loader detects the mix.
    """
    files = [(Path(p), bytes(d)) for p, d in files]
    staged: list[tuple[int, str, Path]] = []
    try:
        for path, data in files:
            path.parent.mkdir(parents=True, exist_ok=True)
            remove_stale_temporaries(path.parent)
            handle, temporary = _locked_temporary(path)
            staged.append((handle, temporary, path))
            os.fchmod(handle, 0o666 & ~_current_umask())
            view = memoryview(data)
            while view:
                view = view[os.write(handle, view) :]
            os.fsync(handle)
        for _, temporary, path in staged:
            os.replace(temporary, path)
        for directory in {path.parent for _, _, path in staged}:
            _fsync_directory(directory)
    finally:
        for handle, temporary, _ in staged:
            os.close(handle)
            if os.path.exists(temporary):
                os.unlink(temporary)


def atomic_save_npz(path: str | Path, **arrays: np.ndarray) -> None:
    """Write an uncompressed ``.npz`` atomically."""
    with atomic_writer(path, "wb") as file:
        np.savez(file, **arrays)


def read_json_object(path: str | Path, error: type[Exception] | None = None, advice: str = "") -> dict:
    """A JSON file that must hold one object (a config, a manifest, a cache entry).

    Raises:
        ``error`` (default :class:`cpmlang.errors.CpmError`): unreadable, not JSON, or not an
        object; the message names the file, then ``advice`` (e.g. "; train the method again").
    """
    if error is None:
        from cpmlang.errors import CpmError as error
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as reason:
        raise error(f"{path}: cannot be read as JSON ({reason}){advice}") from None
    if not isinstance(data, dict):
        raise error(f"{path}: expected a JSON object{advice}")
    return data


def file_sha256(path: str | Path) -> str:
    """The sha256 of a file's bytes, as a hex string (read in chunks)."""
    with open(path, "rb") as file:
        return hashlib.file_digest(file, "sha256").hexdigest()


def safetensors_shapes(data: bytes) -> dict[str, tuple[int, ...]]:
    """The tensor shapes a safetensors file's header declares (its JSON header only: nothing is
    allocated), so that a config's sizes can be checked before a model is built.

    Raises:
        ValueError: the bytes do not start with a well-formed safetensors header.
    """
    if len(data) < 8:
        raise ValueError(f"{len(data)} bytes, too short for a safetensors header")
    length = int.from_bytes(data[:8], "little")
    if length < 2 or length > len(data) - 8:
        raise ValueError(f"header length {length} does not fit the file's {len(data)} bytes")
    try:
        header = json.loads(bytes(data[8 : 8 + length]).decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as error:
        raise ValueError(f"header is not JSON ({error})") from None
    if not isinstance(header, dict):
        raise ValueError("header is not a JSON object")
    shapes: dict[str, tuple[int, ...]] = {}
    for name, entry in header.items():
        if name == "__metadata__":
            continue
        shape = entry.get("shape") if isinstance(entry, dict) else None
        if not isinstance(shape, list) or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape):
            raise ValueError(f"tensor {name!r} has no valid shape")
        shapes[name] = tuple(shape)
    return shapes


def remove_stale_temporaries(directory: str | Path, older_than: float = STALE_SECONDS) -> list[Path]:
    """Remove the temporary files (``.NAME.XXXXXXXX.tmp``) that killed writers left in
    ``directory``: those last modified more than ``older_than`` seconds ago whose writer's lock
    is free. A file still locked belongs to a live writer and is kept, whatever its age.

    Returns the files removed. Never raises for a file it cannot inspect or remove.
    """
    removed: list[Path] = []
    cutoff = time.time() - older_than
    try:
        entries = list(os.scandir(directory))
    except OSError:
        return removed
    for entry in entries:
        if not _TEMPORARY.match(entry.name):
            continue
        try:
            if not entry.is_file(follow_symlinks=False) or entry.stat(follow_symlinks=False).st_mtime > cutoff:
                continue
            descriptor = os.open(entry.path, os.O_RDONLY | os.O_NOFOLLOW)
        except OSError:
            continue
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:  # a live writer holds it
            os.close(descriptor)
            continue
        try:
            # Still the same file (not renamed onto its target meanwhile, nor replaced)?
            if os.path.samestat(os.fstat(descriptor), os.stat(entry.path, follow_symlinks=False)):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
        except OSError:
            pass
        finally:
            os.close(descriptor)
    return removed


def _locked_temporary(path: Path) -> tuple[int, str]:
    """A new temporary file beside ``path`` (descriptor, name), under this writer's flock."""
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as error:  # a file system without flock: the age rule alone protects it
        if error.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EINVAL):
            os.close(handle)
            os.unlink(temporary)
            raise
    return handle, temporary


def _fsync_directory(directory: Path) -> None:
    """Make the renames in ``directory`` durable (best effort)."""
    try:
        descriptor = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(descriptor)
    except OSError:
        pass
    finally:
        os.close(descriptor)


def _current_umask() -> int:
    """The process's umask (reading it means setting it; it is set straight back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
