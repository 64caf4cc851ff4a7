"""The command line's edge, as a user meets it: bad values are usage errors, never tracebacks.

Each case runs the command line's ``main`` in this process (what ``python -m cpmlang`` calls),
with its own stdout, stderr and working folder, and asserts the exit code and the message; an
uncaught exception fails the test. The entry point itself (``python -m cpmlang``: its exit
status and a closed pipe) is checked in a real subprocess.
"""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cpmlang import __version__
from cpmlang.files import atomic_write_text

REPO = Path(__file__).resolve().parents[2]
POUR = str(REPO / "skills" / "pour.cpm")


def cpmlang(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """``cpmlang ARGS`` in this process: its exit status, stdout and stderr."""
    import torch

    from cpmlang.cli import main

    out, err = io.StringIO(), io.StringIO()
    folder, threads = os.getcwd(), torch.get_num_threads()  # --threads must not leak into later tests
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                status = main(list(args))
            except SystemExit as exit:  # argparse's usage errors and --version
                status = exit.code if isinstance(exit.code, int) else int(exit.code is not None)
    finally:
        os.chdir(folder)
        torch.set_num_threads(threads)
    return subprocess.CompletedProcess(args, status, out.getvalue(), err.getvalue())


def test_python_m_cpmlang_is_the_command_line():
    done = subprocess.run([sys.executable, "-m", "cpmlang", "rn"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "did you mean 'run'?" in done.stderr and "Traceback" not in done.stderr


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Path:
    from cpmlang.scene import save_scene
    from cpmlang.sim import make_scene

    path = tmp_path_factory.mktemp("scene") / "scene.npz"
    save_scene(make_scene("mug", "bowl", 0), path)
    return path


def test_version():
    done = cpmlang("--version")
    assert done.returncode == 0 and done.stdout.strip() == f"cpmlang {__version__}"


def test_a_mistyped_command_gets_a_suggestion():
    done = cpmlang("rn")
    assert done.returncode == 2 and "invalid choice: 'rn'" in done.stderr and "did you mean 'run'?" in done.stderr


@pytest.mark.parametrize(
    "args, message",
    [
        (["--samples", "0"], "argument --samples: must be between 1 and 1000, got 0"),
        (["--samples", "-1"], "argument --samples: must be between 1 and 1000, got -1"),
        (["--samples", "1000000"], "argument --samples: must be between 1 and 1000, got 1000000"),
        (["--samples", "five"], "argument --samples: expected an integer, got 'five'"),
        (["--steps", "0"], "argument --steps: must be at least 1, got 0"),
        (["--seed", "-1"], "argument --seed: must be between 0 and 4294967295, got -1"),
        (["--threads", "0"], "argument --threads: must be at least 1, got 0"),
        (["--sampl", "3"], "unrecognized arguments: --sampl"),  # no prefix matching of options
    ],
)
def test_bad_run_arguments_are_usage_errors(scene, args, message):
    done = cpmlang("run", POUR, "--scene", str(scene), *args)
    assert done.returncode == 2 and message in done.stderr


def test_an_abbreviated_option_is_not_taken_for_the_full_one(scene):
    done = cpmlang("run", POUR, "--scen", str(scene))
    assert done.returncode == 2 and "--scene" in done.stderr


def test_too_many_steps_name_the_limit(scene, tmp_path):
    done = cpmlang("run", POUR, "--scene", str(scene), "--steps", "500", "--out", str(tmp_path / "t.json"))
    assert done.returncode == 1 and "500 steps asked" in done.stderr and "ask for 1 to 200 (--steps)" in done.stderr


def test_outputs_never_overwrite_inputs(scene):
    before = scene.read_bytes()
    for option in ("--out", "--save-scene", "--render"):
        done = cpmlang("run", POUR, "--scene", str(scene), option, str(scene))
        assert done.returncode == 1 and f"{option} {scene}: that is an input of this command" in done.stderr
    assert scene.read_bytes() == before


def test_a_bad_export_suffix_fails_before_sampling(scene, tmp_path):
    done = cpmlang("run", POUR, "--scene", str(scene), "--export", str(tmp_path / "x.obj"))
    assert done.returncode == 1 and "expected a file ending in .glb or .gltf" in done.stderr
    assert "samples in" not in done.stdout


def test_demo_reports_a_file_in_the_way(tmp_path):
    (tmp_path / "demo").write_text("mine")
    done = cpmlang("demo", cwd=tmp_path)
    assert done.returncode == 1 and "demo: exists and is not a folder" in done.stderr
    assert (tmp_path / "demo").read_text() == "mine"


def test_a_closed_pipe_ends_quietly():
    """``cpmlang check --json skills | head``: the reader leaves before the output is written."""
    process = subprocess.Popen(
        [sys.executable, "-m", "cpmlang", "check", "--json", str(REPO / "skills")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    process.stdout.close()  # before the command has written anything
    _, err = process.communicate(timeout=60)
    assert process.returncode == 141 and err == b""


def test_written_files_respect_the_umask(tmp_path):
    previous = os.umask(0o027)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
    finally:
        os.umask(previous)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o640


@pytest.mark.slow  # subprocesses; CI runs it, `-m "not slow"` skips it
@pytest.mark.parametrize("delay", [0.15, 0.25, 0.4, 0.6])  # past the interpreter's own start-up
def test_ctrl_c_while_starting_is_quiet(delay):
    """Ctrl-C while the package and the command modules load (a loaded machine makes that
    seconds long) ends as Ctrl-C during the work does: status 130, no traceback. (Before the
    first line of ``cpmlang/__main__.py`` runs, Python's own start-up may still print one.)"""
    import signal
    import time

    process = subprocess.Popen(
        [sys.executable, "-m", "cpmlang", "check", str(REPO / "skills")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    time.sleep(delay)
    os.killpg(process.pid, signal.SIGINT)
    _, err = process.communicate(timeout=60)
    assert b"Traceback" not in err
    # 0: it had finished; -SIGINT: the signal came while the interpreter was exiting, quietly
    assert process.returncode in (0, 130, -signal.SIGINT), err


@pytest.mark.parametrize("status", [130, 3])
def test_the_process_exit_keeps_its_status_and_runs_the_atexit_handlers(tmp_path, status):
    """:func:`cpmlang.cli.exit_process` after Ctrl-C leaves the interpreter's shutdown out (it
    could turn 130 into death by SIGINT), but not the atexit handlers or the buffered output."""
    code = (
        "import atexit, pathlib, sys\n"
        "from cpmlang.cli import exit_process\n"
        f"atexit.register(lambda: pathlib.Path({str(tmp_path / 'ran')!r}).write_text('yes'))\n"
        "sys.stdout.write('buffered')\n"
        f"exit_process({status})\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=60)
    assert done.returncode == status, done.stderr
    assert done.stdout == b"buffered"
    assert (tmp_path / "ran").read_text() == "yes"
