"""``cpmlang segment``: label a scene's parts with the learned segmenter."""

from __future__ import annotations


def register(subparsers) -> None:
    segment = subparsers.add_parser(
        "segment", help="predict part masks for a scene (or a raw scene cloud) with the learned segmenter"
    )
    source = segment.add_mutually_exclusive_group(required=True)
    source.add_argument("scene", nargs="?", help="scene.npz (its part keys, if any, are replaced)")
    source.add_argument("--cloud", help="one point cloud of a whole table scene (.npz key 'points', or .ply)")
    segment.add_argument("--function-near", default=None, help="x,y,z near the function object (with --cloud)")
    segment.add_argument("--anchor-near", default=None, help="x,y,z near the anchor object (with --cloud)")
    segment.add_argument("-o", "--out", required=True, help="labelled scene.npz")
    segment.add_argument("--weights", default=None, help="segmenter folder (default weights/segmenter)")
    segment.set_defaults(func=_segment)


def parse_point(text: str | None, option: str | None = None):
    """``"x,y,z"`` in metres as a list of three finite floats (None stays None); ``option``
    (``"--function-near"``) names the option in the error."""
    import math

    from cpmlang.errors import CpmError

    if text is None:
        return None
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        where = f"{option}: " if option else ""
        raise CpmError(f"{where}expected a point as x,y,z in metres (three finite numbers), got {text!r}")
    return values


def scene_from_input(
    scene_path=None,
    cloud_path=None,
    function_near=None,
    anchor_near=None,
    weights=None,
    force=False,
    extra_roles=(),
    extra_near=None,
):
    """A scene with part masks: as loaded, segmented when it lacks part keys (or ``force``), or
    from a raw cloud (with an object for each of ``extra_roles``, hinted by ``extra_near``).

    Returns:
        ``(scene, predictions)``: ``predictions`` (role -> the segmenter's
        :class:`~cpmlang.perception.segmenter.PartPrediction`) when the masks are the
        segmenter's, else None.
    """
    from cpmlang.errors import CpmError
    from cpmlang.scene import load_scene

    if cloud_path is None:
        scene = load_scene(scene_path, require_parts=False)
        if not force and scene.anchor.part_names and scene.function.part_names:
            return scene, None  # nothing to segment: neither torch nor the segmenter is loaded
    from cpmlang.perception.raw_scene import label_scene, load_cloud, relabel_scene, split_scene_objects
    from cpmlang.perception.segmenter import DEFAULT_DIRECTORY, load_segmenter

    if cloud_path is not None:
        points = load_cloud(cloud_path)
        try:
            objects = split_scene_objects(points, function_near, anchor_near, tuple(extra_roles), extra_near)
        except CpmError as error:  # the objects could not be found: say in which cloud
            raise CpmError(f"{cloud_path}: {error}") from None
        extras = {role: objects[role] for role in extra_roles}
        return label_scene(objects["function"], objects["anchor"], load_segmenter(weights or DEFAULT_DIRECTORY), extras)
    return scene, relabel_scene(scene, load_segmenter(weights or DEFAULT_DIRECTORY))


def describe_parts(scene, predictions: dict | None = None) -> str:
    """One line per object: its points, centroid and parts found (points, and the segmenter's
    mean confidence on them when ``predictions`` are given)."""
    from cpmlang.objects.catalog import PART_NAMES

    lines = []
    labels = [("function", "function object F"), ("anchor", "anchor A")] + [(r, f"object {r}") for r in scene.extras]
    for role, label in labels:
        observation = scene.role(role)
        centre = ", ".join(f"{v:.3f}" for v in observation.centroid)
        parts = []
        for j, name in enumerate(observation.part_names):
            mask = observation.part_masks[:, j]
            text = f"{name} {int(mask.sum())}"
            if predictions is not None:
                text += f" ({predictions[role].probabilities[mask, PART_NAMES.index(name)].mean():.2f})"
            parts.append(text)
        heading = "parts (points, mean confidence)" if predictions is not None else "parts (points)"
        lines.append(f"{label}: {len(observation.points)} points at ({centre}); {heading}: {', '.join(parts) or 'none'}")
    return "\n".join(lines)


def _segment(args) -> int:
    from cpmlang.scene import save_scene

    scene, predictions = scene_from_input(
        args.scene,
        args.cloud,
        parse_point(args.function_near, "--function-near"),
        parse_point(args.anchor_near, "--anchor-near"),
        args.weights,
        force=True,
    )
    save_scene(scene, args.out)
    print(describe_parts(scene, predictions))
    print(f"wrote {args.out}")
    return 0
