"""Demonstrations of three key poses, end to end: the expert's middle waypoint, the dataset,
the examples, a primitive's three-pose model beside its two-pose one, and a ``keyposes 3`` run."""

import numpy as np
import pytest

from cpmlang.data.examples import build_examples, skill_graphs
from cpmlang.data.generate import generate_dataset, load_demonstrations
from cpmlang.data.splits import write_splits
from cpmlang.errors import CpmError
from cpmlang.paths import skills_dir

SHARD = 2


@pytest.fixture(scope="module")
def three_pose_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("data3")
    generate_dataset("safe_place", 3 * SHARD, root, workers=1, shard_size=SHARD, progress=False, keyposes=3)
    demos = load_demonstrations(root)
    write_splits(demos, root)
    build_examples(demos, skill_graphs(skills_dir()), root)
    return root


def test_demonstrations_keep_the_experts_middle_waypoint(three_pose_data):
    demos = load_demonstrations(three_pose_data)
    assert demos and all(d.poses.shape == (3, 4, 4) for d in demos)
    for demo in demos:  # a placement descends straight: the middle lies between start and end
        start, middle, end = demo.poses[:, 2, 3]
        assert start > middle > end
        np.testing.assert_allclose(demo.poses[1, :2, 3], demo.poses[2, :2, 3], atol=1e-12)
    examples = np.load(three_pose_data / "examples" / "contain.npz")
    assert examples["poses"].shape[1:] == (3, 4, 4)


def test_a_dataset_holds_one_number_of_key_poses(three_pose_data):
    with pytest.raises(CpmError, match="keyposes=3, this run asks for 2"):
        generate_dataset("safe_place", 4 * SHARD, three_pose_data, workers=1, shard_size=SHARD, progress=False)


def test_three_pose_models_train_beside_the_two_pose_ones_and_run(three_pose_data, tmp_path):
    from cpmlang.compose.pipeline import run_skill, trajectory_document
    from cpmlang.lang import load_skill
    from cpmlang.models.io import load_primitive
    from cpmlang.models.train import train_primitive
    from cpmlang.registry import Registry
    from cpmlang.trajectory import load_trajectory

    common = {"data_dir": three_pose_data, "config": "tiny", "max_steps": 3, "progress": False, "threads": 1}
    three = train_primitive("contain", run_dir=tmp_path / "run3", **common)
    assert three.out_dir.name == "keyposes-3"  # beside the user's two-pose contain, not over it
    assert load_primitive(three.out_dir).config.num_poses == 3
    assert Registry.discover().keyposes_model("contain", 3) == three.out_dir
    assert Registry.discover().keyposes_model("contain", 4) is None
    two = train_primitive("contain", run_dir=tmp_path / "run2", out_dir=tmp_path / "two", keyposes=2, **common)
    assert load_primitive(two.out_dir).config.num_poses == 2

    skill = tmp_path / "place3.cpm"
    skill.write_text(
        'skill place3(F, A) {\n    "Place F into A through the pose where it enters."\n    keyposes 3\n'
        "    contain(head(F), body(A))\n    touch(tip(F), bottom(A))\n"
        "    above(tip(F), rim(A)) at middle by 0.005\n}\n"
    )
    graph = load_skill(skill)
    assert graph.keyposes == 3
    scene = load_demonstrations(three_pose_data)[0].to_scene()
    result = run_skill(graph, scene, num_samples=3, seed=0, steps=4)
    assert result.poses.shape == (3, 3, 4, 4)
    models = {term.relation: term.primitive.config.num_poses for term in result.sampler.terms}
    assert models == {"contain": 3, "touch": 2} and result.sampler.diffused == 3
    document = trajectory_document(result, scene, str(skill), "scene.npz")
    waypoints = np.asarray(document["samples"][0]["waypoints"])
    assert len(waypoints) == 39 and np.allclose(waypoints[19], result.poses[0, 1])
    path = tmp_path / "traj.json"
    import json

    path.write_text(json.dumps(document))
    assert load_trajectory(path).samples[0].poses.shape == (3, 4, 4)
    document["samples"][1]["poses"] = document["samples"][1]["poses"][::2]  # a sample of two key poses
    path.write_text(json.dumps(document))
    with pytest.raises(CpmError, match=r"samples\[1\]\.poses.*\(3, 4, 4\)"):
        load_trajectory(path)
