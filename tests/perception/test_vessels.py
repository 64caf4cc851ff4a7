"""A container's handle from its geometry (issue 14): the points outside its wall."""

import numpy as np
import pytest

from cpmlang.errors import CpmError
from cpmlang.objects import generate, sample_points
from cpmlang.objects.catalog import PART_NAMES
from cpmlang.perception.segmenter import _apply_handle_rule
from cpmlang.perception.vessels import handle_outside_wall, vessel_axis


def seen_from_one_side(points, masks, direction):
    """The points whose outward horizontal offset faces ``direction``, a crude partial view
    (half the outer wall) plus everything inside the opening (floor and inner wall)."""
    offset = points[:, :2] - points[:, :2].mean(axis=0)
    keep = offset @ np.asarray(direction) > -0.01
    return points[keep], {name: mask[keep] for name, mask in masks.items()}


def iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


@pytest.mark.parametrize("category", ["mug", "pan"])
def test_the_handle_of_a_mug_or_pan_is_found_where_it_leaves_the_wall(category):
    for seed in range(3):
        obj = generate(category, seed)
        points, masks = sample_points(obj, 3000, np.random.default_rng(seed))
        points = points + np.array([0.4, -0.2, 0.7])  # anywhere on a table
        assert iou(handle_outside_wall(points), masks["handle"]) > 0.75
        # Seen from the handle's side and from across: the handle is found either way.
        for direction in ((1.0, 0.0), (0.0, 1.0)):
            seen, seen_masks = seen_from_one_side(points, masks, direction)
            assert iou(handle_outside_wall(seen), seen_masks["handle"]) > 0.6


@pytest.mark.parametrize("category", ["cup", "bowl", "pot", "wine_glass"])
def test_a_container_without_a_handle_gets_almost_none(category):
    for seed in range(3):
        points, _ = sample_points(generate(category, seed), 3000, np.random.default_rng(seed))
        assert handle_outside_wall(points).mean() < 0.01


def test_the_axis_is_not_pulled_towards_the_handle():
    obj = generate("mug", 1)
    points, masks = sample_points(obj, 3000, np.random.default_rng(1))
    body = points[~masks["handle"]]
    assert np.linalg.norm(vessel_axis(points) - vessel_axis(body)) < 0.002
    assert np.linalg.norm(points[:, :2].mean(0) - vessel_axis(body)) > 0.003  # the mean is pulled


def test_tiny_and_flat_clouds_give_no_handle():
    assert not handle_outside_wall(np.zeros((2, 3))).any()
    flat = np.random.default_rng(0).uniform(-0.1, 0.1, (200, 3)) * [1, 1, 0]
    assert handle_outside_wall(flat).sum() < 200


def test_the_rule_replaces_the_handle_on_containers_only_and_clears_other_parts():
    obj = generate("mug", 2)
    points, masks = sample_points(obj, 3000, np.random.default_rng(2))
    names = {name: j for j, name in enumerate(PART_NAMES)}
    above = np.zeros((len(points), len(PART_NAMES)), bool)
    above[:, names["body"]] = True  # a network that saw no handle: everything is body
    above[masks["rim"], names["rim"]] = True
    wall = above.copy()
    _apply_handle_rule(wall, points, names, "wall", seed=0)
    handle = wall[:, names["handle"]]
    assert iou(handle, masks["handle"]) > 0.75
    assert not (wall[handle][:, [names["body"], names["rim"], names["bottom"]]]).any()
    # A tool (more head than rim) is left alone.
    tool = above.copy()
    tool[:, names["head"]] = True
    _apply_handle_rule(tool, points, names, "wall", seed=0)
    assert (tool == np.where(np.arange(len(PART_NAMES)) == names["head"], True, above)).all()
    # The union keeps the network's handle points too.
    network = above.copy()
    network[:5, names["handle"]] = True
    _apply_handle_rule(network, points, names, "union", seed=0)
    assert network[:5, names["handle"]].all()
    with pytest.raises(CpmError, match="handle_rule must be one of wall, union or None"):
        _apply_handle_rule(above.copy(), points, names, "outside", seed=0)
