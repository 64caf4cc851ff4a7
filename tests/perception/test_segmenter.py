"""The part segmenter: it overfits a tiny set of rendered clouds; weights round-trip; bad files fail clearly."""

import numpy as np
import pytest
import torch

from cpmlang.errors import CpmError
from cpmlang.objects.catalog import PART_NAMES
from cpmlang.perception.segmenter import PartSegmenter, SegmenterConfig, load_segmenter, object_frame, predict_masks, save_segmenter
from cpmlang.sim import make_scene

TINY = SegmenterConfig(num_points=256, point_widths=(32, 64), global_width=64, head_widths=(64, 32))


def _catalogue_masks(observation):
    masks = np.zeros((len(observation.points), len(PART_NAMES)), dtype=np.float32)
    for j, name in enumerate(observation.part_names):
        masks[:, PART_NAMES.index(name)] = observation.part_masks[:, j]
    return masks


@pytest.fixture(scope="module")
def clouds():
    rng = np.random.default_rng(0)
    points, masks = [], []
    for function, anchor, seed in (("mug", "bowl", 0), ("knife", "cup", 1)):
        scene = make_scene(function, anchor, seed)
        for observation in (scene.function, scene.anchor):
            chosen = rng.choice(len(observation.points), TINY.num_points, replace=False)
            points.append(object_frame(observation.points[chosen]))
            masks.append(_catalogue_masks(observation)[chosen])
    return torch.from_numpy(np.stack(points)), torch.from_numpy(np.stack(masks))


def test_segmenter_overfits_a_tiny_set(clouds):
    torch.manual_seed(0)
    points, masks = clouds
    model = PartSegmenter(TINY)
    optimiser = torch.optim.Adam(model.parameters(), lr=3e-3)
    for _ in range(300):
        loss = torch.nn.functional.binary_cross_entropy_with_logits(model(points), masks)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    predicted = torch.sigmoid(model(points)) > 0.5
    truth = masks > 0.5
    inter = (predicted & truth).sum().item()
    union = (predicted | truth).sum().item()
    assert inter / union > 0.85


def test_save_load_round_trip_and_prediction(tmp_path, clouds):
    model = PartSegmenter(TINY).eval()
    save_segmenter(model, tmp_path, "# card\n")
    loaded = load_segmenter(tmp_path)
    points = clouds[0][:1]
    torch.testing.assert_close(model(points), loaded(points), atol=0, rtol=0)
    names, masks = predict_masks(loaded, clouds[0][0].numpy())
    assert masks.shape == (TINY.num_points, len(names))
    assert set(names) <= set(PART_NAMES)


def test_missing_or_corrupt_weights_are_clear_errors(tmp_path):
    with pytest.raises(CpmError, match="no trained part segmenter"):
        load_segmenter(tmp_path)
    save_segmenter(PartSegmenter(TINY), tmp_path, "# card\n")
    (tmp_path / "model.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(CpmError, match="unreadable weights"):
        load_segmenter(tmp_path)
    save_segmenter(PartSegmenter(SegmenterConfig(num_points=256, point_widths=(16, 32), global_width=32, head_widths=(32, 16))), tmp_path, "")
    config = (tmp_path / "config.json").read_text().replace('"global_width": 32', '"global_width": 64')
    (tmp_path / "config.json").write_text(config)
    with pytest.raises(CpmError, match="do not match"):
        load_segmenter(tmp_path)
