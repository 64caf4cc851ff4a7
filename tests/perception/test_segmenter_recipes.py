"""Issue 14's segmenter recipe options: each one changes the input or training as intended, trains,
round-trips through config.json, and a config without them (every shipped one) is the old network."""

import json
import math

import numpy as np
import pytest
import torch

from cpmlang.errors import CpmError
from cpmlang.models.encoders import neighbour_graph
from cpmlang.perception.point_layers import canonical_frame, point_features
from cpmlang.perception.segmenter import (
    DEFAULT_DIRECTORY,
    PartSegmenter,
    SegmenterConfig,
    load_segmenter,
    save_segmenter,
    segment_object,
)
from cpmlang.perception.training import SegmenterModule, train_segmenter

TINY = SegmenterConfig(num_points=128, neighbours=8, edge_widths=(16, 16), global_width=32, head_widths=(32,))
OPTIONS = {"frame": "pca", "point_features": ("axial", "height", "shape"), "global_dropout": 0.5}


def tiny(**changes) -> SegmenterConfig:
    return SegmenterConfig(**{**TINY.__dict__, **changes})


def tool_like(seed=0, count=128) -> torch.Tensor:
    """A flat elongated cloud (B=2) along a random horizontal direction, wider at one end."""
    rng = np.random.default_rng(seed)
    clouds = []
    for _ in range(2):
        u = rng.uniform(-0.08, 0.08, count)
        width = np.where(u > 0.03, 0.02, 0.005)
        v = rng.uniform(-1, 1, count) * width
        z = rng.uniform(0, 0.005, count)
        angle = rng.uniform(0, 2 * np.pi)
        x, y = math.cos(angle) * u - math.sin(angle) * v, math.sin(angle) * u + math.cos(angle) * v
        cloud = np.stack([x, y, z], -1)
        clouds.append(cloud - cloud.mean(0))
    return torch.tensor(np.stack(clouds), dtype=torch.float32)


def reference_forward(model: PartSegmenter, points: torch.Tensor) -> torch.Tensor:
    """The network's forward as it was before the issue-14 options (xyz in, no dropout)."""
    k = model.config.neighbours
    near, wide = neighbour_graph(points, k), neighbour_graph(points, k, dilation=2)
    features, local = points, []
    for depth, layer in enumerate(model.edges):
        features = layer(features, near if depth == 0 else wide)
        local.append(features)
    local = torch.cat(local, dim=-1)
    global_feature = model.global_mlp(local).max(dim=1).values
    return model.head(torch.cat([points, local, global_feature[:, None].expand(-1, points.shape[1], -1)], dim=-1))


@pytest.mark.skipif(not (DEFAULT_DIRECTORY / "config.json").exists(), reason="no shipped segmenter")
def test_shipped_config_loads_with_the_defaults_and_gives_the_old_outputs():
    data = json.loads((DEFAULT_DIRECTORY / "config.json").read_text())
    assert not {"frame", "point_features", "global_dropout"} & set(data)  # written before the options
    model = load_segmenter(DEFAULT_DIRECTORY)
    assert model.config.frame == "centroid" and model.config.point_features == () and model.config.global_dropout == 0.0
    assert model.config.input_width == 3
    points = tool_like(1, model.config.num_points)
    with torch.no_grad():
        assert torch.equal(model(points), reference_forward(model, points))


def test_default_config_has_the_old_state_dict_shapes():
    old_keys = {k: v.shape for k, v in PartSegmenter(TINY).state_dict().items()}
    assert {k: v.shape for k, v in PartSegmenter(tiny(global_dropout=0.3)).state_dict().items()} == old_keys
    wider = PartSegmenter(tiny(point_features=("axial", "shape")))
    assert wider.edges[0].centre.in_features == 3 + 1 + 3
    assert wider.head[0][0].in_features == 3 + 1 + 3 + 32 + 32


def test_canonical_frame_removes_yaw_and_puts_the_long_axis_on_x():
    points = tool_like(2)
    turned = canonical_frame(points)
    assert torch.all(turned[..., 0].var(dim=1) > 4 * turned[..., 1].var(dim=1))
    assert torch.allclose(turned[..., 2], points[..., 2] - points[..., 2].mean(1, keepdim=True))
    angle = torch.tensor(1.1)
    rotation = torch.tensor([[angle.cos(), -angle.sin(), 0.0], [angle.sin(), angle.cos(), 0.0], [0.0, 0.0, 1.0]])
    again = canonical_frame(points @ rotation.T)
    assert torch.allclose(again.abs(), turned.abs(), atol=1e-5)  # the same up to the axis' sign
    flips = torch.tensor([[-1.0, 1.0], [1.0, -1.0]])
    flipped = canonical_frame(points, flips)
    assert torch.allclose(flipped, turned * torch.tensor([[[-1.0, 1.0, 1.0]], [[1.0, -1.0, 1.0]]]))


def test_pca_frame_flips_at_random_in_training_only():
    model = PartSegmenter(tiny(frame="pca"))
    points = tool_like(3)
    near = neighbour_graph(points, 8)
    model.eval()
    assert torch.equal(model.inputs(points, near), model.inputs(points, near))
    assert torch.allclose(model.inputs(points, near), canonical_frame(points))
    model.train()
    torch.manual_seed(0)
    drawn = {
        tuple(torch.sign(model.inputs(points, near)[:, 0, 0] * canonical_frame(points)[:, 0, 0]).tolist()) for _ in range(20)
    }
    assert len(drawn) > 1


def test_point_features_are_scale_free_and_describe_the_neighbourhood():
    points = tool_like(4)
    near = neighbour_graph(points, 8)
    axial = point_features(points, ("axial",), near)[..., 0]
    assert axial.min() >= 0 and torch.allclose(axial.max(dim=1).values, torch.ones(2))
    assert torch.allclose(point_features(points * 1.7, ("axial",), near)[..., 0], axial, atol=1e-5)
    height = point_features(points, ("height",), near)
    assert torch.allclose(height[..., 0].min(dim=1).values, torch.zeros(2))
    assert torch.allclose(height[..., 1].max(dim=1).values, torch.ones(2))
    # A straight line is linear, a flat sheet planar.
    t = torch.linspace(-0.1, 0.1, 64)
    line = torch.stack([t, 0.3 * t, torch.zeros_like(t)], -1)[None]
    grid = torch.stack(torch.meshgrid(t[::8], t[::8], indexing="ij"), -1).reshape(-1, 2)
    sheet = torch.cat([grid, torch.zeros(len(grid), 1)], -1)[None]
    shape_line = point_features(line, ("shape",), neighbour_graph(line, 8))
    shape_sheet = point_features(sheet, ("shape",), neighbour_graph(sheet, 8))
    assert shape_line[..., 0].min() > 0.99
    assert shape_sheet[..., 1].mean() > 0.5 and shape_sheet[..., 2].max() < 1e-4
    assert point_features(points, ("axial", "height", "shape"), near).shape == (2, 128, 6)


def test_global_dropout_is_random_in_training_and_off_in_eval():
    model = PartSegmenter(tiny(global_dropout=0.5))
    points = tool_like(5)
    model.train()
    torch.manual_seed(0)
    assert not torch.allclose(model(points), model(points))
    model.eval()
    assert torch.equal(model(points), model(points))


def test_anisotropic_scale_stretches_the_training_clouds(monkeypatch):
    module = SegmenterModule(TINY, anisotropic_scale=(0.5, 2.0))
    seen = []

    def capture(points, graphs=None):
        seen.append((points.detach().clone(), graphs))
        return torch.zeros(points.shape[0], points.shape[1], len(TINY.part_names), requires_grad=True)

    monkeypatch.setattr(module.network, "forward", capture)
    points = torch.randn(8, 128, 3) * 0.05
    batch = (points, torch.zeros(8, 128, len(TINY.part_names)), neighbour_graph(points, 8), neighbour_graph(points, 8, 2))
    torch.manual_seed(0)
    with pytest.warns(UserWarning):  # self.log outside a trainer
        module.training_step(batch, 0)
    stretched, graphs = seen[0]
    assert graphs is None  # rebuilt on the stretched cloud
    ratio = stretched.std(dim=1) / points.std(dim=1)
    # Uniform scale (0.85-1.15) and yaw mix x and y, but z is stretched on its own, far outside the uniform range.
    assert ratio[:, 2].max() / ratio[:, 2].min() > 1.5
    plain = SegmenterModule(TINY)
    monkeypatch.setattr(plain.network, "forward", capture)
    with pytest.warns(UserWarning):
        plain.training_step(batch, 0)
    assert seen[1][1] is not None and (seen[1][0].std(dim=1)[:, 2] / points.std(dim=1)[:, 2]).max() < 1.2


def test_new_options_round_trip_through_config_json(tmp_path):
    config = tiny(**OPTIONS)
    model = PartSegmenter(config).eval()
    save_segmenter(model, tmp_path / "seg", "card")
    data = json.loads((tmp_path / "seg" / "config.json").read_text())
    assert data["frame"] == "pca" and data["point_features"] == ["axial", "height", "shape"] and data["global_dropout"] == 0.5
    loaded = load_segmenter(tmp_path / "seg")
    assert loaded.config == config
    cloud = tool_like(6, 300)[0].numpy()
    assert np.array_equal(segment_object(model, cloud).probabilities, segment_object(loaded, cloud).probabilities)


@pytest.mark.parametrize(
    "key, value, message",
    [
        ("frame", "world", "frame must be one of centroid, pca"),
        ("frame", 3, "frame must be one of"),
        ("point_features", ["axial", "colour"], "point_features must be a list of distinct names"),
        ("point_features", ["axial", "axial"], "point_features must be a list of distinct names"),
        ("point_features", "axial", "point_features must be a list"),
        ("global_dropout", 1.0, r"global_dropout must be a number in \[0, 1\)"),
        ("global_dropout", "0.5", "global_dropout must be a number"),
        ("global_dropout", True, "global_dropout must be a number"),
    ],
)
def test_bad_option_values_are_clear_errors(key, value, message):
    with pytest.raises(CpmError, match=f"config.json: {message}"):
        SegmenterConfig.from_dict({key: value}, "config.json")


@pytest.fixture
def data_dir(cloud_data_dir):
    return cloud_data_dir


def test_each_option_trains_a_few_steps_and_is_recorded(data_dir, tmp_path):
    result = train_segmenter(
        str(data_dir),
        tmp_path / "seg",
        max_steps=2,
        batch_size=4,
        config=tiny(**OPTIONS),
        progress=False,
        evaluate=False,
        anisotropic_scale=(0.7, 1.4),
    )
    assert result["steps"] == 2 and result["anisotropic_scale"] == [0.7, 1.4]
    assert result["config"]["frame"] == "pca" and result["config"]["global_dropout"] == 0.5
    card = (tmp_path / "seg" / "README.md").read_text()
    assert "anisotropic scale 0.7-1.4 per axis" in card and "input frame pca" in card
    assert load_segmenter(tmp_path / "seg").config == tiny(**OPTIONS)
    with pytest.raises(CpmError, match="anisotropic_scale"):
        train_segmenter(str(data_dir), tmp_path / "bad", max_steps=1, config=TINY, progress=False, anisotropic_scale=(1.4, 0.7))


def test_train_segmenter_cli_takes_the_recipe_options(data_dir, tmp_path, capsys):
    from cpmlang.cli import main

    out = tmp_path / "seg"
    args = ["train", "segmenter", "--data", str(data_dir), "--max-steps", "1", "--out", str(out), "--no-progress"]
    options = [
        "--frame",
        "pca",
        "--point-features",
        "axial",
        "shape",
        "--global-dropout",
        "0.25",
        "--anisotropic-scale",
        "0.8",
        "1.2",
    ]
    assert main([*args, *options]) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["frame"] == "pca" and config["point_features"] == ["axial", "shape"] and config["global_dropout"] == 0.25
    assert json.loads((out / "metrics.json").read_text())["anisotropic_scale"] == [0.8, 1.2]
    assert "anisotropic scale 0.8-1.2 per axis" in (out / "README.md").read_text()
    capsys.readouterr()
    assert main([*args, "--point-features", "curvature"]) == 1
    assert "point_features must be a list of distinct names of axial, height, shape" in capsys.readouterr().err
    assert main([*args, "--anisotropic-scale", "1.2", "0.8"]) == 1
    assert "anisotropic_scale must be (low, high) with 0 < low <= high" in capsys.readouterr().err


def test_extra_clouds_add_only_the_categories_the_data_lacks(data_dir, tmp_path):
    from cpmlang.data.clouds import generate_clouds, load_clouds

    extra = tmp_path / "wide"
    generate_clouds(4, extra, shard_size=4, progress=False, function_categories=("spatula", "ladle"))
    added = sorted(set(load_clouds(extra).categories) - set(load_clouds(data_dir).categories))
    assert "spatula" in added or "ladle" in added
    result = train_segmenter(
        str(data_dir),
        tmp_path / "seg",
        max_steps=1,
        batch_size=4,
        config=TINY,
        progress=False,
        evaluate=False,
        extra_clouds=extra,
    )
    assert result["extra_categories"] == added
    assert f"clouds of {', '.join(added)} added from {extra}" in (tmp_path / "seg" / "README.md").read_text()
    with pytest.raises(CpmError, match="no cloud of a category"):
        train_segmenter(str(data_dir), tmp_path / "bad", max_steps=1, config=TINY, progress=False, extra_clouds=data_dir)
    with pytest.raises(CpmError, match="--function-categories spatula ladle --out .*missing"):
        train_segmenter(
            str(data_dir), tmp_path / "bad", max_steps=1, config=TINY, progress=False, extra_clouds=tmp_path / "missing"
        )
