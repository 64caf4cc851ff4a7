"""The learned part segmenter g_phi (paper section 3.1): per-point, multi-label part names.

A PointNet-style segmentation network (Qi et al. 2017): a shared per-point MLP, a max-pooled
global feature concatenated back onto every point, and a per-point head predicting one logit per
part name of :data:`cpmlang.objects.catalog.PART_NAMES`. Multi-label (sigmoid, not softmax)
because parts overlap: a knife's ``tip`` points are also ``head`` points, a container's ``rim``
points are also ``body`` points.

Input frame: each object's cloud centred on its centroid, axes parallel to the world (the
object frame of DESIGN section 1), so the network sees metric sizes and which way is up.

Weights are shared as ``weights/segmenter/`` (``model.safetensors``, ``config.json``,
``README.md``); loading uses no pickle.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from cpmlang.errors import CpmError
from cpmlang.objects.catalog import PART_NAMES
from cpmlang.paths import REPO_ROOT

DEFAULT_DIRECTORY = REPO_ROOT / "weights" / "segmenter"
THRESHOLD = 0.5


@dataclass(frozen=True)
class SegmenterConfig:
    """Widths of the segmentation network and its input size."""

    num_points: int = 1024
    point_widths: tuple[int, ...] = (64, 128)
    global_width: int = 256
    head_widths: tuple[int, ...] = (128, 64)
    part_names: tuple[str, ...] = PART_NAMES

    @classmethod
    def from_dict(cls, data: dict, source: str = "config") -> "SegmenterConfig":
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise CpmError(f"{source}: unknown segmenter config key '{unknown[0]}'; known: {', '.join(sorted(known))}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})


def _mlp(widths: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(widths[:-1], widths[1:]):
        layers += [nn.Linear(a, b), nn.LayerNorm(b), nn.GELU()]
    return nn.Sequential(*layers)


class PartSegmenter(nn.Module):
    """Per-point part logits (B, N, P) from object-frame clouds (B, N, 3)."""

    def __init__(self, config: SegmenterConfig | None = None):
        super().__init__()
        self.config = config or SegmenterConfig()
        c = self.config
        self.point_mlp = _mlp([3, *c.point_widths])
        self.global_mlp = _mlp([c.point_widths[-1], c.global_width])
        self.head = nn.Sequential(
            _mlp([c.point_widths[-1] + c.global_width, *c.head_widths]), nn.Linear(c.head_widths[-1], len(c.part_names))
        )

    def forward(self, points: Tensor) -> Tensor:
        local = self.point_mlp(points)
        global_feature = self.global_mlp(local).max(dim=1).values
        joined = torch.cat([local, global_feature[:, None].expand(-1, points.shape[1], -1)], dim=-1)
        return self.head(joined)


def object_frame(points: np.ndarray) -> np.ndarray:
    """Centre a cloud (N, 3) on its centroid (the network's input frame)."""
    return (points - points.mean(axis=0)).astype(np.float32)


@torch.no_grad()
def predict_masks(model: PartSegmenter, points: np.ndarray, threshold: float = THRESHOLD) -> tuple[list[str], np.ndarray]:
    """Segment one object's cloud (N, 3) of any size.

    Returns:
        The part names with at least one point and their masks (N, P') bool.
    """
    model.eval()
    logits = model(torch.from_numpy(object_frame(points))[None])[0]
    masks = (torch.sigmoid(logits) > threshold).numpy()
    names = [name for j, name in enumerate(model.config.part_names) if masks[:, j].any()]
    keep = [j for j, name in enumerate(model.config.part_names) if name in names]
    return names, masks[:, keep]


def save_segmenter(model: PartSegmenter, directory: str | Path, card: str) -> None:
    """Write ``model.safetensors``, ``config.json`` and the model card ``README.md`` atomically."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    from safetensors.torch import save

    from cpmlang.files import atomic_write_bytes, atomic_write_text

    atomic_write_bytes(directory / "model.safetensors", save({k: v.contiguous() for k, v in model.state_dict().items()}))
    config = {"class_name": "PartSegmenter", "library": "cpmlang", **asdict(model.config)}
    atomic_write_text(directory / "config.json", json.dumps(config, indent=2))
    atomic_write_text(directory / "README.md", card)


def load_segmenter(directory: str | Path = DEFAULT_DIRECTORY) -> PartSegmenter:
    """Load shared segmenter weights; clear errors for a missing, corrupted or mismatched file."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    directory = Path(directory)
    config_path, weights_path = directory / "config.json", directory / "model.safetensors"
    if not weights_path.exists() or not config_path.exists():
        raise CpmError(f"{directory}: no trained part segmenter here; train one with `cpmlang train segmenter`")
    try:
        data = json.loads(config_path.read_text())
    except json.JSONDecodeError as error:
        raise CpmError(f"{config_path}: not valid JSON ({error})") from None
    data = {k: v for k, v in data.items() if k not in ("class_name", "library")}
    model = PartSegmenter(SegmenterConfig.from_dict(data, str(config_path)))
    try:
        state = load_file(str(weights_path))
    except (SafetensorError, OSError) as error:
        raise CpmError(f"{weights_path}: unreadable weights ({error})") from None
    try:
        model.load_state_dict(state)
    except RuntimeError as error:
        raise CpmError(f"{weights_path}: weights do not match {config_path} ({str(error).splitlines()[0]})") from None
    return model.eval()
