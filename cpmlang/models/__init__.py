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


# Every name is imported on first use: `cpmlang.models.sampling`'s table of samplers is read by
# the CLI without torch, and code that samples never pays for `import lightning`.
_HOMES = {
    "PRESETS": "config",
    "ModelConfig": "config",
    "resolve_config": "config",
    "PrimitiveDenoiser": "denoiser",
    "ENCODERS": "encoders",
    "build_encoder": "encoders",
    "register_encoder": "encoders",
    "LoadedPrimitive": "io",
    "WeightsError": "io",
    "load_primitive": "io",
    "save_primitive": "io",
    "TangentNormalizer": "normalization",
    "NoiseSchedule": "schedule",
    "ScheduleConfig": "schedule",
    "PrimitiveModule": "module",
    "PrimitiveDataModule": "module",
    "train_primitive": "train",
}


def __getattr__(name: str):
    if name in _HOMES:
        import importlib

        return getattr(importlib.import_module(f"cpmlang.models.{_HOMES[name]}"), name)
    raise AttributeError(f"module 'cpmlang.models' has no attribute {name!r}")
