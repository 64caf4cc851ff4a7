"""Primitive diffusion models: point-cloud encoders, the diffusion transformer, the noise
schedule, the tangent-space normaliser, Lightning training and safetensors export.

Public API (see each module's docstring):

* :class:`ModelConfig`, :func:`resolve_config`, :data:`PRESETS` (``paper``, ``small``, ``tiny``)
* :class:`NoiseSchedule`, :class:`ScheduleConfig`
* :class:`TangentNormalizer`
* :class:`PrimitiveDenoiser` (``encode_points``, ``denoise``, ``forward``)
* :data:`ENCODERS`, :func:`register_encoder`, :func:`build_encoder`
* :func:`save_primitive`, :func:`load_primitive`, :class:`LoadedPrimitive`, :class:`WeightsError`
* Lightning: :class:`PrimitiveModule`, :class:`PrimitiveDataModule` (``cpmlang.models.module``,
  imported on first use) and :func:`train_primitive` (``cpmlang.models.train``)
"""

from cpmlang.models.config import PRESETS, ModelConfig, resolve_config
from cpmlang.models.denoiser import PrimitiveDenoiser
from cpmlang.models.encoders import ENCODERS, build_encoder, register_encoder
from cpmlang.models.io import LoadedPrimitive, WeightsError, load_primitive, save_primitive
from cpmlang.models.normalization import TangentNormalizer
from cpmlang.models.schedule import NoiseSchedule, ScheduleConfig

__all__ = [
    "ENCODERS",
    "PRESETS",
    "LoadedPrimitive",
    "ModelConfig",
    "NoiseSchedule",
    "PrimitiveDataModule",
    "PrimitiveDenoiser",
    "PrimitiveModule",
    "ScheduleConfig",
    "TangentNormalizer",
    "WeightsError",
    "build_encoder",
    "load_primitive",
    "register_encoder",
    "resolve_config",
    "save_primitive",
    "train_primitive",
]


def __getattr__(name: str):
    # Lightning is imported only by code that trains: the composed sampler loads weights
    # without paying for `import lightning`.
    if name in ("PrimitiveModule", "PrimitiveDataModule"):
        from cpmlang.models import module

        return getattr(module, name)
    if name == "train_primitive":
        from cpmlang.models.train import train_primitive

        return train_primitive
    raise AttributeError(f"module 'cpmlang.models' has no attribute {name!r}")
