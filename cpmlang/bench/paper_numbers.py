"""The paper's published numbers (Liu et al., CoRL 2023), copied from its LaTeX tables.

These are reference values for the report, printed beside ours and always labelled as the
paper's; nothing is computed from them. Scores are task completion scores (0-100, tables 1-4),
success rates are percentages with the paper's spread over 3 seeds (appendix tables).
Keys: method names of :mod:`cpmlang.baselines`, tasks, held-out function categories.
"""

from __future__ import annotations

_CATEGORIES = (
    ("pour", "bowl"),
    ("pour", "wine_glass"),
    ("pour", "mug"),
    ("pour", "pan"),
    ("safe_place", "fork"),
    ("safe_place", "pen"),
    ("safe_place", "scissors"),
)

# Table 1: novel instances, task score.
TABLE1 = {
    "transformer_bc": {"pour": 19.21, "safe_place": 37.11},
    "taxpose": {"pour": 21.71, "safe_place": 76.97},
    "pc_ddpm": {"pour": 75.83, "safe_place": 51.55},
    "part_aware_pc_ddpm": {"pour": 75.28, "safe_place": 42.68},
    "cpm": {"pour": 80.00, "safe_place": 70.99},
}

# Table 2: novel categories (the held-out function category), task score.
_TABLE2_ROWS = {
    "transformer_bc": (10.23, 20.91, 6.06, 32.04, 26.15, 31.93, 26.44),
    "taxpose": (23.32, 3.82, 8.64, 46.14, 50.90, 67.60, 36.80),
    "pc_ddpm": (63.02, 75.95, 71.39, 64.39, 40.60, 46.63, 32.34),
    "part_aware_pc_ddpm": (58.98, 72.11, 67.11, 66.17, 39.76, 48.04, 28.15),
    "cpm": (79.32, 81.44, 77.57, 62.13, 55.94, 59.45, 63.35),
}
TABLE2 = {m: {f"{t}/{c}": v for (t, c), v in zip(_CATEGORIES, row)} for m, row in _TABLE2_ROWS.items()}

# Table 3: ablations, task score averaged over the held-out categories.
TABLE3 = {
    "cpm_6d": {"pour": 71.22, "safe_place": 68.77},
    "cpm_train_composed": {"pour": 69.89, "safe_place": 48.46},
    "cpm": {"pour": 75.11, "safe_place": 59.58},
}

# Table 4: single primitives vs composition, averaged over the held-out categories.
# (*: the paper removed test cases without the primitive's parts.)
TABLE4 = {
    "pour": {"primitive:align": 70.05, "primitive:facing_up": 16.42, "primitive:tilt": 68.69, "cpm": 75.11},
    "safe_place": {"primitive:contain": 41.22, "primitive:touch": 9.34, "primitive:place": 39.86, "cpm": 59.58},
}

# Appendix tables: success rates (mean, std over 3 seeds).
TABLE1_SUCCESS = {
    "transformer_bc": {"pour": (17.53, 3.13), "safe_place": (33.27, 2.14)},
    "taxpose": {"pour": (21.33, 0.58), "safe_place": (74.00, 1.00)},
    "pc_ddpm": {"pour": (70.67, 1.27), "safe_place": (48.73, 2.97)},
    "part_aware_pc_ddpm": {"pour": (73.60, 2.60), "safe_place": (36.53, 2.20)},
    "cpm": {"pour": (76.87, 1.70), "safe_place": (68.87, 2.25)},
}
_TABLE2_SUCCESS_ROWS = {
    "transformer_bc": ((10.00, 2.51), (19.20, 0.92), (5.80, 1.93), (29.33, 2.04), (24.00, 1.51), (27.33, 2.34), (18.47, 2.93)),
    "taxpose": ((21.00, 1.00), (3.00, 1.00), (8.00, 1.00), (42.67, 2.08), (47.67, 3.21), (62.67, 4.04), (33.33, 1.15)),
    "pc_ddpm": ((56.53, 2.00), (70.67, 3.06), (68.67, 4.31), (59.93, 2.80), (38.00, 3.83), (43.47, 1.68), (28.47, 0.83)),
    "part_aware_pc_ddpm": (
        (54.87, 2.10),
        (68.33, 2.97),
        (65.20, 4.61),
        (62.00, 3.56),
        (28.67, 1.68),
        (42.40, 3.12),
        (17.67, 2.70),
    ),
    "cpm": ((76.40, 1.78), (78.93, 3.14), (76.00, 5.26), (54.67, 1.50), (53.93, 2.91), (56.53, 2.04), (62.07, 1.72)),
}
TABLE2_SUCCESS = {m: {f"{t}/{c}": v for (t, c), v in zip(_CATEGORIES, row)} for m, row in _TABLE2_SUCCESS_ROWS.items()}

# The held-out categories of tables 2-4, per task, in the paper's column order.
PAPER_CATEGORIES = {"pour": ("bowl", "wine_glass", "mug", "pan"), "safe_place": ("fork", "pen", "scissors")}


def paper_value(table: str, method: str, task: str, category: str | None = None) -> float | tuple[float, float] | None:
    """The paper's number for one cell, or None where the paper has none."""
    if table == "table1":
        return TABLE1.get(method, {}).get(task)
    if table == "table1_success":
        return TABLE1_SUCCESS.get(method, {}).get(task)
    if table == "table2":
        return TABLE2.get(method, {}).get(f"{task}/{category}")
    if table == "table2_success":
        return TABLE2_SUCCESS.get(method, {}).get(f"{task}/{category}")
    if table == "table3":
        return TABLE3.get(method, {}).get(task)
    if table == "table4":
        return TABLE4.get(task, {}).get(method)
    return None
