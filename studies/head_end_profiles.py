"""Issue 14, a diagnosis: can a tool's head end be told from its shape's profile on a category
never seen? Nothing is chosen here.

Protocol (fixed before the run):

* **clouds**: every tool cloud of the two validation renders ``data/val`` and ``data/val3``
  (fresh instances; no benchmark test cloud) with at least 5 head points;
* **features**: the cloud along its principal horizontal axis, cut into 12 bins of its length;
  per bin its width, thickness, share of the points and mean height, each scaled by its largest
  bin, and the tool's length: the profile a hand-made "head end" rule would read. Each cloud
  gives two examples, its profile with the head at the far end (label 1) and reversed (label 0);
* **classifiers**: logistic regression and a one-hidden-layer network (32 units), Adam, 500
  full-batch steps, weight decay 1e-3, seed 0;
* **measure**: leave-one-category-out accuracy (trained on the other eight tool categories),
  per category; 0.5 is a coin, below 0.5 means the category's head sits where the other
  categories' bodies do;
* **why** (a second table): per category, the share of its clouds whose head end (the last
  third of the length) is wider, and higher, than its other end (the first third), from the
  same profiles.

With ``--extra DIR`` the tool clouds of ``DIR`` whose categories the renders lack (the
segmenter-only spatula and ladle, ``cpmlang data clouds --function-categories spatula ladle``)
join every training set and are never left out: would more tools whose head is their wide end
move a left-out fork or spoon? Its result is ``results/segmenter-head-end-wide.{json,md}``.

Usage::

    python studies/head_end_profiles.py        # results/segmenter-head-end.{json,md}
    cpmlang data clouds --num 300 --seed 11 --function-categories spatula ladle --out data/wide-val
    python studies/head_end_profiles.py --extra data/wide-val
"""

from __future__ import annotations

import sys

import numpy as np

BINS = 12
RENDERS = ("data/val", "data/val3")


def profile(points: np.ndarray, head: np.ndarray) -> np.ndarray:
    """The profile features of a tool cloud (N, 3), head towards the far end."""
    xy = points[:, :2] - points[:, :2].mean(axis=0)
    axis = np.linalg.svd(xy, full_matrices=False)[2][0]
    along, across = xy @ axis, xy @ np.array([-axis[1], axis[0]])
    height = points[:, 2] - points[:, 2].min()
    if along[head].mean() < along.mean():
        along = -along
    bins = np.minimum(((along - along.min()) / max(np.ptp(along), 1e-9) * BINS).astype(int), BINS - 1)
    rows = np.zeros((4, BINS))
    for k in range(BINS):
        chosen = bins == k
        if chosen.sum() >= 2:
            rows[:, k] = np.ptp(across[chosen]), np.ptp(height[chosen]), chosen.mean(), height[chosen].mean()
    rows /= np.maximum(rows.max(axis=1, keepdims=True), 1e-9)
    return np.concatenate([rows.reshape(-1), [np.ptp(along)]])


def reversed_profile(features: np.ndarray) -> np.ndarray:
    rows = features[:-1].reshape(4, BINS)[:, ::-1]
    return np.concatenate([rows.reshape(-1), features[-1:]])


def accuracy(train_x, train_y, test_x, test_y, hidden: bool) -> float:
    import torch

    torch.manual_seed(0)
    width = train_x.shape[1]
    model = (
        torch.nn.Sequential(torch.nn.Linear(width, 32), torch.nn.ReLU(), torch.nn.Linear(32, 1))
        if hidden
        else torch.nn.Linear(width, 1)
    )
    optimiser = torch.optim.Adam(model.parameters(), 1e-2, weight_decay=1e-3)
    x, y = torch.tensor(train_x, dtype=torch.float32), torch.tensor(train_y, dtype=torch.float32)
    for _ in range(500):
        optimiser.zero_grad()
        torch.nn.functional.binary_cross_entropy_with_logits(model(x)[:, 0], y).backward()
        optimiser.step()
    with torch.no_grad():
        predicted = model(torch.tensor(test_x, dtype=torch.float32))[:, 0] > 0
    return float((predicted.numpy() == (test_y > 0.5)).mean())


def main() -> None:
    import argparse

    from cpmlang.bench.report import protocol_bullets, write_result
    from cpmlang.data.clouds import load_clouds
    from cpmlang.objects.catalog import CATEGORIES, PART_NAMES

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--extra", default=None, help="a cloud set whose other tool categories join every training set")
    args = parser.parse_args()
    head_column = PART_NAMES.index("head")
    features, labels, categories = [], [], []
    renders = list(RENDERS) + ([args.extra] if args.extra else [])
    seen: set[str] = set()
    for render in renders:
        clouds = load_clouds(render)
        extra = render == args.extra
        for c in range(len(clouds)):
            category = str(clouds.categories[c])
            if CATEGORIES[category].kind != "tool" or (extra and category in seen):
                continue
            if not extra:
                seen.add(category)
            points, truth = clouds.cloud(c)
            if truth[:, head_column].sum() < 5:
                continue
            forward = profile(points, truth[:, head_column])
            features += [forward, reversed_profile(forward)]
            labels += [1.0, 0.0]
            categories += [category, category]
    x, y, categories = np.array(features), np.array(labels), np.array(categories)
    ends = {}
    third = BINS // 3
    for category in sorted(set(categories)):
        forward = x[(categories == category) & (y > 0.5), :-1].reshape(-1, 4, BINS)
        width, height = forward[:, 0], forward[:, 3]
        ends[category] = {
            "head_end_wider": float((width[:, -third:].mean(1) > width[:, :third].mean(1)).mean()),
            "head_end_higher": float((height[:, -third:].mean(1) > height[:, :third].mean(1)).mean()),
        }
    rows = {}
    for category in sorted(seen):
        out = categories == category
        rows[category] = {
            "clouds": int(out.sum() // 2),
            "logistic": accuracy(x[~out], y[~out], x[out], y[out], hidden=False),
            "hidden_layer": accuracy(x[~out], y[~out], x[out], y[out], hidden=True),
        }
    added = sorted(set(categories) - seen)
    lines = [
        "# Which end is a tool's head, from its profile, on a category never seen (issue 14, diagnosis)",
        "",
        *(
            [
                f"Every training set also has the tool clouds of `{args.extra}` ({', '.join(added)}: {int(np.isin(categories, added).sum() // 2)} clouds)."
            ]
            if added
            else []
        ),
        "",
        "Protocol (fixed before the run):",
        "",
        *protocol_bullets(__doc__, "Protocol (fixed before the run):", "Usage"),
        "",
        "| left-out category | clouds | logistic regression | one hidden layer |",
        "|---|---:|---:|---:|",
    ]
    for category, row in rows.items():
        lines.append(f"| {category} | {row['clouds']} | {row['logistic']:.2f} | {row['hidden_layer']:.2f} |")
    lines += [
        "",
        "Which end is wider and which is higher (share of a category's clouds; the head end is the last third of the length):",
        "",
        "| category | head end wider | head end higher |",
        "|---|---:|---:|",
        *(f"| {c} | {e['head_end_wider']:.2f} | {e['head_end_higher']:.2f} |" for c, e in ends.items()),
    ]
    write_result(
        "segmenter-head-end-wide" if added else "segmenter-head-end",
        {
            "renders": list(RENDERS),
            "extra": args.extra,
            "extra_categories": added,
            "bins": BINS,
            "categories": rows,
            "ends": ends,
        },
        "\n".join(lines),
        command="python studies/head_end_profiles.py " + " ".join(sys.argv[1:]),
    )


if __name__ == "__main__":
    main()
