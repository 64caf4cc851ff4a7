"""``cpmlang bench tables``: the smoke scale end to end, the cache, invalidation and resume."""

from __future__ import annotations

import json
import shutil
import time

import numpy as np
import pytest

from cpmlang.bench.cache import Cache
from cpmlang.bench.experiments import TABLES, Experiment, all_experiments, select_experiments
from cpmlang.bench.scales import SCALES
from cpmlang.bench.tables import run_tables

pytestmark = pytest.mark.slow  # runs the smoke benchmark and its cache end to end; `-m "not slow"` skips it

SCALE = SCALES["smoke"]


def _copy(smoke_data, smoke_run, tmp_path):
    """A private copy of the dataset and of the smoke run's cache (the tests below modify them)."""
    data, cache = tmp_path / "data", tmp_path / "cache"
    shutil.copytree(smoke_data, data)
    shutil.copytree(smoke_run[0], cache)
    return data, cache


def test_smoke_scale_runs_end_to_end_and_writes_well_formed_tables(smoke_run):
    _, out, summary, _ = smoke_run
    assert not summary["failed"], summary["failed"]
    expected = {e.name for e in all_experiments(SCALE)} - set(summary["skipped"])
    assert len(expected) >= 20
    assert {name.rsplit("@", 1)[0] for name in summary["evaluated"]} == expected
    report = (out / "REPORT.md").read_text()
    for table in TABLES.values():
        assert table.title in report
    assert "Produced by" in report and "paper" in report
    assert "| CPM (ours) |" in report and "⟨align, rim, rim⟩" in report
    for image in ("table2.png", "table2_success.png", "table4.png"):
        assert (out / image).stat().st_size > 1000
    assert "| CPM vs |" in report
    data = json.loads((out / "REPORT.json").read_text())
    assert data["scale"] == "smoke" and set(data["tables"]) == set(TABLES)
    table1 = data["tables"]["table1"]
    cpm = next(c for c in table1["cells"] if c["method"] == "cpm" and c["mean"] is not None)
    assert cpm["ci"][0] <= cpm["mean"] <= cpm["ci"][1]
    assert table1["paired"] and all(p["verdict"] in ("ahead", "tie", "behind") for p in table1["paired"])
    for name in expected:
        result = json.loads((out / "experiments" / f"{Experiment(*name.split('/')).slug}.json").read_text())
        assert result["experiment"] == name and "commit" in result["provenance"]
        (seed,) = result["seeds"]
        assert seed["trials"] == seed["cases"] * SCALE.samples and 1 <= seed["cases"] <= SCALE.cases[result["task"]]
        assert 0 <= result["score"] <= 100 and 0 <= result["success_rate"] <= 100


def test_a_second_run_recomputes_nothing(smoke_data, smoke_run):
    cache, out, first, _ = smoke_run
    done = {p: p.stat().st_mtime_ns for p in cache.glob("models/*/done.json")}
    evaluations = {p: p.stat().st_mtime_ns for p in cache.glob("evaluations/*.json")}
    again = run_tables("smoke", data_dir=smoke_data, out_dir=out, cache_dir=cache, log=None)
    assert again["trained"] == [] and again["evaluated"] == [] and not again["failed"]
    assert len(again["eval_cached"]) == len(first["evaluated"])
    assert {p: p.stat().st_mtime_ns for p in cache.glob("models/*/done.json")} == done
    assert {p: p.stat().st_mtime_ns for p in cache.glob("evaluations/*.json")} == evaluations


def test_changing_a_split_file_invalidates_only_its_experiments(smoke_data, smoke_run, tmp_path):
    data, cache = _copy(smoke_data, smoke_run, tmp_path)
    only = ["safe_place/category:fork/pc_ddpm", "safe_place/instance/pc_ddpm"]
    # The key hashes contents, not paths: the copied dataset is the same dataset.
    assert run_tables("smoke", data_dir=data, out_dir=tmp_path / "out", cache_dir=cache, only=only, log=None)["trained"] == []
    split = data / "splits" / "category-fork.json"
    parts = json.loads(split.read_text())
    parts["train"] = parts["train"][1:]
    split.write_text(json.dumps(parts))
    summary = run_tables("smoke", data_dir=data, out_dir=tmp_path / "out", cache_dir=cache, only=only, log=None)
    assert summary["trained"] == ["safe_place/category:fork/pc_ddpm"]
    assert sorted(summary["evaluated"]) == ["safe_place/category:fork/pc_ddpm@0"]
    assert "safe_place/instance/pc_ddpm@0" in summary["eval_cached"]
    # The archive (written by the first run) holds that training under the old split only: the
    # run says which input differs.
    assert summary["archived_under_other_inputs"] == {"safe_place/category:fork/pc_ddpm": ["split_file"]}


def test_changing_a_config_value_invalidates_the_training(smoke_data, smoke_run, tmp_path):
    data, cache = _copy(smoke_data, smoke_run, tmp_path)
    experiment = Experiment("safe_place", "instance", "transformer_bc")
    before = Cache(cache, SCALE, data).training_key(experiment)
    changed = SCALE.with_changes(model_overrides={"lr": 0.01})
    assert Cache(cache, changed, data).training_key(experiment) != before
    assert Cache(cache, SCALE.with_changes(train_steps=21), data).training_key(experiment) != before
    # Data of the other task does not belong to this experiment's inputs.
    (data / "pour" / "shard-00000.npz").unlink()
    assert Cache(cache, SCALE, data).training_key(experiment) == before
    summary = run_tables(changed, data_dir=data, out_dir=tmp_path / "out", cache_dir=cache, only=[experiment.name], log=None)
    assert summary["trained"] == [experiment.name] and summary["evaluated"] == [f"{experiment.name}@0"]


def _killed_mid_run(smoke_data, smoke_run, tmp_path):
    """A copy of the smoke run as if killed while training one experiment and before
    evaluating another: (data, cache, the experiment, the other)."""
    data, cache = _copy(smoke_data, smoke_run, tmp_path)
    experiment = Experiment("safe_place", "instance", "pc_ddpm")
    store = Cache(cache, SCALE, data)
    (store.model_folder(experiment) / "done.json").unlink()
    other = Experiment("safe_place", "category:fork", "primitive:touch")
    store.evaluation_path(other, 0).unlink()
    return data, cache, experiment, other


def test_a_killed_run_resumes_at_the_unfinished_experiments(smoke_data, smoke_run, tmp_path):
    data, cache, experiment, other = _killed_mid_run(smoke_data, smoke_run, tmp_path)
    summary = run_tables("smoke", data_dir=data, out_dir=tmp_path / "out", cache_dir=cache, log=None)
    assert summary["trained"] == [experiment.name]
    assert sorted(summary["evaluated"]) == sorted([f"{experiment.name}@0", f"{other.name}@0"])


def test_evaluations_of_finished_trainings_share_the_pool_with_the_trainings(smoke_data, smoke_run, tmp_path, monkeypatch):
    import cpmlang.bench.tables as tables

    data, cache, experiment, other = _killed_mid_run(smoke_data, smoke_run, tmp_path)
    pools, follow_ups = [], []

    def named(specs):
        return [(kind, spec["experiment"]["method"], spec["experiment"]["split"]) for kind, spec in specs]

    def recording(function, specs, *args, follow_up=None, **kwargs):
        pools.append(named(specs))

        def recorded(result):
            jobs = follow_up(result)
            follow_ups.extend(named(jobs))
            return jobs

        return real(function, specs, *args, follow_up=recorded if follow_up else None, **kwargs)

    real = tables.run_jobs
    monkeypatch.setattr(tables, "run_jobs", recording)
    run_tables("smoke", data_dir=data, out_dir=tmp_path / "out", cache_dir=cache, log=None)
    # The training first, the evaluation that needs no training beside it; the new training's
    # evaluation joins that pool when the training ends, and nothing is left for a second one.
    assert pools[0] == [("train", "pc_ddpm", "instance"), ("eval", "primitive:touch", "category:fork")]
    assert follow_ups == [("eval", "pc_ddpm", "instance")]
    assert pools[1:] == [[]]
    assert (tmp_path / "out" / "REPORT.md").is_file()


def test_only_selects_tables_and_globs():
    assert {e.method for e in select_experiments(SCALE, ["table3"])} == {
        "cpm_6d",
        "cpm_object_frames",
        "cpm_train_composed",
        "cpm_direct_sum",
        "cpm",
    }
    assert [e.name for e in select_experiments(SCALE, ["pour/instance/cpm"])] == ["pour/instance/cpm"]
    with pytest.raises(Exception, match="matches no experiment"):
        select_experiments(SCALE, ["nothing/*"])


def test_killing_a_parallel_run_leaves_no_workers(tmp_path):
    """Workers that ignore SIGTERM (as Lightning's trainers do) still end with their parent."""
    import os
    import signal
    import subprocess
    import sys

    script = tmp_path / "pool.py"
    pids = tmp_path / "pids"
    script.write_text(
        "import os, signal, sys, time\n"
        "from cpmlang.bench.pool import run_jobs\n"
        "def job(path):\n"
        "    signal.signal(signal.SIGTERM, lambda *a: None)\n"
        "    with open(path, 'a') as f: f.write(f'{os.getpid()}\\n')\n"
        "    time.sleep(120)\n"
        "if __name__ == '__main__':\n"
        "    run_jobs(job, [sys.argv[1], sys.argv[1]], workers=2)\n"
    )
    parent = subprocess.Popen([sys.executable, str(script), str(pids)], cwd=tmp_path)
    deadline = time.time() + 60
    while time.time() < deadline and (not pids.exists() or len(pids.read_text().split()) < 2):
        time.sleep(0.2)
    workers = [int(p) for p in pids.read_text().split()]
    assert len(workers) == 2
    parent.send_signal(signal.SIGTERM)
    parent.wait(timeout=30)

    def alive(pid: int) -> bool:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        # A zombie of an already-dead process counts as gone.
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().split(")")[-1].split()[0] != "Z"

    deadline = time.time() + 10
    while time.time() < deadline and any(alive(p) for p in workers):
        time.sleep(0.2)
    assert not any(alive(p) for p in workers)


def test_cells_carry_intervals_and_pairs_match_on_the_same_cases():
    """A cell's interval resamples cases within each held-out category; CPM minus a baseline
    is taken on the cases both were evaluated on, and its verdict follows the interval."""
    from cpmlang.bench.aggregate import cell_interval, cell_value, paired_difference

    table = TABLES["table3"]  # category splits averaged into one column per task
    rng = np.random.default_rng(0)
    results = {}
    for category, shift in (("mug", 30.0), ("pan", 20.0)):
        base = rng.uniform(20, 60, size=30)
        for method, values in (("cpm", base + shift), ("cpm_direct_sum", base)):
            cases = {f"0/{category}-{i}": float(v) for i, v in enumerate(values)}
            if method == "cpm_direct_sum":
                cases.pop(f"0/{category}-0")  # a case the ablation was not evaluated on
            name = Experiment("pour", f"category:{category}", method).name
            results[name] = {
                "score": float(np.mean(list(cases.values()))),
                "score_std": None,
                "score_per_seed": [float(np.mean(list(cases.values())))],
                "score_per_case": cases,
            }
    low, high = cell_interval(table, results, "pour", "cpm", ("mug", "pan"))
    mean = cell_value(table, results, "pour", "cpm", ("mug", "pan"))["mean"]
    assert low < mean < high and high - low < 20
    pair = paired_difference(table, results, "pour", "cpm", "cpm_direct_sum", ("mug", "pan"))
    assert pair["cases"] == 58 and pair["difference"] == pytest.approx(25.0)
    assert pair["verdict"] == "ahead" and pair["ci"][0] == pytest.approx(25.0) == pair["ci"][1]
    assert paired_difference(table, results, "pour", "cpm", "pc_ddpm", ("mug", "pan")) is None


def test_a_network_short_of_its_budget_is_named():
    from cpmlang.bench.jobs import budget_shortfalls

    training = {"align": {"steps": 500}, "tilt": {"steps": 81, "seconds": 150.0}, "facing_up": {"steps": 500}}
    assert budget_shortfalls(training, 500) == [("tilt", 81)]
    assert budget_shortfalls({"steps": 92, "seconds": 150.0}, 500) == [("network", 92)]
    assert budget_shortfalls({"steps": 92}, None) == [] and budget_shortfalls({"demonstrations": 40}, 500) == []


def test_a_run_resumes_from_the_committed_archive_alone(smoke_data, smoke_run, tmp_path):
    """A new machine has only the archive (no cache, no weights): nothing is recomputed; an
    evaluation missing from it retrains its training (the weights are not archived), and the
    new record re-keys that training's evaluations."""
    _, out, _, _ = smoke_run
    archive = tmp_path / "archive"
    shutil.copytree(out / "archive", archive)
    assert any(archive.rglob("done.json")) and not any(archive.rglob("*.safetensors"))
    first = tmp_path / "cache"
    summary = run_tables("smoke", data_dir=smoke_data, out_dir=tmp_path / "out", cache_dir=first, archive_dir=archive, log=None)
    assert summary["trained"] == [] and summary["evaluated"] == [] and not summary["failed"]
    experiment = Experiment("safe_place", "instance", "pc_ddpm")
    (archive / Cache(first, SCALE, smoke_data).evaluation_path(experiment, 0).relative_to(first)).unlink()
    again = run_tables(
        "smoke", data_dir=smoke_data, out_dir=tmp_path / "out2", cache_dir=tmp_path / "cache2", archive_dir=archive, log=None
    )
    assert again["trained"] == [experiment.name] and again["evaluated"] == [f"{experiment.name}@0"]
    assert not again["failed"]


def test_a_second_training_seed_is_its_own_training_and_row(smoke_data, tmp_path):
    """The training-variance rows: the same experiment trained with the config's seed + 1 is a
    separate training (its own key, the first training's key unchanged) and a row of the report."""
    cpu = SCALES["cpu"]
    names = {e.name for e in all_experiments(cpu)}
    assert "pour/category:mug/cpm+train1" in names and "safe_place/category:fork/part_aware_pc_ddpm+train1" in names
    scale = SCALE.with_changes(variance={"safe_place": ("pc_ddpm",)})
    first, second = Experiment("safe_place", "category:fork", "pc_ddpm"), Experiment("safe_place", "category:fork", "pc_ddpm", 1)
    store = Cache(tmp_path / "cache", scale, smoke_data)
    assert "train_seed" not in store.training_inputs(first)
    assert store.training_config(second)["seed"] == store.training_config(first)["seed"] + 1
    assert store.training_key(first) != store.training_key(second)
    summary = run_tables(
        scale,
        data_dir=smoke_data,
        out_dir=tmp_path / "out",
        cache_dir=tmp_path / "cache",
        only=["safe_place/category:fork/pc_ddpm*"],
        log=None,
    )
    assert sorted(summary["trained"]) == [first.name, second.name] and not summary["failed"]
    report = (tmp_path / "out" / "REPORT.md").read_text()
    assert "### Training variance" in report and "| safe_place | fork |" in report
    (row,) = json.loads((tmp_path / "out" / "REPORT.json").read_text())["training_variance"]
    assert row["experiment"] == second.name and row["paired"]["verdict"] in ("ahead", "tie", "behind")


def test_an_unchanged_experiment_file_keeps_the_provenance_that_computed_it(tmp_path):
    from cpmlang.bench.render import write_experiment_files

    result = {"task": "pour", "split": "category:mug", "method": "cpm", "score": 50.0, "per_case": [1.0, 2.0]}
    write_experiment_files({"a": result}, SCALE, tmp_path, "stage 1")
    (path,) = (tmp_path / "experiments").glob("*.json")
    write_experiment_files({"a": dict(result)}, SCALE, tmp_path, "stage 2")
    assert json.loads(path.read_text())["provenance"]["command"] == "stage 1"
    write_experiment_files({"a": {**result, "score": 51.0}}, SCALE, tmp_path, "stage 3")
    assert json.loads(path.read_text())["provenance"]["command"] == "stage 3"


def test_another_samplers_run_goes_beside_the_report(smoke_data, smoke_run, tmp_path):
    """``--sampler`` writes a report that names its sampler; ``--beside`` puts its table 2 into
    the scale's own report, paired on the same cases; another scale's report is refused."""
    from cpmlang.errors import CpmError

    data, cache = _copy(smoke_data, smoke_run, tmp_path)
    only = ["safe_place/category:fork/cpm"]
    options = dict(data_dir=data, cache_dir=cache, only=only, log=None)
    run_tables(SCALE, out_dir=tmp_path / "ddim2", sampler="ddim", sampler_steps=2, **options)
    assert json.loads((tmp_path / "ddim2" / "REPORT.json").read_text())["sampler"] == "ddim-2"
    summary = run_tables(SCALE, out_dir=tmp_path / "main", beside=tmp_path / "ddim2", **options)
    assert not summary["evaluated"]  # the scale's own evaluations are cached
    assert "### Table 2 with ddim-2 beside ddim-4" in (tmp_path / "main" / "REPORT.md").read_text()
    second = json.loads((tmp_path / "main" / "REPORT.json").read_text())["second_sampler"]
    (fork,) = [c for c in second["cells"] if c["category"] == "fork"]
    assert fork["paired"]["cases"] >= 1 and fork["paired"]["verdict"] in ("ahead", "tie", "behind")
    with pytest.raises(CpmError, match="a smoke run's report; this run is cpu"):
        run_tables(SCALES["cpu"], out_dir=tmp_path / "cpu", beside=tmp_path / "ddim2", **options)


def test_a_second_sampler_in_the_same_run_trains_each_model_once_for_both(smoke_data, smoke_run, tmp_path, monkeypatch):
    """``--also-sampler``: a model trained in the run is evaluated under both samplers as it
    ends, its evaluation under the run's own sampler too (cached, but re-keyed by the new
    training); the second sampler's report is what a ``--sampler`` run would write, and goes
    beside the run's own."""
    import cpmlang.bench.tables as tables

    data, cache = _copy(smoke_data, smoke_run, tmp_path)
    experiment = Experiment("safe_place", "category:fork", "cpm")
    # As restored from an archive: the record and the evaluation, no weights.
    shutil.rmtree(Cache(cache, SCALE, data).model_folder(experiment) / "artifacts")
    pools = []
    real = tables.run_jobs
    monkeypatch.setattr(
        tables, "run_jobs", lambda function, specs, *a, **k: pools.append(len(specs)) or real(function, specs, *a, **k)
    )
    options = dict(data_dir=data, cache_dir=cache, only=[experiment.name], log=None)
    also = dict(also_sampler="ddim", also_sampler_steps=2, also_out=tmp_path / "ddim2")
    summary = run_tables(SCALE, out_dir=tmp_path / "main", **options, **also)
    assert summary["trained"] == [experiment.name]
    assert sorted(summary["evaluated"]) == [f"{experiment.name}@0", f"{experiment.name}@0 (ddim-2)"]
    assert pools == [1, 0]  # the training alone; both evaluations followed it, none was left for the end
    assert json.loads((tmp_path / "ddim2" / "REPORT.json").read_text())["sampler"] == "ddim-2"
    assert any((tmp_path / "ddim2" / "archive" / "evaluations").glob("*.json"))
    assert "### Table 2 with ddim-2 beside ddim-4" in (tmp_path / "main" / "REPORT.md").read_text()
    # The same as a --sampler run of the same trainings: nothing left to compute for it.
    alone = run_tables(SCALE, out_dir=tmp_path / "ddim2-alone", sampler="ddim", sampler_steps=2, **options)
    assert alone["trained"] == [] and alone["evaluated"] == []
    assert run_tables(SCALE, out_dir=tmp_path / "main", **options, **also)["evaluated"] == []
