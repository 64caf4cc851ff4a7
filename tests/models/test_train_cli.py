"""``cpmlang train primitive``: arguments, user errors, and two-process DDP training."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from cpmlang.cli import main
from cpmlang.models.io import load_primitive


def test_help_lists_the_options(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["train", "primitive", "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    for option in ("--data", "--config", "--split", "--max-epochs", "--max-steps", "--max-time", "--devices",
                   "--strategy", "--resume", "--out", "--run-dir"):
        assert option in out


def test_missing_data_tells_the_user_to_generate_it(tmp_path, capsys):
    status = main(["train", "primitive", "align", "--data", str(tmp_path / "nodata"), "--config", "tiny",
                   "--out", str(tmp_path / "out"), "--run-dir", str(tmp_path / "run")])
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
    status = main(["train", "primitive", "align", "--data", str(synthetic_data), "--config", "tiny",
                   "--split", "category:mug", "--max-steps", "3", "--out", str(out),
                   "--run-dir", str(tmp_path / "run"), "--no-progress", "--threads", "1"])
    assert status == 0
    assert "exported" in capsys.readouterr().out
    assert load_primitive(out).relation == "align"
    assert "- name: category-mug" in (out / "README.md").read_text()


def test_ddp_two_processes_train_one_primitive(synthetic_data, tmp_path):
    """Two CPU processes (gloo) through Lightning's ``ddp``, which re-launches the command."""
    out, run = tmp_path / "out", tmp_path / "run"
    command = [sys.executable, "-m", "cpmlang", "train", "primitive", "align", "--data", str(synthetic_data),
               "--config", "tiny", "--max-steps", "5", "--devices", "2", "--strategy", "ddp",
               "--out", str(out), "--run-dir", str(run), "--no-progress"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
    env.setdefault("GLOO_SOCKET_IFNAME", "lo")  # loopback: sandboxes may have no other interface
    start = time.perf_counter()
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert done.stdout.count("exported") == 1  # rank 0 only
    loaded = load_primitive(out)
    card = (out / "README.md").read_text()
    assert "- devices: 2" in card and "- strategy: ddp" in card and "- steps: 5" in card
    assert loaded.config.name == "tiny"
    assert time.perf_counter() - start < 240


def test_default_output_and_config_come_from_the_registry(synthetic_data, tmp_path, monkeypatch):
    root = tmp_path / "primitives"
    (root / "align").mkdir(parents=True)
    (root / "align" / "spec.yaml").write_text(
        "name: align\ndescription: Align the rims.\nsignature: [function, anchor]\n"
        "model:\n  config: tiny\n  pos_dim: 6\n"
    )
    monkeypatch.setenv("CPMLANG_PRIMITIVES", str(root))
    status = main(["train", "primitive", "align", "--data", str(synthetic_data), "--max-steps", "2",
                   "--run-dir", str(tmp_path / "run"), "--no-progress", "--threads", "1"])
    assert status == 0
    loaded = load_primitive(root / "align")
    assert loaded.config.name == "tiny" and loaded.config.pos_dim == 6  # the spec's override
    assert (root / "align" / "spec.yaml").read_text().startswith("name: align")


def test_bad_override_in_spec_names_the_spec(synthetic_data, tmp_path, monkeypatch, capsys):
    root = tmp_path / "primitives"
    (root / "align").mkdir(parents=True)
    (root / "align" / "spec.yaml").write_text(
        "name: align\ndescription: Align the rims.\nsignature: [function, anchor]\n"
        "model:\n  config: tiny\n  hidden_dim: 64\n"
    )
    monkeypatch.setenv("CPMLANG_PRIMITIVES", str(root))
    assert main(["train", "primitive", "align", "--data", str(synthetic_data), "--run-dir", str(tmp_path / "run")]) == 1
    err = capsys.readouterr().err
    assert "align/spec.yaml: model:" in err and "unknown key 'hidden_dim'" in err
