"""``cpmlang.objects`` is light to import: the catalogue is data, the generators load on first use."""

from __future__ import annotations

import subprocess
import sys

import pytest


def test_the_catalogue_loads_no_mesh_code_and_the_rest_loads_on_use():
    code = (
        "import sys\n"
        "import cpmlang.objects as objects\n"
        "from cpmlang.objects.catalog import PART_NAMES, PART_WITHIN\n"
        "assert objects.PART_NAMES == PART_NAMES and 'mug' in objects.CATEGORIES\n"
        "heavy = [m for m in ('manifold3d', 'trimesh', 'pybullet', 'torch') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
        "assert 'cpmlang.objects.generators' not in sys.modules\n"
        "from cpmlang.objects import generate, GENERATORS\n"
        "assert set(GENERATORS) == set(objects.CATEGORIES)\n"
        "assert generate('mug', 0).category == 'mug'\n"
        "assert 'manifold3d' in sys.modules\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_lazy_names_and_unknown_names():
    import cpmlang.objects as objects
    from cpmlang.objects.base import PartLabelledObject
    from cpmlang.objects.sampling import sample_points

    assert objects.PartLabelledObject is PartLabelledObject and objects.sample_points is sample_points
    assert set(objects.__all__) <= set(dir(objects))
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        objects.nothing  # noqa: B018


def test_generate_imported_from_its_module_works_in_a_fresh_process():
    """``cpmlang.objects.timing`` imports ``generate`` straight from ``generators``: it loads the
    generator modules itself."""
    code = "from cpmlang.objects.timing import benchmark_generation\nprint(benchmark_generation(1, ['mug']))\n"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
