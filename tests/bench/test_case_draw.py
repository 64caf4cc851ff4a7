"""The benchmark's test cases: a fixed order per seed, and the balanced draw over anchors."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

from cpmlang.bench.jobs import draw_cases


@dataclass
class _Demo:
    index: int
    anchor_category: str

    def to_scene(self):
        return self.index


# 18 wide-anchor demonstrations for every 2 narrow ones: the skew of kept pour demonstrations.
DEMOS = [_Demo(i, "pot" if i % 10 < 9 else "cup") for i in range(100)]


def _anchors(cases):
    return Counter(demo.anchor_category for demo, _ in cases)


def test_the_plain_draw_inherits_the_data_s_skew_and_is_fixed_by_the_seed():
    cases = draw_cases(DEMOS, "pour", "instance", 0, 20, lambda scene: True)
    assert cases == draw_cases(DEMOS, "pour", "instance", 0, 20, lambda scene: True)
    assert cases != draw_cases(DEMOS, "pour", "instance", 1, 20, lambda scene: True)
    assert _anchors(cases)["pot"] >= 14


def test_the_balanced_draw_takes_anchor_categories_in_turn_until_one_runs_out():
    cases = draw_cases(DEMOS, "pour", "instance", 0, 10, lambda scene: True, balance="anchor_category")
    assert _anchors(cases) == {"pot": 5, "cup": 5}
    # Only ten cups exist: beyond them the pots fill the remaining turns.
    cases = draw_cases(DEMOS, "pour", "instance", 0, 30, lambda scene: True, balance="anchor_category")
    assert _anchors(cases) == {"pot": 20, "cup": 10}
    assert len({demo.index for demo, _ in cases}) == 30


def test_the_balanced_draw_skips_unusable_scenes_and_keeps_each_category_s_seeded_order():
    plain = [d.index for d, _ in draw_cases(DEMOS, "pour", "instance", 0, 100, lambda s: True) if d.anchor_category == "cup"]
    usable = lambda scene: scene != plain[0]  # noqa: E731 - the first cup of the seeded order is unusable
    cases = draw_cases(DEMOS, "pour", "instance", 0, 6, usable, balance="anchor_category")
    cups = [demo.index for demo, _ in cases if demo.anchor_category == "cup"]
    assert plain[0] not in cups and cups == plain[1 : 1 + len(cups)]
