"""Where a result came from: the commit, marked dirty by changed inputs, not by the results."""

import shutil
import subprocess

import pytest

from cpmlang.provenance import git_commit


@pytest.mark.skipif(shutil.which("git") is None, reason="needs git")
def test_a_changed_result_file_does_not_mark_the_commit_dirty_a_changed_source_does(tmp_path):
    def git(*args):
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "robot.md").write_text("old\n")
    (tmp_path / "module.py").write_text("x = 1\n")
    git("add", "-A")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "init")
    clean = git_commit(tmp_path, mark_dirty=True)
    assert clean and not clean.endswith("-dirty")
    (tmp_path / "results" / "robot.md").write_text("new\n")  # a benchmark rewriting its report
    (tmp_path / "untracked.txt").write_text("")
    assert git_commit(tmp_path, mark_dirty=True) == clean
    (tmp_path / "module.py").write_text("x = 2\n")
    assert git_commit(tmp_path, mark_dirty=True) == clean + "-dirty"
