"""The learned part segmenter g_phi (paper section 3.1): per-point, multi-label part names.

The paper segments with a point transformer (Zhao et al. 2021). This one is an EdgeConv network
(DGCNN, Wang et al. 2019) sized for a CPU: three edge convolutions over each point's k nearest
neighbours give every point a description of the surface around it (how wide, flat, curved or
pointed the object is there), a max-pooled global feature says what the whole object looks like,
and a per-point head predicts one logit per part name of :data:`cpmlang.objects.catalog.PART_NAMES`.
The first shipped segmenter was a PointNet (one point at a time plus a global feature); it could
not tell one end of a flat tool from the other, so it put a fork's ``head`` on its handle.

Choices, and why:

* **Static neighbourhoods**: the k-nearest-neighbour graph is built once, in 3D, not recomputed
  in feature space per layer as in DGCNN; the layers after the first use a *dilated* graph (every
  second of the 2k nearest) so three layers see about three times as far as one (~4 cm on a
  512-point tool). Feature-space kNN costs O(N^2 C) per layer and did not pay on a CPU.
* **Edge functions linear in the neighbour** (:class:`EdgeConv`): the max over neighbours then
  commutes with the per-point layers, so only a gather and a max run per edge; a per-edge MLP
  as in DGCNN made a training step ~10x slower on a CPU.
* **Multi-label** (sigmoid, not softmax) because parts overlap: a knife's ``tip`` points are also
  ``head`` points, a container's ``rim`` points are also ``body`` points.
* **Fixed input size**: the network runs on ``num_points`` points of the object (a seeded
  random subset, or repeated points when the cloud is smaller); every other point takes the
  prediction of its nearest segmented point (:func:`segment_object`).

Input frame: each object's cloud centred on its centroid, axes parallel to the world (the
object frame of the scene file's conventions), so the network sees metric sizes and which way
is up.

Options for categories the segmenter never saw (issue 14; all off by default, so a
``config.json`` without them, every one written before they existed, builds the same network
and gives the same outputs):

* ``frame = "pca"``: the cloud is turned about the vertical so that its principal horizontal
  axis (PCA of x, y) is x (:func:`canonical_frame`); yaw is gone, up stays up. The sign of the
  axis is arbitrary, so training flips x and y at random and which end is a tool's head must
  come from the geometry.
* ``point_features``: per-point inputs concatenated to xyz (:data:`POINT_FEATURES`): how far
  along the principal horizontal axis a point lies, as a fraction of the object's half-length
  (``axial``, unsigned), its height above the object's lowest point, in metres and as a fraction
  of the object's height (``height``), and the linearity, planarity and scattering of its
  k nearest neighbours (``shape``, local PCA); they are the same on any category's scale.
* ``global_dropout``: dropout on the max-pooled global feature during training, so the
  per-point head cannot lean on the whole-object (category) description alone.

Weights are shared as ``weights/segmenter/`` (``model.safetensors``, ``config.json``,
``README.md``); loading uses no pickle. ``config.json`` records the sha256 of
``model.safetensors`` and loading requires and checks it; every value of ``config.json`` is
type-checked and bounded, and the network's tensor shapes are compared with the safetensors
header before the network is built (all of it :mod:`cpmlang.artifacts`, the one format of every
trained network; a ``config.json`` written before ``format_version`` existed reads as version 1).
An export replaces the previous one as a primitive's does: every file is written and flushed first, then all are renamed with
``config.json`` last, so a killed export leaves the old segmenter whole, and a kill between two
renames leaves a pair whose sha256 check fails instead of a silently mixed one.

Length (~400 lines, over the project's ~300): a quarter is this docstring; the rest is one
artifact's config (validated key by key), network, inference rules and I/O, which change
together; the building blocks are in :mod:`cpmlang.perception.point_layers`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from cpmlang.artifacts import CONFIG_NAME, WEIGHTS_NAME, ArtifactKind, read_artifact, write_artifact
from cpmlang.errors import CpmError
from cpmlang.geometry.points import centred, resample_covering
from cpmlang.models.encoders import neighbour_graph
from cpmlang.objects.catalog import PART_NAMES, PART_WITHIN, TIP_BAND
from cpmlang.paths import shipped_weights_dir
from cpmlang.perception.point_layers import (
    POINT_FEATURES,
    EdgeConv,
    canonical_frame,
    mlp,
    point_features,
)

DEFAULT_DIRECTORY = shipped_weights_dir() / "segmenter"
THRESHOLD = 0.5
HANDLE_RULES = ("wall", "union")  # segment_object's handle_rule: the geometry's handle, or its union with the network's
MIN_RIM_POINTS = 10  # the handle rule applies where the network finds at least this many rim points, more than head
SINGLE_REGION_PARTS: tuple[str, ...] = ("tip", "head")  # parts that are one connected region on every tool
REGION_RADIUS = 0.015  # metres: points closer than this are one region
FRAMES = ("centroid", "pca")  # the network's input frame (SegmenterConfig.frame)
CONFIG_KEYS = ("class_name", "library", "sha256", "format_version")  # config.json's keys besides the network's sizes
# Bounds of the sizes a config may ask for: far above any useful segmenter, low enough that
# building and running one fits in memory (segmenting computes num_points^2 distances).
LIMITS = {"num_points": 8192, "neighbours": 256, "width": 65536, "layers": 64, "parts": 64}
# How config.json records the segmenter (the layout of the shipped weights/*/config.json): its
# class under "class_name" (optional there), the weights' sha256 at the top level.
KIND = ArtifactKind(
    "PartSegmenter",
    class_key="class_name",
    hash_key=("sha256",),
    class_required=False,
    advice="train the segmenter again",
    messages={
        "missing_weights": "{directory}: no trained part segmenter here; train one with `cpmlang train segmenter`",
        "missing_config": "{directory}: no trained part segmenter here; train one with `cpmlang train segmenter`",
        "no_hash": (
            "{config}: records no sha256 of " + "model.safetensors, so the weights cannot be checked; it comes "
            "from an older cpmlang. Train it again (`cpmlang train segmenter --out {directory}`), or, if you "
            'trust the file, record its hash yourself (`sha256sum {weights}`) as "sha256": "..." in {config}'
        ),
        "hash_differs": (
            "{weights}: unreadable weights: their sha256 does not match the one recorded in {config} "
            "(the file is corrupted, or the two files come from different exports); {advice}"
        ),
        "unreadable": "{weights}: unreadable weights ({error})",
        "not_safetensors": "{weights}: unreadable weights (not safetensors: {error})",
        "mismatch": "{weights}: weights do not match {config} ({error})",
    },
)


@dataclass(frozen=True)
class SegmenterConfig:
    """Widths of the segmentation network, its neighbourhoods and its input size."""

    num_points: int = 512
    neighbours: int = 16
    edge_widths: tuple[int, ...] = (64, 64, 64)
    global_width: int = 256
    head_widths: tuple[int, ...] = (128, 64)
    part_names: tuple[str, ...] = PART_NAMES
    frame: str = "centroid"
    point_features: tuple[str, ...] = ()
    global_dropout: float = 0.0

    @property
    def input_width(self) -> int:
        """Channels per input point: xyz and the :data:`POINT_FEATURES` chosen."""
        return 3 + sum(POINT_FEATURES[name] for name in self.point_features)

    @classmethod
    def from_dict(cls, data: dict, source: str = "config") -> SegmenterConfig:
        """Build from ``config.json``'s sizes; every error names ``source`` and the key.

        Raises:
            CpmError: an unknown key, a value of the wrong type (a string, list or null where a
                number is expected), or a size out of bounds (:data:`LIMITS`).
        """
        if not isinstance(data, dict):
            raise CpmError(f"{source}: expected a JSON object")
        known = set(cls.__dataclass_fields__)
        if "point_widths" in data:
            raise CpmError(f"{source}: a PointNet segmenter of an older cpmlang; retrain it with `cpmlang train segmenter`")
        unknown = sorted(set(data) - known)
        if unknown:
            raise CpmError(f"{source}: unknown segmenter config key '{unknown[0]}'; known: {', '.join(sorted(known))}")
        values = {}
        for key, value in data.items():
            if key == "num_points":
                values[key] = _size(value, source, key, LIMITS["num_points"])
            elif key == "neighbours":
                values[key] = _size(value, source, key, LIMITS["neighbours"])
            elif key == "global_width":
                values[key] = _size(value, source, key, LIMITS["width"])
            elif key in ("edge_widths", "head_widths"):
                if not isinstance(value, list) or not 1 <= len(value) <= LIMITS["layers"]:
                    raise CpmError(f"{source}: {key} must be a list of 1 to {LIMITS['layers']} widths, got {_shown(value)}")
                values[key] = tuple(_size(v, source, f"{key}[{i}]", LIMITS["width"]) for i, v in enumerate(value))
            elif key == "part_names":
                if (
                    not isinstance(value, list)
                    or not 1 <= len(value) <= LIMITS["parts"]
                    or not all(isinstance(v, str) and v for v in value)
                    or len(set(value)) != len(value)
                ):
                    raise CpmError(
                        f"{source}: part_names must be a list of 1 to {LIMITS['parts']} distinct names, got {_shown(value)}"
                    )
                values[key] = tuple(value)
            elif key == "frame":
                if value not in FRAMES:
                    raise CpmError(f"{source}: frame must be one of {', '.join(FRAMES)}, got {_shown(value)}")
                values[key] = value
            elif key == "point_features":
                if (
                    not isinstance(value, list)
                    or not all(isinstance(v, str) and v in POINT_FEATURES for v in value)
                    or len(set(value)) != len(value)
                ):
                    raise CpmError(
                        f"{source}: point_features must be a list of distinct names of {', '.join(POINT_FEATURES)}, "
                        f"got {_shown(value)}"
                    )
                values[key] = tuple(value)
            elif key == "global_dropout":
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value < 1.0:
                    raise CpmError(f"{source}: global_dropout must be a number in [0, 1), got {_shown(value)}")
                values[key] = float(value)
        return cls(**values)


def _shown(value) -> str:
    text = "null" if value is None else f"{type(value).__name__} {value!r}"
    return text if len(text) <= 80 else text[:77] + "..."


def _size(value, source: str, key: str, limit: int) -> int:
    """An integer in [1, limit], or a CpmError naming ``source`` and ``key``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise CpmError(f"{source}: {key} must be an integer, got {_shown(value)}")
    if not 1 <= value <= limit:
        raise CpmError(f"{source}: {key} = {value} is out of range (1 to {limit})")
    return value


class PartSegmenter(nn.Module):
    """Per-point part logits (B, N, P) from object-frame clouds (B, N, 3)."""

    def __init__(self, config: SegmenterConfig | None = None):
        super().__init__()
        self.config = config or SegmenterConfig()
        c = self.config
        widths = [c.input_width, *c.edge_widths]
        self.edges = nn.ModuleList(EdgeConv(a, b) for a, b in zip(widths[:-1], widths[1:]))
        local_width = sum(c.edge_widths)
        self.global_mlp = mlp([local_width, c.global_width])
        # No parameters: a config without global_dropout has the same state dict as before.
        self.global_dropout = nn.Dropout(c.global_dropout) if c.global_dropout > 0 else nn.Identity()
        self.head = nn.Sequential(
            mlp([c.input_width + local_width + c.global_width, *c.head_widths]), nn.Linear(c.head_widths[-1], len(c.part_names))
        )

    def inputs(self, points: Tensor, near: Tensor, flips: Tensor | None = None) -> Tensor:
        """The network's per-point input (B, N, input_width) from object-frame clouds (B, N, 3):
        xyz in the config's frame, then its point features. In training mode a ``pca`` frame
        flips x and y at random unless ``flips`` (B, 2) is given."""
        c = self.config
        if c.frame == "centroid" and not c.point_features:
            return points
        with torch.no_grad():
            if c.frame == "pca":
                if flips is None and self.training:
                    flips = torch.randint(0, 2, (points.shape[0], 2), device=points.device) * 2 - 1
                points = canonical_frame(points, flips)
            if c.point_features:
                points = torch.cat([points, point_features(points, c.point_features, near)], dim=-1)
        return points

    def forward(self, points: Tensor, graphs: tuple[Tensor, Tensor] | None = None, flips: Tensor | None = None) -> Tensor:
        """Logits (B, N, P); ``graphs`` are the near and dilated neighbour indices (B, N, k) when
        precomputed (training computes them once per cloud), else they are built here;
        ``flips``: see :meth:`inputs`."""
        if graphs is None:
            with torch.no_grad():
                k = min(self.config.neighbours, points.shape[1])
                near = neighbour_graph(points, k)
                wide = neighbour_graph(points, k, dilation=2) if 2 * k <= points.shape[1] else near
        else:
            near, wide = graphs
        points = self.inputs(points, near, flips)
        features, local = points, []
        for depth, layer in enumerate(self.edges):
            features = layer(features, near if depth == 0 else wide)
            local.append(features)
        local = torch.cat(local, dim=-1)
        global_feature = self.global_dropout(self.global_mlp(local).max(dim=1).values)
        joined = torch.cat([points, local, global_feature[:, None].expand(-1, points.shape[1], -1)], dim=-1)
        return self.head(joined)


@dataclass
class PartPrediction:
    """The segmenter's reading of one object's cloud.

    Attributes:
        part_names: the parts with at least one point.
        masks: (N, P') bool, one column per name in ``part_names``.
        probabilities: (N, len(PART_NAMES)) float32 per-point confidence of every part name.
        centroids: part name -> (3,) mean of its points (what the primitives consume).
    """

    part_names: list[str]
    masks: np.ndarray
    probabilities: np.ndarray
    centroids: dict[str, np.ndarray] = field(default_factory=dict)


def keep_strongest_region(
    mask: np.ndarray, points: np.ndarray, confidence: np.ndarray, radius: float = REGION_RADIUS
) -> np.ndarray:
    """The connected region (points closer than ``radius``) of ``mask`` (N,) with the largest
    summed ``confidence`` (N,); the other regions are dropped."""
    from cpmlang.perception.regions import radius_components

    chosen = np.flatnonzero(mask)
    if len(chosen) < 2:
        return mask
    labels = radius_components(points[chosen], radius)
    best = np.argmax(np.bincount(labels, weights=confidence[chosen]))
    kept = np.zeros_like(mask)
    kept[chosen[labels == best]] = True
    return kept


def tip_of_head(points: np.ndarray, head: np.ndarray, band: float) -> np.ndarray:
    """The tip (N,) bool of a tool's cloud (N, 3) given its ``head`` mask: the head points within
    ``band`` metres of the head's far end along the cloud's principal axis, the axis pointing
    from the cloud's centroid towards the head (the objects' own definition of a tip,
    :data:`cpmlang.objects.catalog.TIP_BAND`, applied to the predicted head)."""
    if head.sum() < 2:
        return head.copy()
    centred_points = points - points.mean(axis=0)
    axis = np.linalg.svd(centred_points, full_matrices=False)[2][0]
    along = centred_points @ axis
    if along[head].mean() < 0:
        along = -along
    return head & (along >= along[head].max() - band)


@torch.no_grad()
def segment_object(
    model: PartSegmenter,
    points: np.ndarray,
    threshold: float = THRESHOLD,
    seed: int = 0,
    nested: bool = True,
    single_region: tuple[str, ...] = SINGLE_REGION_PARTS,
    tip_band: float | None = TIP_BAND,
    handle_rule: str | None = "wall",
) -> PartPrediction:
    """Segment one object's cloud (N, 3) of any size (deterministic for a seed).

    With ``nested`` a point keeps a part of :data:`~cpmlang.objects.catalog.PART_WITHIN` only
    if it also has the enclosing part (a tip point must be a head point), which removes a
    stray "tip" at a tool's handle end; each part of ``single_region`` keeps only its strongest
    connected region (:func:`keep_strongest_region`): a tool has one head and one tip. Both rules were chosen
    on validation clouds (``results/segmenter-val.md``). With ``tip_band`` (metres; the default,
    chosen on validation clouds in ``results/segmenter-tip-rule.md``) the tip is not the network's
    but derived from the head as the objects define it (:func:`tip_of_head`), where the network
    found a tip at all; ``tip_band=None`` keeps the network's tip. With ``handle_rule`` (on an
    object the network reads as a container: at least :data:`MIN_RIM_POINTS` rim points, more
    rim than head) the handle is the points outside the container's wall
    (:func:`cpmlang.perception.vessels.handle_outside_wall`; ``"wall"``, the default), or those
    and the network's (``"union"``), and no handle point is also body, rim or bottom;
    ``handle_rule=None`` keeps the network's handle. The default was chosen on validation
    clouds (``results/segmenter-handle-rule-round2.md``; round 1,
    ``results/segmenter-handle-rule.md``, chose its two lengths).
    """
    from scipy.spatial import cKDTree

    model.eval()
    points = np.asarray(points, np.float64)
    chosen = resample_covering(len(points), model.config.num_points, np.random.default_rng(seed))
    frame = centred(points, points.mean(axis=0))
    logits = model(torch.from_numpy(frame[chosen])[None])[0]
    sampled = torch.sigmoid(logits).numpy()
    # Every point takes the prediction of its nearest segmented point.
    _, nearest = cKDTree(frame[chosen]).query(frame)
    probabilities = sampled[nearest].astype(np.float32)
    above = probabilities > threshold
    names_index = {name: j for j, name in enumerate(model.config.part_names)}
    if handle_rule is not None:
        _apply_handle_rule(above, points, names_index, handle_rule, seed)
    for part in single_region:
        if part in names_index:
            j = names_index[part]
            above[:, j] = keep_strongest_region(above[:, j], points, probabilities[:, j])
    if nested:
        for part, within in PART_WITHIN.items():
            if part in names_index and within in names_index:
                above[:, names_index[part]] &= above[:, names_index[within]]
    if tip_band is not None and "tip" in names_index and "head" in names_index:
        head, tip = names_index["head"], names_index["tip"]
        above[:, tip] = tip_of_head(points, above[:, head], tip_band) if above[:, tip].any() else False
    names = [name for j, name in enumerate(model.config.part_names) if above[:, j].any()]
    keep = [model.config.part_names.index(name) for name in names]
    masks = above[:, keep]
    centroids = {name: points[masks[:, i]].mean(axis=0) for i, name in enumerate(names)}
    return PartPrediction(part_names=names, masks=masks, probabilities=probabilities, centroids=centroids)


def _apply_handle_rule(above: np.ndarray, points: np.ndarray, names_index: dict, rule: str, seed: int) -> None:
    """``segment_object``'s handle rule, in place on the part masks ``above`` (N, P)."""
    from cpmlang.perception.vessels import handle_outside_wall

    if rule not in HANDLE_RULES:
        raise CpmError(f"handle_rule must be one of {', '.join(HANDLE_RULES)} or None, got {rule!r}")
    if "handle" not in names_index or "rim" not in names_index:
        return
    rim = int(above[:, names_index["rim"]].sum())
    head = int(above[:, names_index["head"]].sum()) if "head" in names_index else 0
    if rim < MIN_RIM_POINTS or rim <= head:
        return
    handle = handle_outside_wall(points, seed)
    if rule == "union":
        handle |= above[:, names_index["handle"]]
    above[:, names_index["handle"]] = handle
    for part in ("body", "rim", "bottom"):
        if part in names_index:
            above[:, names_index[part]] &= ~handle


def predict_masks(model: PartSegmenter, points: np.ndarray, threshold: float = THRESHOLD) -> tuple[list[str], np.ndarray]:
    """Segment one object's cloud (N, 3): the part names with at least one point, masks (N, P') bool."""
    prediction = segment_object(model, points, threshold)
    return prediction.part_names, prediction.masks


def save_segmenter(model: PartSegmenter, directory: str | Path, card: str) -> None:
    """Write ``model.safetensors``, ``config.json`` (recording the weights' sha256) and the model
    card ``README.md``: all written in full first, then renamed, ``config.json`` last (see the
    module's docstring)."""
    config = {"library": "cpmlang", "sha256": None, **asdict(model.config)}  # sha256: set by write_artifact
    write_artifact(directory, model.state_dict(), config, card, KIND)


def load_segmenter(directory: str | Path = DEFAULT_DIRECTORY) -> PartSegmenter:
    """Load shared segmenter weights; clear errors for a missing, corrupted or mismatched file.

    Raises:
        CpmError: naming the file: a missing file; a ``config.json`` that is not JSON, has an
            unknown key, a value of the wrong type or size (naming the key), or no sha256 of the
            weights; weights whose sha256 differs, that are not safetensors, or whose tensors do
            not fit the config (checked on the header, before the network is built).
    """

    def parse(data: dict, config_path: Path) -> SegmenterConfig:
        if "library" in data and data["library"] != "cpmlang":
            raise CpmError(f"{config_path}: library is {data['library']!r}, expected 'cpmlang'")
        return SegmenterConfig.from_dict({k: v for k, v in data.items() if k not in CONFIG_KEYS}, str(config_path))

    def expected(config: SegmenterConfig) -> dict:
        with torch.device("meta"):  # shapes only: nothing of the config's sizes is allocated
            return {k: tuple(v.shape) for k, v in PartSegmenter(config).state_dict().items()}

    artifact = read_artifact(directory, KIND, parse=parse, expected=expected)
    config, state = artifact.parsed, artifact.tensors
    weights_path, config_path = artifact.directory / WEIGHTS_NAME, artifact.directory / CONFIG_NAME
    model = PartSegmenter(config)
    try:
        model.load_state_dict(state)
    except RuntimeError as error:
        raise CpmError(f"{weights_path}: weights do not match {config_path} ({str(error).splitlines()[0]})") from None
    return model.eval()
