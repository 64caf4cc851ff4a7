"""A non-editable install carries the shipped skills, primitives and weights: `cpmlang demo` works
from any directory (CI also installs the wheel into a fresh venv, `.ci/run`)."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # builds a wheel and runs the demo from it; `-m "not slow"` skips it

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed_wheel(tmp_path_factory) -> Path:
    """The project built as a wheel and unpacked (what pip would install) into a folder."""
    out = tmp_path_factory.mktemp("wheel")
    done = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(out), str(REPO)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if done.returncode != 0 and "No module named pip" in done.stderr:
        pytest.skip("pip is not installed in this environment")
    assert done.returncode == 0, done.stderr[-2000:]
    [wheel] = out.glob("cpmlang-*.whl")
    target = out / "site"
    with zipfile.ZipFile(wheel) as archive:
        names = archive.namelist()
        archive.extractall(target)
    for shipped in (
        "skills/pour.cpm",
        "primitives/align/model.safetensors",
        "primitives/align/spec.yaml",
        "weights/segmenter/model.safetensors",
    ):
        assert f"cpmlang/_shipped/{shipped}" in names
    return target


def test_demo_runs_from_the_wheel_in_another_directory(installed_wheel, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(installed_wheel), "OMP_NUM_THREADS": "1"}
    where = subprocess.run(
        [sys.executable, "-c", "import cpmlang.paths as p; print(p.shipped_dir('primitives'))"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        check=True,
    )
    assert Path(where.stdout.strip()) == installed_wheel / "cpmlang" / "_shipped" / "primitives"
    done = subprocess.run(
        [sys.executable, "-m", "cpmlang", "demo"], capture_output=True, text=True, cwd=tmp_path, env=env, timeout=300
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "simulated the rank-0 pour in PyBullet: score" in done.stdout
    assert (tmp_path / "demo" / "pour.png").is_file()
