"""``ModelConfig``: every number that defines a primitive diffusion model and its training.

One flat dataclass (as lerobot's ``DiffusionConfig``) holding the network, the noise schedule
and the training hyper-parameters, with three presets:

* ``paper``: the appendix's table exactly (PCT on 512 points, out dim 200, position embedding
  16, time embedding 40, pose encoder 200, 4 layers, 4 heads, hidden 128, dropout 0, T = 200,
  linear betas 1e-4..0.02, Huber loss, 2000 epochs, Adam 1e-4, gradient clip 1.0).
* ``small``: sized for this project's CPU machines, so that one primitive trains to a useful
  model in about ten minutes on two cores (PointNet on 256 points; see models/README.md for the
  measurements that chose it).
* ``tiny``: widths 8 to 16, one layer, 32 points, for tests.

How the appendix's table is read: the transformer's tokens are the concatenation
``[feature (200); position (16); time (40)]`` = 256 wide, and "hidden dim 128" is the
feed-forward width of each layer, as in StructDiffusion's code, on which the paper's model is
built (``TransformerEncoderLayer(d_model=encoder_input_dim, dim_feedforward=encoder_hidden_dim)``).
``model_dim = None`` keeps that reading (no projection); an integer adds a linear projection of
the tokens to that width.

Configs load from presets, YAML or JSON files, or dicts; unknown keys and wrongly typed values
are errors naming the key, and so are sizes beyond :data:`LIMITS` (a ``config.json`` saying
``ff_dim: 1000000000`` must fail with a message, not allocate gigabytes).

Length (~450 lines, over the project's ~300): the model configuration: one dataclass whose every
field is type-checked and bounded with a message naming the key, and the named presets; most of
the length is the fields' documentation.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, get_type_hints

from cpmlang.errors import CpmError, did_you_mean
from cpmlang.models.schedule import NoiseSchedule, ScheduleConfig

__all__ = ["ModelConfig", "PRESETS", "LIMITS", "resolve_config"]

# Upper bounds of the sizes, far above any useful model (the paper's is 512 points, widths of at
# most 256, 4 layers, 200 steps) and low enough that building or running one fits in memory.
MAX_WIDTH = 65536
LIMITS: dict[str, int] = {
    "num_points": 8192,
    "num_poses": 64,
    "feature_dim": MAX_WIDTH,
    "pose_hidden_dim": MAX_WIDTH,
    "pos_dim": MAX_WIDTH,
    "time_dim": MAX_WIDTH,
    "model_dim": MAX_WIDTH,
    "num_layers": 256,
    "num_heads": 1024,
    "ff_dim": MAX_WIDTH,
    "diffusion_steps": 100_000,
    "batch_size": 1 << 20,
}

_LOSSES = ("huber", "mse")
_PRECISIONS = ("32-true", "32", "bf16-mixed", "bf16-true", "64-true", "16-mixed")


@dataclass
class ModelConfig:
    """Network, diffusion and training parameters of one primitive.

    Attributes (network):
        name: the preset it came from, or a label of your own.
        num_points: points per part cloud fed to h_p (randomly subsampled from the data's 512).
        num_poses: N, pose tokens (2: start and end).
        point_scale: factor applied to part-frame coordinates (metres) before h_p; parts are
            ~0.1 m across, so 10 brings the encoder's inputs to O(1).
        encoder: registered point-cloud encoder (``pointnet`` or ``pct``).
        encoder_options: keyword options of that encoder (e.g. ``{"widths": [64, 128, 256]}``).
        feature_dim: output width of h_p and of the pose encoder h_T (paper: 200 both).
        pose_hidden_dim: hidden width of the two-layer pose MLP h_T.
        pos_dim: learned position embedding width (paper 16).
        time_dim: sinusoidal time embedding width (paper 40).
        model_dim: transformer width; ``None`` = the token width feature+pos+time, no projection.
        num_layers, num_heads: transformer encoder layers and attention heads (paper 4, 4).
        ff_dim: feed-forward ("hidden") width of each layer (paper 128).
        dropout: transformer dropout (paper 0).

    Attributes (diffusion):
        diffusion_steps, beta_start, beta_end, beta_schedule, variance: the
            :class:`~cpmlang.models.schedule.NoiseSchedule`.
        min_std_translation, min_std_rotation: floors of the normaliser's std (m, rad).

    Attributes (training):
        loss: ``huber`` (paper) or ``mse``, on the predicted noise; huber_delta its threshold.
        lr, weight_decay: Adam's.
        batch_size: per device.
        grad_clip: gradient-norm clip (paper 1.0).
        precision: Lightning precision (``32-true`` or ``bf16-mixed`` on CPU).
        max_epochs, max_steps, max_time: default stopping rule (the command line overrides);
            ``max_time`` as ``DD:HH:MM:SS``.
        check_val_every_n_epoch: validation cadence.
        val_fraction: share of training demonstrations held out when a split has no val ids.
        num_workers: DataLoader workers (0: examples are small and in memory).
        seed: seed of weights, subsampling and the held-out choice.
    """

    name: str = "custom"
    # inputs
    num_points: int = 512
    num_poses: int = 2
    point_scale: float = 10.0
    # h_p
    encoder: str = "pct"
    encoder_options: dict[str, Any] = field(default_factory=dict)
    feature_dim: int = 200
    # h_T, h_pos, h_time
    pose_hidden_dim: int = 200
    pos_dim: int = 16
    time_dim: int = 40
    # transformer
    model_dim: int | None = None
    num_layers: int = 4
    num_heads: int = 4
    ff_dim: int = 128
    dropout: float = 0.0
    # diffusion
    diffusion_steps: int = 200
    beta_start: float = 1e-4
    beta_end: float = 0.02
    beta_schedule: str = "linear"
    variance: str = "posterior"
    min_std_translation: float = 0.005
    min_std_rotation: float = 0.02
    # training
    loss: str = "huber"
    huber_delta: float = 1.0
    lr: float = 1e-4
    weight_decay: float = 0.0
    batch_size: int = 64
    grad_clip: float = 1.0
    precision: str = "32-true"
    max_epochs: int | None = 2000
    max_steps: int = -1
    max_time: str | None = None
    check_val_every_n_epoch: int = 1
    val_fraction: float = 0.1
    num_workers: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        self.validate()

    # -- derived -------------------------------------------------------------------------------

    @property
    def token_dim(self) -> int:
        """Width of a concatenated token [feature; position; time]."""
        return self.feature_dim + self.pos_dim + self.time_dim

    @property
    def width(self) -> int:
        """The transformer's d_model."""
        return self.model_dim if self.model_dim is not None else self.token_dim

    @property
    def schedule_config(self) -> ScheduleConfig:
        return ScheduleConfig(
            num_steps=self.diffusion_steps,
            beta_start=self.beta_start,
            beta_end=self.beta_end,
            beta_schedule=self.beta_schedule,
            variance=self.variance,
        )

    def make_schedule(self) -> NoiseSchedule:
        return NoiseSchedule(self.schedule_config)

    @property
    def min_std(self) -> tuple[float, ...]:
        """The normaliser's floors for (v_x, v_y, v_z, omega_x, omega_y, omega_z)."""
        return (self.min_std_translation,) * 3 + (self.min_std_rotation,) * 3

    # -- checks --------------------------------------------------------------------------------

    def validate(self) -> None:
        """Raise :class:`CpmError` naming the first inconsistent field."""
        positive = [
            "num_points",
            "num_poses",
            "feature_dim",
            "pose_hidden_dim",
            "pos_dim",
            "time_dim",
            "num_layers",
            "num_heads",
            "ff_dim",
            "diffusion_steps",
            "batch_size",
            "check_val_every_n_epoch",
        ]
        for key in positive:
            if getattr(self, key) < 1:
                raise CpmError(f"model config: {key} must be at least 1, got {getattr(self, key)}")
        if self.model_dim is not None and self.model_dim < 1:
            raise CpmError(f"model config: model_dim must be at least 1 or null, got {self.model_dim}")
        for key, limit in LIMITS.items():
            value = getattr(self, key)
            if value is not None and value > limit:
                raise CpmError(f"model config: {key} = {value} is too large (at most {limit})")
        _check_options(self.encoder_options, "encoder_options")
        if self.time_dim % 2:
            raise CpmError(f"model config: time_dim must be even (sin and cos halves), got {self.time_dim}")
        if self.width % self.num_heads:
            raise CpmError(
                f"model config: the transformer width {self.width} (model_dim, or feature_dim + pos_dim + "
                f"time_dim) must be divisible by num_heads = {self.num_heads}"
            )
        if self.loss not in _LOSSES:
            raise CpmError(f"model config: loss must be one of {', '.join(_LOSSES)}, got {self.loss!r}")
        if str(self.precision) not in _PRECISIONS:
            raise CpmError(f"model config: precision must be one of {', '.join(_PRECISIONS)}, got {self.precision!r}")
        if not 0 <= self.dropout < 1:
            raise CpmError(f"model config: dropout must be in [0, 1), got {self.dropout}")
        if not 0 <= self.val_fraction < 1:
            raise CpmError(f"model config: val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.lr <= 0 or self.grad_clip < 0 or self.point_scale <= 0:
            raise CpmError("model config: lr and point_scale must be positive, grad_clip non-negative")
        if (self.max_epochs is None or self.max_epochs < 0) and self.max_steps < 0 and not self.max_time:
            raise CpmError("model config: set a stopping rule: max_epochs, max_steps or max_time")
        if self.min_std_translation <= 0 or self.min_std_rotation <= 0:
            raise CpmError("model config: min_std_translation and min_std_rotation must be positive")
        # The encoder name and options, and the schedule, are checked by their own builders.
        from cpmlang.models.encoders import ENCODERS

        if self.encoder not in ENCODERS:
            raise CpmError(f"model config: unknown encoder {self.encoder!r}; {did_you_mean(self.encoder, sorted(ENCODERS))}")
        self.schedule_config  # noqa: B018  (raises on a bad schedule)

    # -- (de)serialisation ---------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-serialisable dict; ``ModelConfig.from_dict`` inverts it."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def from_dict(cls, data: dict[str, Any], base: ModelConfig | None = None, source: str = "model config") -> ModelConfig:
        """Build from a dict, on top of ``base`` (default: the class defaults).

        Raises:
            CpmError: naming an unknown key (with the closest known one) or a value of the
                wrong type.
        """
        if not isinstance(data, dict):
            raise CpmError(f"{source}: expected a mapping of keys to values, got {type(data).__name__}")
        hints = get_type_hints(cls)
        fields = {f.name for f in dataclasses.fields(cls)}
        values = dataclasses.asdict(base) if base is not None else {}
        for key, value in data.items():
            if key not in fields:
                raise CpmError(f"{source}: unknown key {key!r}; {did_you_mean(key, fields, what='known keys')}")
            values[key] = _coerce(key, value, hints[key], source)
        return cls(**values)

    @classmethod
    def from_file(cls, path: str | Path) -> ModelConfig:
        """Load a ``.yaml``/``.yml``/``.json`` file. A top-level ``base: <preset>`` key starts
        from that preset and overrides only the keys given."""
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as error:
            raise CpmError(f"{path}: cannot read model config: {error.strerror or error}") from None
        try:
            if path.suffix == ".json":
                data = json.loads(text)
            else:
                import yaml

                data = yaml.safe_load(text) or {}
        except Exception as error:  # json.JSONDecodeError, yaml.YAMLError
            raise CpmError(f"{path}: not valid {'JSON' if path.suffix == '.json' else 'YAML'}: {error}") from None
        if not isinstance(data, dict):
            raise CpmError(f"{path}: expected a mapping of keys to values")
        base = None
        if "base" in data:
            base = preset(data.pop("base"))
        return cls.from_dict(data, base=base, source=str(path))

    def replace(self, **changes: Any) -> ModelConfig:
        """A copy with some fields changed (validated)."""
        return ModelConfig.from_dict(changes, base=self)


def _check_options(value: Any, where: str) -> None:
    """Encoder options are JSON scalars or lists of them, integers at most ``MAX_WIDTH``."""
    if isinstance(value, dict):
        for key, item in value.items():
            if not isinstance(key, str):
                raise CpmError(f"model config: {where}: keys must be strings, got {key!r}")
            _check_options(item, f"{where}.{key}")
    elif isinstance(value, (list, tuple)):
        if len(value) > 256:
            raise CpmError(f"model config: {where} has {len(value)} entries (at most 256)")
        for index, item in enumerate(value):
            if isinstance(item, (dict, list, tuple)):
                raise CpmError(f"model config: {where}[{index}] must be a number or a string, got {type(item).__name__}")
            _check_options(item, f"{where}[{index}]")
    elif isinstance(value, bool) or value is None or isinstance(value, (float, str)):
        return
    elif isinstance(value, int):
        if value > MAX_WIDTH:
            raise CpmError(f"model config: {where} = {value} is too large (at most {MAX_WIDTH})")
    else:
        raise CpmError(f"model config: {where} has the wrong type ({type(value).__name__})")


def _coerce(key: str, value: Any, hint: Any, source: str) -> Any:
    """Check ``value`` against the field's type, converting int -> float where harmless."""
    text = str(hint)
    allows_none = "None" in text
    if value is None:
        if allows_none:
            return None
        raise CpmError(f"{source}: {key} must not be null")
    bad = CpmError(f"{source}: {key} has the wrong type ({type(value).__name__}: {value!r}); expected {text}")
    if hint is float or (allows_none and "float" in text):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        return float(value)
    if hint is int or (allows_none and "int" in text):
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad
        return value
    if hint is str or (allows_none and "str" in text):
        if not isinstance(value, str):
            raise bad
        return value
    if "dict" in text:
        if not isinstance(value, dict):
            raise bad
        return dict(value)
    return value


# -- presets -----------------------------------------------------------------------------------

PRESETS: dict[str, dict[str, Any]] = {
    # The appendix's table (Model Parameters), exactly. Batch size is not in the table.
    "paper": dict(
        name="paper",
        num_points=512,
        encoder="pct",
        encoder_options={},
        feature_dim=200,
        pose_hidden_dim=200,
        pos_dim=16,
        time_dim=40,
        model_dim=None,
        num_layers=4,
        num_heads=4,
        ff_dim=128,
        dropout=0.0,
        diffusion_steps=200,
        beta_start=1e-4,
        beta_end=0.02,
        beta_schedule="linear",
        loss="huber",
        lr=1e-4,
        grad_clip=1.0,
        batch_size=64,
        precision="32-true",
        max_epochs=2000,
    ),
    # CPU-sized (see models/README.md): PointNet on 256 points, a 4-layer 128-wide transformer,
    # a larger learning rate for a short run, bf16 autocast, ~3,000 steps (about ten minutes on
    # one core of this machine).
    "small": dict(
        name="small",
        num_points=256,
        encoder="pointnet",
        encoder_options={"widths": [64, 128, 256]},
        feature_dim=96,
        pose_hidden_dim=96,
        pos_dim=16,
        time_dim=16,
        model_dim=None,
        num_layers=4,
        num_heads=4,
        ff_dim=256,
        dropout=0.0,
        loss="huber",
        lr=1e-3,
        grad_clip=1.0,
        batch_size=64,
        precision="bf16-mixed",
        max_epochs=None,
        max_steps=3000,
    ),
    # For tests: widths 8-16, one layer, 32 points; trains in seconds.
    "tiny": dict(
        name="tiny",
        num_points=32,
        encoder="pointnet",
        encoder_options={"widths": [8, 16]},
        feature_dim=12,
        pose_hidden_dim=16,
        pos_dim=4,
        time_dim=8,
        model_dim=None,
        num_layers=1,
        num_heads=2,
        ff_dim=16,
        lr=3e-3,
        batch_size=16,
        precision="32-true",
        max_epochs=None,
        max_steps=200,
        check_val_every_n_epoch=1,
    ),
}


def preset(name: str) -> ModelConfig:
    """The named preset (``paper``, ``small``, ``tiny``)."""
    if name not in PRESETS:
        raise CpmError(f"unknown model config preset {name!r}; {did_you_mean(name, PRESETS)}")
    return ModelConfig(**PRESETS[name])


def resolve_config(spec: str | Path | dict | ModelConfig | None, overrides: dict | None = None) -> ModelConfig:
    """A config from a preset name, a file path, a dict (a primitive's ``spec.yaml`` ``model:``
    entry, whose ``config`` key names a preset or file and whose other keys override it), or a
    ``ModelConfig``. ``None`` gives the ``small`` preset."""
    if isinstance(spec, ModelConfig):
        config = spec
    elif spec is None:
        config = preset("small")
    elif isinstance(spec, dict):
        spec = dict(spec)
        inner = spec.pop("config", None)
        return resolve_config(inner, {**spec, **(overrides or {})})
    elif str(spec) in PRESETS:
        config = preset(str(spec))
    elif Path(spec).suffix in (".yaml", ".yml", ".json") or Path(spec).exists():
        config = ModelConfig.from_file(spec)
    else:
        hint = did_you_mean(spec, PRESETS, what="presets")
        raise CpmError(
            f"unknown model config {str(spec)!r}; {hint}" + ("" if hint.startswith("did") else ", or a .yaml/.json file")
        )
    if overrides:
        config = ModelConfig.from_dict(overrides, base=config)
    return config
