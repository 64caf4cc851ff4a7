"""Demonstration shards on disk: one ``.npz`` per block of candidates, written atomically.

A shard holds the *kept* (successful) demonstrations of its block of candidate indices and a
table of every attempt (for the statistics). Point clouds of different sizes are stored
concatenated with offsets, and part masks use the fixed column order of
:data:`cpmlang.objects.catalog.PART_NAMES`, so a shard needs no pickle to load.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cpmlang import numerics
from cpmlang.errors import CpmError
from cpmlang.files import atomic_save_npz, atomic_write_text
from cpmlang.objects.catalog import PART_NAMES


@dataclass
class Demonstration:
    """One successful demonstration, as rendered and simulated."""

    demo_id: str
    task: str
    function_category: str
    anchor_category: str
    function_seed: int
    anchor_seed: int
    scene_seed: int
    function_points: np.ndarray  # (N_F, 3) float32, world frame, as observed
    function_masks: np.ndarray  # (N_F, len(PART_NAMES)) bool
    anchor_points: np.ndarray  # (N_A, 3) float32
    anchor_masks: np.ndarray  # (N_A, len(PART_NAMES)) bool
    function_pose: np.ndarray  # (4, 4) canonical-to-world pose of F as observed
    anchor_pose: np.ndarray  # (4, 4)
    poses: np.ndarray  # (N, 4, 4) expert key poses, N = the dataset's keyposes (docs/formats.md, Conventions)
    score: float

    def part_points(self, role: str, part: str) -> np.ndarray:
        """Points (n, 3) of ``part`` of the function (``"F"``) or anchor (``"A"``) object."""
        points, masks = (self.function_points, self.function_masks) if role == "F" else (self.anchor_points, self.anchor_masks)
        return points[masks[:, PART_NAMES.index(part)]]

    def parts(self, role: str) -> list[str]:
        """Names of the parts observed (with at least one point) on F or A."""
        masks = self.function_masks if role == "F" else self.anchor_masks
        return [name for j, name in enumerate(PART_NAMES) if masks[:, j].any()]

    def to_scene(self):
        """The demonstration's scene (points, masks, categories, seeds and poses; no meshes)."""
        from cpmlang.scene import ObjectObservation, Scene

        def observation(points, masks, category, seed, pose):
            present = [j for j in range(len(PART_NAMES)) if masks[:, j].any()]
            return ObjectObservation(
                points=points,
                part_names=[PART_NAMES[j] for j in present],
                part_masks=masks[:, present],
                category=category,
                seed=seed,
                pose=pose,
            )

        return Scene(
            anchor=observation(self.anchor_points, self.anchor_masks, self.anchor_category, self.anchor_seed, self.anchor_pose),
            function=observation(
                self.function_points, self.function_masks, self.function_category, self.function_seed, self.function_pose
            ),
        )


def _masks_in_catalogue_order(observation) -> np.ndarray:
    masks = np.zeros((len(observation.points), len(PART_NAMES)), dtype=bool)
    for j, name in enumerate(observation.part_names):
        masks[:, PART_NAMES.index(name)] = observation.part_masks[:, j]
    return masks


def write_shard(path: Path, kept: list[tuple], attempts: list[dict], keyposes: int = 2) -> None:
    """Write one shard.

    Args:
        kept: (demo_id, case, scene, poses, score) of each successful candidate.
        attempts: one dict per candidate: index, function_category, anchor_category, score, success.
        keyposes: the number of key poses of each demonstration (its poses are (keyposes, 4, 4)).
    """
    arrays: dict[str, np.ndarray] = {
        "attempt_index": np.array([a["index"] for a in attempts], dtype=np.int64),
        "attempt_function_category": np.array([a["function_category"] for a in attempts], dtype=str),
        "attempt_anchor_category": np.array([a["anchor_category"] for a in attempts], dtype=str),
        "attempt_score": np.array([a["score"] for a in attempts], dtype=np.float64),
        "attempt_success": np.array([a["success"] for a in attempts], dtype=bool),
        "demo_ids": np.array([k[0] for k in kept], dtype=str).reshape(-1),
        "task": np.array([k[1].task for k in kept], dtype=str).reshape(-1),
        "scene_seed": np.array([k[1].scene_seed for k in kept], dtype=np.int64),
        "poses": np.array([k[3] for k in kept], dtype=np.float64).reshape(-1, keyposes, 4, 4),
        "score": np.array([k[4] for k in kept], dtype=np.float64),
    }
    for role in ("function", "anchor"):
        observations = [getattr(k[2], role) for k in kept]
        counts = [len(o.points) for o in observations]
        arrays[f"{role}_offsets"] = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        arrays[f"{role}_points"] = (
            np.concatenate([o.points for o in observations]).astype(np.float32) if kept else np.zeros((0, 3), np.float32)
        )
        arrays[f"{role}_masks"] = (
            np.concatenate([_masks_in_catalogue_order(o) for o in observations]) if kept else np.zeros((0, len(PART_NAMES)), bool)
        )
        arrays[f"{role}_category"] = np.array([o.category for o in observations], dtype=str).reshape(-1)
        arrays[f"{role}_seed"] = np.array([o.seed for o in observations], dtype=np.int64)
        arrays[f"{role}_pose"] = np.array([o.pose for o in observations], dtype=np.float64).reshape(-1, 4, 4)
    atomic_save_npz(path, **arrays)


def _load_shard(path: Path, keys=None) -> dict[str, np.ndarray]:
    """The arrays of a shard (only those for which ``keys(name)`` holds, when given)."""
    try:
        with np.load(path, allow_pickle=False) as archive:
            return {name: archive[name] for name in archive.files if keys is None or keys(name)}
    except Exception as error:  # noqa: BLE001 - any unreadable shard is the same user-facing problem
        raise CpmError(
            f"{path}: not a readable demonstration shard ({error}); delete it and rerun `cpmlang data generate` to rebuild it"
        ) from None


def _attempts(data: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {k[len("attempt_") :]: v for k, v in data.items() if k.startswith("attempt_")}


def read_attempts(path: Path) -> dict[str, np.ndarray]:
    """Read only one shard's attempts table (no point clouds are decompressed)."""
    return _attempts(_load_shard(path, lambda name: name.startswith("attempt_")))


def read_shard(path: Path) -> tuple[list[Demonstration], dict[str, np.ndarray]]:
    """Read one shard: its demonstrations and its attempts table."""
    data = _load_shard(path)
    demos = []
    for i, demo_id in enumerate(data["demo_ids"]):
        f0, f1 = data["function_offsets"][i : i + 2]
        a0, a1 = data["anchor_offsets"][i : i + 2]
        demos.append(
            Demonstration(
                demo_id=str(demo_id),
                task=str(data["task"][i]),
                function_category=str(data["function_category"][i]),
                anchor_category=str(data["anchor_category"][i]),
                function_seed=int(data["function_seed"][i]),
                anchor_seed=int(data["anchor_seed"][i]),
                scene_seed=int(data["scene_seed"][i]),
                function_points=data["function_points"][f0:f1],
                function_masks=data["function_masks"][f0:f1],
                anchor_points=data["anchor_points"][a0:a1],
                anchor_masks=data["anchor_masks"][a0:a1],
                function_pose=data["function_pose"][i],
                anchor_pose=data["anchor_pose"][i],
                poses=data["poses"][i],
                score=float(data["score"][i]),
            )
        )
    return demos, _attempts(data)


# -- manifests -----------------------------------------------------------------------------------

MANIFEST_NAME = "manifest.json"


def write_manifest(path: str | Path, manifest: dict) -> None:
    """Write a dataset folder's ``manifest.json`` atomically (a killed run leaves none, or a whole one)."""
    atomic_write_text(path, json.dumps(manifest, indent=2))


def read_manifest(path: str | Path, required: tuple[str, ...] = ("shard_size", "base_seed")) -> dict:
    """A dataset folder's ``manifest.json`` (demonstrations or segmenter clouds).

    Raises:
        CpmError: naming the file, when it cannot be read, is not a JSON object, or lacks one of
            ``required`` as an integer. The message says how to recover: the manifest only
            records the shard size and base seed of the shards beside it.
    """
    path = Path(path)
    fix = (
        "it records the shard size and base seed the shards beside it were made with: delete it and rerun "
        "with those settings (it is written again), or use another --out"
    )
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise CpmError(f"{path}: cannot be read ({error.strerror or error})") from None
    except ValueError as error:  # JSONDecodeError, UnicodeDecodeError
        raise CpmError(f"{path}: corrupt dataset manifest, not valid JSON ({error}); {fix}") from None
    if not isinstance(data, dict):
        raise CpmError(f"{path}: corrupt dataset manifest, expected a JSON object; {fix}")
    for key in required:
        value = data.get(key)
        if isinstance(value, bool) or not isinstance(value, int):
            raise CpmError(f"{path}: corrupt dataset manifest, {key} is {value!r}, expected an integer; {fix}")
    return data


def start_or_resume(folder: Path, manifest: dict, what: str) -> None:
    """Write ``folder/manifest.json`` for a new sharded dataset, or check that the one there was
    made with the same ``shard_size``, ``base_seed``, ``keyposes`` (2 where a manifest has
    none), ``function_categories`` (none where a manifest has none) and ``numerics``
    (:mod:`cpmlang.numerics`; not checked where a manifest has none), so resuming adds
    matching shards.

    Raises:
        CpmError: the existing manifest records other settings, naming the file, the key and both
            values; ``what`` names the dataset in the message ("dataset", "cloud dataset").
    """
    manifest = {**manifest, "numerics": numerics.mode()}
    manifest_file = folder / "manifest.json"
    if not manifest_file.exists():
        write_manifest(manifest_file, manifest)
        return
    existing = read_manifest(manifest_file)
    defaults = {"keyposes": 2}
    for key in ("shard_size", "base_seed", "keyposes", "function_categories"):
        if existing.get(key, defaults.get(key)) != manifest.get(key, defaults.get(key)):
            raise CpmError(
                f"{manifest_file}: the existing {what} was made with {key}={existing.get(key, defaults.get(key))}, "
                f"this run asks for {manifest.get(key, defaults.get(key))}; use another --out or the same settings"
            )
    # A manifest from before numerics were recorded says nothing either way.
    if "numerics" in existing and "numerics" in manifest and existing["numerics"] != manifest["numerics"]:
        raise CpmError(
            f"{manifest_file}: the existing {what} was made with {existing['numerics']} numerics, this process runs "
            f"{manifest['numerics']} ones, so new shards would not match the old bit for bit; "
            f"{'set' if existing['numerics'] == 'native' else 'unset'} {numerics.NATIVE_VARIABLE}=1 or use another --out"
        )
