"""Packaging hook: a wheel carries the shipped skills, primitives and weights inside the package.

They live beside the package in the checkout (``skills/``, ``primitives/``, ``weights/``); a
non-editable install (``pip install .``, a wheel) copies them to ``cpmlang/_shipped/``, where
``cpmlang.paths.shipped_dir`` finds them, so ``cpmlang demo`` works from any directory. All other
metadata is in pyproject.toml.
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

SHIPPED_FOLDERS = ("skills", "primitives", "weights")  # cpmlang.paths.SHIPPED_FOLDERS (importing it would import the package)


class BuildWithShippedFolders(build_py):
    """``build_py`` that also copies the shipped folders into the built package."""

    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return  # an editable install reads them from the checkout
        root = Path(__file__).resolve().parent
        target = Path(self.build_lib) / "cpmlang" / "_shipped"
        for name in SHIPPED_FOLDERS:
            if (target / name).exists():
                shutil.rmtree(target / name)
            shutil.copytree(root / name, target / name, ignore=shutil.ignore_patterns("__pycache__", ".*"))


setup(cmdclass={"build_py": BuildWithShippedFolders})
