"""Saving and loading a trained primitive: ``model.safetensors`` + ``config.json`` + ``README.md``.

As diffusers and lerobot do: the weights are a safetensors file (no pickle anywhere on the load
path), ``config.json`` says which class to build with which parameters, and ``README.md`` is
the model card. Lightning ``.ckpt`` files stay in the run directory, for ``--resume`` only.

``model.safetensors`` holds the denoiser's state dict under ``denoiser.<name>`` and the
normaliser's statistics as float64 tensors ``normalizer.mean`` and ``normalizer.std`` (N, 6).

``config.json``::

    {"_class_name": "PrimitiveDenoiser", "_cpmlang_version": "0.1.0", "format_version": 1,
     "relation": "align", "model": {...ModelConfig...}, "schedule": {...},
     "normalizer": {"kind": "tangent_zscore", ...},
     "weights": {"file": "model.safetensors", "sha256": "...", "num_parameters": ...}}

Each file is written to a temporary file in the same directory and renamed over the old one,
so a reader never sees a half-written file; the weights' sha256 in ``config.json`` ties the two
files together, so a pair from different runs (or an export interrupted between the renames) is
reported instead of silently loaded. The directory's other files (``spec.yaml``) are untouched.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

import cpmlang
from cpmlang.errors import CpmError
from cpmlang.files import atomic_write_bytes
from cpmlang.models.config import ModelConfig
from cpmlang.models.denoiser import PrimitiveDenoiser
from cpmlang.models.normalization import TangentNormalizer
from cpmlang.models.schedule import NoiseSchedule

__all__ = ["WeightsError", "LoadedPrimitive", "save_primitive", "load_primitive", "render_card",
           "WEIGHTS_NAME", "CONFIG_NAME", "CARD_NAME"]

WEIGHTS_NAME = "model.safetensors"
CONFIG_NAME = "config.json"
CARD_NAME = "README.md"
FORMAT_VERSION = 1
CLASS_NAME = "PrimitiveDenoiser"


class WeightsError(CpmError):
    """A primitive's saved files are missing, corrupted, truncated or do not match each other.

    The message always names the offending file.
    """


@dataclass
class LoadedPrimitive:
    """A primitive ready for sampling.

    Attributes:
        denoiser: the network, in eval mode, on the requested device.
        normalizer: maps between tangent vectors and the denoiser's z coordinates.
        schedule: the noise schedule it was trained with.
        config: its ModelConfig.
        relation: the primitive's name as recorded at export.
        directory: where it was loaded from.
        info: the whole ``config.json``.
    """

    denoiser: PrimitiveDenoiser
    normalizer: TangentNormalizer
    schedule: NoiseSchedule
    config: ModelConfig
    relation: str
    directory: Path
    info: dict[str, Any] = field(default_factory=dict)


# -- saving ------------------------------------------------------------------------------------


def _atomic_write(path: Path, data: bytes) -> None:
    atomic_write_bytes(path, data)


def save_primitive(
    directory: str | Path,
    model: nn.Module,
    normalizer: TangentNormalizer,
    config: ModelConfig,
    card: dict[str, Any] | None = None,
    *,
    schedule: NoiseSchedule | None = None,
    relation: str | None = None,
) -> Path:
    """Write ``model.safetensors``, ``config.json`` and ``README.md`` into ``directory``.

    Args:
        directory: the primitive's directory (created if needed).
        model: a :class:`PrimitiveDenoiser` (or any module with a ``denoiser`` attribute, such
            as the Lightning ``PrimitiveModule``).
        normalizer: the normaliser the model was trained with.
        config: the model's config.
        card: model-card sections, rendered generically (see :func:`render_card`); a
            ``quality`` section is added as a placeholder if absent.
        schedule: defaults to ``config.make_schedule()``.
        relation: the primitive's name (defaults to ``card["relation"]`` or the directory name).

    Returns:
        The path of the weights file.
    """
    from safetensors.torch import save as safetensors_save

    denoiser = getattr(model, "denoiser", model)
    if not isinstance(denoiser, PrimitiveDenoiser):
        raise TypeError(f"expected a PrimitiveDenoiser, got {type(denoiser).__name__}")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    card = dict(card or {})
    relation = relation or card.get("relation") or directory.name
    schedule = schedule or config.make_schedule()

    tensors = {f"denoiser.{k}": v.detach().to("cpu").contiguous().clone() for k, v in denoiser.state_dict().items()}
    tensors.update({f"normalizer.{k}": v for k, v in normalizer.state_dict().items()})
    metadata = {"format": "pt", "cpmlang_version": cpmlang.__version__, "relation": str(relation)}
    blob = safetensors_save(tensors, metadata=metadata)
    info = {
        "_class_name": CLASS_NAME,
        "_cpmlang_version": cpmlang.__version__,
        "_torch_version": torch.__version__.split("+")[0],
        "format_version": FORMAT_VERSION,
        "relation": relation,
        "model": config.to_dict(),
        "schedule": schedule.to_config(),
        "normalizer": normalizer.info(),
        "weights": {
            "file": WEIGHTS_NAME,
            "sha256": hashlib.sha256(blob).hexdigest(),
            "num_parameters": denoiser.num_parameters(),
            "num_tensors": len(tensors),
        },
    }
    card.setdefault("relation", relation)
    card.setdefault(
        "quality",
        "Not measured yet: sample this primitive alone with the composed sampler and record "
        "its pose errors and task scores here.",
    )
    weights_path = directory / WEIGHTS_NAME
    # Weights first, then the config naming their hash: a reader between the two renames gets
    # a clear mismatch error, never a silently wrong model.
    _atomic_write(weights_path, blob)
    _atomic_write(directory / CONFIG_NAME, (json.dumps(info, indent=2) + "\n").encode())
    _atomic_write(directory / CARD_NAME, render_card(card, info).encode())
    return weights_path


def _title(key: str) -> str:
    return key.replace("_", " ").strip().capitalize()


def _render_value(value: Any, indent: str = "") -> list[str]:
    """Markdown bullets for nested dicts and lists; other values as one line."""
    if isinstance(value, dict):
        lines = []
        for k, v in value.items():
            if isinstance(v, dict) or (isinstance(v, list) and any(isinstance(x, (dict, list)) for x in v)):
                lines.append(f"{indent}- {k}:")
                lines.extend(_render_value(v, indent + "  "))
            elif isinstance(v, list):
                lines.append(f"{indent}- {k}: {', '.join(_scalar(x) for x in v)}")
            else:
                lines.append(f"{indent}- {k}: {_scalar(v)}")
        return lines
    if isinstance(value, list):
        lines = []
        for v in value:
            if isinstance(v, (dict, list)):
                lines.extend(_render_value(v, indent + "  "))
            else:
                lines.append(f"{indent}- {_scalar(v)}")
        return lines
    return [f"{indent}{_scalar(value)}"]


def _scalar(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def render_card(card: dict[str, Any], info: dict[str, Any] | None = None) -> str:
    """The model card (Markdown with a YAML header, as Hugging Face cards).

    Every key of ``card`` becomes a section titled from the key (``final_val_loss`` ->
    "Final val loss"); dict values become bullet lists, lists bullets, other values a
    paragraph; a ``command`` is shown as a code block.
    """
    relation = card.get("relation", "primitive")
    lines = ["---", "library_name: cpmlang", "tags:", "- cpmlang", "- diffusion", "- primitive",
             f"- {relation}", "---", "", f"# Primitive `{relation}`", ""]
    lines.append(
        "A part-conditioned diffusion model over the two key poses (start, end) of the function "
        "part relative to the anchor part (Composable Part-Based Manipulation, sec. 3.2)."
    )
    if info:
        model = info.get("model", {})
        lines += [
            "",
            f"- architecture: {model.get('encoder')} point encoder on {model.get('num_points')} points, "
            f"{model.get('num_layers')}-layer transformer ({model.get('num_heads')} heads), "
            f"{info.get('weights', {}).get('num_parameters')} parameters",
            f"- preset: {model.get('name')}",
            f"- schedule: {info.get('schedule', {}).get('num_steps')} steps, "
            f"{info.get('schedule', {}).get('beta_schedule')} betas",
            f"- files: `{WEIGHTS_NAME}` (weights and normaliser statistics), `{CONFIG_NAME}`; load with "
            "`cpmlang.models.load_primitive(directory)`",
        ]
    for key, value in card.items():
        if key == "relation":
            continue
        lines += ["", f"## {_title(key)}", ""]
        if key == "command":
            lines += ["```", str(value), "```"]
        else:
            lines += _render_value(value)
    return "\n".join(lines) + "\n"


# -- loading -----------------------------------------------------------------------------------


def load_primitive(
    directory: str | Path, device: str | torch.device = "cpu", verify_hash: bool = True
) -> LoadedPrimitive:
    """Load a primitive saved by :func:`save_primitive` (no pickle involved).

    Args:
        directory: the primitive's directory.
        device: where to put the denoiser.
        verify_hash: check the weights' sha256 against ``config.json``.

    Raises:
        WeightsError: naming the file, when a file is missing, unreadable, truncated or
            corrupted, or when the weights do not match the config (missing or unexpected
            tensors, wrong shapes, another hash).
    """
    from safetensors.torch import load as safetensors_load

    directory = Path(directory)
    config_path, weights_path = directory / CONFIG_NAME, directory / WEIGHTS_NAME
    if not weights_path.is_file():
        raise WeightsError(
            f"{weights_path}: no trained weights; train them with `cpmlang train primitive {directory.name}`"
        )
    if not config_path.is_file():
        raise WeightsError(f"{config_path}: missing (it must accompany {WEIGHTS_NAME}); re-export the primitive")
    try:
        info = json.loads(config_path.read_text())
    except (OSError, ValueError) as error:
        raise WeightsError(f"{config_path}: cannot be read as JSON ({error})") from None
    if not isinstance(info, dict):
        raise WeightsError(f"{config_path}: expected a JSON object")
    if info.get("_class_name") != CLASS_NAME:
        raise WeightsError(f"{config_path}: _class_name is {info.get('_class_name')!r}, expected {CLASS_NAME!r}")
    if info.get("format_version", FORMAT_VERSION) > FORMAT_VERSION:
        raise WeightsError(
            f"{config_path}: format_version {info['format_version']} is newer than this cpmlang "
            f"({cpmlang.__version__}) reads ({FORMAT_VERSION})"
        )
    for key in ("model", "schedule"):
        if not isinstance(info.get(key), dict):
            raise WeightsError(f"{config_path}: missing or invalid {key!r} section")
    try:
        config = ModelConfig.from_dict(info["model"], source=f"{config_path}: model")
        schedule = NoiseSchedule.from_config(info["schedule"])
    except CpmError as error:
        raise WeightsError(str(error) if str(config_path) in str(error) else f"{config_path}: {error}") from None
    if schedule.num_steps != config.diffusion_steps:
        raise WeightsError(
            f"{config_path}: schedule has {schedule.num_steps} steps but the model config says {config.diffusion_steps}"
        )

    try:
        blob = weights_path.read_bytes()
    except OSError as error:
        raise WeightsError(f"{weights_path}: cannot be read ({error.strerror or error})") from None
    expected_hash = info.get("weights", {}).get("sha256") if isinstance(info.get("weights"), dict) else None
    if verify_hash and expected_hash and hashlib.sha256(blob).hexdigest() != expected_hash:
        raise WeightsError(
            f"{weights_path}: its sha256 does not match the one recorded in {CONFIG_NAME}: the file is "
            "corrupted, or the two files come from different exports; re-export the primitive"
        )
    try:
        tensors = safetensors_load(blob)
    except Exception as error:  # safetensors raises SafetensorError (and others) on bad bytes
        raise WeightsError(
            f"{weights_path}: not a readable safetensors file (truncated or corrupted): {error}"
        ) from None

    denoiser = PrimitiveDenoiser(config)
    expected = {f"denoiser.{k}": v for k, v in denoiser.state_dict().items()}
    problems = []
    missing = sorted(set(expected) - set(tensors))
    if missing:
        problems.append(f"missing tensors {_few(missing)}")
    extra = sorted(k for k in set(tensors) - set(expected) if not k.startswith("normalizer."))
    if extra:
        problems.append(f"unexpected tensors {_few(extra)}")
    wrong = [
        f"{k} {tuple(tensors[k].shape)} (config implies {tuple(v.shape)})"
        for k, v in expected.items()
        if k in tensors and tensors[k].shape != v.shape
    ]
    if wrong:
        problems.append(f"wrong shapes: {_few(wrong)}")
    for key in ("normalizer.mean", "normalizer.std"):
        if key not in tensors:
            problems.append(f"missing tensor {key}")
        elif tuple(tensors[key].shape) != (config.num_poses, 6):
            problems.append(f"{key} has shape {tuple(tensors[key].shape)}, expected ({config.num_poses}, 6)")
    nonfinite = [k for k, v in tensors.items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if nonfinite:
        problems.append(f"non-finite values in {_few(nonfinite)}")
    if problems:
        raise WeightsError(f"{weights_path}: does not match {CONFIG_NAME}: " + "; ".join(problems))
    try:
        normalizer = TangentNormalizer(
            tensors["normalizer.mean"],
            tensors["normalizer.std"],
            min_std=tuple(info.get("normalizer", {}).get("min_std", config.min_std)),
        )
    except CpmError as error:
        raise WeightsError(f"{weights_path}: {error}") from None
    state = {k[len("denoiser."):]: v.to(expected[k].dtype) for k, v in tensors.items() if k in expected}
    denoiser.load_state_dict(state, strict=True)
    denoiser.eval().to(device)
    return LoadedPrimitive(
        denoiser=denoiser,
        normalizer=normalizer,
        schedule=schedule,
        config=config,
        relation=str(info.get("relation", directory.name)),
        directory=directory,
        info=info,
    )


def _few(items: list[str], n: int = 4) -> str:
    shown = ", ".join(items[:n])
    return shown + (f" and {len(items) - n} more" if len(items) > n else "")
