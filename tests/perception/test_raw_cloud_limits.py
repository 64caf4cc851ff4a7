"""Raw clouds that cannot be clouds, hints that cannot be points, and bounded memory on big clouds
(docs/formats.md, Raw table-scene cloud)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import tracemalloc
import zipfile

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from cpmlang.cli import main
from cpmlang.cli.perception_commands import parse_point
from cpmlang.errors import CpmError
from cpmlang.perception.raw_scene import load_cloud, save_cloud, split_scene_cloud, table_cloud
from cpmlang.perception.regions import radius_components
from cpmlang.sim import make_scene

PLY_HEADER = "ply\nformat ascii 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"


@pytest.fixture(scope="module")
def raw(tmp_path_factory):
    """A raw table cloud (cpmlang scene make --raw) of a fork beside a cup."""
    return table_cloud(make_scene("fork", "cup", 0), seed=0)


@pytest.mark.parametrize(
    "text",
    [
        "ply\nformat ascii 1.0\nend_header\n",  # a header and nothing else
        PLY_HEADER.format(n=0),  # a header declaring no vertices
    ],
)
def test_a_header_only_ply_is_a_clear_error(tmp_path, text, capsys):
    path = tmp_path / "empty.ply"
    path.write_text(text)
    with pytest.raises(
        CpmError, match=r"empty.ply: (a .ply file without vertices|expected points of shape \(N, 3\) with N >= 10)"
    ):
        load_cloud(path)
    assert main(["segment", "--cloud", str(path), "-o", str(tmp_path / "out.npz")]) == 1
    assert "Traceback" not in capsys.readouterr().err


def test_string_points_are_refused(tmp_path, capsys):
    np.savez(tmp_path / "strings.npz", points=np.full((20, 3), "1.5"))
    with pytest.raises(CpmError, match=r"expected points as numbers .*, got dtype <U3"):
        load_cloud(tmp_path / "strings.npz")
    (tmp_path / "text.ply").write_text(PLY_HEADER.format(n=12) + "a b c\n" * 12)
    with pytest.raises(CpmError, match="not a readable .ply file"):
        load_cloud(tmp_path / "text.ply")
    np.savez(tmp_path / "objects.npz", points=np.array([[1.0, 2.0, 3.0]] * 20, dtype=object))
    with pytest.raises(CpmError, match="got dtype object"):
        load_cloud(tmp_path / "objects.npz")
    assert main(["segment", "--cloud", str(tmp_path / "strings.npz"), "-o", str(tmp_path / "out.npz")]) == 1
    assert "Traceback" not in capsys.readouterr().err


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 1e30])
def test_nan_inf_and_far_points_are_refused(tmp_path, raw, bad):
    points = raw.astype(np.float64)
    points[5, 2] = bad
    for suffix in (".npz", ".ply"):
        path = tmp_path / f"bad{suffix}"
        if suffix == ".npz":
            np.savez(path, points=points)
        else:
            path.write_text(PLY_HEADER.format(n=len(points)) + "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in points.tolist()))
        expected = "coordinate of magnitude 1e\\+30" if bad == 1e30 else r"points contain NaN or inf \(1 of"
        with pytest.raises(CpmError, match=expected):
            load_cloud(path)


def test_a_cloud_over_the_size_limit_is_refused_unread(tmp_path, raw, monkeypatch):
    save_cloud(raw, tmp_path / "raw.npz")
    save_cloud(raw, tmp_path / "raw.ply")
    assert len(load_cloud(tmp_path / "raw.npz")) == len(raw)
    monkeypatch.setenv("CPMLANG_MAX_CLOUD_BYTES", "1000")
    for name in ("raw.npz", "raw.ply"):
        with pytest.raises(CpmError, match=r"more than the limit of 1000 bytes.*CPMLANG_MAX_CLOUD_BYTES"):
            load_cloud(tmp_path / name)
    monkeypatch.delenv("CPMLANG_MAX_CLOUD_BYTES")
    bomb = tmp_path / "bomb.npz"
    with zipfile.ZipFile(bomb, "w") as archive:  # a header declaring 12 TB of points
        header = repr({"descr": "<f4", "fortran_order": False, "shape": (10**12, 3)}).encode()
        header += b" " * (-(10 + len(header) + 1) % 64) + b"\n"
        archive.writestr("points.npy", b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header)
    with pytest.raises(CpmError, match="more than the limit of 1073741824 bytes"):
        load_cloud(bomb)
    with pytest.raises(CpmError, match="not a regular file"):
        load_cloud(tmp_path)


@pytest.mark.parametrize("text", ["nan,0,0", "0,inf,0", "1,2", "a,b,c", "0,0,-inf"])
def test_hints_must_be_three_finite_numbers(text, tmp_path, capsys):
    with pytest.raises(CpmError, match=r"--function-near: expected a point as x,y,z in metres \(three finite numbers\)"):
        parse_point(text, "--function-near")
    # refused before the cloud is even read (it does not exist) or the segmenter loaded
    assert main(["segment", "--cloud", str(tmp_path / "none.npz"), "--function-near", text, "-o", str(tmp_path / "o.npz")]) == 1
    err = capsys.readouterr().err
    assert "--function-near: expected a point" in err and "Traceback" not in err


def test_split_refuses_a_nan_hint_before_any_work(raw, monkeypatch):
    import cpmlang.perception.raw_scene as raw_scene

    monkeypatch.setattr(raw_scene, "clean_cloud", lambda points: pytest.fail("cleaned the cloud first"))
    for hint in ([np.nan, 0, 0], [0, 0], "x"):
        with pytest.raises(CpmError, match="three finite coordinates"):
            split_scene_cloud(raw, function_near=hint)


def _components(points, radius):
    """The graph of every pair at once: what radius_components computed before it was chunked."""
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(points), len(points)))
    return connected_components(graph, directed=False)[1]


@pytest.mark.parametrize(
    "count,radius",
    [
        (1, 0.1),
        (2, 0.5),
        (300, 0.1),
        pytest.param(5000, 0.04, marks=pytest.mark.slow),  # over a second each
        pytest.param(5000, 0.08, marks=pytest.mark.slow),
    ],
)
def test_chunked_regions_are_the_regions(count, radius):
    points = np.random.default_rng(count).uniform(0, 1, (count, 3))
    expected = _components(points, radius)
    for chunk in (1, 7, 500, 4096):
        np.testing.assert_array_equal(radius_components(points, radius, chunk=chunk), expected)


@pytest.mark.slow  # a dense cloud, over a second; CI runs it, `-m "not slow"` skips it
def test_regions_of_a_dense_cloud_take_bounded_memory():
    # 64 000 points 1 apart, radius 3.5: ~5.7 million pairs, whose list alone is 91 MB (207 MB
    # peak for all of them at once); in chunks of 4096 points the peak stays well below.
    grid = np.stack(np.meshgrid(*[np.arange(40.0)] * 3), -1).reshape(-1, 3)
    grid += np.random.default_rng(0).normal(0, 0.01, grid.shape)
    tracemalloc.start()
    try:
        labels = radius_components(grid, 3.5)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert labels.max() == 0 and peak < 120e6


BIG_CLOUD = textwrap.dedent("""
    import resource, sys
    limit = int(2.5 * 2**30)
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    from cpmlang.cli.perception_commands import scene_from_input
    scene, predictions = scene_from_input(cloud_path=sys.argv[1])
    print(len(scene.function.points), len(scene.anchor.points), sorted(scene.function.part_names),
          resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
""")


@pytest.mark.skipif(sys.platform != "linux", reason="RLIMIT_AS and ru_maxrss in kB are Linux's")
@pytest.mark.slow  # end to end; CI runs it, `-m "not slow"` skips it
def test_a_megapixel_cloud_becomes_a_scene_in_bounded_memory(tmp_path, raw):
    # A 1-megapixel cloud: the raw cloud `cpmlang scene make --raw` writes, upsampled with 1 mm jitter.
    rng = np.random.default_rng(0)
    big = raw[rng.integers(0, len(raw), 1_000_000)] + rng.normal(0, 0.001, (1_000_000, 3)).astype(np.float32)
    np.savez(tmp_path / "big.npz", points=big)
    env = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}  # no per-thread arenas
    done = subprocess.run(
        [sys.executable, "-c", BIG_CLOUD, str(tmp_path / "big.npz")],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, **env},
    )
    assert done.returncode == 0, done.stderr[-3000:]
    words = done.stdout.split()
    function, anchor, maxrss_kb = int(words[0]), int(words[1]), int(words[-1])
    assert function > 500 and anchor > 5000 and "'head'" in done.stdout  # the fork, its head found, and the cup
    assert maxrss_kb * 1024 < 2e9, f"peak resident memory {maxrss_kb / 1e6:.2f} GB"
