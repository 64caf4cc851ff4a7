"""The part segmenter: it overfits a tiny set of rendered clouds; inference covers every point;
weights round-trip; bad files fail clearly; the shipped weights find a tool's head and tip."""

import json

import numpy as np
import pytest
import torch

from cpmlang.data.clouds import _full_masks
from cpmlang.errors import CpmError
from cpmlang.geometry.points import centred, resample_covering
from cpmlang.models.encoders import neighbour_graph
from cpmlang.objects.catalog import PART_NAMES
from cpmlang.perception.segmenter import (
    DEFAULT_DIRECTORY,
    PartSegmenter,
    SegmenterConfig,
    load_segmenter,
    predict_masks,
    save_segmenter,
    segment_object,
)
from cpmlang.sim import make_scene

TINY = SegmenterConfig(num_points=256, neighbours=8, edge_widths=(32, 32), global_width=64, head_widths=(64, 32))


@pytest.fixture(scope="module")
def clouds():
    rng = np.random.default_rng(0)
    points, masks = [], []
    for function, anchor, seed in (("mug", "bowl", 0), ("knife", "cup", 1)):
        scene = make_scene(function, anchor, seed)
        for observation in (scene.function, scene.anchor):
            chosen = resample_covering(len(observation.points), TINY.num_points, rng)
            points.append(centred(observation.points[chosen], observation.points[chosen].mean(axis=0)))
            masks.append(_full_masks(observation)[chosen].astype(np.float32))
    return torch.from_numpy(np.stack(points)), torch.from_numpy(np.stack(masks))


def test_segmenter_overfits_a_tiny_set(clouds):
    torch.manual_seed(0)
    points, masks = clouds
    model = PartSegmenter(TINY)
    optimiser = torch.optim.Adam(model.parameters(), lr=3e-3)
    graphs = (neighbour_graph(points, TINY.neighbours), neighbour_graph(points, TINY.neighbours, dilation=2))  # as training does
    for _ in range(200):
        loss = torch.nn.functional.binary_cross_entropy_with_logits(model(points, graphs), masks)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    predicted = torch.sigmoid(model(points)) > 0.5
    truth = masks > 0.5
    inter = (predicted & truth).sum().item()
    union = (predicted | truth).sum().item()
    assert inter / union > 0.85


def test_neighbour_graphs_are_nearest_first_and_precomputed_graphs_match(clouds):
    points = clouds[0][:2]
    near = neighbour_graph(points, 8)
    assert near.shape == (2, TINY.num_points, 8)
    assert (near[..., 0] == torch.arange(TINY.num_points)).all()  # each point is its own nearest
    distances = torch.cdist(points, points)
    picked = torch.gather(distances, 2, near)
    assert (picked[..., 1:] >= picked[..., :-1] - 1e-9).all()
    wide = neighbour_graph(points, 8, dilation=2)
    model = PartSegmenter(TINY).eval()
    with torch.no_grad():
        torch.testing.assert_close(model(points), model(points, (near, wide)))


def test_segment_object_labels_every_point_deterministically():
    model = PartSegmenter(TINY).eval()
    scene = make_scene("fork", "cup", 3)
    for points in (scene.function.points, scene.anchor.points, scene.function.points[:100]):
        first, again = segment_object(model, points), segment_object(model, points)
        assert first.probabilities.shape == (len(points), len(PART_NAMES))
        assert first.masks.shape == (len(points), len(first.part_names))
        np.testing.assert_array_equal(first.probabilities, again.probabilities)
        for j, name in enumerate(first.part_names):
            np.testing.assert_allclose(first.centroids[name], points[first.masks[:, j]].mean(0), atol=1e-6)
    names, masks = predict_masks(model, scene.function.points)
    assert masks.shape == (len(scene.function.points), len(names)) and set(names) <= set(PART_NAMES)


def test_save_load_round_trip(tmp_path, clouds):
    model = PartSegmenter(TINY).eval()
    save_segmenter(model, tmp_path, "# card\n")
    loaded = load_segmenter(tmp_path)
    points = clouds[0][:1]
    torch.testing.assert_close(model(points), loaded(points), atol=0, rtol=0)


def test_missing_corrupt_mismatched_or_old_weights_are_clear_errors(tmp_path):
    with pytest.raises(CpmError, match="no trained part segmenter"):
        load_segmenter(tmp_path)
    save_segmenter(PartSegmenter(TINY), tmp_path, "# card\n")
    (tmp_path / "model.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(CpmError, match="unreadable weights"):
        load_segmenter(tmp_path)
    save_segmenter(PartSegmenter(TINY), tmp_path, "")
    config = (tmp_path / "config.json").read_text().replace('"global_width": 64', '"global_width": 32')
    (tmp_path / "config.json").write_text(config)
    with pytest.raises(CpmError, match="do not match"):
        load_segmenter(tmp_path)
    (tmp_path / "config.json").write_text(json.dumps({"num_points": 1024, "point_widths": [64, 128]}))
    with pytest.raises(CpmError, match="older cpmlang"):
        load_segmenter(tmp_path)


@pytest.mark.parametrize("category, seed", [("fork", 11), ("pen", 12), ("scissors", 13), ("knife", 14)])
def test_shipped_segmenter_finds_a_tools_head_and_tip_at_the_right_end(category, seed):
    """Novel instances (fresh seeds) of tools: head, tip and body found, each nearer its own true
    centroid than the other end's, the tip within 3 cm."""
    scene = make_scene(category, "cup", 10_000 + seed)
    tool = scene.function
    prediction = segment_object(load_segmenter(DEFAULT_DIRECTORY), tool.points)
    assert {"head", "tip", "body"} <= set(prediction.part_names)

    def truth(part):
        return tool.points[tool.part_masks[:, tool.part_names.index(part)]].mean(0)

    handle_end = tool.points[np.argmax(np.linalg.norm(tool.points - truth("tip"), axis=1))]
    for part in ("head", "tip"):
        found = prediction.centroids[part]
        assert np.linalg.norm(found - truth(part)) < np.linalg.norm(found - handle_end), part
    assert np.linalg.norm(prediction.centroids["tip"] - truth("tip")) < 0.03


def test_a_part_keeps_its_strongest_connected_region():
    from cpmlang.perception.segmenter import keep_strongest_region

    rng = np.random.default_rng(0)
    near_end = rng.normal(0, 0.003, (30, 3))
    far_end = rng.normal(0, 0.003, (20, 3)) + [0.15, 0, 0]
    points = np.concatenate([near_end, far_end, rng.uniform(-0.1, 0.1, (50, 3))])
    mask = np.r_[np.ones(50, bool), np.zeros(50, bool)]
    confidence = np.r_[np.full(30, 0.6), np.full(20, 0.99), np.zeros(50)]  # 18.0 vs 19.8 summed
    kept = keep_strongest_region(mask, points, confidence)
    np.testing.assert_array_equal(kept, np.r_[np.zeros(30, bool), np.ones(20, bool), np.zeros(50, bool)])
    assert keep_strongest_region(np.zeros(100, bool), points, confidence).sum() == 0


@pytest.mark.parametrize("seed", range(3))
def test_the_tip_is_the_far_end_of_the_head_whichever_way_the_tool_lies(seed):
    from scipy.spatial.transform import Rotation

    from cpmlang.perception.segmenter import tip_of_head

    rng = np.random.default_rng(seed)
    along = rng.uniform(-0.1, 0.1, 2000)
    local = np.column_stack([along, rng.uniform(-0.01, 0.01, 2000), rng.uniform(0, 0.004, 2000)])
    head_at_plus = rng.random() < 0.5
    head = along > 0.04 if head_at_plus else along < -0.04
    points = local @ Rotation.random(random_state=seed).as_matrix().T + rng.normal(size=3)
    tip = tip_of_head(points, head, 0.015)
    far = along.max() if head_at_plus else -along.min()
    expected = head & ((along if head_at_plus else -along) >= far - 0.015)
    # The cloud's principal axis is the tool's length up to sampling noise: a few boundary points may differ.
    assert expected.sum() > 50 and (tip != expected).sum() <= 0.05 * expected.sum() and not (tip & ~head).any()
    assert np.array_equal(tip_of_head(points, np.zeros(2000, bool), 0.015), np.zeros(2000, bool))


def test_segment_object_derives_the_tip_only_where_the_network_found_one():
    torch.manual_seed(0)
    model = PartSegmenter(TINY)
    points = np.random.default_rng(0).normal(size=(300, 3)) * [0.08, 0.01, 0.003]
    head, tip = model.config.part_names.index("head"), model.config.part_names.index("tip")
    with torch.no_grad():
        for layer in model.head[-1:]:
            layer.weight.zero_()
            layer.bias.fill_(-5.0)
            layer.bias[head] = 5.0  # every point head
    derived = segment_object(model, points)
    assert "tip" not in derived.part_names  # no tip predicted: none derived
    with torch.no_grad():
        model.head[-1].bias[tip] = 5.0  # every point tip as well
    network = segment_object(model, points, tip_band=None, single_region=())
    derived = segment_object(model, points, single_region=())
    assert network.masks[:, network.part_names.index("tip")].all()
    derived_tip = derived.masks[:, derived.part_names.index("tip")]
    assert 0 < derived_tip.sum() < 0.3 * len(points)  # only the far end of the head
