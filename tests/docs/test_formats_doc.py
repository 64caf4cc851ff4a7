"""docs/formats.md, the users' reference for the file formats, against the code.

Its Python examples run as written (each block on its own, in an empty working directory), and
every scene key and trajectory key the code reads or writes is named in it.
"""

from __future__ import annotations

import json
import re
from types import SimpleNamespace

import numpy as np
import pytest

from cpmlang.paths import REPO_ROOT

DOC = REPO_ROOT / "docs" / "formats.md"
TEXT = DOC.read_text(encoding="utf-8")


def _blocks(language: str) -> list[str]:
    return re.findall(rf"^```{language}\n(.*?)^```", TEXT, flags=re.S | re.M)


PYTHON_BLOCKS = _blocks("python")


def test_the_doc_has_python_examples():
    assert len(PYTHON_BLOCKS) >= 2  # the scene file and the raw cloud


@pytest.mark.parametrize("index", range(len(PYTHON_BLOCKS)))
def test_python_examples_run(index, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code = compile(PYTHON_BLOCKS[index], f"{DOC}:python block {index}", "exec")
    exec(code, {"__name__": "__formats_doc__"})
    assert capsys.readouterr().out  # each example shows its result


def test_the_scene_example_writes_a_scene_that_loads(tmp_path, monkeypatch):
    from cpmlang.scene import load_scene

    monkeypatch.chdir(tmp_path)
    block = next(b for b in PYTHON_BLOCKS if "load_scene" in b)
    exec(compile(block, f"{DOC}:scene example", "exec"), {})
    scene = load_scene(tmp_path / "scene.npz")
    assert scene.anchor.part_names and scene.function.part_names


def _written_scene_keys(tmp_path) -> tuple[set[str], set[str]]:
    """(required, all) keys of a scene file cpmlang writes; required: refused as missing when removed
    (one key of a pair, such as the mesh's, is refused for another reason)."""
    from cpmlang.scene import SceneError, load_scene, save_scene
    from cpmlang.sim import make_scene

    path = tmp_path / "scene.npz"
    save_scene(make_scene("mug", "bowl", 0), path)
    with np.load(path) as archive:
        data = dict(archive)
    required = set()
    for key in data:
        np.savez(tmp_path / "without.npz", **{k: v for k, v in data.items() if k != key})
        try:
            load_scene(tmp_path / "without.npz")
        except SceneError as error:
            assert f"'{key}'" in str(error)
            if f"missing key '{key}'" in str(error):
                required.add(key)
    return required, set(data)


def test_every_scene_key_is_documented(tmp_path):
    from cpmlang.scene import ROLES

    required, written = _written_scene_keys(tmp_path)
    assert required == {f"{role}_{name}" for role in ROLES for name in ("points", "part_names", "part_masks")}
    for key in sorted(required):
        assert f"`{key}`" in TEXT, f"required scene key {key} is not in {DOC}"
    for key in sorted(written):  # optional keys are listed once, for the anchor
        assert f"`{key}`" in TEXT or f"`{key.replace('function_', 'anchor_', 1)}`" in TEXT, f"scene key {key} is not in {DOC}"


def _written_trajectory_document(tmp_path) -> dict:
    """A document as ``cpmlang run`` writes it, built by the code that writes it."""
    from cpmlang.compose.pipeline import RunResult, trajectory_document
    from cpmlang.lang import load_skill, select_constraints
    from cpmlang.scene import ObjectObservation, Scene
    from cpmlang.trajectory import TrajectoryFile

    graph = load_skill(REPO_ROOT / "skills" / "pour.cpm")
    points = np.random.default_rng(0).normal(size=(20, 3)).astype(np.float32)
    masks = np.ones((20, 2), bool)
    scene = Scene(ObjectObservation(points, ["rim", "body"], masks), ObjectObservation(points, ["rim", "body"], masks))
    used, dropped = select_constraints(graph, scene.function.part_names, scene.anchor.part_names)
    primitive = SimpleNamespace(relation="align", directory=tmp_path, info={"weights": {"sha256": "ab" * 32}})
    sampler = SimpleNamespace(terms=[SimpleNamespace(relation="align", primitive=primitive)])
    result = RunResult(
        graph,
        used,
        dropped,
        sampler,
        np.tile(np.eye(4), (1, 2, 1, 1)),
        np.zeros(1),
        0.0,
        {"name": "ddpm", "steps": 200, "seed": 0},
    )
    document = trajectory_document(result, scene, "skills/pour.cpm", "scene.npz")
    TrajectoryFile.from_document(document)  # a valid document
    return document


def test_every_trajectory_key_is_documented(tmp_path):
    document = _written_trajectory_document(tmp_path)
    for key in document:
        assert f"`{key}`" in TEXT, f"trajectory key {key} is not in {DOC}"
    example = next(json.loads(b) for b in _blocks("json") if '"samples"' in b)
    assert list(example) == list(document)  # the example shows the keys in the written order
    assert example["format_version"] == document["format_version"]
    for name in ("primitives", "constraints", "samples"):  # and the keys of their entries
        assert set(example[name][0]) == set(document[name][0]), name


def test_the_doc_stands_on_its_own():
    assert "DESIGN" not in TEXT
