"""The catalogue's PART_WITHIN holds on rendered objects: a tip is head, a rim and a bottom are body."""

import pytest

from cpmlang.objects.catalog import PART_WITHIN
from cpmlang.sim import make_scene


@pytest.mark.parametrize(
    "function, anchor, seed", [("knife", "cup", 0), ("fork", "mug", 1), ("mug", "bowl", 2), ("wine_glass", "pot", 3)]
)
def test_nested_parts_lie_within_their_part(function, anchor, seed):
    scene = make_scene(function, anchor, seed)
    checked = 0
    for observation in (scene.function, scene.anchor):
        for part, within in PART_WITHIN.items():
            if part in observation.part_names and within in observation.part_names:
                inner = observation.part_masks[:, observation.part_names.index(part)]
                outer = observation.part_masks[:, observation.part_names.index(within)]
                assert not (inner & ~outer).any(), (observation.category, part, within)
                checked += 1
    assert checked >= 1
