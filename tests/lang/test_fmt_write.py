"""`cpmlang fmt --write` replaces a file atomically: a failed write leaves the old text whole,
the file keeps its permissions, and a symbolic link stays a link."""

from __future__ import annotations

import os
import stat

import pytest

from cpmlang.cli import main

MESSY = "skill s(F,A){align(rim(F),rim(A))  weight 2 # c\n}"
CANONICAL = "skill s(F, A) {\n    align(rim(F), rim(A)) weight 2.0  # c\n}\n"


def test_fmt_write_is_atomic_and_keeps_permissions(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    skill = tmp_path / "s.cpm"
    skill.write_text(MESSY)
    skill.chmod(0o600)
    real = os.fsync

    def full_disk(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", full_disk)
    assert main(["fmt", "--write", "s.cpm"]) == 1
    err = capsys.readouterr().err
    assert "s.cpm: cannot be rewritten (No space left on device)" in err and "Traceback" not in err
    assert skill.read_text() == MESSY  # the old text, whole
    assert [p.name for p in tmp_path.iterdir()] == ["s.cpm"]  # no temporary file left
    monkeypatch.setattr(os, "fsync", real)
    assert main(["fmt", "--write", "s.cpm"]) == 0
    assert skill.read_text() == CANONICAL
    assert stat.S_IMODE(skill.stat().st_mode) == 0o600


def test_fmt_write_through_a_symbolic_link(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "real.cpm").write_text(MESSY)
    (tmp_path / "link.cpm").symlink_to("real.cpm")
    assert main(["fmt", "--write", "link.cpm"]) == 0
    assert (tmp_path / "link.cpm").is_symlink()
    assert (tmp_path / "real.cpm").read_text() == CANONICAL


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write any file")
def test_fmt_write_leaves_a_read_only_file_alone(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    skill = tmp_path / "s.cpm"
    skill.write_text(MESSY)
    skill.chmod(0o444)
    assert main(["fmt", "--write", "s.cpm"]) == 1
    assert "s.cpm: cannot be rewritten (Permission denied)" in capsys.readouterr().err
    assert skill.read_text() == MESSY
