"""Skill files that are not files or too big, and error reports that stay linear in their size."""

from __future__ import annotations

import bisect
import os
import subprocess
import sys

import pytest

from cpmlang.cli import main
from cpmlang.lang import errors as lang_errors
from cpmlang.lang import trivia
from cpmlang.lang.errors import SkillCheckError, SkillErrors, SkillFileError, raise_if_any
from cpmlang.lang.loader import MAX_SKILL_BYTES, read_source
from cpmlang.lang.syntax import Span

from .conftest import REPO


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_a_fifo_is_refused_without_waiting_for_a_writer(tmp_path):
    fifo = tmp_path / "pipe.cpm"
    os.mkfifo(fifo)
    # In a child process, so that a regression fails on the timeout instead of hanging the suite.
    done = subprocess.run(
        [sys.executable, "-m", "cpmlang", "check", str(fifo)], capture_output=True, text=True, timeout=60, cwd=REPO
    )
    assert done.returncode == 1
    assert "not a regular file (a FIFO, socket or device?), not a skill file" in done.stderr
    assert "Traceback" not in done.stderr


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="needs /dev/zero")
def test_dev_zero_is_refused(capsys):
    assert main(["check", "/dev/zero"]) == 1
    err = capsys.readouterr().err
    assert "/dev/zero: not a regular file" in err and "Traceback" not in err


def test_a_directory_and_a_file_over_1_mib(tmp_path, capsys):
    with pytest.raises(SkillFileError, match="is a directory"):
        read_source(tmp_path)
    big = tmp_path / "big.cpm"
    big.write_text("skill big(F, A) {\n" + "# " + "x" * MAX_SKILL_BYTES + "\n}\n")
    assert MAX_SKILL_BYTES == 1 << 20
    assert main(["check", str(big)]) == 1
    err = capsys.readouterr().err
    assert f"{big}: larger than 1048576 bytes (1 MiB), the limit for a skill file" in err and "Traceback" not in err
    just = tmp_path / "just.cpm"
    just.write_bytes(b"skill s(F, A) { align(rim(F), rim(A)) }\n".ljust(MAX_SKILL_BYTES, b" "))
    assert read_source(just).startswith("skill s")


def _skill(count: int, line: str) -> str:
    return "skill big(F, A) {\n" + "\n".join([f"    {line}"] * count) + "\n}\n"


def test_rendering_20k_errors_is_linear():
    source = _skill(20_000, "align(rim(F), rim(A))")
    spans = [Span("big.cpm", line, 5, line, 26) for line in range(2, 20_002)]  # each constraint's line
    errors = [SkillCheckError("duplicate constraint", span, source=source) for span in spans]
    lang_errors._lines.cache_clear()
    with pytest.raises(SkillErrors) as error:
        raise_if_any(errors)
    text = error.value.render()
    # Splitting the 500 kB source for each of the 3 x 20 000 renderings took minutes: it is split once.
    assert lang_errors._lines.cache_info().misses == 1
    assert text.endswith("\n\n20000 errors") and text.count("align(rim(F), rim(A))") == 20_000


def test_check_of_many_errors_exits_1(tmp_path, capsys):
    path = tmp_path / "dup.cpm"
    path.write_text(_skill(2_000, "alignn(rim(F), rim(A))"))
    lang_errors._lines.cache_clear()
    lang_errors._did_you_mean.cache_clear()
    assert main(["check", str(path)]) == 1
    # One split of the file, one suggestion computed for the 2000 identical slips.
    assert lang_errors._lines.cache_info().misses <= 1 and lang_errors._did_you_mean.cache_info().misses <= 2
    err = capsys.readouterr().err
    assert "2000 errors" in err and err.count("did you mean 'align'?") == 2000 and "Traceback" not in err


@pytest.mark.slow
@pytest.mark.parametrize("line", ["align(rim(F), rim(A))", "alignn(rim(F), rim(A))", "align(rimm(F), rim(A))"])
def test_check_of_20k_constraints_with_errors(tmp_path, capsys, line):
    path = tmp_path / "big.cpm"
    path.write_text(_skill(20_000, line))
    lang_errors._lines.cache_clear()
    assert main(["check", str(path)]) == 1
    assert lang_errors._lines.cache_info().misses <= 1  # the 20 000 reports share one split of the file
    assert "Traceback" not in capsys.readouterr().err


@pytest.mark.slow
def test_formatting_a_20k_line_commented_skill_is_linear(monkeypatch):
    """Comments are attached by bisection; comparing each with every statement took minutes."""
    from cpmlang.lang import format_skill, parse

    body = "".join(f"    # note {i}\n    align(rim(F), rim(A)) weight {i + 1}.0  # trailing {i}\n" for i in range(10_000))
    source = "# a skill\nskill big(F, A) {\n" + body + "}\n# the end\n"
    searches = 0

    def counted_bisect(*args, **kwargs):
        nonlocal searches
        searches += 1
        return bisect.bisect_right(*args, **kwargs)

    monkeypatch.setattr(trivia, "bisect_right", counted_bisect)
    formatted = format_skill(parse(source))
    # The quadratic attachment compared every comment with every statement (2 minutes); now each
    # of the 20 002 comments finds its place by two bisections.
    assert searches <= 2 * 20_002
    assert formatted == source
