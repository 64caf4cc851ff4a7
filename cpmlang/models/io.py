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

The files are written and read by :mod:`cpmlang.artifacts`, as every trained network of
cpmlang is. How an export replaces the previous one (:func:`save_primitive`): all three files are first
written in full to temporary files beside their targets and flushed to disk, and only then
renamed onto the targets, ``model.safetensors`` and ``README.md`` first and ``config.json`` last
(:func:`cpmlang.files.atomic_write_files`). A run killed while writing (serialising, hashing,
flushing: all the slow part) leaves the previous primitive whole and loadable. A kill in the
microseconds between two renames leaves new weights beside the old ``config.json``; that pair is
never loaded silently, because ``config.json`` must record the sha256 of ``model.safetensors``
and :func:`load_primitive` checks it. (A swap of whole folders was not chosen: the folder also
holds the user's ``spec.yaml``, and Linux has no portable atomic exchange of two folders.) The
directory's other files (``spec.yaml``) are untouched.

Loading trusts nothing in ``config.json``: every value's type is checked (an error names the file
and the key), the sha256 is required, sizes are bounded (:data:`~cpmlang.models.config.LIMITS`)
and the network's tensor shapes are compared with those the safetensors header declares before
the network is built, so a config claiming ``ff_dim: 1000000000`` fails without allocating.

Length (~390 lines, over the project's ~300): one artifact kind end to end (export, load, checks,
the card); the shared format lives in cpmlang.artifacts, what is left is the primitive's own.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

import cpmlang
from cpmlang.artifacts import CARD_NAME, CONFIG_NAME, WEIGHTS_NAME, ArtifactKind, few, read_artifact, type_name, write_artifact
from cpmlang.errors import CpmError
from cpmlang.models.config import ModelConfig
from cpmlang.models.denoiser import PrimitiveDenoiser
from cpmlang.models.normalization import TangentNormalizer
from cpmlang.models.schedule import NoiseSchedule

__all__ = [
    "WeightsError",
    "LoadedPrimitive",
    "save_primitive",
    "load_primitive",
    "render_card",
    "WEIGHTS_NAME",
    "CONFIG_NAME",
    "CARD_NAME",
]

FORMAT_VERSION = 1
CLASS_NAME = "PrimitiveDenoiser"


class WeightsError(CpmError):
    """A primitive's saved files are missing, corrupted, truncated or do not match each other.

    The message always names the offending file.
    """


KIND = ArtifactKind(
    CLASS_NAME,
    FORMAT_VERSION,
    error=WeightsError,
    advice="re-export the primitive",
    optional_prefix="normalizer.",
    messages={
        "missing_weights": "{weights}: no trained weights; train them with `cpmlang train primitive {name}`",
        "no_hash": (
            "{config}: records no sha256 of " + WEIGHTS_NAME + " ({key}), so the weights cannot be checked; "
            "it comes from an older cpmlang. Re-export the primitive: `cpmlang train primitive {name} --resume` "
            "from its run, or train it again; or, if you trust the file, record its hash yourself "
            '(`sha256sum {weights}`) as "weights": {{"sha256": "..."}} in {config}'
        ),
        "hash_differs": (
            "{weights}: its sha256 does not match the one recorded in " + CONFIG_NAME + ": the file is "
            "corrupted, or the two files come from different exports (an export interrupted between "
            "its renames); re-export the primitive"
        ),
    },
)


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
    denoiser = getattr(model, "denoiser", model)
    if not isinstance(denoiser, PrimitiveDenoiser):
        raise TypeError(f"expected a PrimitiveDenoiser, got {type(denoiser).__name__}")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    card = dict(card or {})
    relation = relation or card.get("relation") or directory.name
    schedule = schedule or config.make_schedule()

    tensors = {f"denoiser.{k}": v for k, v in denoiser.state_dict().items()}
    tensors.update({f"normalizer.{k}": v for k, v in normalizer.state_dict().items()})
    info = {  # "_class_name" first, "format_version" and "weights.sha256" are written by write_artifact
        "_cpmlang_version": cpmlang.__version__,
        "_torch_version": torch.__version__.split("+")[0],
        "format_version": None,
        "relation": relation,
        "model": config.to_dict(),
        "schedule": schedule.to_config(),
        "normalizer": normalizer.info(),
        "weights": {
            "file": WEIGHTS_NAME,
            "sha256": None,  # set by write_artifact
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
    # All written and flushed first, then renamed with the config naming the weights' hash last:
    # see the module's docstring.
    metadata = {"format": "pt", "cpmlang_version": cpmlang.__version__, "relation": str(relation)}
    return write_artifact(directory, tensors, info, render_card(card, info), KIND, metadata=metadata)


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
            if isinstance(v, list) and not any(isinstance(x, (dict, list)) for x in v):
                lines.append(f"{indent}- {', '.join(_scalar(x) for x in v)}")  # a row, e.g. (step, loss)
            elif isinstance(v, (dict, list)):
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
    lines = [
        "---",
        "library_name: cpmlang",
        "tags:",
        "- cpmlang",
        "- diffusion",
        "- primitive",
        f"- {relation}",
        "---",
        "",
        f"# Primitive `{relation}`",
        "",
    ]
    count = int((info or {}).get("model", {}).get("num_poses", 2))
    poses = "the two key poses (start, end)" if count == 2 else f"{count} key poses (start, {count - 2} middle, end)"
    lines.append(
        f"A part-conditioned diffusion model over {poses} of the function "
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


def load_primitive(directory: str | Path, device: str | torch.device = "cpu", verify_hash: bool = True) -> LoadedPrimitive:
    """Load a primitive saved by :func:`save_primitive` (no pickle involved).

    Args:
        directory: the primitive's directory.
        device: where to put the denoiser.
        verify_hash: check the weights' sha256 against ``config.json`` (which must record it);
            ``False`` skips that check (for tests of the other checks).

    Raises:
        WeightsError: naming the file, when a file is missing, unreadable, truncated or
            corrupted; when ``config.json`` lacks the weights' sha256, has a value of the wrong
            type or an implausible size (naming the key); or when the weights do not match the
            config (missing or unexpected tensors, wrong shapes, another hash). Every check of
            sizes happens before the network is built.
    """
    directory = Path(directory)
    config_path, weights_path = directory / CONFIG_NAME, directory / WEIGHTS_NAME

    def expected(parsed) -> dict:
        # From a network on the meta device (no memory): a config whose sizes the weights do not
        # have fails here, before anything of its size is allocated.
        try:
            with torch.device("meta"):
                return {f"denoiser.{k}": tuple(v.shape) for k, v in PrimitiveDenoiser(parsed[0]).state_dict().items()}
        except CpmError as error:
            raise WeightsError(f"{config_path}: model: {error}") from None
        except (TypeError, ValueError, RuntimeError) as error:
            raise WeightsError(f"{config_path}: model: the network cannot be built from it ({error})") from None

    def normalizer_problems(parsed, shapes: dict) -> list[str]:
        problems = []
        for key in ("normalizer.mean", "normalizer.std"):
            if key not in shapes:
                problems.append(f"missing tensor {key}")
            elif shapes[key] != (parsed[0].num_poses, 6):
                problems.append(f"{key} has shape {shapes[key]}, expected ({parsed[0].num_poses}, 6)")
        return problems

    artifact = read_artifact(
        directory, KIND, parse=_parse_config, expected=expected, more_problems=normalizer_problems, verify=verify_hash
    )
    info, tensors = artifact.info, artifact.tensors
    config, schedule_section = artifact.parsed
    nonfinite = [k for k, v in tensors.items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if nonfinite:
        raise WeightsError(f"{weights_path}: does not match {CONFIG_NAME}: non-finite values in {few(nonfinite)}")
    try:
        schedule = NoiseSchedule.from_config(schedule_section)
    except CpmError as error:
        raise WeightsError(f"{config_path}: {error}") from None
    try:
        normalizer = TangentNormalizer(
            tensors["normalizer.mean"],
            tensors["normalizer.std"],
            min_std=_min_std(info, config, config_path),
        )
    except CpmError as error:
        raise WeightsError(f"{weights_path}: {error}") from None
    denoiser = PrimitiveDenoiser(config)
    dtypes = {k: v.dtype for k, v in denoiser.state_dict().items()}
    state = {k[len("denoiser.") :]: v.to(dtypes[k[len("denoiser.") :]]) for k, v in tensors.items() if k.startswith("denoiser.")}
    denoiser.load_state_dict(state, strict=True)
    denoiser.eval().to(device)
    return LoadedPrimitive(
        denoiser=denoiser,
        normalizer=normalizer,
        schedule=schedule,
        config=config,
        relation=info.get("relation", directory.name),
        directory=directory,
        info=info,
    )


# The schedule section's keys and the types their values must have (besides "class_name").
_SCHEDULE_TYPES = {"num_steps": int, "beta_start": float, "beta_end": float, "beta_schedule": str, "variance": str}


def _parse_config(info: dict, config_path: Path) -> tuple[ModelConfig, dict]:
    """The ModelConfig and the (type-checked) schedule section of a ``config.json`` (its class and
    format_version are :func:`~cpmlang.artifacts.read_artifact`'s to check)."""
    if "relation" in info and not isinstance(info["relation"], str):
        raise WeightsError(f"{config_path}: relation must be a string, got {type_name(info['relation'])}")
    for key in ("model", "schedule"):
        if not isinstance(info.get(key), dict):
            raise WeightsError(f"{config_path}: missing or invalid {key!r} section")
    try:
        config = ModelConfig.from_dict(info["model"], source=f"{config_path}: model")
    except CpmError as error:
        raise WeightsError(str(error) if str(config_path) in str(error) else f"{config_path}: {error}") from None
    schedule = info["schedule"]
    for key, value in schedule.items():
        if key == "class_name":
            continue
        wanted = _SCHEDULE_TYPES.get(key)
        if wanted is None:
            raise WeightsError(f"{config_path}: schedule: unknown key {key!r}; known keys: {', '.join(_SCHEDULE_TYPES)}")
        ok = (isinstance(value, (int, float)) if wanted is float else isinstance(value, wanted)) and not isinstance(value, bool)
        if not ok:
            raise WeightsError(
                f"{config_path}: schedule: {key} has the wrong type ({type_name(value)}: {value!r}); expected {wanted.__name__}"
            )
    if schedule.get("num_steps", config.diffusion_steps) != config.diffusion_steps:
        raise WeightsError(
            f"{config_path}: schedule has {schedule['num_steps']} steps but the model config says {config.diffusion_steps}"
        )
    return config, schedule


def _min_std(info: dict, config: ModelConfig, config_path: Path) -> tuple[float, ...]:
    section = info.get("normalizer", {})
    if not isinstance(section, dict):
        raise WeightsError(f"{config_path}: normalizer must be an object, got {type_name(section)}")
    value = section.get("min_std", list(config.min_std))
    if (
        not isinstance(value, list)
        or len(value) != 6
        or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)
    ):
        raise WeightsError(f"{config_path}: normalizer.min_std must be a list of 6 numbers, got {value!r}")
    return tuple(float(x) for x in value)
