"""cpmlang.parallel: the local and Ray backends of ``data generate`` and ``bench tables``.

The Ray tests start one local Ray instance for the module (2 CPUs, no dashboard) and are
skipped when Ray is not installed (``pip install 'cpmlang[ray]'``).
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from cpmlang import numerics
from cpmlang.bench.experiments import get_scale, run_jobs
from cpmlang.errors import CpmError
from cpmlang.parallel import RAY_MISSING, LocalExecutor, make_executor

SHARD = 2


def _error(executor, function, jobs) -> BaseException:
    with pytest.raises(Exception) as caught:
        list(executor.map_unordered(function, jobs))
    return caught.value


def _same_shard_bytes(a, b):
    """``a`` and ``b`` hold the same shard files, byte for byte."""
    files_a = sorted(p.relative_to(a) for p in a.rglob("shard-*.npz"))
    assert files_a and files_a == sorted(p.relative_to(b) for p in b.rglob("shard-*.npz"))
    for name in files_a:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


# -- local -------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "options", [{"workers": 1}, {"workers": 2, "start_method": "fork", "max_tasks_per_child": 1}, {"workers": 2}]
)
def test_local_backend_runs_every_job_and_reraises_errors(options):
    executor = LocalExecutor(**options)
    assert sorted(executor.map_unordered(math.sqrt, [16.0, 1.0, 9.0, 4.0])) == [1.0, 2.0, 3.0, 4.0]
    error = _error(executor, get_scale, ["cpu", "no-such-scale"])
    assert type(error) is CpmError and "unknown scale 'no-such-scale'" in str(error)


def _step(job):
    """Test jobs: ("square", v) -> v*v; ("wait", path) waits up to 60 s for the file; ("go", path)
    returns at once (its follow-up writes the file)."""
    import time
    from pathlib import Path

    kind, value = job
    if kind == "square":
        return kind, value * value
    if kind == "wait":
        deadline = time.monotonic() + 60
        while not Path(value).exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        return kind, Path(value).exists()
    if kind == "touch":
        Path(value).write_text("x")
    return kind, value


def _squares_below_50(result):
    kind, value = result
    return [("square", value)] if kind == "square" and value < 50 else []


def _touch_after_go(result):
    kind, value = result
    return [("touch", value)] if kind == "go" else []


@pytest.mark.parametrize(
    "options", [{"workers": 1}, {"workers": 2, "start_method": "fork", "max_tasks_per_child": 1}, {"workers": 2}]
)
def test_follow_up_jobs_run_in_the_same_pool(options):
    executor = LocalExecutor(**options)
    results = executor.map_unordered(_step, [("square", 2), ("square", 3)], _squares_below_50)
    assert sorted(v for _, v in results) == [4, 9, 16, 81, 256]  # 2 -> 4 -> 16 -> 256; 3 -> 9 -> 81


@pytest.mark.parametrize("options", [{"workers": 2, "start_method": "fork"}, {"workers": 2}])
def test_a_follow_up_starts_while_a_first_job_still_runs(tmp_path, options):
    """The first job waits for a file that only the other job's follow-up writes: were follow-ups
    held until every first job had finished, it would wait out its 60 s and find none."""
    flag = str(tmp_path / "flag")
    results = dict(LocalExecutor(**options).map_unordered(_step, [("wait", flag), ("go", flag)], _touch_after_go))
    assert results == {"wait": True, "go": flag, "touch": flag}


def test_follow_ups_run_before_the_jobs_not_yet_started_serially():
    results = LocalExecutor(workers=1).map_unordered(_step, [("square", 2), ("square", 3)], _squares_below_50)
    assert [v for _, v in results] == [4, 16, 256, 9, 81]  # 2's chain is finished before 3 starts


def _logged_step(job):
    """Test jobs in a folder: each appends its kind to ``starts`` as it starts; "wait" waits up
    to 60 s for ``flag``, "touch" writes it, "go" and "square" return at once."""
    import time
    from pathlib import Path

    kind, folder = job
    with open(Path(folder) / "starts", "a") as starts:
        starts.write(kind + "\n")
    if kind == "wait":
        deadline = time.monotonic() + 60
        while not (Path(folder) / "flag").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
    if kind == "touch":
        (Path(folder) / "flag").write_text("x")
    return kind, folder


@pytest.mark.parametrize("options", [{"workers": 2, "start_method": "fork"}, {"workers": 2}])
def test_a_follow_up_goes_ahead_of_a_first_job_not_yet_started(tmp_path, options):
    """Two workers, three first jobs: "wait" holds one worker until the flag exists, "go" ends at
    once and its follow-up "touch" writes the flag. The follow-up must take the free worker
    before "square" (queued first) does; were it queued behind, "square" would start first."""
    jobs = [("wait", str(tmp_path)), ("go", str(tmp_path)), ("square", str(tmp_path))]
    finished = sorted(kind for kind, _ in LocalExecutor(**options).map_unordered(_logged_step, jobs, _touch_after_go))
    assert finished == ["go", "square", "touch", "wait"]
    starts = (tmp_path / "starts").read_text().split()
    assert starts.index("touch") < starts.index("square"), starts


def test_run_jobs_reports_each_result():
    seen = []
    assert sorted(run_jobs(math.sqrt, [4.0, 9.0], workers=2, progress=seen.append)) == [2.0, 3.0]
    assert sorted(seen) == [2.0, 3.0]


def test_bad_backend_options_are_user_errors():
    with pytest.raises(CpmError, match="unknown backend 'slurm'"):
        make_executor("slurm")
    with pytest.raises(CpmError, match="--ray-address needs --backend ray"):
        make_executor("local", ray_address="10.0.0.1:6379")


def test_missing_ray_is_a_one_line_error(monkeypatch, tmp_path, capsys):
    from cpmlang.cli import main

    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(CpmError) as caught:
        make_executor("ray")
    assert str(caught.value) == RAY_MISSING and "pip install 'cpmlang[ray]'" in RAY_MISSING
    assert main(["data", "generate", "--task", "pour", "--num", "2", "--out", str(tmp_path / "data"), "--backend", "ray"]) == 1
    assert (
        main(
            [
                "bench",
                "tables",
                "--backend",
                "ray",
                "--dry-run",
                "--cache",
                str(tmp_path / "cache"),
                "--out",
                str(tmp_path / "out"),
            ]
        )
        == 1
    )
    err = capsys.readouterr().err
    assert err.splitlines() == [RAY_MISSING, RAY_MISSING]
    assert not list(tmp_path.rglob("shard-*.npz"))


def test_nothing_imports_ray_with_the_local_backend(tmp_path):
    code = (
        "import math, sys\n"
        "from cpmlang.cli import build_parser\n"
        "import cpmlang.bench.tables, cpmlang.data.generate\n"
        "from cpmlang.parallel import make_executor\n"
        "build_parser()\n"
        "assert sorted(make_executor('local', 2, start_method='fork').map_unordered(math.sqrt, [1.0, 4.0])) == [1.0, 2.0]\n"
        "assert 'ray' not in sys.modules, 'ray was imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=tmp_path, timeout=120)


# -- ray ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ray_instance():
    """A local Ray instance for this module; the executors join it (ray.is_initialized())."""
    ray = pytest.importorskip("ray")
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="WARNING")
    yield ray
    ray.shutdown()


@pytest.mark.slow  # end to end; CI runs it, `-m "not slow"` skips it
def test_ray_backend_runs_every_job_and_reraises_errors_as_local(ray_instance):
    for workers in (None, 1):
        executor = make_executor("ray", workers)
        assert sorted(executor.map_unordered(math.sqrt, [16.0, 1.0, 9.0, 4.0])) == [1.0, 2.0, 3.0, 4.0]
    local = _error(make_executor("local", 1), get_scale, ["no-such-scale"])
    remote = _error(make_executor("ray"), get_scale, ["cpu", "no-such-scale"])
    assert type(remote) is CpmError and str(remote) == str(local)
    remote = _error(make_executor("ray"), math.sqrt, [-1.0])
    assert type(remote) is ValueError and str(remote) == "math domain error"
    seen = []
    assert sorted(run_jobs(math.sqrt, [4.0, 9.0], workers=2, progress=seen.append, backend="ray")) == [2.0, 3.0]
    assert sorted(seen) == [2.0, 3.0]
    # follow-ups (the driver's function; the tasks' must be importable on a worker): 16 -> 4 -> 2 -> 1.41
    results = make_executor("ray", 2).map_unordered(math.sqrt, [16.0], lambda r: [r] if r > 1.5 else [])
    assert sorted(results) == [math.sqrt(2.0), 2.0, 4.0]


@pytest.mark.slow  # end to end; CI runs it, `-m "not slow"` skips it
def test_ray_tasks_run_in_the_drivers_folder_and_environment(ray_instance, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("CPMLANG_PARALLEL_TEST", "from-the-driver")
    executor = make_executor("ray")
    assert list(executor.map_unordered(os.path.abspath, ["."])) == [str(tmp_path)]
    assert list(executor.map_unordered(os.getenv, ["CPMLANG_PARALLEL_TEST"])) == ["from-the-driver"]
    # The numerics pins reach a worker as it starts, before Ray's own imports load numpy there,
    # and from the driver, not from whatever environment the cluster was started in: a value
    # changed in the driver after the instance started is the one the task sees.
    worker_mode = list(executor.map_unordered(lambda _: __import__("cpmlang.numerics").numerics.mode(), [None]))
    assert worker_mode == ["portable" if numerics._pinnable() else "native"]
    monkeypatch.setenv("OPENBLAS_CORETYPE", "Zen")
    assert list(executor.map_unordered(os.getenv, ["OPENBLAS_CORETYPE"])) == ["Zen"]


@pytest.mark.slow  # end to end; CI runs it, `-m "not slow"` skips it
def test_ray_and_local_generate_the_same_shards_and_resume_alike(ray_instance, tmp_path):
    from cpmlang.data.generate import dataset_statistics, generate_dataset

    local, remote = tmp_path / "local", tmp_path / "ray"
    generate_dataset("safe_place", 2 * SHARD, local, workers=1, shard_size=SHARD, base_seed=3, progress=False)
    summary = generate_dataset(
        "safe_place", 2 * SHARD, remote, shard_size=SHARD, base_seed=3, progress=False, backend="ray", workers=None
    )
    assert summary["new_shards"] == 2
    _same_shard_bytes(local, remote)
    assert (local / "safe_place" / "manifest.json").read_bytes() == (remote / "safe_place" / "manifest.json").read_bytes()
    assert dataset_statistics(remote)["safe_place"]["simulated"] == 2 * SHARD
    # A run killed after its first shard, resumed with Ray, ends with the same dataset.
    resumed = tmp_path / "resumed"
    shutil.copytree(local / "safe_place", resumed / "safe_place")
    (resumed / "safe_place" / "shard-00001.npz").unlink()
    summary = generate_dataset("safe_place", 2 * SHARD, resumed, shard_size=SHARD, base_seed=3, progress=False, backend="ray")
    assert summary["new_shards"] == 1
    _same_shard_bytes(local, resumed)
    for name in ("shard-00000.npz", "shard-00001.npz"):
        with np.load(local / "safe_place" / name) as x, np.load(resumed / "safe_place" / name) as y:
            assert all(np.array_equal(x[k], y[k]) for k in x.files)
