"""The training objective, the data module and train_primitive end to end (tiny models)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from models_testkit import synthetic_examples, write_synthetic_data

from cpmlang.errors import CpmError
from cpmlang.models.data import RelationExamples, load_split
from cpmlang.models.io import load_primitive
from cpmlang.models.module import PrimitiveDataModule, PrimitiveExamples, PrimitiveModule
from cpmlang.models.normalization import TangentNormalizer
from cpmlang.models.train import parse_max_time, train_primitive


def test_tiny_model_overfits_a_tiny_dataset(tiny_config):
    """Two examples, the tiny preset: the noise-prediction loss falls at least tenfold
    (measured: 20-35x over seeds; four examples reach only 8-16x in these 500 steps)."""
    torch.manual_seed(0)
    arrays = synthetic_examples(2, points=64)
    examples = RelationExamples(
        "r", None, arrays["anchor_points"], arrays["function_points"], arrays["poses"], arrays["demo_ids"], {}
    )
    config = tiny_config(lr=1e-2)
    module = PrimitiveModule.from_parts(config, TangentNormalizer.from_poses(examples.poses, config.min_std))
    data = PrimitiveExamples(examples, config.num_points, random=False)
    # Each example 16 times per batch: more (t, noise) draws per step, a steadier descent.
    batch = {k: torch.stack([data[i][k] for i in range(len(data))]).repeat(16, *([1] * data[0][k].ndim)) for k in data[0]}

    def fixed_loss() -> float:
        module.eval()
        with torch.no_grad():
            return float(module.diffusion_loss(batch, torch.Generator().manual_seed(0)))

    steps = 500
    optimizer = module.configure_optimizers()
    decay = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, steps)
    before = fixed_loss()
    for _ in range(steps):
        module.train()
        loss = module.diffusion_loss(batch)
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(module.parameters(), config.grad_clip)
        optimizer.step()
        decay.step()
    after = fixed_loss()
    assert after < before / 10, (before, after)


def test_data_module_instance_split_holds_out_val(synthetic_data):
    dm = PrimitiveDataModule(synthetic_data, "align", "instance", num_points=32, batch_size=8)
    dm.setup("fit")
    split = load_split(synthetic_data, "instance")
    assert split.val == []  # so 10% of the 32 training demos are held out, deterministically
    assert dm.summary["val_held_out_from_train"] and dm.summary["val_demos"] == 3
    assert dm.summary["train_examples"] == 29 and dm.summary["excluded_examples"] == 8  # the test demos
    again = PrimitiveDataModule(synthetic_data, "align", "instance", num_points=32, batch_size=8)
    again.setup("fit")
    assert torch.equal(dm.val_set.xi, again.val_set.xi)
    batch = next(iter(dm.train_dataloader()))
    assert batch["anchor_points"].shape == (8, 32, 3) and batch["xi"].shape == (8, 2, 6)
    # Validation subsets are fixed, training subsets are redrawn.
    assert torch.equal(dm.val_set[0]["anchor_points"], dm.val_set[0]["anchor_points"])
    assert not torch.equal(dm.train_set[0]["anchor_points"], dm.train_set[0]["anchor_points"])


def test_data_module_uses_split_val_and_category_splits(tmp_path):
    root = write_synthetic_data(tmp_path, num_demos=30, val_in_instance_split=True)
    dm = PrimitiveDataModule(root, "align", "instance", num_points=16)
    dm.setup()
    assert not dm.summary["val_held_out_from_train"] and dm.summary["val_examples"] == 4
    dm = PrimitiveDataModule(root, "align", "category:mug", num_points=16)
    dm.setup()
    assert dm.summary["split"] == "category-mug"
    assert "mug" not in dm.summary["train_function_category"]
    # The normaliser sees the training part only.
    train_poses = np.load(root / "examples" / "align.npz")["poses"]
    assert not torch.allclose(dm.normalizer.mean, TangentNormalizer.from_poses(train_poses).mean)


def test_missing_split_and_relation(synthetic_data):
    with pytest.raises(CpmError, match=r"no split 'category:knife'; available: .*category:mug.*instance"):
        PrimitiveDataModule(synthetic_data, "align", "category:knife").setup()
    with pytest.raises(
        CpmError, match=r"examples/tilt.npz: no training examples .*it has examples for: align.*cpmlang data generate"
    ):
        PrimitiveDataModule(synthetic_data, "tilt", "instance").setup()


def test_bad_examples_file(tmp_path):
    root = write_synthetic_data(tmp_path, num_demos=10)
    arrays = dict(np.load(root / "examples" / "align.npz"))
    arrays["poses"] = arrays["poses"][:, :, :3]
    np.savez(root / "examples" / "align.npz", **arrays)
    with pytest.raises(CpmError, match=r"align.npz: poses must have shape \(10, N, 4, 4\)"):
        PrimitiveDataModule(root, "align").setup()
    del arrays["demo_ids"]
    np.savez(root / "examples" / "align.npz", **arrays)
    with pytest.raises(CpmError, match="missing key 'demo_ids'"):
        PrimitiveDataModule(root, "align").setup()


def test_parse_max_time():
    assert parse_max_time("00:00:10:00").total_seconds() == 600
    assert parse_max_time("10").total_seconds() == 600
    assert parse_max_time("1:30:00").total_seconds() == 5400
    assert parse_max_time("90s").total_seconds() == 90
    with pytest.raises(CpmError, match="--max-time"):
        parse_max_time("ten minutes")


def test_train_export_and_resume(synthetic_data, tmp_path):
    out, run = tmp_path / "out", tmp_path / "run"
    result = train_primitive(
        "align",
        data_dir=synthetic_data,
        config="tiny",
        max_steps=6,
        out_dir=out,
        run_dir=run,
        progress=False,
        threads=1,
        command="cpmlang train primitive align --config tiny",
    )
    assert result.steps == 6 and result.best_val_loss is not None
    assert (run / "checkpoints" / "last.ckpt").is_file() and (run / "logs").is_dir()
    assert json.loads((run / "model_config.json").read_text())["name"] == "tiny"
    loaded = load_primitive(out)
    assert loaded.relation == "align" and loaded.config.name == "tiny"
    card = (out / "README.md").read_text()
    for text in (
        "## Split",
        "- name: instance",
        "- steps: 6",
        "## Validation",
        "best_val_loss",
        "plateau_step_95",
        "curve",
        "## Command",
        "cpmlang train primitive align --config tiny",
        "## Git commit",
        "## Timing",
        "## Quality",
    ):
        assert text in card, text
    again = train_primitive(
        "align", data_dir=synthetic_data, max_steps=10, out_dir=out, run_dir=run, resume=True, progress=False, threads=1
    )
    assert again.steps == 10  # continued from step 6, with the run's saved config
    assert load_primitive(out).config.name == "tiny"


def test_the_same_training_twice_gives_the_same_weights_bit_for_bit(synthetic_data, tmp_path):
    """What lets a benchmark retrain a model whose weights were not archived and call it the
    same model: a training is a function of its inputs (seeded; one thread; the numerics
    cpmlang.numerics pins)."""
    from safetensors.torch import load_file

    weights = []
    for name in ("first", "second"):
        train_primitive(
            "align",
            data_dir=synthetic_data,
            config="tiny",
            max_steps=8,
            out_dir=tmp_path / name,
            run_dir=tmp_path / f"{name}-run",
            progress=False,
            threads=1,
        )
        (file,) = (tmp_path / name).glob("*.safetensors")
        weights.append(load_file(file))
    assert weights[0].keys() == weights[1].keys() and weights[0]
    for key in weights[0]:
        assert torch.equal(weights[0][key], weights[1][key]), key


def test_the_plateau_is_the_first_step_with_95_percent_of_the_improvement():
    from cpmlang.training import BestWeights

    best = BestWeights()
    assert best.plateau_step() is None and best.curve() == []
    best.history = [(10, 1.0), (20, 0.5), (30, 0.06), (40, 0.0), (50, 0.02)]
    assert best.plateau_step() == 40  # 0.06 is 94% of the way from 1.0 to 0.0
    assert best.plateau_step(0.9) == 30
    assert best.curve(3) == [[10, 1.0], [30, 0.06], [50, 0.02]]


def test_resume_without_checkpoint(synthetic_data, tmp_path):
    with pytest.raises(CpmError, match="nothing to resume"):
        train_primitive("align", data_dir=synthetic_data, config="tiny", run_dir=tmp_path / "none", out_dir=tmp_path, resume=True)


def test_train_leaves_the_thread_count_alone(synthetic_data, tmp_path):
    before = torch.get_num_threads()
    train_primitive(
        "align",
        data_dir=synthetic_data,
        config="tiny",
        max_steps=1,
        out_dir=tmp_path / "o",
        run_dir=tmp_path / "r",
        progress=False,
        threads=2,
    )
    assert torch.get_num_threads() == before


def test_bf16_falls_back_to_32_bit_on_a_cpu_without_bf16(monkeypatch):
    import cpmlang.training as training

    monkeypatch.setattr(training, "cpu_has_bf16", lambda: False)
    with pytest.warns(UserWarning, match="no native bfloat16"):
        assert training.cpu_precision("bf16-mixed") == "32-true"
    assert training.cpu_precision("32-true") == "32-true"
    assert training.build_trainer(precision="bf16-mixed", accelerator="cpu").precision == "32-true"
    monkeypatch.setattr(training, "cpu_has_bf16", lambda: True)
    assert training.cpu_precision("bf16-mixed") == "bf16-mixed"


def test_card_renders_a_curve_as_rows():
    from cpmlang.models.io import render_card

    card = render_card({"relation": "align", "validation": {"best_val_loss": 0.25, "curve": [[10, 0.5], [20, 0.25]]}})
    assert "- curve:\n  - 10, 0.5\n  - 20, 0.25" in card  # one (step, loss) row a line, not four loose numbers
