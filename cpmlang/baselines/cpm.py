"""CPM itself and its single primitives, as benchmark methods.

* ``cpm``: trains every primitive of ``skills/<task>.cpm`` with
  :func:`cpmlang.models.train.train_primitive` on the split's training ids (exported into the
  experiment's folder, never the shipped ``primitives/``), and samples with
  :func:`cpmlang.compose.pipeline.run_skill`, composing them at inference time.
* ``primitive:<relation>`` (paper, table 4): one of those primitives alone, sampled through a
  skill of that single constraint. It reuses the ``cpm`` experiment's weights
  (``trains_as = "cpm"``), and applies only to scenes that have the constraint's parts (the
  paper removed the others: table 4's asterisks).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import torch

from cpmlang.baselines.base import PoseModel
from cpmlang.errors import CpmError
from cpmlang.tasks import load_task_skill, skill_supported

__all__ = ["CPM", "SinglePrimitive"]


def _trained(directory: Path) -> bool:
    from cpmlang.models.io import load_primitive

    try:
        load_primitive(directory)
    except CpmError:
        return False
    return True


class CPM(PoseModel):
    """Composable part-based manipulation: one primitive per relation, composed at inference."""

    name = "cpm"
    display_name = "CPM (ours)"
    composition = "pullback"  # how the primitives' noise predictions are summed (ComposedSampler)

    def train(self, data_dir, split, task, config, run_dir, *, max_steps=None, max_time=None) -> Path:
        from cpmlang.models.train import train_primitive

        run_dir = Path(run_dir)
        artifacts = run_dir / "artifacts"
        stats = {}
        for relation in load_task_skill(task).relations:
            out = artifacts / relation
            if _trained(out):  # a resumed experiment keeps the primitives it finished
                continue
            result = train_primitive(
                relation,
                data_dir=data_dir,
                config=config,
                split=split,
                max_steps=max_steps,
                max_time=max_time,
                out_dir=out,
                run_dir=run_dir / "runs" / relation,
                threads=torch.get_num_threads(),
                progress=False,
            )
            stats[relation] = {"steps": result.steps, "seconds": round(result.seconds, 2), "best_val_loss": result.best_val_loss}
            # Lightning's resume checkpoints are not needed once the weights are exported.
            shutil.rmtree(run_dir / "runs" / relation / "checkpoints", ignore_errors=True)
        self.write_info(artifacts, task, split, config, training=stats)
        self.load(artifacts)
        return artifacts

    def load(self, artifacts) -> CPM:
        from cpmlang.models.io import load_primitive

        artifacts = Path(artifacts)
        info = self.read_info(artifacts)
        self.graph = load_task_skill(info["task"])
        self.primitives = {relation: load_primitive(artifacts / relation) for relation in self._relations()}
        return self

    def _relations(self) -> tuple[str, ...]:
        return self.graph.relations

    def applicable(self, scene) -> bool:
        return skill_supported(self.graph, scene)

    def reweight(self, weights: dict[str, float]) -> CPM:
        self.graph = self.graph.reweighted(weights)
        return self

    def sample(self, scene, num_samples: int, seed: int) -> np.ndarray:
        from cpmlang.compose.pipeline import run_skill

        # Every sample is scored, so the ranking (which only orders them) is skipped.
        result = run_skill(
            self.graph,
            scene,
            num_samples,
            seed=seed,
            sampler=self.sampler,
            steps=self.sampler_steps,
            primitives=self.primitives,
            rank=False,
            composition=self.composition,
        )
        return result.poses


class DirectSumCPM(CPM):
    """Ablation: CPM's primitives composed by the paper's literal update, the sum of the noise
    predictions with no pull-back between part frames (table 3; trains as ``cpm``)."""

    name = "cpm_direct_sum"
    display_name = "CPM, direct sum of noise predictions (paper's update, no pull-back)"
    trains_as = "cpm"
    composition = "sum"


class SinglePrimitive(CPM):
    """One of the skill's primitives alone (``primitive:<relation>``)."""

    name = "primitive"
    parametrised = True
    trains_as = "cpm"

    @classmethod
    def parameter_name(cls) -> str:
        return "relation"

    @property
    def label(self) -> str:
        constraint = getattr(self, "constraint", None)
        if constraint is None:
            return f"<{self.parameter}>"
        return f"<{constraint.relation}, {constraint.function_part}, {constraint.anchor_part}>"

    def _relations(self) -> tuple[str, ...]:
        matches = [c for c in self.graph.constraints if c.relation == self.parameter]
        if not matches:
            raise CpmError(
                f"skill '{self.graph.skill}' has no constraint with relation '{self.parameter}' (it uses {', '.join(self.graph.relations)})"
            )
        self.constraint = matches[0]
        return (self.parameter,)

    def applicable(self, scene) -> bool:
        return (
            self.constraint.function_part in scene.function.part_names and self.constraint.anchor_part in scene.anchor.part_names
        )

    def sample(self, scene, num_samples: int, seed: int) -> np.ndarray:
        from cpmlang.compose.pipeline import build_terms
        from cpmlang.compose.sampler import ComposedSampler

        terms = build_terms([self.constraint], scene, self.primitives, seed)
        return ComposedSampler(terms).sample(num_samples, seed=seed, sampler=self.sampler, steps=self.sampler_steps).numpy()
