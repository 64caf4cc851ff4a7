"""``cpmlang check``, ``cpmlang fmt`` and ``cpmlang primitives`` through ``cpmlang.cli.main``."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from cpmlang.cli import main

from .conftest import REPO, SHIPPED

BAD = """\
skill bad(F, A) {
    algn(rim(F), rim(A))
    tilt(bdy(F), body(A))
}
"""


def run(capsys, *argv: str) -> tuple[int, str, str]:
    status = main(list(argv))
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return status, out, err


def test_check_shipped_skills(capsys, in_repo):
    status, out, err = run(capsys, "check", *[f"skills/{p.name}" for p in SHIPPED])
    assert status == 0 and err == ""
    assert "skill pour(F, A)" in out and "skill safe_place(F, A)" in out
    assert "facing_up(handle(F), body(A))  weight 1  optional  skills/pour.cpm:6:5" in out


def test_check_a_directory_and_json(capsys, in_repo):
    status, out, _ = run(capsys, "check", "--json", "skills")
    assert status == 0
    graphs = json.loads(out)
    assert {g["skill"] for g in graphs} >= {"pour", "safe_place", "pour_no_handle"}


def test_check_reports_every_error_of_every_file(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.cpm").write_text(BAD)
    (tmp_path / "syntax.cpm").write_text("skill s(F, A) {\n    align(rim(F), rim(A)\n}\n")
    (tmp_path / "good.cpm").write_text("skill good(F, A) { align(rim(F), rim(A)) }\n")
    status, out, err = run(capsys, "check", "bad.cpm", "syntax.cpm", "good.cpm", "missing.cpm")
    assert status == 1
    assert "skill good(F, A)" in out  # good files still print
    assert "bad.cpm:2:5: unknown relation 'algn'; did you mean 'align'?" in err
    assert "bad.cpm:3:10: unknown part 'bdy'; did you mean 'body'?" in err
    assert " 3 |     tilt(bdy(F), body(A))\n   |          ^^^" in err
    assert "syntax.cpm:2:25: missing ')' to close the constraint" in err
    assert "missing.cpm: no such file" in err
    assert err.rstrip().endswith("4 errors")


def test_check_non_utf8_and_directory_without_skills(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "latin1.cpm").write_bytes(b'skill s(F, A) { "caf\xe9" align(rim(F), rim(A)) }')
    status, _, err = run(capsys, "check", "latin1.cpm")
    assert status == 1 and "latin1.cpm: not valid UTF-8" in err
    (tmp_path / "empty").mkdir()
    status, _, err = run(capsys, "check", "empty")
    assert status == 1 and "empty: a directory without .cpm files" in err


@pytest.mark.skipif(sys.platform == "win32" or __import__("os").geteuid() == 0, reason="root reads anything")
def test_check_unreadable_file(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "secret.cpm"
    path.write_text(BAD)
    path.chmod(0)
    status, _, err = run(capsys, "check", "secret.cpm")
    assert status == 1 and "permission denied" in err


def test_check_bad_primitive_spec_is_a_clean_error(capsys, tmp_path, monkeypatch, in_repo):
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "spec.yaml").write_text("name: broken\n")
    monkeypatch.setenv("CPMLANG_PRIMITIVES", str(tmp_path))
    status, _, err = run(capsys, "check", "skills/pour.cpm")
    assert status == 1 and "spec.yaml: missing key 'description'" in err


def test_fmt_prints_checks_and_writes(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    messy = "skill s(F,A){align(rim(F),rim(A))  weight 2 # c\n}"
    (tmp_path / "s.cpm").write_text(messy)
    canonical = "skill s(F, A) {\n    align(rim(F), rim(A)) weight 2.0  # c\n}\n"

    status, out, _ = run(capsys, "fmt", "s.cpm")
    assert status == 0 and out == canonical
    assert (tmp_path / "s.cpm").read_text() == messy  # printing does not write

    status, out, err = run(capsys, "fmt", "--check", "--diff", "s.cpm")
    assert status == 1 and "would reformat s.cpm" in err and "+    align(rim(F), rim(A)) weight 2.0  # c" in out

    status, _, err = run(capsys, "fmt", "--write", "s.cpm")
    assert status == 0 and "reformatted s.cpm" in err
    assert (tmp_path / "s.cpm").read_text() == canonical

    status, out, err = run(capsys, "fmt", "--check", "s.cpm")
    assert (status, out, err) == (0, "", "")


def test_fmt_shipped_skills_are_formatted(capsys, in_repo):
    status, _, err = run(capsys, "fmt", "--check", "skills")
    assert status == 0, err


def test_fmt_syntax_error(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.cpm").write_text("skill s(F, A) {\n    align(rim(F), )\n}\n")
    status, _, err = run(capsys, "fmt", "--write", "s.cpm")
    assert status == 1 and "s.cpm:2:19: missing argument" in err
    assert (tmp_path / "s.cpm").read_text().startswith("skill s(F, A) {\n    align(rim(F), )")


def test_fmt_check_and_write_exclude_each_other(capsys):
    with pytest.raises(SystemExit) as caught:
        main(["fmt", "--check", "--write", "x.cpm"])
    assert caught.value.code == 2


def test_primitives(capsys):
    status, out, _ = run(capsys, "primitives")
    assert status == 0
    lines = out.splitlines()
    assert lines[-1].startswith("tilt: also a model of 3 key poses (") and lines[-1].endswith("keyposes-3)")
    lines = lines[:-1]
    assert [line.split("(")[0] for line in lines] == [
        "above",
        "align",
        "clear",
        "contain",
        "facing_up",
        "level",
        "place",
        "tilt",
        "touch",
        "upright",
    ]
    assert all(("not trained" in line) or ("  trained  " in line) or ("  analytic  " in line) for line in lines)
    assert all("  shipped  " in line for line in lines)


def test_primitives_show_where_each_comes_from(capsys, tmp_path, monkeypatch):
    monkeypatch.delenv("CPMLANG_PRIMITIVES", raising=False)
    monkeypatch.setenv("CPMLANG_HOME", str(tmp_path))
    (tmp_path / "primitives" / "align").mkdir(parents=True)
    (tmp_path / "primitives" / "align" / "spec.yaml").write_text(
        "name: align\ndescription: My align.\nsignature: [function, anchor]\n"
    )
    status, out, _ = run(capsys, "primitives")
    assert status == 0
    [mine] = [line for line in out.splitlines() if line.startswith("align(")]
    assert "not trained" in mine and "  user  " in mine and "My align." in mine
    assert "hidden: align (shipped, " in out and "by user (" in out
    status, out, _ = run(capsys, "primitives", "--json")
    assert [e["origin"] for e in json.loads(out) if e["name"] == "align"] == ["user"]


def test_no_primitives_is_an_error(capsys, tmp_path):
    status, _, err = run(capsys, "primitives", "--root", str(tmp_path))
    assert status == 1 and "no primitives found" in err


def test_primitives_json_and_root(capsys, tmp_path):
    (tmp_path / "stack").mkdir()
    (tmp_path / "stack" / "spec.yaml").write_text(
        "name: stack\ndescription: Stack F on A.\nsignature: [function, anchor]\nmodel: {config: small}\n"
    )
    status, out, _ = run(capsys, "primitives", "--json", "--root", str(tmp_path))
    assert status == 0
    [entry] = [e for e in json.loads(out) if e["name"] == "stack"]
    assert entry["trained"] is False and entry["signature"] == ["function", "anchor"]


@pytest.mark.parametrize("command", ["check", "fmt", "primitives"])
def test_help(capsys, command):
    with pytest.raises(SystemExit) as caught:
        main([command, "--help"])
    assert caught.value.code == 0
    assert f"usage: cpmlang {command}" in capsys.readouterr().out


def test_cpmlang_check_imports_no_mesh_or_simulator():
    """``cpmlang check`` learns the part names from the catalogue alone (cpmlang.objects is lazy)."""
    code = (
        "import sys\n"
        "from cpmlang.cli import main\n"
        "assert main(['check', 'skills/pour.cpm']) == 0\n"
        "heavy = [m for m in ('torch', 'pybullet', 'lightning', 'manifold3d', 'trimesh') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
        "assert 'cpmlang.objects.catalog' in sys.modules and 'cpmlang.objects.geometry' not in sys.modules\n"
    )
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_language_commands_import_no_torch():
    """The commands themselves (not the other command groups) stay light."""
    code = (
        "import argparse, sys\n"
        "from cpmlang.cli import lang_commands\n"
        "parser = argparse.ArgumentParser(prog='cpmlang')\n"
        "lang_commands.register(parser.add_subparsers())\n"
        "for argv in (['check', 'skills'], ['fmt', '--check', 'skills'], ['primitives']):\n"
        "    args = parser.parse_args(argv)\n"
        "    assert args.func(args) == 0, argv\n"
        "heavy = [m for m in ('torch', 'pybullet', 'lightning', 'manifold3d', 'trimesh') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
