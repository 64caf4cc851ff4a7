"""``cpmlang train primitive``: arguments, user errors, and two-process DDP training."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from cpmlang.cli import main
from cpmlang.models.io import load_primitive

REPO_PRIMITIVES = Path(__file__).resolve().parents[2] / "primitives"


def test_help_lists_the_options(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["train", "primitive", "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    for option in (
        "--data",
        "--config",
        "--split",
        "--max-epochs",
        "--max-steps",
        "--max-time",
        "--devices",
        "--strategy",
        "--resume",
        "--out",
        "--run-dir",
    ):
        assert option in out


def test_missing_data_tells_the_user_to_generate_it(tmp_path, capsys):
    status = main(
        [
            "train",
            "primitive",
            "align",
            "--data",
            str(tmp_path / "nodata"),
            "--config",
            "tiny",
            "--out",
            str(tmp_path / "out"),
            "--run-dir",
            str(tmp_path / "run"),
        ]
    )
    assert status == 1
    err = capsys.readouterr().err
    assert "nodata/examples/align.npz" in err and "cpmlang data generate" in err
    assert not (tmp_path / "out").exists()


def test_bad_arguments(tmp_path, capsys):
    assert main(["train", "primitive", "align", "--max-time", "soon", "--out", str(tmp_path)]) == 1
    assert "--max-time 'soon'" in capsys.readouterr().err
    assert main(["train", "primitive", "align", "--config", "huge", "--data", str(tmp_path), "--out", str(tmp_path)]) == 1
    assert "unknown model config 'huge'" in capsys.readouterr().err


def test_cli_trains_and_exports(synthetic_data, tmp_path, capsys):
    out = tmp_path / "out"
    status = main(
        [
            "train",
            "primitive",
            "align",
            "--data",
            str(synthetic_data),
            "--config",
            "tiny",
            "--split",
            "category:mug",
            "--max-steps",
            "3",
            "--out",
            str(out),
            "--run-dir",
            str(tmp_path / "run"),
            "--no-progress",
            "--threads",
            "1",
        ]
    )
    assert status == 0
    assert "exported" in capsys.readouterr().out
    assert load_primitive(out).relation == "align"
    assert "- name: category-mug" in (out / "README.md").read_text()


@pytest.mark.slow  # two processes through Lightning DDP
def test_ddp_two_processes_train_one_primitive(synthetic_data, tmp_path):
    """Two CPU processes (gloo) through Lightning's ``ddp``, which re-launches the command."""
    out, run = tmp_path / "out", tmp_path / "run"
    command = [
        sys.executable,
        "-m",
        "cpmlang",
        "train",
        "primitive",
        "align",
        "--data",
        str(synthetic_data),
        "--config",
        "tiny",
        "--max-steps",
        "5",
        "--devices",
        "2",
        "--strategy",
        "ddp",
        "--out",
        str(out),
        "--run-dir",
        str(run),
        "--no-progress",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
    env.setdefault("GLOO_SOCKET_IFNAME", "lo")  # loopback: sandboxes may have no other interface
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert done.stdout.count("exported") == 1  # rank 0 only
    loaded = load_primitive(out)
    card = (out / "README.md").read_text()
    assert "- devices: 2" in card and "- strategy: ddp" in card and "- steps: 5" in card
    assert loaded.config.name == "tiny"


def test_default_output_and_config_come_from_the_registry(synthetic_data, tmp_path, monkeypatch):
    root = tmp_path / "primitives"
    (root / "align").mkdir(parents=True)
    (root / "align" / "spec.yaml").write_text(
        "name: align\ndescription: Align the rims.\nsignature: [function, anchor]\nmodel:\n  config: tiny\n  pos_dim: 6\n"
    )
    monkeypatch.setenv("CPMLANG_PRIMITIVES", str(root))
    status = main(
        [
            "train",
            "primitive",
            "align",
            "--data",
            str(synthetic_data),
            "--max-steps",
            "2",
            "--run-dir",
            str(tmp_path / "run"),
            "--no-progress",
            "--threads",
            "1",
        ]
    )
    assert status == 0
    loaded = load_primitive(root / "align")
    assert loaded.config.name == "tiny" and loaded.config.pos_dim == 6  # the spec's override
    assert (root / "align" / "spec.yaml").read_text().startswith("name: align")


def test_bad_override_in_spec_names_the_spec(synthetic_data, tmp_path, monkeypatch, capsys):
    root = tmp_path / "primitives"
    (root / "align").mkdir(parents=True)
    (root / "align" / "spec.yaml").write_text(
        "name: align\ndescription: Align the rims.\nsignature: [function, anchor]\nmodel:\n  config: tiny\n  hidden_dim: 64\n"
    )
    monkeypatch.setenv("CPMLANG_PRIMITIVES", str(root))
    assert main(["train", "primitive", "align", "--data", str(synthetic_data), "--run-dir", str(tmp_path / "run")]) == 1
    err = capsys.readouterr().err
    assert "align/spec.yaml: model:" in err and "unknown key 'hidden_dim'" in err


def test_default_output_is_the_users_folder_and_the_registry_uses_it(synthetic_data, tmp_path, monkeypatch, capsys):
    """The README's first training command must never touch the shipped primitives/align/."""
    from cpmlang.paths import shipped_primitives_dir
    from cpmlang.registry import Registry

    monkeypatch.delenv("CPMLANG_PRIMITIVES", raising=False)
    monkeypatch.setenv("CPMLANG_HOME", str(tmp_path / "home"))
    shipped = shipped_primitives_dir() / "align" / "model.safetensors"
    before = shipped.read_bytes()
    status = main(
        [
            "train",
            "primitive",
            "align",
            "--data",
            str(synthetic_data),
            "--config",
            "tiny",
            "--max-steps",
            "2",
            "--run-dir",
            str(tmp_path / "run"),
            "--no-progress",
            "--threads",
            "1",
        ]
    )
    assert status == 0
    out = capsys.readouterr().out
    mine = tmp_path / "home" / "primitives" / "align"
    assert f"exported {mine / 'model.safetensors'}" in out and "the registry now uses it for 'align' (user)" in out
    assert shipped.read_bytes() == before
    found = Registry.discover().get("align")
    assert found.directory == mine and found.origin == "user" and found.is_trained
    assert load_primitive(mine).config.name == "tiny"


def test_shipped_weights_are_replaced_only_with_force(synthetic_data, tmp_path, monkeypatch, capsys):
    from cpmlang.paths import shipped_primitives_dir

    monkeypatch.setattr("cpmlang.paths.REPO_ROOT", tmp_path)  # a stand-in checkout, so the real shipped files are safe
    (tmp_path / "primitives").mkdir()
    import shutil

    shutil.copytree(REPO_PRIMITIVES / "align", tmp_path / "primitives" / "align")
    assert shipped_primitives_dir() == tmp_path / "primitives"
    target = tmp_path / "primitives" / "align"
    args = [
        "train",
        "primitive",
        "align",
        "--data",
        str(synthetic_data),
        "--config",
        "tiny",
        "--max-steps",
        "2",
        "--out",
        str(target),
        "--run-dir",
        str(tmp_path / "run"),
        "--no-progress",
        "--threads",
        "1",
    ]
    before = (target / "model.safetensors").read_bytes()
    assert main(args) == 1
    assert "would replace the shipped primitive 'align'" in capsys.readouterr().err
    assert (target / "model.safetensors").read_bytes() == before
    assert main([*args, "--force"]) == 0
    assert (target / "model.safetensors").read_bytes() != before


def test_out_is_a_complete_registry_entry(synthetic_data, tmp_path, monkeypatch, capsys):
    from cpmlang.registry import Registry

    out = tmp_path / "mine" / "align"
    assert (
        main(
            [
                "train",
                "primitive",
                "align",
                "--data",
                str(synthetic_data),
                "--config",
                "tiny",
                "--max-steps",
                "2",
                "--out",
                str(out),
                "--run-dir",
                str(tmp_path / "run"),
                "--no-progress",
                "--threads",
                "1",
            ]
        )
        == 0
    )
    assert f"CPMLANG_PRIMITIVES={out.parent}" in capsys.readouterr().out
    assert (out / "spec.yaml").read_text() == (REPO_PRIMITIVES / "align" / "spec.yaml").read_text()
    monkeypatch.setenv("CPMLANG_PRIMITIVES", str(out.parent))
    assert Registry.discover().get("align").directory == out


def test_zero_steps_are_refused(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:  # a usage error at the command line
        main(["train", "primitive", "align", "--max-steps", "0", "--out", str(tmp_path / "out")])
    assert exit_.value.code == 2 and "argument --max-steps: must be at least 1, got 0" in capsys.readouterr().err
    from cpmlang.errors import CpmError
    from cpmlang.models.train import train_primitive

    with pytest.raises(CpmError, match="must be at least 1"):  # and from Python
        train_primitive("align", max_steps=0, out_dir=tmp_path / "out")
    assert not (tmp_path / "out").exists()
