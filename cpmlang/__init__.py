"""cpmlang: manipulation skills as part-to-part constraints, executed by composing diffusion models.

The package is laid out by architecture layer (see README, "Layout"):
``lang`` (the .cpm language), ``geometry`` (SE(3)), ``objects`` (procedural part-labelled objects),
``sim`` (PyBullet worlds, rendering, scores), ``data`` (demonstrations and training examples),
``models`` (primitive diffusion models), ``compose`` (the composed sampler), ``bench``
(benchmark harness) and ``cli`` (the ``cpmlang`` command).
"""

__version__ = "0.1.0"
