"""Spliced training tools (issue 14): one tool's head on another category's body, labels exact."""

import json

import numpy as np
import pytest

from cpmlang.errors import CpmError
from cpmlang.objects.catalog import PART_NAMES
from cpmlang.perception.splicing import splice_tools, tool_frame
from cpmlang.perception.training import train_segmenter

HEAD, TIP, BODY = (PART_NAMES.index(p) for p in ("head", "tip", "body"))


def lying_tool(rng, length, head_length, head_width, body_width, count=200, yaw=None):
    """A flat tool along a random yaw: head at +u, and its part masks (count, P)."""
    u = rng.uniform(0, length, count)
    head = u >= length - head_length
    v = rng.uniform(-1, 1, count) * np.where(head, head_width, body_width)
    z = rng.uniform(0, 0.004, count) + 0.3  # on a table 30 cm up
    yaw = rng.uniform(0, 2 * np.pi) if yaw is None else yaw
    x, y = np.cos(yaw) * u - np.sin(yaw) * v, np.sin(yaw) * u + np.cos(yaw) * v
    points = np.stack([x, y, z], -1)
    masks = np.zeros((count, len(PART_NAMES)), np.float32)
    masks[head, HEAD] = 1
    masks[u >= length - 0.015, TIP] = 1
    masks[~head, BODY] = 1
    return points - points.mean(0), masks


def test_tool_frame_puts_the_head_at_plus_x_from_zero_and_the_table_at_zero():
    rng = np.random.default_rng(0)
    points, masks = lying_tool(rng, 0.2, 0.06, 0.02, 0.005)
    frame = tool_frame(points, masks[:, HEAD] > 0)
    head = masks[:, HEAD] > 0
    assert frame[head, 0].min() == pytest.approx(0.0, abs=1e-9)
    assert frame[~head, 0].max() < 0.005 and frame[~head, 0].min() == pytest.approx(-0.14, abs=0.01)
    assert frame[:, 2].min() == pytest.approx(0.0, abs=1e-9) and frame[:, 2].max() < 0.005


def test_a_splice_joins_one_category_head_to_another_category_body_with_their_labels():
    rng = np.random.default_rng(1)
    clouds = [lying_tool(rng, 0.2, 0.06, 0.025, 0.004), lying_tool(rng, 0.15, 0.03, 0.003, 0.015)]
    points = np.stack([c[0] for c in clouds]).astype(np.float32)
    masks = np.stack([c[1] for c in clouds])
    categories = np.array(["spoon", "screwdriver"])
    spliced, spliced_masks = splice_tools(points, masks, categories, 6, np.random.default_rng(2))
    assert spliced.shape == (6, 200, 3) and spliced_masks.shape == (6, 200, len(PART_NAMES))
    for cloud, mask in zip(spliced, spliced_masks):
        head, body = mask[:, HEAD] > 0, mask[:, BODY] > 0
        assert (head ^ body).all()  # every point keeps one donor's label
        assert not (mask[:, TIP] > 0)[~head].any()  # the tip stays on the head
        assert np.abs(cloud.mean(0)).max() < 1e-6  # centred
        frame = tool_frame(cloud, head)
        assert frame[body, 0].max() <= 1e-6  # the body ends where the head begins
        # Widths say the donors: a spoon's wide head goes with a screwdriver's wide grip, a
        # screwdriver's narrow bit with a spoon's narrow handle, never a tool with its own part.
        spoon_head = np.ptp(frame[head, 1]) > 0.03
        screwdriver_body = np.ptp(frame[body, 1]) > 0.02
        assert spoon_head == screwdriver_body


def test_splicing_needs_two_tool_categories():
    rng = np.random.default_rng(3)
    points, masks = lying_tool(rng, 0.2, 0.06, 0.02, 0.005)
    spliced, _ = splice_tools(points[None].astype(np.float32), masks[None], np.array(["knife"]), 4, rng)
    assert len(spliced) == 0


@pytest.fixture
def data_dir(cloud_data_dir):
    return cloud_data_dir


def test_training_with_spliced_tools_records_them(data_dir, tmp_path):
    from tests.perception.test_segmenter_recipes import TINY

    result = train_segmenter(
        str(data_dir), tmp_path / "seg", max_steps=2, batch_size=4, config=TINY, progress=False, evaluate=False, splice=0.5
    )
    assert result["splice"] == 0.5 and result["spliced_clouds"] > 0
    assert "spliced tools" in (tmp_path / "seg" / "README.md").read_text()
    with pytest.raises(CpmError, match=r"splice must be a share in \[0, 1\)"):
        train_segmenter(str(data_dir), tmp_path / "bad", max_steps=1, config=TINY, progress=False, splice=1.0)


def test_train_segmenter_cli_takes_splice(data_dir, tmp_path):
    from cpmlang.cli import main

    out = tmp_path / "seg"
    args = ["train", "segmenter", "--data", str(data_dir), "--max-steps", "1", "--out", str(out), "--no-progress"]
    assert main([*args, "--splice", "0.25"]) == 0
    assert json.loads((out / "metrics.json").read_text())["splice"] == 0.25
