"""The Python API re-exported at the package top (``cpmlang.run``, ``make_scene``, ``evaluate``)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import cpmlang
from cpmlang.errors import CpmError


@pytest.mark.slow  # end to end; CI runs it, `-m "not slow"` skips it
def test_the_readme_example_runs_on_the_shipped_primitives(tmp_path):
    scene = cpmlang.make_scene("mug", "bowl", seed=0)
    result = cpmlang.run("pour", scene, samples=2, seed=0)
    assert result.poses.shape == (2, 2, 4, 4)
    trials = cpmlang.evaluate(scene, result)
    assert len(trials) == 2 and all(0.0 <= t.score <= 100.0 for t in trials)

    # the same through files: a scene path, the trajectory file `cpmlang run` writes
    from cpmlang.compose.pipeline import trajectory_document
    from cpmlang.trajectory import save_trajectory_document

    cpmlang.save_scene(scene, tmp_path / "scene.npz")
    from cpmlang.paths import skills_dir

    again = cpmlang.run(skills_dir() / "pour.cpm", tmp_path / "scene.npz", samples=2, seed=0)
    np.testing.assert_allclose(again.poses, result.poses)  # same seed, same samples
    save_trajectory_document(trajectory_document(result, scene, "pour.cpm", "scene.npz"), tmp_path / "traj.json")
    from_file = cpmlang.evaluate(tmp_path / "scene.npz", cpmlang.load_trajectory(tmp_path / "traj.json"))
    assert [t.score for t in from_file] == [t.score for t in trials]
    assert len(cpmlang.evaluate(scene, result.poses[0], task="pour")) == 1  # one (2, 4, 4) trajectory


def test_bad_input_is_a_clear_error():
    scene = cpmlang.make_scene("mug", "bowl", seed=0)
    with pytest.raises(CpmError, match="no shipped skill of that name .*shipped: .*pour"):
        cpmlang.run("pur", scene)
    with pytest.raises(CpmError, match="samples must be a whole number of at least 1"):
        cpmlang.run("pour", scene, samples=0)
    with pytest.raises(AttributeError, match="no attribute 'rn'"):
        cpmlang.rn  # noqa: B018


def test_import_cpmlang_loads_no_torch():
    code = (
        "import sys, cpmlang; assert 'torch' not in sys.modules and 'pybullet' not in sys.modules; print(sorted(cpmlang.__all__))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "run" in done.stdout and "evaluate" in done.stdout
