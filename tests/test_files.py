"""cpmlang.files: stale temporary files of killed writers are removed on the next write into
their folder (never a live writer's, never a young one); several files are replaced together;
text is UTF-8; permissions can be kept."""

from __future__ import annotations

import fcntl
import os
import stat
import time

import pytest

from cpmlang.files import (
    STALE_SECONDS,
    atomic_write_files,
    atomic_write_text,
    atomic_writer,
    remove_stale_temporaries,
    safetensors_shapes,
)


def _temporary(folder, name, age):
    path = folder / name
    path.write_bytes(b"half a file")
    then = time.time() - age
    os.utime(path, (then, then))
    return path


def test_stale_temporaries_are_removed_on_the_next_write(tmp_path):
    old = _temporary(tmp_path, ".manifest.json.k2j4h_x9.tmp", 2 * STALE_SECONDS)
    other = _temporary(tmp_path, ".shard-00003.npz.abcdefgh.tmp", 2 * STALE_SECONDS)
    young = _temporary(tmp_path, ".manifest.json.zzzzzzzz.tmp", 60)
    unrelated = _temporary(tmp_path, "notes.tmp", 2 * STALE_SECONDS)
    hidden = _temporary(tmp_path, ".config", 2 * STALE_SECONDS)
    atomic_write_text(tmp_path / "split.json", "{}")
    assert not old.exists() and not other.exists()
    assert young.exists() and unrelated.exists() and hidden.exists()
    assert (tmp_path / "split.json").read_text() == "{}"


def test_a_live_writers_temporary_is_never_removed(tmp_path):
    # A slow writer (an hour into its work) still holds the lock of its temporary file.
    with atomic_writer(tmp_path / "big.npz") as file:
        file.write(b"partial")
        [live] = [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
        then = time.time() - 3 * STALE_SECONDS
        os.utime(live, (then, then))
        assert remove_stale_temporaries(tmp_path) == []
        atomic_write_text(tmp_path / "other.json", "{}")  # another write into the folder
        assert live.exists()
        file.write(b" and the rest")
    assert (tmp_path / "big.npz").read_bytes() == b"partial and the rest"
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_a_locked_old_temporary_of_another_process_is_kept(tmp_path):
    path = _temporary(tmp_path, ".x.json.a1b2c3d4.tmp", 2 * STALE_SECONDS)
    descriptor = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(descriptor, fcntl.LOCK_EX)
        assert remove_stale_temporaries(tmp_path) == []
        assert path.exists()
    finally:
        os.close(descriptor)
    assert remove_stale_temporaries(tmp_path) == [path]


def test_text_is_utf8_and_permissions_can_be_kept(tmp_path):
    target = tmp_path / "s.cpm"
    atomic_write_text(target, "skill é\n", permissions=0o640)
    assert target.read_bytes() == "skill é\n".encode()
    assert stat.S_IMODE(target.stat().st_mode) == 0o640


def test_files_written_together_replace_nothing_when_one_fails(tmp_path, monkeypatch):
    (tmp_path / "a").write_bytes(b"old a")
    (tmp_path / "b").write_bytes(b"old b")
    real = os.fsync
    calls = []

    def failing(fd):
        calls.append(fd)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return real(fd)

    monkeypatch.setattr(os, "fsync", failing)
    with pytest.raises(OSError):
        atomic_write_files([(tmp_path / "a", b"new a"), (tmp_path / "b", b"new b")])
    monkeypatch.undo()
    assert (tmp_path / "a").read_bytes() == b"old a" and (tmp_path / "b").read_bytes() == b"old b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b"]
    atomic_write_files([(tmp_path / "a", b"new a"), (tmp_path / "b", b"new b")])
    assert (tmp_path / "a").read_bytes() == b"new a" and (tmp_path / "b").read_bytes() == b"new b"


def test_safetensors_shapes_reads_the_header_only():
    import torch
    from safetensors.torch import save

    blob = save({"w": torch.zeros(3, 4), "b": torch.zeros(4)})
    assert safetensors_shapes(blob) == {"w": (3, 4), "b": (4,)}
    for bad in (b"", b"\xff" * 16, blob[:20]):
        with pytest.raises(ValueError):
            safetensors_shapes(bad)
